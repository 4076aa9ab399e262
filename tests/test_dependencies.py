"""Direct-feedthrough information: manifest ``dependencies``, ModelStructure in the XML, and
the shipped models' declarations against their numerically observed feedthrough.

The XML expectations are derived from the FMI rules (FMI 2.0: 1-based ModelVariables
indices; FMI 3.0: value references) by reading the XML's own variable list, and the shipped
models' declarations are checked by perturbing each input and state of a running FMU (FMPy's
bindings, not the project's runtime) and watching which outputs move.
"""

from __future__ import annotations

import math
from ctypes import POINTER, c_double
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from lxml import etree

from codegen.build import REPO_ROOT
from codegen.manifest import ManifestError, load_manifest
from codegen.model_description import fmi2_model_description, fmi3_model_description
from tests.cases import EXCITE
from tests.fmi_helpers import instance
from tests.models import OSC_MODEL, osc_variables, write_manifest, write_oscillator

MODELS = ("ExoskeletonPlant", "HumanArm", "VSM", "MagneticVSAJoint")


def _with_feedthrough(variables: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The test oscillator plus an output y = x + F (depends on state x and input F)."""
    out = [dict(v) for v in variables]
    out.append({"name": "y", "type": "Real", "causality": "output",
                "variability": "continuous", "unit": "m", "description": "x + F (test)",
                "dependencies": ["F", "x"]})
    return out


def _oscillator_model(tmp_path: Path) -> dict[str, Any]:
    write_oscillator(tmp_path)   # model.c beside the manifest
    return dict(OSC_MODEL)


def test_dependencies_reach_the_xml_as_indices_and_value_references(tmp_path: Path) -> None:
    model = _oscillator_model(tmp_path)
    m = load_manifest(write_manifest(tmp_path, model, _with_feedthrough(osc_variables())))
    states = [v.name for v in m.states]
    assert states, "the oscillator has states"

    root2 = etree.fromstring(fmi2_model_description(m))
    names2 = [sv.get("name") for sv in root2.find("ModelVariables")]
    index = {n: i + 1 for i, n in enumerate(names2)}          # FMI 2.0: 1-based
    deps2 = {names2[int(u.get("index")) - 1]: u.get("dependencies")
             for u in root2.find("ModelStructure/Outputs")}
    assert sorted(map(int, deps2["y"].split())) == sorted([index["F"], index["x"]])
    for s in states:
        if m.variable(s).causality == "output":
            assert deps2[s] == str(index[s])   # a state output depends on its state only

    root3 = etree.fromstring(fmi3_model_description(m))
    vr = {el.get("name"): int(el.get("valueReference")) for el in root3.find("ModelVariables")}
    name_of = {r: n for n, r in vr.items()}
    deps3 = {name_of[int(o.get("valueReference"))]: o.get("dependencies")
             for o in root3.find("ModelStructure").iter("Output")}
    assert sorted(map(int, deps3["y"].split())) == sorted([vr["F"], vr["x"]])


def test_empty_dependencies_is_written_as_no_dependency(tmp_path: Path) -> None:
    model = _oscillator_model(tmp_path)
    variables = _with_feedthrough(osc_variables())
    variables[-1]["dependencies"] = []
    m = load_manifest(write_manifest(tmp_path, model, variables))
    root = etree.fromstring(fmi3_model_description(m))
    y_vr = m.variable("y").vr
    (out,) = [o for o in root.find("ModelStructure").iter("Output")
              if int(o.get("valueReference")) == y_vr]
    assert out.get("dependencies") == ""     # declared: depends on nothing


@pytest.mark.parametrize(("deps", "fragment"), [
    (["nope"], "dependencies: 'nope': no such variable"),
    (["mass"], "'mass' is neither an input nor a state"),
    (["F", "F"], "lists F more than once"),
    ("F", "must be a list of names"),
])
def test_bad_dependencies_name_the_variable_and_rule(tmp_path: Path, deps: Any,
                                                     fragment: str) -> None:
    model = _oscillator_model(tmp_path)
    variables = _with_feedthrough(osc_variables())
    variables[-1]["dependencies"] = deps
    with pytest.raises(ManifestError) as err:
        load_manifest(write_manifest(tmp_path, model, variables))
    assert "variable 'y'" in str(err.value) and fragment in str(err.value)


def test_dependencies_only_on_outputs_and_states_on_themselves(tmp_path: Path) -> None:
    model = _oscillator_model(tmp_path)
    variables = _with_feedthrough(osc_variables())
    param = next(v for v in variables if v["causality"] == "parameter")
    param["dependencies"] = []
    with pytest.raises(ManifestError, match="declared on outputs only"):
        load_manifest(write_manifest(tmp_path, model, variables))

    variables = _with_feedthrough(osc_variables())
    state = next(v for v in variables if v.get("state"))
    if state["causality"] != "output":
        state["causality"] = "output"
    state["dependencies"] = ["F"]
    with pytest.raises(ManifestError, match="a state output depends on its state only"):
        load_manifest(write_manifest(tmp_path, model, variables))


# ---------------------------------------------------------------------------------------
# the shipped models: declared dependencies against observed feedthrough


def _generic_inputs(name: str, md_vars: dict[str, Any]) -> dict[str, Any]:
    """Non-trivial values for every input (so that no feedthrough hides behind a zero)."""
    values: dict[str, Any] = {}
    for k, (n, v) in enumerate(sorted(md_vars.items())):
        if v.causality != "input":
            continue
        if v.type == "Boolean":
            values[n] = True
        else:
            values[n] = 0.1 + 0.05 * k
    if name == "ExoskeletonPlant":
        values["duty"] = 0.6
    return values


def _ptr(x: np.ndarray) -> Any:
    return x.ctypes.data_as(POINTER(c_double))


def _observed_feedthrough(model: str) -> tuple[dict[str, set[str]], dict[str, Any]]:
    """For each output (not a state), the inputs and states whose perturbation moves it."""
    m = load_manifest(REPO_ROOT / "fmus" / "models" / model / "manifest.toml")
    with instance(model, "2", "ME", initialize=False) as inst:
        values = {**_generic_inputs(model, inst.vars), **EXCITE.get(model, {})}
        inst.set(values)
        inst.initialize()
        outputs = [v.name for v in m.variables if v.causality == "output" and not v.state]
        nx = len(m.states)
        x0 = np.zeros(nx)
        if nx:
            inst.fmu.getContinuousStates(_ptr(x0), nx)
        base = {o: inst.get(o) for o in outputs}
        seen: dict[str, set[str]] = {o: set() for o in outputs}
        probes: list[tuple[str, Any, Any]] = []
        for v in m.variables:
            if v.causality == "input":
                old = values.get(v.name, v.start)
                new = (not old) if v.type == "Boolean" else float(old) + 1e-3 * (1 + abs(old))
                probes.append((v.name, old, new, v.variability == "discrete"))
        for name, old, new, discrete in probes:
            if discrete:   # FMI 2.0: discrete inputs change in event mode only
                inst.fmu.enterEventMode()
            inst.set({name: new})
            for o in outputs:
                if not math.isclose(inst.get(o), base[o], rel_tol=1e-12, abs_tol=1e-12):
                    seen[o].add(name)
            inst.set({name: old})
            if discrete:
                inst.fmu.newDiscreteStates()
                inst.fmu.enterContinuousTimeMode()
        for k, s in enumerate(m.states):
            x = x0.copy()
            x[k] += 1e-3 * (1 + abs(x[k]))
            inst.fmu.setContinuousStates(_ptr(x), nx)
            for o in outputs:
                if not math.isclose(inst.get(o), base[o], rel_tol=1e-12, abs_tol=1e-12):
                    seen[o].add(s.name)
            inst.fmu.setContinuousStates(_ptr(x0), nx)
    return seen, {v.name: v for v in m.variables}


@pytest.mark.parametrize("model", MODELS)
def test_shipped_outputs_declare_every_observed_feedthrough(model: str) -> None:
    seen, variables = _observed_feedthrough(model)
    for out, observed in seen.items():
        declared = variables[out].dependencies
        assert declared is not None, f"{model}.{out} declares no dependencies"
        missing = observed - set(declared)
        assert not missing, f"{model}.{out} depends on {sorted(missing)} but does not declare it"


def test_cuff_torque_feeds_through_from_the_link_inputs() -> None:
    # tau_act = k_cuff (theta_2 - theta_p) + b_cuff (omega_2 - omega_p): direct feedthrough
    seen, variables = _observed_feedthrough("HumanArm")
    assert seen["tau_act"] == {"theta_p", "omega_p", "theta_2", "omega_2"}
    assert set(variables["tau_act"].dependencies or ()) == seen["tau_act"]
    # the plant's link angle is a state: no feedthrough from its torque input
    _, plant = _observed_feedthrough("ExoskeletonPlant")
    assert plant["theta_p"].dependencies == ("theta_p",)
