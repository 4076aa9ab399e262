"""Builds of the DUE firmware's portable C: the ARM ELF (``make firmware``) and a host shared
library of the same files (protocol, safety, control step) for tests and the PIL reference.

The host library compiles exactly the sources the firmware compiles apart from the board
drivers: ``firmware/due/due_protocol.c``, ``due_safety.c``, the control glue and the
``firmware/control`` files listed in ``firmware/control/sources.txt``, with
``-ffp-contract=off`` so that float arithmetic is evaluated as on the Cortex-M3 (no fused
multiply-add; DESIGN.md contract 3)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
from pathlib import Path

from orchestrator.paths import BUILD_DIR, REPO_ROOT

DUE_DIR = REPO_ROOT / "firmware" / "due"
CONTROL_DIR = REPO_ROOT / "firmware" / "control"
SOURCES_LIST = CONTROL_DIR / "sources.txt"
FIRMWARE_OUT = BUILD_DIR / "firmware"
ARM_GCC = "arm-none-eabi-gcc"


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


def _digest(paths: list[Path], flags: list[str]) -> str:
    h = hashlib.sha256(" ".join(flags).encode())
    headers = (sorted(DUE_DIR.glob("*.h")) + sorted(CONTROL_DIR.rglob("*.h"))
               + sorted((BUILD_DIR / "gen" / "control").glob("*.h")))
    for p in [*paths, *headers]:
        h.update(str(p).encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:16]


def build_host_library(out_dir: Path | None = None, cc: str = "cc") -> Path:
    """Compile the portable firmware C into a shared library for ctypes; cached by content."""
    out_dir = out_dir or FIRMWARE_OUT / "host"
    srcs = host_sources()
    gen = generated_headers()
    flags = ["-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Wextra", "-Werror",
             "-Wdouble-promotion", "-ffp-contract=off", f"-I{DUE_DIR}", f"-I{CONTROL_DIR}",
             f"-I{gen}"]
    lib = out_dir / f"libdue_host_{_digest(srcs, flags)}.so"
    if lib.is_file():
        return lib
    out_dir.mkdir(parents=True, exist_ok=True)
    tmp = lib.with_suffix(".so.tmp")
    cmd = [cc, *flags, "-o", str(tmp), *map(str, srcs), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"host build of the firmware C failed:\n{' '.join(cmd)}\n{proc.stderr}")
    tmp.replace(lib)
    return lib


def arm_toolchain() -> str | None:
    """Path of arm-none-eabi-gcc, or None when it is not installed."""
    return shutil.which(ARM_GCC)


def build_firmware() -> list[Path]:
    """``make firmware-build`` (the build without set-up); returns the ELF files.  Raises with the compiler output on failure."""
    proc = subprocess.run(["make", "--no-print-directory", "firmware-build"], cwd=REPO_ROOT,
                          capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"make firmware failed:\n{proc.stdout}\n{proc.stderr}")
    return [FIRMWARE_OUT / "exo_due.elf", FIRMWARE_OUT / "exo_due_200hz.elf"]
