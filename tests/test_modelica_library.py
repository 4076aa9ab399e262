"""The ExoVSA Modelica package in the independent `modelica` engine (PyPI): every class
parses, every example flattens, is balanced and causalises; the parameters agree with the
FMUs' modelDescription.xml (names, defaults, units), and the generated declarations are up
to date with the manifests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fmpy import read_model_description
from modelica.ir import nodes as ir
from modelica.sim import causalize, flatten

from orchestrator.common.paths import fmu_path
from tests.modelica_tools import exovsa_program, exovsa_tools

REPO = Path(__file__).resolve().parent.parent
PKG = REPO / "modelica" / "ExoVSA"


tools = exovsa_tools()
program = exovsa_program


EXAMPLES = [n.strip() for n in (PKG / "Examples" / "package.order").read_text().split()
            if n.strip()]


def test_engine_is_the_pypi_package() -> None:
    import modelica

    assert "site-packages" in str(Path(modelica.__file__).resolve())


def test_every_class_parses_and_is_listed() -> None:
    names = tools.class_names(program().classes[0])
    files = {str(p.relative_to(PKG.parent).with_suffix("")).replace("/", ".")
             .removesuffix(".package") for p in PKG.rglob("*.mo")}
    assert files <= set(names)
    assert len(names) >= 30


def test_examples_cover_the_brief() -> None:
    assert {"VSMCurves", "FreeVibrationM0", "FreeVibrationM1_1", "MotorInputM0",
            "MotorInputM1_1", "ArmGravityPayload", "ArmImpedancePayload",
            "MagneticCouplerSlip", "MagneticJointSlip", "ArmExoskeleton"} <= set(EXAMPLES)


@pytest.mark.parametrize("example", EXAMPLES)
def test_example_flattens_balanced_and_causalises(example: str) -> None:
    flat = flatten([program()], f"ExoVSA.Examples.{example}")
    assert flat.is_balanced(), example
    causalize(flat)


def test_no_tool_specific_annotations() -> None:
    for path in PKG.rglob("*.mo"):
        text = path.read_text()
        for vendor in ("__Dymola", "__OpenModelica", "__OMC", "__Modelon"):
            assert vendor not in text, f"{path}: {vendor}"


def test_replaceable_vsm_swaps_the_spring() -> None:
    src = """
    model Swap
      ExoVSA.Exoskeleton.ExoskeletonPlant plant(redeclare model VSMModel =
        ExoVSA.VSM.Geometric, i_cmd = 0, duty = 0.1, dir = true, enable = true);
    end Swap;
    """
    from modelica.lang import parse

    flat = flatten([program(), parse(src)], "Swap")
    assert "plant.vsm.k_s" in flat and "plant.vsm.poly_c1" not in flat
    assert flat.is_balanced()


# ---- parameters: Modelica (flattened by the engine) against the FMUs' XML -----------------

def _value(expr: Any) -> float | bool:
    match expr:
        case ir.RealLiteral(value=v) | ir.IntLiteral(value=v):
            return v
        case ir.BoolLiteral(value=v):
            return v
        case ir.Unary(op="-", operand=inner):
            return -_value(inner)
    raise AssertionError(f"not a literal default: {expr}")


def _modelica_parameters(cls: str) -> dict[str, Any]:
    flat = flatten([program()], cls)
    return {v.name: v for v in flat.variables
            if v.variability == "parameter" and "." not in v.name}


def _fmu_parameters(model: str) -> dict[str, Any]:
    md = read_model_description(str(fmu_path(model, "2")))
    return {v.name: v for v in md.modelVariables if v.causality == "parameter"
            and v.name not in ("cs_rtol", "cs_atol", "cs_max_step")}


def _fmu_start(var: Any) -> float | bool:
    if var.type == "Boolean":
        return str(var.start).lower() in ("true", "1")
    return float(var.start)


# (FMU, Modelica classes holding its parameters, FMU state names given as <name>_start)
HOLDERS = {
    "VSM": (["ExoVSA.VSM.Polynomial", "ExoVSA.VSM.Geometric", "ExoVSA.VSM.Magnetic",
             "ExoVSA.VSM.Damper"], []),
    "ExoskeletonPlant": (["ExoVSA.Exoskeleton.ExoskeletonPlant", "ExoVSA.VSM.Polynomial",
                          "ExoVSA.VSM.Geometric", "ExoVSA.VSM.Magnetic"],
                         ["theta_m", "omega_m", "theta_p", "omega_p"]),
    "HumanArm": (["ExoVSA.Human.HumanArm"], []),
    "MagneticVSAJoint": (["ExoVSA.Joint.MagneticVSAJoint"], []),
}


VARIANTS = ("Polynomial", "Geometric", "Magnetic")


@pytest.mark.parametrize("model", sorted(HOLDERS))
def test_parameters_agree_with_fmu(model: str) -> None:
    classes, starts = HOLDERS[model]
    mo: dict[str, Any] = {}
    for cls in classes:
        for name, var in _modelica_parameters(cls).items():
            if name in mo and name != "vsm_type":
                assert _value(mo[name].binding) == _value(var.binding), name
            mo.setdefault(name, var)
    fmu = _fmu_parameters(model)
    missing = []
    for name, fv in fmu.items():
        if name == "vsm_type":   # the FMU's variant switch is the choice of VSM class
            variants = {_value(_modelica_parameters(c)["vsm_type"].binding)
                        for c in classes if c.split(".")[-1] in VARIANTS}
            assert variants == {1, 2, 3}
            continue
        if name not in mo:
            missing.append(name)
            continue
        mv = mo[name]
        assert _value(mv.binding) == pytest.approx(_fmu_start(fv), rel=1e-15, abs=0), name
        if fv.type == "Real":
            assert mv.unit == (fv.unit or ""), name
        assert mv.base_type == fv.type, name
    assert not missing, f"{model}: FMU parameters without a Modelica parameter: {missing}"
    if starts:
        md = read_model_description(str(fmu_path(model, "2")))
        by = {v.name: v for v in md.modelVariables}
        plant = _modelica_parameters(classes[0])
        for s in starts:
            assert _value(plant[f"{s}_start"].binding) == float(by[s].start), s
            assert plant[f"{s}_start"].unit == by[s].unit, s


def test_state_starts_agree_with_fmu() -> None:
    for model, cls, states in (("HumanArm", "ExoVSA.Human.HumanArm", ["theta_2", "omega_2"]),
                               ("MagneticVSAJoint", "ExoVSA.Joint.MagneticVSAJoint",
                                ["q", "dq", "theta", "dtheta", "sigma", "dsigma"])):
        flat = flatten([program()], cls)
        by = {v.name: v for v in read_model_description(str(fmu_path(model, "2")))
              .modelVariables}
        for s in states:
            assert _value(flat[s].start) == float(by[s].start), (model, s)
            assert flat[s].unit == by[s].unit, (model, s)


@pytest.mark.parametrize("model, cls", [("ExoskeletonPlant", "ExoVSA.Exoskeleton.ExoskeletonPlant"),
                                        ("HumanArm", "ExoVSA.Human.HumanArm"),
                                        ("MagneticVSAJoint", "ExoVSA.Joint.MagneticVSAJoint")])
def test_state_nominals_agree_with_fmu(model: str, cls: str) -> None:
    """A state the FMU gives a nominal (the scale of its absolute tolerance) carries the same
    nominal in the Modelica model (state of the same name), and no other state has one."""
    flat = flatten([program()], cls)
    mo = {name.split(".")[-1]: flat[name] for name in flat.states}
    md = read_model_description(str(fmu_path(model, "2")))
    fmu = {v.name: float(v.nominal) for v in md.modelVariables if v.nominal is not None}
    for name, nominal in fmu.items():
        assert name in mo, (model, name)
        assert mo[name].nominal is not None and _value(mo[name].nominal) == nominal, (model, name)
    assert {n for n, s in mo.items() if s.nominal is not None} == set(fmu), model


def test_generated_declarations_are_up_to_date() -> None:
    assert tools.stale_files() == [], "run python modelica/exovsa_tools.py"


def test_a_default_changed_in_the_modelica_file_is_detected() -> None:
    path = PKG / "Exoskeleton" / "ExoskeletonPlant.mo"
    text = path.read_text()
    assert "n_gear(unit=\"1\") = 270.0" in text
    edited = text.replace("n_gear(unit=\"1\") = 270.0", "n_gear(unit=\"1\") = 271.0")
    assert tools.regenerate(edited) == text   # the generator restores the manifest's value


def test_generator_rejects_unknown_names() -> None:
    bad = ("  // BEGIN GENERATED from fmus/physics/vsm_parameters.toml (no_such_param)\n"
           "  // END GENERATED\n")
    with pytest.raises(tools.GenerationError, match="no_such_param"):
        tools.regenerate(bad)
    with pytest.raises(tools.GenerationError, match="no END"):
        tools.regenerate("  // BEGIN GENERATED from fmus/physics/vsm_parameters.toml (k_s)\n")
