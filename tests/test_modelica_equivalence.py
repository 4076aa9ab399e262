"""Equivalence of the ExoVSA Modelica examples and the model FMUs.

Each example is simulated in the independent `modelica` engine (Radau) and the corresponding
FMU(s) in FMPy (Model Exchange, CVode) with the same parameters, start values and inputs.
Tolerance over the whole horizon, per variable: |mo - fmu| <= ATOL + RTOL * max|fmu|.
The magnetic slip examples also compare the slip count; points within EVENT_GAP of a slip
(where the torque jumps by 2 tau_max and the two tools' event times differ by their
locator tolerances) are excluded from the torque comparison.
"""

from __future__ import annotations

from ctypes import POINTER, c_double
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import simulate_fmu
from modelica.sim import causalize, flatten, simulate
from scipy.integrate import solve_ivp

from orchestrator.common.paths import fmu_path
from tests.fmi_helpers import instance
from tests.modelica_tools import exovsa_program

REPO = Path(__file__).resolve().parent.parent
RTOL = 2e-4     # relative to the signal's largest magnitude over the horizon
ATOL = 1e-6
EVENT_GAP = 2e-3   # s

program = exovsa_program


def run_modelica(example: str, stop: float, grid: np.ndarray) -> Any:
    system = causalize(flatten([program()], f"ExoVSA.Examples.{example}"))
    return simulate(system, stop=stop, times=grid, tolerance=1e-9, absolute=1e-10)


def on_grid(result: Any, name: str, grid: np.ndarray) -> np.ndarray:
    return np.interp(grid, result.time, result[name])


def run_fmu(model: str, stop: float, grid: np.ndarray, start: dict[str, Any],
            inputs: np.ndarray | None = None) -> Any:
    res = simulate_fmu(str(fmu_path(model, "2")), fmi_type="ModelExchange", solver="CVode",
                       stop_time=stop, output_interval=float(grid[1] - grid[0]),
                       relative_tolerance=1e-9, start_values=start, input=inputs,
                       record_events=False)
    return res


def fmu_on_grid(res: Any, name: str, grid: np.ndarray) -> np.ndarray:
    t = res["time"]
    keep = np.concatenate([np.diff(t) > 0, [True]])   # drop duplicated event points
    return np.interp(grid, t[keep], res[name][keep])


def assert_close(mo: np.ndarray, fmu: np.ndarray, what: str,
                 mask: np.ndarray | None = None) -> None:
    if mask is not None:
        mo, fmu = mo[mask], fmu[mask]
    bound = ATOL + RTOL * float(np.max(np.abs(fmu)))
    err = float(np.max(np.abs(mo - fmu)))
    assert err <= bound, f"{what}: max |modelica - fmu| = {err:.3g} > {bound:.3g}"


# ---- exoskeleton plant: thesis section 3.2.3 ------------------------------------------------

PLANT_CASES = {
    # example: (stop, FMU start values) - the same as orchestrator/interop/verification.py
    "FreeVibrationM0": (3.0, {"M_payload": 0.0, "init_mode": 0, "theta_m": 0.0,
                              "theta_p": 0.4}),
    "FreeVibrationM1_1": (3.0, {"M_payload": 1.1, "init_mode": 0, "theta_m": 0.0,
                                "theta_p": 0.4}),
    "MotorInputM0": (0.6, {"M_payload": 0.0, "input_mode": 1, "init_mode": 1,
                           "i_cmd": 0.25}),
    "MotorInputM1_1": (0.6, {"M_payload": 1.1, "input_mode": 1, "init_mode": 1,
                             "i_cmd": 1.0}),
}


SLOW_PLANT_CASES = {"FreeVibrationM1_1"}   # the slower free vibration (loaded); M0 stays fast


@pytest.mark.parametrize("example", [pytest.param(e, marks=pytest.mark.slow)
                                     if e in SLOW_PLANT_CASES else e
                                     for e in sorted(PLANT_CASES)])
def test_plant_experiment(example: str) -> None:
    stop, start = PLANT_CASES[example]
    grid = np.linspace(0.0, stop, 301)
    mo = run_modelica(example, stop, grid)
    fmu = run_fmu("ExoskeletonPlant", stop, grid, start)
    for name in ("theta_p", "omega_p", "theta_m", "omega_m", "theta_d", "tau_vsm",
                 "tau_reflected", "i_motor", "arm_encoder_raw"):
        assert_close(on_grid(mo, f"plant.{name}", grid), fmu_on_grid(fmu, name, grid),
                     f"{example}.{name}")
    # the experiment moves: not a trivially equal rest state
    assert np.ptp(fmu_on_grid(fmu, "theta_p", grid)) > 0.05


# ---- human arm ---------------------------------------------------------------------------

@pytest.mark.parametrize("example,arm_model", [("ArmGravityPayload", 1),
                                               ("ArmImpedancePayload", 2)])
def test_arm_under_gravity(example: str, arm_model: int) -> None:
    stop = 3.0
    grid = np.linspace(0.0, stop, 301)
    mo = run_modelica(example, stop, grid)
    fmu = run_fmu("HumanArm", stop, grid, {"arm_model": arm_model, "m_hand_load": 1.0,
                                           "k_cuff": 0.0, "b_cuff": 0.0, "theta_2": 0.5})
    for name in ("theta_2", "omega_2", "tau_grav_elbow", "tau_muscle", "X12", "G2"):
        assert_close(on_grid(mo, f"arm.{name}", grid), fmu_on_grid(fmu, name, grid),
                     f"{example}.{name}")
    assert np.ptp(fmu_on_grid(fmu, "theta_2", grid)) > 0.1


# ---- VSM curves and the magnetic coupler's slip ---------------------------------------------

def _ramp(times: list[float], values: list[float]) -> np.ndarray:
    sig = np.zeros(len(times), dtype=[("time", np.float64), ("theta_in", np.float64)])
    sig["time"], sig["theta_in"] = times, values
    return sig


@pytest.mark.parametrize("component,vsm_type", [("polynomial", 1), ("geometric", 2),
                                                ("magnetic", 3)])
def test_vsm_curves(component: str, vsm_type: int) -> None:
    grid = np.linspace(0.0, 1.0, 201)
    mo = run_modelica("VSMCurves", 1.0, grid)
    fmu = run_fmu("VSM", 1.0, grid, {"vsm_type": vsm_type, "theta_in": -1.0},
                  _ramp([0.0, 1.0], [-1.0, 1.0]))
    for name in ("theta_d", "tau_vsm", "k_vsm"):
        assert_close(on_grid(mo, f"{component}.{name}", grid), fmu_on_grid(fmu, name, grid),
                     f"VSMCurves.{component}.{name}")


def _away_from(events: np.ndarray, grid: np.ndarray) -> np.ndarray:
    if events.size == 0:
        return np.ones_like(grid, dtype=bool)
    return np.min(np.abs(grid[:, None] - events[None, :]), axis=1) > EVENT_GAP


def _jumps(t: np.ndarray, count: np.ndarray) -> np.ndarray:
    return t[1:][np.diff(count) != 0]


def test_magnetic_coupler_slip() -> None:
    grid = np.linspace(0.0, 1.0, 1001)
    mo = run_modelica("MagneticCouplerSlip", 1.0, grid)
    fmu = run_fmu("VSM", 1.0, grid, {"vsm_type": 3}, _ramp([0.0, 1.0], [0.0, 7.0]))
    # slips at 100 %, 300 % equivalent deflection: theta_d = pi/2, 3 pi/2 (4 poles)
    assert mo["coupler.slip_count"][-1] == fmu["slip_count"][-1] == 2
    slips = np.array([e.time for e in mo.events])
    assert slips == pytest.approx([np.pi / 2 / 7, 3 * np.pi / 2 / 7], abs=1e-6)
    mask = _away_from(slips, grid)
    for name in ("tau_vsm", "k_vsm", "phi_equiv", "pole_index"):
        assert_close(on_grid(mo, f"coupler.{name}", grid)[mask],
                     fmu_on_grid(fmu, name, grid)[mask], f"MagneticCouplerSlip.{name}")


@pytest.mark.slow   # a whole example in both tools
def test_magnetic_joint_slip() -> None:
    grid = np.linspace(0.0, 0.3, 301)
    mo = run_modelica("MagneticJointSlip", 0.3, grid)
    fmu = run_fmu("MagneticVSAJoint", 0.3, grid, {"tau_m": 150.0, "tau_ext": -150.0, "theta": 0.05})
    assert mo["joint.coupler.slip_count"][-1] == fmu["slip_count"][-1] >= 2
    for name in ("q", "dq", "theta", "dtheta"):
        assert_close(on_grid(mo, f"joint.{name}", grid), fmu_on_grid(fmu, name, grid),
                     f"MagneticJointSlip.{name}")
    slips = _jumps(fmu["time"], fmu["slip_count"])
    mask = _away_from(slips, grid)
    assert_close(on_grid(mo, "joint.tau_elastic", grid)[mask],
                 fmu_on_grid(fmu, "tau_elastic", grid)[mask], "MagneticJointSlip.tau_elastic")


# ---- arm + exoskeleton: two FMUs connected in Model Exchange -------------------------------

def _ptr(a: np.ndarray) -> Any:
    return a.ctypes.data_as(POINTER(c_double))


def _coupled_fmus(stop: float, grid: np.ndarray) -> dict[str, np.ndarray]:
    """ExoskeletonPlant and HumanArm, integrated together (their states in one vector):
    plant theta_p/omega_p -> arm inputs, arm tau_act -> plant input.  No algebraic loop:
    theta_p, omega_p are states of the plant."""
    plant_p = {"M_payload": 0.0, "input_mode": 1, "init_mode": 1, "i_cmd": 0.3}
    arm_p = {"arm_model": 1, "m_hand_load": 0.5, "tau_h": 0.2}
    with instance("ExoskeletonPlant", params=plant_p) as plant, \
            instance("HumanArm", params=arm_p) as arm:
        np_ = plant.md.numberOfContinuousStates
        na = arm.md.numberOfContinuousStates

        def exchange() -> None:
            arm.set({"theta_p": plant.get("theta_p"), "omega_p": plant.get("omega_p")})
            plant.set({"tau_act": arm.get("tau_act")})

        def rhs(t: float, y: np.ndarray) -> np.ndarray:
            plant.fmu.setTime(t)
            arm.fmu.setTime(t)
            plant.fmu.setContinuousStates(_ptr(np.ascontiguousarray(y[:np_])), np_)
            arm.fmu.setContinuousStates(_ptr(np.ascontiguousarray(y[np_:])), na)
            exchange()
            dp = np.zeros(np_)
            da = np.zeros(na)
            plant.fmu.getDerivatives(_ptr(dp), np_)
            arm.fmu.getDerivatives(_ptr(da), na)
            return np.concatenate([dp, da])

        y0p = np.zeros(np_)
        y0a = np.zeros(na)
        plant.fmu.getContinuousStates(_ptr(y0p), np_)
        arm.fmu.getContinuousStates(_ptr(y0a), na)
        sol = solve_ivp(rhs, (0.0, stop), np.concatenate([y0p, y0a]), method="Radau",
                        t_eval=grid, rtol=1e-9, atol=1e-10)
        assert sol.success, sol.message
        out: dict[str, np.ndarray] = {k: [] for k in ("theta_p", "omega_p", "theta_m",
                                                       "theta_2", "tau_act", "tau_vsm")}
        for k, t in enumerate(sol.t):
            rhs(t, sol.y[:, k])
            for name in ("theta_p", "omega_p", "theta_m", "tau_vsm"):
                out[name].append(plant.get(name))
            out["theta_2"].append(arm.get("theta_2"))
            out["tau_act"].append(arm.get("tau_act"))
        return {k: np.asarray(v) for k, v in out.items()}


@pytest.mark.slow   # a whole example in both tools
def test_arm_and_exoskeleton_coupled() -> None:
    stop = 2.0
    grid = np.linspace(0.0, stop, 201)
    mo = run_modelica("ArmExoskeleton", stop, grid)
    ref = _coupled_fmus(stop, grid)
    names = {"theta_p": "plant.theta_p", "omega_p": "plant.omega_p",
             "theta_m": "plant.theta_m", "tau_vsm": "plant.tau_vsm",
             "theta_2": "arm.theta_2", "tau_act": "arm.tau_act"}
    for fmu_name, mo_name in names.items():
        assert_close(on_grid(mo, mo_name, grid), ref[fmu_name], f"ArmExoskeleton.{fmu_name}")
    assert np.ptp(ref["theta_p"]) > 0.05
