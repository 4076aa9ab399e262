"""Small test models written as Python data (manifest) and C, built with codegen by the test
modules that need their own FMUs (not a test module: shared by several).

- a tiny TOML writer for manifests (``manifest_text``, ``write_manifest``) and ``real_var``;
- the damped oscillator of tests/test_codegen.py (also used by tests/test_dependencies.py);
- the linear first-order model and the proportional controller of tests/test_master.py (also
  used by tests/test_master_events.py);
- ``build_models``: writes model sources into a directory and builds them (FMI 2.0 and 3.0);
  tests/conftest.py's ``build_test_fmus`` fixture calls it with a fresh temporary directory.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from codegen.build import build_fmus

# ---------------------------------------------------------------------------------------
# a tiny TOML writer (the manifests of the tests are built as Python data)


def toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    raise TypeError(value)


def manifest_text(model: dict[str, Any], variables: list[dict[str, Any]]) -> str:
    lines = ["[model]"] + [f"{k} = {toml_value(v)}" for k, v in model.items()]
    for var in variables:
        lines += ["", "[[variables]]"] + [f"{k} = {toml_value(v)}" for k, v in var.items()]
    return "\n".join(lines) + "\n"


def write_manifest(directory: Path, model: dict[str, Any], variables: list[dict[str, Any]]) -> Path:
    path = directory / "manifest.toml"
    path.write_text(manifest_text(model, variables), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------------------
# the reference model: m x'' + d x' + k x = F, zero crossings of x counted as events

OSC_C = r"""
#include <math.h>
#include <stdio.h>
#include "model_vars.h"

void model_initialize(ModelData *m)
{
    m->r[R_omega0] = sqrt(m->r[R_k] / m->r[R_mass]);
}

int model_validate(const ModelData *m, char *msg, size_t len)
{
    if (!(m->r[R_mass] > 0.0)) {
        snprintf(msg, len, "mass = %g: must be positive", m->r[R_mass]);
        return 1;
    }
    return 0;
}

void model_evaluate(ModelData *m)
{
    m->r[R_der_x] = m->r[R_v];
    m->r[R_der_v] = (m->r[R_F] - m->r[R_d] * m->r[R_v] - m->r[R_k] * m->r[R_x]) / m->r[R_mass];
    m->r[R_crossing] = m->r[R_x];
}

bool model_event_update(ModelData *m)
{
    bool now = m->r[R_x] > 0.0;
    if (now != m->b[B_positive]) {
        m->b[B_positive] = now;
        m->i[I_n_cross] += 1;
    }
    return false;
}
"""

OSC_MODEL: dict[str, Any] = {
    "name": "CgOscillator",
    "description": "Damped oscillator m x'' + d x' + k x = F <test> & \"quotes\"",
    "sources": ["model.c"],
    "default_experiment": {"start": 0.0, "stop": 5.0, "step": 1e-3, "tolerance": 1e-6},
}


def osc_variables() -> list[dict[str, Any]]:
    def real(name: str, causality: str, unit: str, description: str, **kw: Any) -> dict:
        return {"name": name, "type": "Real", "causality": causality,
                "variability": kw.pop("variability", "continuous"), "unit": unit,
                "description": description, **kw}

    return [
        real("x", "output", "m", "Position x", start=1.0, state=True),
        real("v", "local", "m/s", "Velocity v", start=0.0, state=True),
        real("der_x", "local", "m/s", "dx/dt", derivative_of="x"),
        real("der_v", "local", "m/s2", "dv/dt", derivative_of="v"),
        real("k", "parameter", "N/m", "Stiffness k", variability="fixed", start=4.0, min=0.0),
        real("d", "parameter", "N.s/m", "Damping d", variability="tunable", start=0.4, min=0.0),
        real("mass", "parameter", "kg", "Mass", variability="fixed", start=1.0, min=1e-9),
        real("F", "input", "N", "External force", start=0.0),
        real("omega0", "calculatedParameter", "rad/s", "Natural frequency sqrt(k/mass)",
             variability="fixed"),
        real("crossing", "local", "m", "Event indicator (x)", event_indicator=True),
        {"name": "n_cross", "type": "Integer", "causality": "output", "variability": "discrete",
         "start": 0, "description": "Number of zero crossings of x"},
        {"name": "positive", "type": "Boolean", "causality": "output",
         "variability": "discrete", "start": True, "description": "x > 0"},
    ]


def write_oscillator(directory: Path, c_source: str = OSC_C) -> Path:
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "model.c").write_text(c_source, encoding="utf-8")
    return write_manifest(directory, OSC_MODEL, osc_variables())


# ---------------------------------------------------------------------------------------
# a linear first-order model and a proportional controller

LIN_C = r"""
#include "model_vars.h"

void model_initialize(ModelData *m) { (void)m; }

int model_validate(const ModelData *m, char *msg, size_t len)
{
    (void)m; (void)msg; (void)len;
    return 0;
}

void model_evaluate(ModelData *m)
{
    m->r[R_der_x] = -m->r[R_a] * m->r[R_x] + m->r[R_b] * m->r[R_u];
    m->r[R_y] = m->r[R_x] + m->r[R_d] * m->r[R_u];
}

bool model_event_update(ModelData *m)
{
    model_evaluate(m);
    return false;
}
"""

GAIN_C = r"""
#include "model_vars.h"

void model_initialize(ModelData *m) { (void)m; }

int model_validate(const ModelData *m, char *msg, size_t len)
{
    (void)m; (void)msg; (void)len;
    return 0;
}

void model_evaluate(ModelData *m) { m->r[R_u] = -m->r[R_K] * (m->r[R_meas] - m->r[R_ref]); }

bool model_event_update(ModelData *m)
{
    model_evaluate(m);
    return false;
}
"""


def real_var(name: str, causality: str, description: str, **kw: Any) -> dict[str, Any]:
    """A Real variable of unit "1" (continuous unless ``variability`` says otherwise)."""
    return {"name": name, "type": "Real", "causality": causality,
            "variability": kw.pop("variability", "continuous"), "unit": "1",
            "description": description, **kw}


# ---------------------------------------------------------------------------------------
# building test models


def build_models(root: Path,
                 sources: Mapping[str, Mapping[str, str]]) -> dict[str, dict[str, Path]]:
    """Writes each model's files (file name -> text, ``manifest.toml`` among them) into
    ``root/<model>`` and builds them all with codegen into ``root/build``; returns
    {model: {"2": FMI 2.0 FMU, "3": FMI 3.0 FMU}}."""
    manifests = []
    for name, files in sources.items():
        directory = root / name
        directory.mkdir()
        for file_name, text in files.items():
            (directory / file_name).write_text(text, encoding="utf-8")
        manifests.append(str(directory / "manifest.toml"))
    out = root / "build"
    build_fmus(manifests, out=out)
    return {name: {v: out / "fmus" / f"fmi{v}" / f"{name}.fmu" for v in ("2", "3")}
            for name in sources}


# the type of conftest.py's build_test_fmus fixture: (label, sources) -> build_models' answer
BuildTestFmus = Callable[[str, Mapping[str, Mapping[str, str]]], dict[str, dict[str, Path]]]
