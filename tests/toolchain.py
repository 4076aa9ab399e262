"""The Cortex-M3 cross toolchain in tests: set-up installs it (tools/apt-packages.txt), so
under CI (CI=true) its absence is a failure; on a developer's machine without it, the tests
that need it are skipped with a loud reason."""

from __future__ import annotations

import os

import pytest

from orchestrator.hardware import firmware as fw

MISSING = ("arm-none-eabi-gcc is not installed (tools/setup.sh installs gcc-arm-none-eabi "
           "from tools/apt-packages.txt)")


def require_arm_toolchain() -> str:
    """Path of arm-none-eabi-gcc; fails under CI and skips elsewhere when it is missing."""
    gcc = fw.arm_toolchain()
    if gcc is None:
        if os.environ.get("CI"):
            pytest.fail(f"CI: {MISSING}")
        pytest.skip(f"LOUD SKIP: {MISSING}")
    return gcc
