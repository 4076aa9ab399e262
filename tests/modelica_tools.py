"""The Modelica side's generator and loader (modelica/exovsa_tools.py, a script loaded by its
path) and the ExoVSA package it parses, each loaded once for the test modules that use them
(tests/test_modelica_library.py, tests/test_modelica_equivalence.py)."""

from __future__ import annotations

import importlib.util
import sys
from functools import cache
from types import ModuleType
from typing import Any

from orchestrator.common.paths import REPO_ROOT


@cache
def exovsa_tools() -> ModuleType:
    spec = importlib.util.spec_from_file_location("exovsa_tools", REPO_ROOT / "modelica" /
                                                  "exovsa_tools.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["exovsa_tools"] = module
    spec.loader.exec_module(module)
    return module


@cache
def exovsa_program() -> Any:
    """The parsed ExoVSA package (exovsa_tools.load_package)."""
    return exovsa_tools().load_package()
