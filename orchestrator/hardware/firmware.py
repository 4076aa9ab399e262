"""The DUE firmware's ARM build (``make firmware``): the toolchain and the ELF files.  The host
builds of the same portable C are :mod:`orchestrator.common.control_lib`."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from orchestrator.common.control_lib import FIRMWARE_OUT
from orchestrator.common.paths import REPO_ROOT

ARM_GCC = "arm-none-eabi-gcc"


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
