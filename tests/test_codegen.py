"""codegen: manifest rules, units, generated XML and C glue, FMU build (tests/test_codegen.py).

The reference model is a damped oscillator (manifest + C, tests/models.py) written into a
temporary directory; its expected XML structure and its trajectory are derived independently (FMI
rules, analytic solution), never from codegen's own output.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import math
import re
import subprocess
import tomllib
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu, validate_model_description
from lxml import etree

from codegen import cglue, units
from codegen.__main__ import main as codegen_main
from codegen.build import (
    CFLAGS,
    FMI_HEADERS_DIR,
    REPO_ROOT,
    BuildError,
    Layout,
    build_fmus,
)
from codegen.manifest import ManifestError, load_manifest
from codegen.model_description import fmi2_model_description, fmi3_model_description
from tests.fmi_helpers import instance
from tests.models import (
    OSC_C,
    OSC_MODEL,
    osc_variables,
    toml_value,
    write_manifest,
    write_oscillator,
)

# ---------------------------------------------------------------------------------------
# the reference model (tests/models.py): m x'' + d x' + k x = F


@pytest.fixture
def osc_manifest(tmp_path: Path) -> Path:
    return write_oscillator(tmp_path / "CgOscillator")


# ---------------------------------------------------------------------------------------
# manifest rules


def _variant(tmp_path: Path, edit: Any) -> Path:
    directory = tmp_path / "m"
    directory.mkdir()
    (directory / "model.c").write_text("/* empty */\n")
    model = dict(OSC_MODEL)
    variables = osc_variables()
    edit(model, variables)
    return write_manifest(directory, model, variables)


def _var(variables: list[dict[str, Any]], name: str) -> dict[str, Any]:
    return next(v for v in variables if v["name"] == name)


def _set(target: str, /, **changes: Any) -> Any:
    def edit(_model: dict, variables: list[dict]) -> None:
        var = _var(variables, target)
        for key, value in changes.items():
            if value is None:
                var.pop(key, None)
            else:
                var[key] = value
    return edit


def _append(**var: Any) -> Any:
    def edit(_model: dict, variables: list[dict]) -> None:
        base = {"type": "Real", "causality": "local", "variability": "continuous",
                "unit": "1", "description": "extra"}
        variables.append({**base, **var})
    return edit


RULE_CASES = [
    # names are unique C identifiers, not C keywords, not `time`
    ("not-identifier", _set("k", name="2k"), "2k", "C identifier"),
    ("keyword", _set("k", name="double"), "double", "C keyword"),
    ("time", _set("k", name="time"), "time", "reserved"),
    ("runtime-name", _set("k", name="cs_rtol"), "cs_rtol", "reserved"),
    ("duplicate", _append(name="k", unit="N/m"), "k", "not unique"),
    # parameters, inputs and states have a start; calculatedParameters do not
    ("parameter-start", _set("k", start=None), "k", "start"),
    ("input-start", _set("F", start=None), "F", "start"),
    ("state-start", _set("v", start=None), "v", "start"),
    ("calc-start", _set("omega0", start=2.0), "omega0", "calculatedParameter"),
    # start lies within [min, max]
    ("start-below-min", _set("k", min=5.0), "k", "below min"),
    ("start-above-max", _set("mass", max=0.5), "mass", "above max"),
    ("min-above-max", _set("d", min=1.0, max=0.5, start=0.7), "d", "greater than max"),
    # a state is a continuous Real (local or output) with exactly one derivative
    ("state-input", _set("x", causality="input"), "x", "state must be"),
    ("state-discrete", _set("v", variability="discrete"), "v", "state must be"),
    ("state-no-derivative", _set("der_v", derivative_of=None), "v", "exactly one"),
    ("state-two-derivatives", _append(name="der_x2", unit="m/s", derivative_of="x"), "x",
     "exactly one"),
    ("derivative-of-unknown", _set("der_x", derivative_of="y"), "der_x", "no such variable"),
    ("derivative-of-non-state", _set("der_x", derivative_of="k"), "der_x", "not a state"),
    ("derivative-output", _set("der_x", causality="output"), "der_x", "derivative_of"),
    # Integer and Boolean variables have no unit and are not continuous
    ("integer-unit", _set("n_cross", unit="1"), "n_cross", "no unit"),
    ("integer-continuous", _set("n_cross", variability="continuous"), "n_cross",
     "cannot be continuous"),
    ("boolean-continuous", _set("positive", variability="continuous"), "positive",
     "cannot be continuous"),
    # unit is known to codegen's unit table
    ("unknown-unit", _set("k", unit="furlong/fortnight"), "k", "unknown unit"),
    ("real-without-unit", _set("k", unit=None), "k", "unit"),
    # types, causalities, variabilities and their combinations
    ("bad-type", _set("k", type="Float"), "k", "type"),
    ("bad-causality", _set("k", causality="param"), "k", "causality"),
    ("parameter-continuous", _set("k", variability="continuous"), "k", "cannot have"),
    ("integer-start-type", _set("n_cross", start=0.5), "n_cross", "integer"),
    ("unknown-key", _set("k", stat=True), "k", "unknown key"),
    ("no-description", _set("k", description=None), "k", "description"),
    ("event-indicator-output", _set("crossing", causality="output"), "crossing",
     "event_indicator"),
    # a nominal is a positive finite typical magnitude of a Real
    ("nominal-integer", _set("n_cross", nominal=2.0), "n_cross", "only a Real"),
    ("nominal-zero", _set("x", nominal=0.0), "x", "must be a finite number > 0"),
    ("nominal-negative", _set("v", nominal=-1.0), "v", "must be a finite number > 0"),
]


@pytest.mark.parametrize(("edit", "variable", "rule"), [c[1:] for c in RULE_CASES],
                         ids=[c[0] for c in RULE_CASES])
def test_manifest_rule_violation_names_file_variable_and_rule(
        tmp_path: Path, edit: Any, variable: str, rule: str) -> None:
    path = _variant(tmp_path, edit)
    with pytest.raises(ManifestError) as info:
        load_manifest(path)
    matching = [p for p in info.value.problems if f"variable '{variable}'" in p]
    assert matching, info.value.problems
    assert any(str(path) in p and rule in p for p in matching), matching


def test_manifest_model_level_errors(tmp_path: Path) -> None:
    def edit(model: dict, _variables: list) -> None:
        model["sources"] = ["missing.c"]
        model["name"] = "not an identifier"

    path = _variant(tmp_path, edit)
    with pytest.raises(ManifestError) as info:
        load_manifest(path)
    text = str(info.value)
    assert "missing.c" in text and "does not exist" in text
    assert "not a C identifier" in text and str(path) in text


def test_valid_manifest_value_references_and_runtime_parameters(osc_manifest: Path) -> None:
    m = load_manifest(osc_manifest)
    names = [v.name for v in m.variables]
    assert names == [v["name"] for v in osc_variables()] + ["cs_rtol", "cs_atol", "cs_max_step"]
    assert [v.vr for v in m.variables] == list(range(1, len(names) + 1))
    rt = {v.name: v for v in m.variables if v.runtime}
    assert rt["cs_rtol"].start == 1e-6 and rt["cs_atol"].start == 1e-8
    assert rt["cs_max_step"].start == 1e-3 and rt["cs_max_step"].unit == "s"
    assert all(v.causality == "parameter" and v.variability == "fixed" for v in rt.values())
    # per-type indices in manifest order, the solver parameters last among the Reals
    assert [v.index for v in m.reals] == list(range(len(m.reals)))
    assert m.reals[-1].name == "cs_max_step"
    assert [s.name for s in m.states] == ["x", "v"]
    assert [d.name for d in m.derivatives] == ["der_x", "der_v"]
    assert re.fullmatch(r"\{[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}\}",
                        m.instantiation_token)


def test_instantiation_token_follows_manifest_content(tmp_path: Path) -> None:
    a = load_manifest(write_oscillator(tmp_path / "a"))
    b = load_manifest(write_oscillator(tmp_path / "b"))
    assert a.instantiation_token == b.instantiation_token
    path = tmp_path / "a" / "manifest.toml"
    path.write_text(path.read_text().replace("start = 4.0", "start = 5.0"))
    assert load_manifest(path).instantiation_token != a.instantiation_token


# ---------------------------------------------------------------------------------------
# included variable files ([model] include)


def write_variables(path: Path, variables: list[dict[str, Any]], header: str = "") -> Path:
    lines = [header] if header else []
    for var in variables:
        lines += ["", "[[variables]]"] + [f"{k} = {toml_value(v)}" for k, v in var.items()]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


SHARED = ("k", "d")
REPO = Path(__file__).resolve().parents[1]


def write_including_oscillator(directory: Path, shared_edit: Any = None) -> tuple[Path, Path]:
    """The oscillator with its parameters k and d moved to ``<directory>/../shared/osc.toml``."""
    variables = osc_variables()
    shared = [v for v in variables if v["name"] in SHARED]
    if shared_edit is not None:
        shared_edit(shared)
    included = write_variables(directory.parent / "shared" / "osc.toml", shared)
    directory.mkdir(parents=True, exist_ok=True)
    (directory / "model.c").write_text(OSC_C, encoding="utf-8")
    model = {**OSC_MODEL, "include": ["../shared/osc.toml"]}
    own = [v for v in variables if v["name"] not in SHARED]
    return write_manifest(directory, model, own), included


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_included_variables_come_first_and_appear_in_the_xml(tmp_path: Path,
                                                             version: str) -> None:
    path, included = write_including_oscillator(tmp_path / "CgOscillator")
    m = load_manifest(path)
    assert m.includes == (included.resolve(),)
    names = [v.name for v in m.variables if not v.runtime]
    own = [v["name"] for v in osc_variables() if v["name"] not in SHARED]
    assert names == [*SHARED, *own]
    assert [v.vr for v in m.variables] == list(range(1, len(m.variables) + 1))
    data = (fmi2_model_description(m, ["model.c"]) if version == "2.0"
            else fmi3_model_description(m))
    xml = tmp_path / "modelDescription.xml"
    xml.write_bytes(data)
    md = read_model_description(str(xml), validate=True, validate_variable_names=True,
                                validate_model_structure=True)
    variables = {v.name: v for v in md.modelVariables}
    assert variables["k"].valueReference == 1 and variables["k"].start == "4.0"
    assert variables["k"].causality == "parameter" and variables["k"].unit == "N/m"
    assert variables["d"].valueReference == 2
    # the same variables as the oscillator that declares k and d itself, renumbered
    plain = load_manifest(write_oscillator(tmp_path / "plain"))
    assert {v.name for v in plain.variables} == {v.name for v in m.variables}


def test_included_file_counts_in_token_and_build_hash(tmp_path: Path) -> None:
    layout = _double_runtime_layout(tmp_path / "repo")
    path, included = write_including_oscillator(tmp_path / "models" / "Osc")
    token = load_manifest(path).instantiation_token
    assert load_manifest(path).instantiation_token == token
    out = tmp_path / "build"
    build_fmus([str(path)], out=out, layout=layout)
    fmu2 = out / "fmus" / "fmi2" / "CgOscillator.fmu"
    mtime = fmu2.stat().st_mtime_ns
    build_fmus([str(path)], out=out, layout=layout)
    assert fmu2.stat().st_mtime_ns == mtime
    # the manifest is unchanged; only the included file's default is
    included.write_text(included.read_text().replace("start = 4.0", "start = 5.0"))
    assert load_manifest(path).instantiation_token != token
    build_fmus([str(path)], out=out, layout=layout)
    assert fmu2.stat().st_mtime_ns != mtime
    with zipfile.ZipFile(fmu2) as zf:
        md = zf.read("modelDescription.xml").decode()
    assert 'name="k"' in md and load_manifest(path).instantiation_token in md


def test_duplicate_name_across_include_and_manifest_names_both_files(tmp_path: Path) -> None:
    def extra_mass(shared: list[dict[str, Any]]) -> None:
        shared.append(next(v for v in osc_variables() if v["name"] == "mass"))

    path, included = write_including_oscillator(tmp_path / "m", extra_mass)
    with pytest.raises(ManifestError) as info:
        load_manifest(path)
    matching = [p for p in info.value.problems if "variable 'mass'" in p]
    assert len(matching) == 1, info.value.problems
    assert "not unique" in matching[0]
    assert str(path) in matching[0] and str(included.resolve()) in matching[0]


def test_missing_include_is_an_error(tmp_path: Path) -> None:
    path, included = write_including_oscillator(tmp_path / "m")
    included.unlink()
    with pytest.raises(ManifestError) as info:
        load_manifest(path)
    text = str(info.value)
    assert "../shared/osc.toml" in text and "does not exist" in text and str(path) in text


def test_included_file_errors_name_the_included_file(tmp_path: Path) -> None:
    def bad_unit(shared: list[dict[str, Any]]) -> None:
        shared[0]["unit"] = "furlong/fortnight"

    path, included = write_including_oscillator(tmp_path / "a", bad_unit)
    with pytest.raises(ManifestError) as info:
        load_manifest(path)
    problem, = [p for p in info.value.problems if "variable 'k'" in p]
    assert f"included file {included.resolve()}" in problem and "unknown unit" in problem
    # an included file holds only [[variables]]: no [model], no nested include
    path, included = write_including_oscillator(tmp_path / "b")
    included.write_text('[model]\ninclude = ["other.toml"]\n' + included.read_text())
    with pytest.raises(ManifestError) as info:
        load_manifest(path)
    assert any(str(included.resolve()) in p and "'model'" in p for p in info.value.problems)


def test_shipped_vsm_parameters_are_declared_once() -> None:
    """VSM and ExoskeletonPlant include the shared VSM parameter file and declare none of its
    variables themselves (docs/architecture.md, contract 1)."""
    models = REPO / "fmus" / "models"
    shared = REPO / "fmus" / "physics" / "vsm_parameters.toml"
    shared_names = {v["name"] for v in tomllib.loads(shared.read_text())["variables"]}
    assert {"vsm_type", "poly_c3", "N_sections", "k_s", "R_pulley", "mag_n_poles"} <= shared_names
    for model in ("VSM", "ExoskeletonPlant"):
        path = models / model / "manifest.toml"
        own = {v["name"] for v in tomllib.loads(path.read_text())["variables"]}
        assert not own & shared_names, (model, own & shared_names)
        m = load_manifest(path)
        assert shared.resolve() in m.includes
        assert shared_names <= {v.name for v in m.variables}


# ---------------------------------------------------------------------------------------
# units


def test_unit_exponents() -> None:
    assert units.base_exponents("N.m") == {"kg": 1, "m": 2, "s": -2}
    assert units.base_exponents("N.m/rad") == {"kg": 1, "m": 2, "s": -2, "rad": -1}
    assert units.base_exponents("N.m.s/rad") == {"kg": 1, "m": 2, "s": -1, "rad": -1}
    assert units.base_exponents("kg.m2") == {"kg": 1, "m": 2}
    assert units.base_exponents("rad/s2") == {"s": -2, "rad": 1}
    assert units.base_exponents("N.m/A") == {"kg": 1, "m": 2, "s": -2, "A": -1}
    assert units.base_exponents("V") == {"kg": 1, "m": 2, "s": -3, "A": -1}
    assert units.base_exponents("kg/m3") == {"kg": 1, "m": -3}
    assert units.base_exponents("Hz") == {"s": -1}
    assert units.base_exponents("1") == {}
    for name in ("1", "rad", "rad/s", "rad/s2", "s", "m", "m/s", "kg", "kg.m2", "N", "N/m",
                 "N.m", "N.m/rad", "N.m.s/rad", "N.m/A", "A", "V", "Hz", "m/s2", "W", "J",
                 "kg/m3"):
        assert units.is_known(name), name
    with pytest.raises(units.UnitError):
        units.base_exponents("N*m")


# ---------------------------------------------------------------------------------------
# modelDescription.xml


def _xml(data: bytes) -> etree._Element:
    return etree.fromstring(data)


@pytest.mark.parametrize("version", ["2.0", "3.0"])
def test_model_description_schema_and_structure(tmp_path: Path, osc_manifest: Path,
                                                version: str) -> None:
    m = load_manifest(osc_manifest)
    data = (fmi2_model_description(m, ["model.c"]) if version == "2.0"
            else fmi3_model_description(m))
    path = tmp_path / "modelDescription.xml"
    path.write_bytes(data)
    md = read_model_description(str(path), validate=True, validate_variable_names=True,
                                validate_model_structure=True)
    assert validate_model_description(md, validate_variable_names=True,
                                      validate_model_structure=True) == []
    assert md.modelName == "CgOscillator"
    assert md.description == OSC_MODEL["description"]  # escaped and read back
    assert md.modelExchange.modelIdentifier == md.coSimulation.modelIdentifier == "CgOscillator"
    variables = {v.name: v for v in md.modelVariables}
    assert variables["time"].valueReference == 0 and variables["time"].causality == "independent"
    assert [v.name for v in md.modelVariables][:3] == ["time", "x", "v"]
    assert variables["cs_max_step"].valueReference == 15
    # initial attributes (FMI 2.0 section 2.2.7 / FMI 3.0 2.4.7.5)
    assert variables["k"].initial == "exact" and variables["k"].start == "4.0"
    assert variables["omega0"].initial == "calculated" and variables["omega0"].start is None
    assert variables["x"].initial == "exact" and variables["x"].start == "1.0"
    assert variables["der_x"].initial == "calculated" and variables["der_x"].start is None
    assert variables["F"].start == "0.0"
    assert variables["k"].unit == "N/m"
    # derivatives in state order; state of each derivative
    assert [(u.variable.name, u.variable.derivative.name) for u in md.derivatives] == [
        ("der_x", "x"), ("der_v", "v")]
    assert {u.variable.name for u in md.outputs} == {"x", "n_cross", "positive"}
    assert {u.variable.name for u in md.initialUnknowns} == {"der_x", "der_v", "omega0"}
    units_defined = {u.name: u for u in md.unitDefinitions}
    assert set(units_defined) >= {"m", "m/s", "m/s2", "N", "N/m", "N.s/m", "kg", "rad/s", "s",
                                  "1"}
    n_m = units_defined["N/m"].baseUnit
    assert (n_m.kg, n_m.m, n_m.s) == (1, 0, -2)
    assert md.defaultExperiment.stopTime == "5.0"
    assert md.defaultExperiment.stepSize == "0.001"
    assert [c.name if hasattr(c, "name") else c for c in md.logCategories] == [
        "logEvents", "logStatusWarning", "logStatusError", "logAll"]
    root = _xml(data)
    me, cs = root.find("ModelExchange"), root.find("CoSimulation")
    assert me is not None and cs is not None
    if version == "2.0":
        assert md.guid == m.instantiation_token
        assert md.numberOfEventIndicators == 1
        assert root.get("variableNamingConvention") == "flat"
        # derivative = 1-based index of the state in ModelVariables (time is 1)
        der_x = root.find("ModelVariables/ScalarVariable[@name='der_x']/Real")
        assert der_x is not None and der_x.get("derivative") == "2"
        # inputs carry no initial attribute in FMI 2.0
        f_var = root.find("ModelVariables/ScalarVariable[@name='F']")
        assert f_var is not None and f_var.get("initial") is None
        assert me.get("providesDirectionalDerivative") == "true"
        assert me.get("canGetAndSetFMUstate") == me.get("canSerializeFMUstate") == "true"
        assert cs.get("canHandleVariableCommunicationStepSize") == "true"
        assert cs.get("canInterpolateInputs") == "false"
        assert cs.get("providesDirectionalDerivative") == "true"
        assert root.find("ModelStructure/InitialUnknowns/Unknown").get("dependencies") is None
    else:
        assert md.instantiationToken == m.instantiation_token
        der_x = root.find("ModelVariables/Float64[@name='der_x']")
        assert der_x is not None and der_x.get("derivative") == "1"  # vr of x
        assert [u.variable.name for u in md.eventIndicators] == ["crossing"]
        n_cross = root.find("ModelVariables/Int32[@name='n_cross']")
        assert n_cross is not None and n_cross.get("start") == "0"
        assert me.get("providesDirectionalDerivatives") == "true"
        assert me.get("needsCompletedIntegratorStep") == "true"
        assert me.get("canGetAndSetFMUState") == me.get("canSerializeFMUState") == "true"
        assert cs.get("hasEventMode") == "false"
        assert cs.get("canHandleVariableCommunicationStepSize") == "true"
        for el in root.iterfind("ModelVariables/Float64"):
            assert el.get("unit") is not None or el.get("declaredType") is not None


# ---------------------------------------------------------------------------------------
# generated C


CHECK_C = r"""
#include <stdio.h>
#include <string.h>
#include "model_vars.h"

int main(void)
{
    size_t k;
    printf("%s %s\n", model_info.model_name, model_info.instantiation_token);
    printf("%zu %zu %zu %zu %zu %zu\n", model_info.n_real, model_info.n_integer,
           model_info.n_boolean, model_info.n_variables, model_info.n_states,
           model_info.n_event_indicators);
    printf("%zu %zu %zu\n", model_info.idx_cs_rtol, model_info.idx_cs_atol,
           model_info.idx_cs_max_step);
    for (k = 0; k < model_info.n_states; k++)
        printf("state %zu %zu\n", model_info.state_index[k], model_info.derivative_index[k]);
    for (k = 0; k < model_info.n_event_indicators; k++)
        printf("event %zu\n", model_info.event_indicator_index[k]);
    if (model_info.n_states == 0 && model_info.state_index != NULL) return 2;
    if (model_info.n_event_indicators == 0 && model_info.event_indicator_index != NULL) return 2;
    for (k = 0; k < model_info.n_variables; k++) {
        const ModelVariable *v = &model_info.variables[k];
        printf("var %s %u %d %d %d %zu %d %d %.17g %.17g %.17g %d\n", v->name, (unsigned)v->vr,
               (int)v->type, (int)v->causality, (int)v->variability, v->index,
               (int)v->has_min, (int)v->has_max, v->min, v->max, v->start, (int)v->is_state);
    }
    return 0;
}
"""


def _run_check_program(tmp_path: Path, manifest: Path) -> list[str]:
    m = load_manifest(manifest)
    gen = tmp_path / "gen"
    header, source = cglue.write_glue(m, gen)
    assert header.name == "model_vars.h" and source.name == "model_vars.c"
    (tmp_path / "check.c").write_text(CHECK_C)
    exe = tmp_path / "check"
    cmd = ["cc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror",
           f"-I{REPO_ROOT / 'fmus' / 'runtime'}", f"-I{gen}", str(source),
           str(tmp_path / "check.c"), "-o", str(exe)]
    run = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    out = subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout
    return out.splitlines()


def test_c_glue_compiles_and_matches_manifest(tmp_path: Path, osc_manifest: Path) -> None:
    m = load_manifest(osc_manifest)
    lines = _run_check_program(tmp_path, osc_manifest)
    assert lines[0] == f"CgOscillator {m.instantiation_token}"
    # 10 manifest Reals + 3 solver parameters, 1 Integer, 1 Boolean, 15 variables
    assert lines[1] == "13 1 1 15 2 1"
    assert lines[2] == "10 11 12"
    # r-indices: x 0, v 1, der_x 2, der_v 3; crossing is the 10th Real (index 9)
    assert lines[3:6] == ["state 0 2", "state 1 3", "event 9"]
    rows = [line.split() for line in lines[6:]]
    assert [r[1] for r in rows] == [v["name"] for v in osc_variables()] + [
        "cs_rtol", "cs_atol", "cs_max_step"]
    assert [int(r[2]) for r in rows] == list(range(1, 16))
    k = next(r for r in rows if r[1] == "k")
    # type Real 0, causality parameter 0, variability fixed 1, index 4, min 0 only, start 4
    assert k[3:] == ["0", "0", "1", "4", "1", "0", "0", "0", "4", "0"]
    positive = next(r for r in rows if r[1] == "positive")
    assert positive[3:6] == ["2", "3", "3"] and positive[11] == "1"
    x = next(r for r in rows if r[1] == "x")
    assert x[-1] == "1"
    header = (tmp_path / "gen" / "model_vars.h").read_text()
    assert '#define MODEL_NAME "CgOscillator"' in header
    assert "#define N_STATES 2" in header and "#define N_EVENT_INDICATORS 1" in header
    assert re.search(r"R_x = 0,.*R_v = 1,.*R_cs_max_step = 12,.*N_REAL\s*\}", header, re.DOTALL)


def test_c_glue_without_states_integers_or_event_indicators(tmp_path: Path) -> None:
    directory = tmp_path / "gain"
    directory.mkdir()
    (directory / "model.c").write_text("/* empty */\n")
    manifest = write_manifest(directory, {"name": "Gain", "description": "y = g u",
                                          "sources": ["model.c"]}, [
        {"name": "u", "type": "Real", "causality": "input", "variability": "continuous",
         "unit": "1", "start": 0.0, "description": "input u"},
        {"name": "y", "type": "Real", "causality": "output", "variability": "continuous",
         "unit": "1", "description": "output y"},
    ])
    lines = _run_check_program(tmp_path, manifest)
    assert lines[1] == "5 0 0 5 0 0"
    header = (tmp_path / "gen" / "model_vars.h").read_text()
    assert "enum { N_INTEGER = 0 };" in header and "enum { N_BOOLEAN = 0 };" in header


# ---------------------------------------------------------------------------------------
# building FMUs: the build mechanics (file set, zip layout, hashes) with a test-double
# runtime whose fmi2.c/fmi3.c only reference model_info, so these tests do not depend on
# fmus/runtime; the real runtime is exercised end to end further below and in other files


def _double_runtime_layout(root: Path) -> Layout:
    runtime = root / "fmus" / "runtime"
    runtime.mkdir(parents=True)
    (root / "fmus" / "physics").mkdir()
    (root / "fmus" / "models").mkdir()
    (runtime / "model.h").write_text((REPO_ROOT / "fmus" / "runtime" / "model.h").read_text())
    for version in ("2", "3"):
        (runtime / f"fmi{version}.c").write_text(
            f'#include "fmi{version}Functions.h"\n#include "model_vars.h"\n'
            "const char *double_model_name(void);\n"
            "const char *double_model_name(void) { return model_info.model_name; }\n")
    return Layout(root)


def test_build_mechanics_with_a_test_double_runtime(tmp_path: Path, osc_manifest: Path) -> None:
    layout = _double_runtime_layout(tmp_path / "repo")
    out = tmp_path / "build"
    paths = build_fmus([str(osc_manifest)], out=out, layout=layout)
    fmu2 = out / "fmus" / "fmi2" / "CgOscillator.fmu"
    fmu3 = out / "fmus" / "fmi3" / "CgOscillator.fmu"
    assert sorted(paths) == sorted([fmu2, fmu3])
    for fmu, platform in ((fmu2, "linux64"), (fmu3, "x86_64-linux")):
        assert validate_fmu(str(fmu)) == []
        with zipfile.ZipFile(fmu) as zf:
            names = set(zf.namelist())
        assert f"binaries/{platform}/CgOscillator.so" in names
        assert {"modelDescription.xml", "documentation/index.html", "sources/model.c",
                "sources/model_vars.c", "sources/model_vars.h", "sources/model.h"} <= names
    with zipfile.ZipFile(fmu3) as zf:
        assert "sources/buildDescription.xml" in zf.namelist()
    assert (out / "gen" / "CgOscillator" / "model_vars.h").is_file()
    index = json.loads((out / "fmus" / "index.json").read_text())
    listed = {e["path"]: e["sha256"] for e in index["fmus"]}
    assert listed == {
        "fmi2/CgOscillator.fmu": hashlib.sha256(fmu2.read_bytes()).hexdigest(),
        "fmi3/CgOscillator.fmu": hashlib.sha256(fmu3.read_bytes()).hexdigest(),
    }
    assert not list((out / "fmus").rglob("*.tmp"))

    # incremental: unchanged inputs are not rebuilt, a changed source is, --force always is
    mtime = fmu2.stat().st_mtime_ns
    build_fmus([str(osc_manifest)], out=out, layout=layout)
    assert fmu2.stat().st_mtime_ns == mtime
    model_c = osc_manifest.parent / "model.c"
    model_c.write_text(model_c.read_text() + "\n/* changed */\n")
    build_fmus([str(osc_manifest)], out=out, layout=layout)
    assert fmu2.stat().st_mtime_ns != mtime
    mtime = fmu2.stat().st_mtime_ns
    build_fmus([str(osc_manifest)], out=out, layout=layout, force=True)
    assert fmu2.stat().st_mtime_ns != mtime


def test_compiler_error_is_build_error_with_stderr(tmp_path: Path) -> None:
    layout = _double_runtime_layout(tmp_path / "repo")
    broken = OSC_C.replace("m->r[R_der_x] = m->r[R_v];", "m->r[R_der_x] = m->r[R_no_such];")
    manifest = write_oscillator(tmp_path / "Broken", broken)
    with pytest.raises(BuildError) as info:
        build_fmus([str(manifest)], out=tmp_path / "build", layout=layout)
    assert "R_no_such" in str(info.value) and "error" in str(info.value)
    assert not list((tmp_path / "build" / "fmus").rglob("*.fmu"))


def test_cli_check(tmp_path: Path, osc_manifest: Path, capsys: pytest.CaptureFixture) -> None:
    assert codegen_main(["check", str(osc_manifest)]) == 0
    bad = _variant(tmp_path, _set("k", unit="furlong"))
    assert codegen_main(["check", str(bad)]) == 1
    assert "variable 'k'" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------
# end to end with the project's runtime (fmus/runtime): build, validate, simulate


def _analytic_x(t: np.ndarray, k: float = 4.0, d: float = 0.4, mass: float = 1.0) -> np.ndarray:
    w0 = math.sqrt(k / mass)
    zeta = d / (2.0 * math.sqrt(k * mass))
    wd = w0 * math.sqrt(1.0 - zeta**2)
    return np.exp(-zeta * w0 * t) * (np.cos(wd * t) + zeta * w0 / wd * np.sin(wd * t))


def _analytic_crossings(stop: float) -> int:
    t = np.linspace(0.0, stop, 200001)
    x = _analytic_x(t)
    return int(np.count_nonzero(np.diff(np.sign(x)) != 0))


@pytest.mark.parametrize("version", ["2", "3"])
@pytest.mark.parametrize("fmi_type", ["ModelExchange", "CoSimulation"])
def test_end_to_end_build_validate_simulate(tmp_path: Path, osc_manifest: Path, version: str,
                                            fmi_type: str) -> None:
    out = tmp_path / "build"
    build_fmus([str(osc_manifest)], out=out)
    fmu = out / "fmus" / f"fmi{version}" / "CgOscillator.fmu"
    assert validate_fmu(str(fmu)) == []
    stop = 5.0
    result = simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=stop, output_interval=1e-2,
                          output=["x", "n_cross", "positive", "omega0"], validate=True)
    t = result["time"]
    assert t[-1] == pytest.approx(stop)
    np.testing.assert_allclose(result["x"], _analytic_x(t), atol=2e-4)
    assert result["omega0"][-1] == pytest.approx(2.0)
    assert int(result["n_cross"][-1]) == _analytic_crossings(stop)
    assert bool(result["positive"][-1]) == bool(_analytic_x(np.array([stop]))[0] > 0)

    # a parameter set before initialisation changes the trajectory as the analytic solution
    result = simulate_fmu(str(fmu), fmi_type=fmi_type, stop_time=2.0, output_interval=1e-2,
                          start_values={"k": 9.0}, output=["x", "omega0"])
    np.testing.assert_allclose(result["x"], _analytic_x(result["time"], k=9.0), atol=2e-4)
    assert result["omega0"][-1] == pytest.approx(3.0)


def test_state_nominals_reach_the_xml_the_api_and_the_cs_error_control(tmp_path: Path) -> None:
    """nominal = 1024 on both states: written to the FMI 2.0/3.0 XML, returned by
    GetNominalsOfContinuousStates (1 for states without one), and the Co-Simulation
    integrator's absolute tolerance is per unit of nominal: the run with cs_atol = 2^-30 is
    bit for bit the run of the unscaled FMU with cs_atol = 2^-30 * 1024 = 2^-20 (exact in
    binary), and differs from the unscaled run at 2^-30."""
    def build(name: str, nominal: float | None) -> Path:
        variables = osc_variables()
        if nominal is not None:
            for v in variables:
                if v["name"] in ("x", "v"):
                    v["nominal"] = nominal
        d = tmp_path / name
        d.mkdir()
        (d / "model.c").write_text(OSC_C, encoding="utf-8")
        build_fmus([str(write_manifest(d, OSC_MODEL, variables))], out=d / "build")
        return d / "build" / "fmus"

    scaled, plain = build("scaled", 1024.0), build("plain", None)
    for version, xpath in (("2", "//ScalarVariable[@name='x']/Real"), ("3", "//Float64[@name='x']")):
        with zipfile.ZipFile(scaled / f"fmi{version}" / "CgOscillator.fmu") as zf:
            node = _xml(zf.read("modelDescription.xml")).xpath(xpath)[0]
        assert float(node.get("nominal")) == 1024.0
    for fmus, want in ((scaled, [1024.0, 1024.0]), (plain, [1.0, 1.0])):
        with instance(fmus / "fmi2" / "CgOscillator.fmu", "2", "ME") as inst:
            nominals = (ctypes.c_double * 2)()
            assert inst.fmu.getNominalsOfContinuousStates(nominals, 2) == 0
            assert list(nominals) == want

    def cs_run(fmus: Path, atol: float) -> np.ndarray:
        res = simulate_fmu(str(fmus / "fmi2" / "CgOscillator.fmu"), fmi_type="CoSimulation",
                           stop_time=3.0, output_interval=0.25, output=["x"],
                           start_values={"cs_atol": atol, "cs_rtol": 1e-12, "cs_max_step": 1.0})
        return res["x"]

    x_scaled = cs_run(scaled, 2.0**-30)
    np.testing.assert_array_equal(x_scaled, cs_run(plain, 2.0**-20))
    x_tight = cs_run(plain, 2.0**-30)
    assert np.abs(x_scaled - x_tight).max() > 1e-9
    np.testing.assert_allclose(x_scaled, _analytic_x(np.arange(13) * 0.25), atol=1e-3)


def test_shipped_sources_compile_on_their_own(tmp_path: Path, osc_manifest: Path) -> None:
    """The sources/ folder of the FMU (FMI 2.0 SourceFiles, FMI 3.0 buildDescription.xml)
    is self-contained: it compiles to a shared library with only the FMI headers added."""
    out = tmp_path / "build"
    build_fmus([str(osc_manifest)], out=out)
    for version in ("2", "3"):
        fmu = out / "fmus" / f"fmi{version}" / "CgOscillator.fmu"
        src = tmp_path / f"src{version}"
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(src)
        md = read_model_description(str(fmu))
        # FMI 2.0 <SourceFiles> and FMI 3.0 sources/buildDescription.xml, as FMPy reads them
        files = md.buildConfigurations[0].sourceFileSets[0].sourceFiles
        assert "model.c" in files and "model_vars.c" in files
        cmd = ["cc", *CFLAGS, f"-I{src / 'sources'}", f"-I{FMI_HEADERS_DIR}",
               *[str(src / "sources" / f) for f in files], "-o", str(tmp_path / "x.so"), "-lm"]
        run = subprocess.run(cmd, capture_output=True, text=True, check=False)
        assert run.returncode == 0, run.stderr


def test_shipped_models_change_discrete_variables_only_at_events() -> None:
    """FMI: a discrete variable changes only at initialisation and events, so model_evaluate
    (called between events) assigns no Integer or Boolean (textual check of its body). The
    plant's sensor counts are therefore integer-valued Real continuous outputs."""
    assign = re.compile(r"m->[ib]\[([IB]_\w+)\]\s*(?:[-+*/|&]?=(?!=)|\+\+|--)")
    for model_c in sorted((REPO / "fmus" / "models").glob("*/model.c")):
        text = model_c.read_text()
        start = text.index("void model_evaluate(")
        body = text[start:text.index("\n}\n", start)]
        assert not assign.findall(body), (model_c, assign.findall(body))
    plant = load_manifest(REPO / "fmus" / "models" / "ExoskeletonPlant" / "manifest.toml")
    for name in ("arm_encoder_raw", "motor_encoder_raw", "loadcell_raw"):
        v = plant.variable(name)
        assert (v.type, v.causality, v.variability, v.unit) == ("Real", "output", "continuous",
                                                                "1"), v
        assert "section 6.3" in v.description and "integer-valued" in v.description
