"""Builds of the DUE firmware's portable C: the ARM ELF (``make firmware``) and a host shared
library of the same files (protocol, safety, control step) for tests and the PIL reference.

The host library compiles exactly the sources the firmware compiles apart from the board
drivers: ``firmware/due/due_protocol.c``, ``due_safety.c``, the control glue and the
``firmware/control`` files listed in ``firmware/control/sources.txt``, with
``-ffp-contract=off`` so that float arithmetic is evaluated as on the Cortex-M3 (no fused
multiply-add; docs/architecture.md, contract 3), through the project's one compile helper
(:mod:`codegen.cbuild`, profile ``FIRMWARE_HOST``).  The same function
(:func:`build_shared_library`) builds
firmware/control alone (:func:`build_control_library`): the control-library tests load it through
tests/control_lib.py, and the stability engine reads the C defaults through it
(:func:`struct_defaults`)."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

from codegen import cbuild
from orchestrator.common.paths import BUILD_DIR, REPO_ROOT

DUE_DIR = REPO_ROOT / "firmware" / "due"
CONTROL_DIR = REPO_ROOT / "firmware" / "control"
SOURCES_LIST = CONTROL_DIR / "sources.txt"
FIRMWARE_OUT = BUILD_DIR / "firmware"


def control_sources() -> list[Path]:
    """The firmware/control C files of sources.txt (relative to firmware/control or to the
    repository), or [] while the list does not exist."""
    if not SOURCES_LIST.is_file():
        return []
    out = []
    for line in SOURCES_LIST.read_text().splitlines():
        entry = line.split("#", 1)[0].strip()
        if not entry:
            continue
        p = CONTROL_DIR / entry
        if not p.is_file():
            p = REPO_ROOT / entry
        if not p.is_file():
            raise FileNotFoundError(f"{SOURCES_LIST}: listed source {entry!r} does not exist")
        out.append(p)
    return out


def glue_source() -> Path:
    return DUE_DIR / ("due_control.c" if control_sources() else "due_control_none.c")


def host_sources() -> list[Path]:
    return [DUE_DIR / "due_protocol.c", DUE_DIR / "due_safety.c", glue_source(),
            *control_sources()]


def generated_headers() -> Path:
    """The gain-set headers of codegen.gains (build/gen/control), generated when needed."""
    gen = BUILD_DIR / "gen" / "control"
    if control_sources():
        from codegen import gains

        gains.generate(gen)
    return gen


HOST_CFLAGS = list(cbuild.FIRMWARE_HOST.compile_flags)
"""The flags of docs/architecture.md, contract 3, for every host build of the firmware C
(codegen/cbuild.py, profile ``FIRMWARE_HOST``; -ffp-contract=off: float evaluated as on the
Cortex-M3, no fused multiply-add); shared libraries add ``-fPIC -shared``."""

compiler = cbuild.compiler


def build_shared_library(sources: list[Path], include_dirs: list[Path], out_dir: Path,
                         stem: str, cc: str | None = None) -> Path:
    """Compile C sources into ``out_dir/<stem>_<content hash>.so`` with :data:`HOST_CFLAGS`
    (+ -fPIC -shared, :meth:`codegen.cbuild.SharedLibrary.cached`); cached by the content of
    the sources, the headers of ``include_dirs``, the compiler and the flags.  Safe when several
    processes build at once (per-process temporary file)."""
    lib = cbuild.SharedLibrary(
        sources=tuple(sources), profile=cbuild.FIRMWARE_HOST, include_dirs=tuple(include_dirs),
        what=f"the host build of the firmware C ({stem})", cc=cc or "")
    return lib.cached(out_dir, stem)


def build_host_library(out_dir: Path | None = None, cc: str | None = None) -> Path:
    """Compile the portable firmware C (protocol, safety, glue, control) into a shared library
    for ctypes; cached by content."""
    srcs = host_sources()
    gen = generated_headers()
    return build_shared_library(srcs, [DUE_DIR, CONTROL_DIR, gen], out_dir or FIRMWARE_OUT / "host",
                                "libdue_host", cc)


def build_control_library(extra_sources: list[Path] | tuple[Path, ...] = (),
                          out_dir: Path | None = None, stem: str = "libexoctl") -> Path:
    """firmware/control alone (the files of sources.txt, gain-set headers generated) as a host
    shared library, plus ``extra_sources`` (e.g. a test's layout shim)."""
    srcs = control_sources()
    if not srcs:
        raise FileNotFoundError(f"{SOURCES_LIST} lists no control sources")
    gen = generated_headers()
    return build_shared_library([*srcs, *extra_sources], [CONTROL_DIR, gen],
                                out_dir or FIRMWARE_OUT / "control", stem)


def struct_defaults(header: str, ctype: str, init_function: str, fields: dict[str, str],
                    args: str = "") -> dict[str, float]:
    """Field values of a firmware/control struct after its initialiser ran, read through a
    generated C shim (no ctypes layout mirror): ``fields`` maps a field name to its C
    expression relative to ``p`` (e.g. ``{"ts": "p.ts"}``); ``args`` are further arguments
    of the initialiser after ``&p`` (e.g. ``"2"`` for ``exo_params_set_preset(&p, 2)``)."""
    import ctypes

    names = list(fields)
    lines = [f'#include "{header}"', "double exo_struct_default(int i);",
             "double exo_struct_default(int i) {", f"    {ctype} p;",
             f"    (void){init_function}(&p{', ' + args if args else ''});",
             "    switch (i) {"]
    lines += [f"    case {i}: return (double)({fields[n]});" for i, n in enumerate(names)]
    lines += ["    default: return 0.0;", "    }", "}"]
    text = "\n".join(lines) + "\n"
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    shim = FIRMWARE_OUT / "control" / f"defaults_{digest}.c"
    shim.parent.mkdir(parents=True, exist_ok=True)
    if not shim.is_file() or shim.read_text() != text:
        tmp = shim.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(shim)
    lib = ctypes.CDLL(str(build_control_library([shim], stem=f"libexodefaults_{digest}")))
    fn = lib.exo_struct_default
    fn.restype = ctypes.c_double
    fn.argtypes = [ctypes.c_int]
    return {n: float(fn(i)) for i, n in enumerate(names)}
