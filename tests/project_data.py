"""Committed project files that several test modules read, read one way everywhere (a helper,
not a test module).

- ``gainset``: a committed gain set (firmware/control/gainsets) by file name or by id, read
  once per session (GainSet is immutable);
- ``scenario_toml``: a scenario file of the library as plain TOML, a fresh dict per call (the
  tests edit it into variants);
- ``manifest_starts``: the start values of TOML variable files (manifests, shared parameter
  files) as plain TOML, not through codegen.manifest;
- ``reference_fmus``: the Modelica Association's Reference FMUs (test fixtures outside the
  repository, ``shared/fixtures/reference-fmus`` beside the checkout or one of its parents, or
  ``$EXO_REFERENCE_FMUS``) and what to say when they are missing.
"""

from __future__ import annotations

import os
import tomllib
from functools import cache
from pathlib import Path
from typing import Any

from codegen import gains
from orchestrator.common.paths import REPO_ROOT
from orchestrator.scenarios.definition import SCENARIO_DIR

PLANT_MANIFEST = "fmus/models/ExoskeletonPlant/manifest.toml"


@cache
def gainset(key: str | int) -> gains.GainSet:
    """The gain set ``firmware/control/gainsets/<key>.toml`` (a name) or the one with id ``key``
    among all of them (gains.load_all, which also checks the ids are unique)."""
    if isinstance(key, str):
        return gains.load_gainset(gains.GAINSETS_DIR / f"{key}.toml")
    return next(s for s in gains.load_all() if s.id == key)


def scenario_toml(name: str) -> dict[str, Any]:
    return tomllib.loads((SCENARIO_DIR / f"{name}.toml").read_text())


def manifest_starts(*files: str) -> dict[str, Any]:
    """{name: start (None without one)} of the [[variables]] of the files (paths relative to the
    repository); a later file's entry replaces an earlier one's."""
    starts: dict[str, Any] = {}
    for f in files:
        data = tomllib.loads((REPO_ROOT / f).read_text())
        starts |= {v["name"]: v.get("start") for v in data["variables"]}
    return starts


REFERENCE_FMUS_REL = Path("shared") / "fixtures" / "reference-fmus"
REFERENCE_FMUS_MISSING = (
    f"the Reference FMUs are not here: no {REFERENCE_FMUS_REL} beside {REPO_ROOT} or its "
    "parents, and $EXO_REFERENCE_FMUS is not set (github.com/modelica/Reference-FMUs; set "
    "EXO_REQUIRE_REFERENCE_FMUS=1 to make this a failure)")


@cache
def reference_fmus() -> Path | None:
    """The Reference FMU folder (``fmi2/``, ``fmi3/``), or None when it is not on this
    machine: its tests then skip with :data:`REFERENCE_FMUS_MISSING` as the reason (pytest
    prints skip reasons, ``-rs`` in pyproject.toml), or fail when
    ``$EXO_REQUIRE_REFERENCE_FMUS`` is set."""
    env = os.environ.get("EXO_REFERENCE_FMUS")
    if env:
        return Path(env)
    for parent in REPO_ROOT.parents:
        if (parent / REFERENCE_FMUS_REL).is_dir():
            return parent / REFERENCE_FMUS_REL
    return None
