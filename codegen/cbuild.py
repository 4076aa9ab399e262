"""Compile C into a shared library: one compiler choice, one flag set, one cache key.

Every C build the project runs on the host goes through :class:`SharedLibrary`: the FMU
binaries (``codegen/build.py``), the native co-simulation master
(``orchestrator/cosim/master.py``) and the host builds of the firmware C
(``orchestrator/common/control_lib.py``). A build is its sources, a flag :class:`Profile`,
include directories, link libraries and the further inputs its product depends on; the
command is always::

    $CC <BASE_CFLAGS> <profile flags> -fPIC -shared -I<dir>... <sources> -o <out> <libraries> -lm

The compiler is :func:`compiler` (``$CC``, else ``cc``, else ``gcc``). :meth:`SharedLibrary.key`
hashes everything the binary is made from: the compiler and its ``--version``, the whole
command (flags, include directories, libraries), the sources, the headers under the include
directories, the listed headers, library files and further inputs. A build is redone only when
that key changes (docs/architecture.md, contract 10), in one of two places:

- :meth:`SharedLibrary.cached`: the key names the file, ``<out_dir>/<stem>_<key>.so`` (host
  builds of the firmware C: variants live side by side, and a rebuilt library is a new path,
  so a process that loaded the old one can load the new one);
- :meth:`SharedLibrary.stamped`: a file with a fixed name, the key beside it in
  ``<out>.inputs`` (the native master, ``build/native/master.so``); :func:`up_to_date` and
  :func:`record_key` are the same test for a product made from the library (an FMU).

Each build writes a temporary file of its own (process and thread) and renames it into place,
so concurrent builds never see half a library. A failed compile raises :class:`CompileError`
naming the build, the command and the compiler's output.

Flag profiles (added to :data:`BASE_CFLAGS`; the only differences between the builds):

- :data:`FMU`: ``-fvisibility=hidden`` (the binary exports the FMI functions only, marked
  visible by the FMI headers) and :data:`FIRMWARE_FLOAT` (controller FMUs compile
  firmware/control);
- :data:`FIRMWARE_HOST`: :data:`FIRMWARE_FLOAT` only; every symbol stays visible, because
  ctypes calls the firmware functions directly;
- :data:`NATIVE`: ``-fvisibility=hidden`` only (master.c marks its ``exo_master_*`` API
  visible); double-precision solver code, not firmware, so contract 3 does not apply.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import shutil
import subprocess
import threading
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)

BASE_CFLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Werror")
"""Flags of every build."""
SHARED_FLAGS: tuple[str, ...] = ("-fPIC", "-shared")
"""Flags that make the output a shared library (after the profile's flags)."""
BASE_LDLIBS: tuple[str, ...] = ("-lm",)
"""Libraries every build links, last on the command line."""

FIRMWARE_FLOAT: tuple[str, ...] = ("-Wdouble-promotion", "-ffp-contract=off")
"""Firmware C (docs/architecture.md, contract 3): no implicit float -> double promotion, and
float arithmetic evaluated as on the Cortex-M3 (no fused multiply-add)."""
HIDDEN: tuple[str, ...] = ("-fvisibility=hidden",)
"""Export only the symbols the sources mark visible."""


@dataclass(frozen=True)
class Profile:
    """The flags one kind of build adds to :data:`BASE_CFLAGS`."""

    name: str
    cflags: tuple[str, ...]

    @property
    def compile_flags(self) -> tuple[str, ...]:
        """:data:`BASE_CFLAGS` and the profile's flags (what an object file is compiled with)."""
        return (*BASE_CFLAGS, *self.cflags)

    @property
    def library_flags(self) -> tuple[str, ...]:
        """:attr:`compile_flags` and :data:`SHARED_FLAGS` (what a shared library is built with)."""
        return (*self.compile_flags, *SHARED_FLAGS)


FMU = Profile("fmu", (*HIDDEN, *FIRMWARE_FLOAT))
"""Model and controller FMU binaries (codegen/build.py)."""
FIRMWARE_HOST = Profile("firmware-host", FIRMWARE_FLOAT)
"""Host builds of the firmware C for ctypes (orchestrator/common/control_lib.py)."""
NATIVE = Profile("native", HIDDEN)
"""The native co-simulation master (orchestrator/cosim/master.py)."""


class CompileError(RuntimeError):
    """The compiler could not be run or failed; the message names the build, the command and
    the compiler's output."""


def compiler() -> str:
    """The host C compiler: ``$CC`` if set, else ``cc``, else ``gcc`` (the first on PATH)."""
    return os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc") or "cc"


@functools.cache
def compiler_identity(cc: str) -> str:
    """``cc --version`` (part of every cache key); once per compiler and process."""
    try:
        run = subprocess.run([cc, "--version"], capture_output=True, text=True, check=False)
    except OSError as exc:
        raise CompileError(f"cannot run the C compiler {cc!r}: {exc}") from exc
    return run.stdout


def header_files(dirs: Iterable[Path]) -> list[Path]:
    """The ``*.h`` files under ``dirs`` (recursively; sorted per directory, each once)."""
    out: list[Path] = []
    seen: set[Path] = set()
    for d in dirs:
        if d.is_dir():
            for p in sorted(d.rglob("*.h")):
                if p not in seen:
                    seen.add(p)
                    out.append(p)
    return out


def stamp_path(artefact: Path) -> Path:
    """Where the key of a fixed-name artefact is kept: ``<artefact>.inputs``."""
    return artefact.with_name(artefact.name + ".inputs")


def up_to_date(artefact: Path, key: str) -> bool:
    """Whether ``artefact`` exists and was made from the inputs of ``key``."""
    stamp = stamp_path(artefact)
    return artefact.is_file() and stamp.is_file() and stamp.read_text().strip() == key


def record_key(artefact: Path, key: str) -> None:
    """Store ``key`` beside ``artefact`` (atomically, after the artefact is in place)."""
    _replace_atomically(stamp_path(artefact), lambda tmp: tmp.write_text(key + "\n"))


def _temporary(path: Path) -> Path:
    """A temporary name next to ``path``, of this process and thread only."""
    return path.with_name(f".{path.name}.{os.getpid()}.{threading.get_ident()}.tmp")


def _replace_atomically(path: Path, write: Callable[[Path], object]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = _temporary(path)
    try:
        write(tmp)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)


@dataclass(frozen=True)
class SharedLibrary:
    """One shared library: what it is compiled from and how.

    ``libraries`` go after the sources (archives, ``-l`` names, linker options; files among
    them are part of the key); ``headers`` are headers outside the include directories (e.g.
    next to the sources); ``inputs`` and ``extra`` (label, bytes) are further files and values
    the product depends on (an FMU's manifest, the code generator). ``what`` names the build
    in errors and logs; ``cc`` defaults to :func:`compiler`."""

    sources: tuple[Path, ...]
    profile: Profile
    include_dirs: tuple[Path, ...] = ()
    libraries: tuple[str, ...] = ()
    headers: tuple[Path, ...] = ()
    inputs: tuple[Path, ...] = ()
    extra: tuple[tuple[str, bytes], ...] = ()
    what: str = "a shared library"
    cc: str = ""

    @property
    def compiler(self) -> str:
        return self.cc or compiler()

    def command(self, out: Path) -> list[str]:
        """The compiler command that writes the library to ``out``."""
        return [self.compiler, *self.profile.library_flags,
                *(f"-I{d}" for d in self.include_dirs), *map(str, self.sources),
                "-o", str(out), *self.libraries, *BASE_LDLIBS]

    def key(self) -> str:
        """SHA-256 (hex) of everything the library is made from."""
        h = hashlib.sha256()

        def add(label: str, data: bytes) -> None:
            h.update(f"{label}\0{len(data)}\0".encode())
            h.update(data)

        cc = self.compiler
        add("cc", cc.encode())
        add("cc --version", compiler_identity(cc).encode())
        add("command", "\0".join(self.command(Path("OUT"))).encode())
        for label, data in self.extra:
            add(label, data)
        library_files = [Path(a) for a in self.libraries if Path(a).is_file()]
        files = [*self.sources, *header_files(self.include_dirs), *self.headers,
                 *library_files, *self.inputs]
        for path in files:
            add(str(path), path.read_bytes())
        return h.hexdigest()

    def build(self, out: Path) -> Path:
        """Compile into ``out`` now (a temporary file renamed into place); return ``out``."""
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = _temporary(out)
        cmd = self.command(tmp)
        log.debug("%s", " ".join(cmd))
        try:
            try:
                run = subprocess.run(cmd, capture_output=True, text=True, check=False)
            except OSError as exc:
                raise CompileError(f"cannot run the C compiler {self.compiler!r}: {exc}") from exc
            if run.returncode != 0:
                raise CompileError(f"compiling {self.what} failed with exit code "
                                   f"{run.returncode}:\n$ {' '.join(cmd)}\n{run.stderr}")
            tmp.replace(out)
        finally:
            tmp.unlink(missing_ok=True)
        return out

    def cached(self, out_dir: Path, stem: str) -> Path:
        """``<out_dir>/<stem>_<key>.so`` (16 hex digits of :meth:`key`), compiled if missing."""
        lib = out_dir / f"{stem}_{self.key()[:16]}.so"
        return lib if lib.is_file() else self.build(lib)

    def stamped(self, out: Path, force: bool = False) -> Path:
        """``out``, compiled when :meth:`key` differs from the one stored beside it (or
        ``force``); the new key is stored after the library is in place."""
        key = self.key()
        if force or not up_to_date(out, key):
            self.build(out)
            record_key(out, key)
        return out
