"""Session set-up and the fixtures several test modules share.

- every model FMU is built once per session (incremental, so cheap when up to date);
- ``build_test_fmus``: test models written by a test module (tests/models.py) built with
  codegen into a fresh temporary directory;
- ``arm_toolchain``: the Cortex-M3 cross compiler (tests/toolchain.py: a failure under CI, a
  loud skip elsewhere), for the modules that need it in every test
  (``pytestmark = pytest.mark.usefixtures("arm_toolchain")``).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import pytest

from tests.models import BuildTestFmus, build_models
from tests.toolchain import require_arm_toolchain


@pytest.fixture(scope="session", autouse=True)
def built_fmus() -> list:
    from codegen.build import build_fmus

    return build_fmus(None)


@pytest.fixture(scope="session")
def build_test_fmus(tmp_path_factory: pytest.TempPathFactory) -> BuildTestFmus:
    """``build_test_fmus(label, {model: {file name: text}})`` writes the models (each with its
    ``manifest.toml``) into a new temporary directory named after ``label``, builds them and
    returns {model: {"2": FMI 2.0 FMU path, "3": FMI 3.0 FMU path}}."""
    def build(label: str, sources: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, Path]]:
        return build_models(tmp_path_factory.mktemp(label), sources)

    return build


@pytest.fixture(scope="module")
def arm_toolchain() -> str:
    """Path of arm-none-eabi-gcc (skips, or fails under CI, when it is missing)."""
    return require_arm_toolchain()
