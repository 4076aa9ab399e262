"""Every model FMU against the FMI standard, checked from outside with FMPy (and libcosim):
validation, simulation as Model Exchange and Co-Simulation, state machine and input
checks, FMU state save/restore, directional derivatives against finite differences taken
here, and independence of instances."""

from __future__ import annotations

import ctypes
import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from orchestrator.common.paths import MODELS_DIR, fmu_path
from tests.cases import EXCITE
from tests.fmi_helpers import Instance, instance

MODELS = sorted(p.parent.name for p in MODELS_DIR.glob("*/manifest.toml"))
VERSIONS = ("2", "3")


def test_models_exist() -> None:
    assert {"ExoskeletonPlant", "VSM", "HumanArm", "MagneticVSAJoint"} <= set(MODELS)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_fmpy_validation(model: str, version: str) -> None:
    problems = validate_fmu(str(fmu_path(model, version)))
    assert problems == [], problems


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_me_and_cs_agree(model: str, version: str) -> None:
    """CVode on Model Exchange and the embedded Dormand-Prince on Co-Simulation, from the
    same start values (the model in motion), agree on every output over 1 s."""
    path = str(fmu_path(model, version))
    md = read_model_description(path)
    stop = 1.0
    me = simulate_fmu(path, fmi_type="ModelExchange", stop_time=stop, output_interval=1e-2,
                      relative_tolerance=1e-9, start_values=EXCITE[model])
    cs = simulate_fmu(path, fmi_type="CoSimulation", stop_time=stop, output_interval=1e-2,
                      step_size=1e-2, start_values=EXCITE[model])
    outputs = [v.name for v in md.modelVariables
               if v.causality == "output" and v.type in ("Real", "Float64")]
    assert outputs
    assert any(np.ptp(me[n]) > 1e-3 for n in outputs) or not md.derivatives  # it moves
    for name in outputs:
        a = np.interp(cs["time"], me["time"], me[name])
        scale = max(1.0, float(np.max(np.abs(a))))
        np.testing.assert_allclose(cs[name], a, atol=1e-4 * scale, err_msg=name)


def _real_vr(md, name: str) -> int:
    return next(v.valueReference for v in md.modelVariables if v.name == name)


@pytest.mark.parametrize("model", MODELS)
def test_directional_derivatives_match_outside_finite_differences(model: str) -> None:
    """The Jacobian d(derivatives, outputs)/d(states, inputs) from
    fmi2GetDirectionalDerivative against central differences taken here (perturbing
    states with fmi2SetContinuousStates and inputs with fmi2SetReal), at a non-trivial
    point."""
    md = read_model_description(str(fmu_path(model, "2")))
    der_vrs = [d.variable.valueReference for d in md.derivatives]
    state_vrs = [d.variable.derivative.valueReference for d in md.derivatives]
    continuous_out = [v.valueReference for v in md.modelVariables
                      if v.causality == "output" and v.type == "Real"
                      and v.variability == "continuous" and v.valueReference not in state_vrs]
    input_vrs = [v.valueReference for v in md.modelVariables
                 if v.causality == "input" and v.type == "Real"]
    unknowns = der_vrs + continuous_out
    knowns = state_vrs + input_vrs
    assert unknowns and knowns
    nx = len(state_vrs)
    with instance(model, "2", "ME") as inst:
        fmu = inst.fmu
        rng = np.random.default_rng(1)
        x0 = np.array(fmu.getReal(state_vrs)) + 0.1 * rng.standard_normal(nx) if nx else []
        u0 = np.array(fmu.getReal(input_vrs)) + 0.1 * rng.standard_normal(len(input_vrs))
        z0 = np.concatenate([x0, u0])

        def apply(z: np.ndarray) -> None:
            if nx:
                fmu.setContinuousStates((ctypes.c_double * nx)(*z[:nx]), nx)
            if input_vrs:
                fmu.setReal(input_vrs, list(z[nx:]))

        def unknown_values() -> np.ndarray:
            vals = []
            if nx:
                dx = (ctypes.c_double * nx)()
                fmu.getDerivatives(dx, nx)
                vals = list(dx)
            if continuous_out:
                vals += list(fmu.getReal(continuous_out))
            return np.array(vals)

        apply(z0)
        jac = np.column_stack([fmu.getDirectionalDerivative(unknowns, [k], [1.0])
                               for k in knowns])
        fd = np.zeros_like(jac)
        for j in range(len(knowns)):
            h = 1e-6 * max(1.0, abs(z0[j]))
            zp, zm = z0.copy(), z0.copy()
            zp[j] += h
            zm[j] -= h
            apply(zp)
            fp = unknown_values()
            apply(zm)
            fm = unknown_values()
            fd[:, j] = (fp - fm) / (2 * h)
        apply(z0)
        scale = np.maximum(1.0, np.abs(fd))
        np.testing.assert_allclose(jac / scale, fd / scale, atol=1e-4)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_state_save_restore_gives_identical_continuation(model: str, version: str) -> None:
    with instance(model, version, "CS") as inst:
        dostep = inst.fmu.doStep
        t = 0.0
        for _ in range(20):
            dostep(t, 0.01)
            t += 0.01
        outputs = [n for n, v in inst.vars.items()
                   if v.causality == "output" and v.type in ("Real", "Float64")]
        if version == "2":
            state = inst.fmu.getFMUstate()
            blob = inst.fmu.serializeFMUstate(state)
        else:
            state = inst.fmu.getFMUState()
            blob = inst.fmu.serializeFMUState(state)
        first = []
        for k in range(30):
            dostep(t + 0.01 * k, 0.01)
            first.append([inst.get(n) for n in outputs])
        if version == "2":
            inst.fmu.setFMUstate(inst.fmu.deSerializeFMUstate(blob))
        else:
            inst.fmu.setFMUState(inst.fmu.deserializeFMUState(blob))
        second = []
        for k in range(30):
            dostep(t + 0.01 * k, 0.01)
            second.append([inst.get(n) for n in outputs])
        assert first == second  # bit for bit


@pytest.mark.parametrize("model", MODELS)
def test_two_instances_alternating_equal_each_alone(model: str) -> None:
    def run_alone() -> list[list[float]]:
        with instance(model, "2", "CS") as a:
            outs = [n for n, v in a.vars.items() if v.causality == "output" and v.type == "Real"]
            rows = []
            for k in range(50):
                a.fmu.doStep(0.01 * k, 0.01)
                rows.append([a.get(n) for n in outs])
            return rows

    alone = run_alone()
    with instance(model, "2", "CS", name="a") as a, instance(model, "2", "CS", name="b") as b:
        outs = [n for n, v in a.vars.items() if v.causality == "output" and v.type == "Real"]
        ra, rb = [], []
        for k in range(50):
            a.fmu.doStep(0.01 * k, 0.01)
            b.fmu.doStep(0.01 * k, 0.01)
            ra.append([a.get(n) for n in outs])
            rb.append([b.get(n) for n in outs])
    assert ra == alone and rb == alone


# ---- misuse: errors, not crashes ------------------------------------------------------------


def _first(inst: Instance, causality: str, types: tuple[str, ...] = ("Real", "Float64")):
    return next((v for v in inst.vars.values() if v.causality == causality and v.type in types),
                None)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_nan_and_inf_rejected_and_value_kept(model: str, version: str) -> None:
    with instance(model, version, "CS", initialize=False) as inst:
        p = _first(inst, "parameter")
        assert p is not None
        before = inst.get(p.name)
        for bad in (math.nan, math.inf, -math.inf):
            inst.messages.clear()
            with pytest.raises(FMICallException):
                inst.set({p.name: bad})
            assert inst.get(p.name) == before
            assert any(p.name in m for m in inst.messages), inst.messages
        inst.initialize()  # instance still usable
        inst.fmu.doStep(0.0, 0.01)


@pytest.mark.parametrize("version", VERSIONS)
@pytest.mark.parametrize("model", MODELS)
def test_out_of_bounds_parameter_rejected(model: str, version: str) -> None:
    with instance(model, version, "CS", initialize=False) as inst:
        bounded = [v for v in inst.vars.values() if v.causality == "parameter"
                   and v.type in ("Real", "Float64") and v.min is not None]
        assert bounded, f"{model}: no parameter declares a minimum"
        v = bounded[0]
        with pytest.raises(FMICallException):
            inst.set({v.name: float(v.min) - 1.0 - abs(float(v.min))})
        assert inst.get(v.name) == float(v.start)
        assert any(v.name in m and "min" in m for m in inst.messages), inst.messages


@pytest.mark.parametrize("model", MODELS)
def test_unknown_value_reference_and_wrong_state(model: str) -> None:
    with instance(model, "2", "ME", initialize=False) as inst:
        with pytest.raises(FMICallException):
            inst.fmu.getReal([10_000_000])
        with pytest.raises(FMICallException):   # derivatives before initialization
            nx = max(1, len(inst.md.derivatives))
            inst.fmu.getDerivatives((ctypes.c_double * nx)(), nx)
        inst.initialize()
        fixed = next((v for v in inst.vars.values() if v.causality == "parameter"
                      and v.variability == "fixed" and v.type == "Real"), None)
        if fixed is not None:   # a fixed parameter cannot change after initialization
            with pytest.raises(FMICallException):
                inst.set({fixed.name: float(fixed.start)})
        out = _first(inst, "output")
        if out is not None:
            with pytest.raises(FMICallException):
                inst.set({out.name: 0.0})


@pytest.mark.parametrize("model", MODELS)
def test_cs_step_from_wrong_time_rejected(model: str) -> None:
    with instance(model, "2", "CS") as inst:
        inst.fmu.doStep(0.0, 0.01)
        with pytest.raises(FMICallException):
            inst.fmu.doStep(0.5, 0.01)
        inst.fmu.doStep(0.01, 0.01)  # the right time still works
