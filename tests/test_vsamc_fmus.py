"""The VSA-MC controller FMUs (firmware/controllers/VsamcEsp, VsamcImpedance) alone and in closed
loop with the MagneticVSAJoint FMU.

The closed loops run in a small Python loop over FMPy's low-level API (Co-Simulation, FMI 2.0 and
3.0, 1 ms): the controller samples the joint's outputs at t_k, the joint integrates over
[t_k, t_k + Ts] with the controller's torques held. The expectations are stated from the VSA-MC
equations, re-derived here with the joint manifest's parameter values (Eqs. 6-12, 14, 17-20,
26-38), not taken from the controller's own output:

- regulation: q -> q_d, the motor angle holds the spring against gravity, K(theta - q) = g(q_d)
  and tau_m = g(q_d) (Eq. 12 at rest); no overshoot (the paper's Fig. 15 result), no slip;
- stiffness: sigma -> sigma_d = Delta_d r_sigma with S0 (A / (A + Delta_d))^3 = S_d (Eqs. 9, 11, 28);
- an external torque at rest gives the static compliance that follows from the control law and
  Eq. 12 at rest (derived in the tests below);
- the 5th-order trajectory (VSA-MC simulation tests) is tracked.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu
from scipy.optimize import brentq

from tests.fmi_helpers import Instance, fmu_file

REPO = Path(__file__).resolve().parent.parent
CONTROLLERS = ["VsamcEsp", "VsamcImpedance"]
TS = 1e-3
Q_STEP = math.pi / 18          # VSA-MC step task and trajectory amplitude


def _starts(path: Path) -> dict[str, float]:
    return {v["name"]: float(v["start"]) for v in tomllib.loads(path.read_text())["variables"]
            if "start" in v and v["type"] != "Boolean"}


# the joint's parameters, read from its manifest and the shared shape file (one source of truth)
JOINT = _starts(REPO / "fmus/models/MagneticVSAJoint/manifest.toml")
JOINT.update(_starts(REPO / "fmus/physics/vsamc_joint_parameters.toml"))
JOINT.update(_starts(REPO / "fmus/physics/vsm_magnetic_shape.toml"))
NP, TMAX_A, GAP_A = JOINT["mag_n_poles"], JOINT["mag_tau_max_a"], JOINT["mag_gap_A"]
DMAX, RS = JOINT["delta_max"], JOINT["r_sigma"]
M, B = JOINT["M_link"], JOINT["B_motor"]
MGL = JOINT["m_link"] * JOINT["g"] * JOINT["l_link"]
SHAPE = (JOINT["mag_a"], JOINT["mag_b"], JOINT["mag_c"], JOINT["mag_d"])
LIB_DEFAULTS = {"K_p": 1000.0, "gamma_link": 1.0, "gamma_motor": 1.0,
                "K_P_imp": 200.0, "K_D_imp": 20.0, "D_eta": 30.0}


def tau_max(delta: float) -> float:
    """Eq. 9: tau_max = K / (A + Delta)^3 with K / A^3 = mag_tau_max_a."""
    return TMAX_A * (GAP_A / (GAP_A + delta)) ** 3


def K(phi: float, delta: float) -> float:
    """Eqs. 6-8: K = tau_max tau_bar(n phi / (2 pi)), pole pair 0."""
    a, b, c, d = SHAPE
    x = NP * phi / (2 * math.pi)
    return tau_max(delta) * (((a * x + b) * x + c) * x + d)


def psi(phi: float, delta: float) -> float:
    """Eq. 11: dK/dphi."""
    a, b, c, _ = SHAPE
    x = NP * phi / (2 * math.pi)
    return tau_max(delta) * ((3 * a * x + 2 * b) * x + c) * NP / (2 * math.pi)


def S0(delta: float) -> float:
    return psi(0.0, delta)


def K_inv(tau: float, delta: float) -> float:
    half = 2 * math.pi / NP * (1 - 1e-12)     # |phi_bar| < 1
    return float(brentq(lambda p: K(p, delta) - tau, -half, half, xtol=1e-15))


def gap_for(S_d: float) -> float:
    """Eqs. 9, 11, 28 solved for Delta_d."""
    return GAP_A * ((S0(0.0) / S_d) ** (1 / 3) - 1)


def quintic(t: float, t0: float = 0.05, T: float = 1.0, h: float = Q_STEP) -> tuple[float, ...]:
    """5th-order rest-to-rest polynomial (VSA-MC simulation tests): h (10 s^3 - 15 s^4 + 6 s^5)."""
    s = min(max((t - t0) / T, 0.0), 1.0)
    return (h * (10 * s**3 - 15 * s**4 + 6 * s**5), h * (30 * s**2 - 60 * s**3 + 30 * s**4) / T,
            h * (60 * s - 180 * s**2 + 120 * s**3) / T**2)


def slave(name: str, version: str) -> Instance:
    """A Co-Simulation instance of a project FMU, named after it."""
    return Instance(name, version, "CS", name=name)


MEAS = ["q", "dq", "theta", "dtheta", "sigma", "dsigma"]
REC = ["t", "q", "theta", "sigma", "tau_m", "tau_sigma", "faults", "enable", "slip_count",
       "phi_equiv", "sigma_d", "delta", "tau_max", "q_ref", "S_0", "status"]


def closed_loop(name: str, version: str, t_end: float,
                refs: Callable[[float], tuple[float, float, float, float]],
                tau_ext: Callable[[float], float] = lambda t: 0.0,
                **params: float | bool) -> dict[str, np.ndarray]:
    """Controller FMU + MagneticVSAJoint FMU, 1 ms loop; refs(t) = (q_d, dq_d, ddq_d, S_d)."""
    ctl, joint = slave(name, version), slave("MagneticVSAJoint", version)
    try:
        ctl.initialize(**params)
        joint.initialize()
        rows = []
        for k in range(round(t_end / TS)):
            t = k * TS
            meas = joint.reals(*MEAS)
            q_d, dq_d, ddq_d, S_d = refs(t)
            ctl.set_reals(MEAS + ["q_d", "dq_d", "ddq_d", "S_d"], meas + [q_d, dq_d, ddq_d, S_d])
            ctl.step(t, TS)
            tau_m, tau_sigma, phi_eq, sigma_d, q_ref, s_0 = ctl.reals(
                "tau_m", "tau_sigma", "phi_equiv", "sigma_d", "q_ref", "S_0")
            joint.set_reals(["tau_m", "tau_sigma", "tau_ext"], [tau_m, tau_sigma, tau_ext(t)])
            joint.step(t, TS)
            rows.append((t, meas[0], meas[2], meas[4], tau_m, tau_sigma, ctl.get("faults"),
                         ctl.get("enable"), joint.get("slip_count"), phi_eq, sigma_d,
                         joint.get("delta"), joint.get("tau_max"), q_ref, s_0, ctl.get("status")))
        a = np.array(rows)
        return {n: a[:, j] for j, n in enumerate(REC)}
    finally:
        ctl.close()
        joint.close()


def at(r: dict[str, np.ndarray], t: float) -> dict[str, float]:
    """The row sampled at t (measurements at t, controller output of that sample)."""
    i = int(np.argmin(np.abs(r["t"] - t)))
    return {n: float(v[i]) for n, v in r.items()}


def healthy(r: dict[str, np.ndarray]) -> None:
    assert np.all(r["faults"] == 0)
    assert np.all(r["enable"] == 1)
    assert np.all(r["slip_count"] == 0)                 # no push-through
    assert np.max(np.abs(r["phi_equiv"])) < 0.5         # inside the usable 50 % (VSA-MC Fig. 9 text)


def check_regulated(row: dict[str, float], q_d: float, delta: float, tol_q: float) -> None:
    """Eq. 12 at rest with q = q_d: K(theta - q) = g(q_d) and tau_m = K = g(q_d)."""
    g = MGL * math.sin(q_d)
    assert abs(row["q"] - q_d) < tol_q
    assert row["theta"] - row["q"] == pytest.approx(K_inv(g, delta), rel=5e-3, abs=2e-6)
    assert row["tau_m"] == pytest.approx(g, rel=5e-3)


# ---------------------------------------------------------------------------------------
# the FMUs themselves


@pytest.mark.parametrize("name", CONTROLLERS)
def test_vsamc_fmus_validate(name: str) -> None:
    for v in ("2", "3"):
        assert validate_fmu(fmu_file(name, v)) == [], (name, v)


def test_joint_parameters_agree_with_the_joint_fmu() -> None:
    """The controller's model of the joint carries the joint FMU's names, types, units and start
    values (the joint manifest is the source; a change there must be made here too)."""
    shared = {"mag_n_poles", "mag_tau_max_a", "mag_gap_A", "delta_max", "M_link", "m_link",
              "l_link", "g", "B_motor", "B_sigma", "r_sigma", "mag_a", "mag_b", "mag_c", "mag_d",
              "mag_full_pitch"}
    joint = {v.name: v
             for v in read_model_description(fmu_file("MagneticVSAJoint", "3")).modelVariables}
    for name in CONTROLLERS:
        ctl = {v.name: v for v in read_model_description(fmu_file(name, "3")).modelVariables}
        params = {n for n, v in ctl.items() if v.causality == "parameter"}
        common = {n for n in params & set(joint) if joint[n].causality == "parameter"
                  and not n.startswith("cs_")}    # the runtime's own solver parameters
        assert common == shared, name
        for n in sorted(shared):
            a, b = ctl[n], joint[n]
            assert (a.type, a.unit, a.variability) == (b.type, b.unit, b.variability), (name, n)
            assert float(a.start) == float(b.start), (name, n)
        # and the connections: the joint's measured outputs are the controller's inputs, the
        # controller's torques the joint's inputs, with the same units
        for n in MEAS:
            assert ctl[n].causality == "input" and joint[n].causality == "output"
            assert ctl[n].unit == joint[n].unit
        for n in ("tau_m", "tau_sigma"):
            assert ctl[n].causality == "output" and joint[n].causality == "input"
            assert ctl[n].unit == joint[n].unit


def test_gain_starts_are_the_library_defaults() -> None:
    """Manifest starts = vsamc_params_set_defaults (firmware/control/vsamc_controller.c)."""
    from tests import control_lib as cl

    p = cl.vsamc_params()
    lib = {"Ts": p.ts, "K_p": p.K_p, "gamma_link": p.gamma_link, "gamma_motor": p.gamma_motor,
           "K_P_imp": p.K_P_imp, "K_D_imp": p.K_D_imp, "D_eta": p.D_eta, "T_sigma": p.T_sigma,
           "gamma_sigma": p.gamma_sigma, "traj_t0": p.traj_t0, "traj_T": p.traj_T,
           "traj_q0": p.traj_q0, "traj_q1": p.traj_q1, "tau_m_max": p.tau_m_max,
           "tau_sigma_max": p.tau_sigma_max, "B_sigma": p.B_sigma, "M_link": p.M,
           "B_motor": p.B, "mag_tau_max_a": p.tau_max_A, "mag_gap_A": p.gap_A,
           "delta_max": p.delta_max, "r_sigma": p.r_sigma, "mag_n_poles": p.n_poles}
    md = {v.name: v for v in read_model_description(fmu_file("VsamcEsp", "2")).modelVariables}
    for n, value in lib.items():
        assert float(np.float32(md[n].start)) == pytest.approx(value, rel=1e-7), n
    assert float(md["m_link"].start) * float(md["g"].start) * float(md["l_link"].start) \
        == pytest.approx(p.mgl, rel=1e-6)
    assert p.traj_mode == int(md["traj_mode"].start) and p.stiffness_control == 1
    for name, mode in (("VsamcEsp", 1), ("VsamcImpedance", 2)):
        cfg = next(v for v in read_model_description(fmu_file(name, "3")).modelVariables
                   if v.name == "configuration")
        assert int(cfg.start) == mode


# ---------------------------------------------------------------------------------------
# closed loops with the joint


def step_then_soften(t: float) -> tuple[float, float, float, float]:
    """Position step pi/18 at 0.05 s (regulation, Eq. 18), S_d 1000 -> 400 N m/rad at 0.8 s."""
    return (Q_STEP if t >= 0.05 else 0.0, 0.0, 0.0, 400.0 if t >= 0.8 else 1000.0)


@pytest.mark.parametrize("version", ["2", "3"])
def test_esp_position_step_stiffness_change_and_external_torque(version: str) -> None:
    tau_e = 2.0
    r = closed_loop("VsamcEsp", version, 2.2, step_then_soften,
                    tau_ext=lambda t: tau_e if t >= 1.4 else 0.0)
    healthy(r)
    assert np.max(r["q"][r["t"] < 1.4]) < Q_STEP * 1.005  # no overshoot (VSA-MC Fig. 15)
    d0 = gap_for(1000.0)
    check_regulated(at(r, 0.799), Q_STEP, d0, 1e-4)
    # stiffness change at constant q_d: q stays, the gap goes to Delta_d (Eqs. 9, 11, 28)
    assert np.max(np.abs(r["q"][(r["t"] > 0.8) & (r["t"] < 1.4)] - Q_STEP)) < 2e-3
    row = at(r, 1.399)
    d1 = gap_for(400.0)
    assert row["sigma"] == pytest.approx(d1 * RS, rel=1e-3)
    assert row["delta"] == pytest.approx(d1, rel=1e-3)
    assert S0(row["delta"]) == pytest.approx(400.0, rel=2e-3)
    assert row["tau_max"] == pytest.approx(tau_max(d1), rel=1e-3)
    assert abs(row["tau_sigma"]) < 1e-4                  # the PD is at rest
    check_regulated(row, Q_STEP, d1, 1e-4)
    # external torque at rest.  Link: K(phi1) = g - tau_e; the controller's model acceleration
    # (K(phi1) - g)/M = -tau_e/M; Eq. 14: K(phi2) = -tau_e; d eta = -D tau_e/(M psi2);
    # motor at rest tau_m = K(phi1) with Eqs. 17-20 gives ubar = -tau_e, so
    # K_p eta = tau_e (1 + K_D D / (M psi2)) and q - q_d = eta - phi2.
    S = S0(d1)
    K_D, D = 2 * math.sqrt(B * (LIB_DEFAULTS["K_p"] + S)), 2 * math.sqrt(M * S)   # Eqs. 26, 27
    phi2 = K_inv(-tau_e, d1)
    eta = tau_e * (1 + K_D * D / (M * psi(phi2, d1))) / LIB_DEFAULTS["K_p"]
    row = at(r, 2.199)
    assert row["q"] - Q_STEP == pytest.approx(eta - phi2, rel=2e-3)
    assert row["tau_m"] == pytest.approx(MGL * math.sin(row["q"]) - tau_e, rel=1e-2)


@pytest.mark.parametrize("version", ["2", "3"])
def test_impedance_position_step_stiffness_change_and_virtual_stiffness(version: str) -> None:
    tau_e = 2.0
    r = closed_loop("VsamcImpedance", version, 4.5, step_then_soften,
                    tau_ext=lambda t: tau_e if t >= 2.0 else 0.0)
    healthy(r)
    before = r["t"] < 2.0
    assert np.max(r["q"][before]) < Q_STEP * 1.005       # overdamped virtual dynamics
    d1 = gap_for(400.0)
    row = at(r, 1.999)
    assert row["sigma"] == pytest.approx(d1 * RS, rel=1e-3)
    check_regulated(row, Q_STEP, d1, 1e-3)
    # external torque at rest.  Link: K(phi1) = g - tau_e, model acceleration -tau_e/M; Eq. 38's
    # derivative d eta = K_D (-tau_e/M) / K_e; Eqs. 35/37 with tau_m = K(phi1) at rest:
    # K_P (q - q_d) = tau_e (1 + (D_eta K_D + B K_P) / (K_e M)), K_e = S0 at the gap (Eq. 34).
    KP, KD, Deta = LIB_DEFAULTS["K_P_imp"], LIB_DEFAULTS["K_D_imp"], LIB_DEFAULTS["D_eta"]
    Ke = S0(d1)
    row = at(r, 4.499)
    assert row["q"] - Q_STEP == pytest.approx(tau_e / KP * (1 + (Deta * KD + B * KP) / (Ke * M)),
                                              rel=2e-3)
    assert row["tau_m"] == pytest.approx(MGL * math.sin(row["q"]) - tau_e, rel=1e-2)


def test_esp_tracks_the_quintic_and_the_internal_trajectory_is_the_quintic() -> None:
    """Tracking form (Eqs. 21-25) with q_d, dq_d, ddq_d of the 5th-order polynomial fed as inputs
    (FMI 2.0), and the same task from the internal generator, traj_mode 1 (FMI 3.0)."""
    def refs(t: float) -> tuple[float, float, float, float]:
        return (*quintic(t), 700.0)

    r = closed_loop("VsamcEsp", "2", 1.3, refs)
    healthy(r)
    err = r["q"] - np.array([quintic(t)[0] for t in r["t"]])
    assert np.max(np.abs(err)) < 0.02 * Q_STEP
    assert abs(err[-1]) < 1e-4
    inner = closed_loop("VsamcEsp", "3", 1.3, lambda t: (0.0, 0.0, 0.0, 700.0), traj_mode=1)
    healthy(inner)
    np.testing.assert_allclose(inner["q_ref"], [quintic(t)[0] for t in inner["t"]], atol=2e-6)
    np.testing.assert_allclose(inner["q"], r["q"], atol=5e-5)


def test_air_gap_reference() -> None:
    """stiffness_ref 1: the gap set point itself (the paper's tests regulate the gap, Fig. 17);
    beyond the screw travel it is clamped and flagged (status 0x0010)."""
    for gap, expected, flag in ((2e-3, 2e-3, 0), (5e-3, DMAX, 0x10)):
        ctl, joint = slave("VsamcEsp", "3"), slave("MagneticVSAJoint", "3")
        try:
            ctl.initialize(stiffness_ref=1)
            joint.initialize()
            for k in range(600):
                meas = joint.reals(*MEAS)
                ctl.set_reals(MEAS + ["delta_d_in"], meas + [gap])
                ctl.step(k * TS, TS)
                joint.set_reals(["tau_m", "tau_sigma"], ctl.reals("tau_m", "tau_sigma"))
                joint.step(k * TS, TS)
            assert ctl.get("delta_d") == pytest.approx(expected, rel=1e-5)
            assert joint.get("delta") == pytest.approx(expected, rel=1e-3)
            assert ctl.get("S_0") == pytest.approx(S0(joint.get("delta")), rel=1e-3)
            assert int(ctl.get("status")) & 0x10 == flag
            assert ctl.get("faults") == 0 and abs(joint.get("q")) < 1e-4
        finally:
            ctl.close()
            joint.close()


# ---------------------------------------------------------------------------------------
# bad inputs, steps and parameters


@pytest.fixture(params=["2", "3"])
def esp(request: pytest.FixtureRequest) -> Iterator[Instance]:
    s = slave("VsamcEsp", request.param)
    yield s
    s.close()


def test_push_through_is_a_latched_fault(esp: Instance) -> None:
    """A deflection beyond 100 % (n phi/(2 pi) > 1, Eq. 8: the coupler slips) puts the outputs in
    the safe state and stays latched."""
    esp.initialize()
    esp.set(theta=0.05, q_d=0.05)
    esp.step(0.0, TS)
    assert esp.get("enable") == 1 and esp.get("faults") == 0
    esp.set(theta=1.05 * 2 * math.pi / NP)
    esp.step(TS, TS)
    assert int(esp.get("faults")) & 0x0200
    assert esp.get("enable") == 0 and esp.get("tau_m") == 0.0 and esp.get("tau_sigma") == 0.0
    assert esp.get("phi_equiv") == pytest.approx(1.05, rel=1e-5)
    esp.set(theta=0.0)
    esp.step(2 * TS, TS)
    assert esp.get("enable") == 0 and int(esp.get("faults")) & 0x0200


def test_rejects_nan_inputs_bad_steps_and_out_of_range(esp: Instance) -> None:
    with pytest.raises(FMICallException):
        esp.set(Ts=0.5)                  # above its maximum 0.1 s
    with pytest.raises(FMICallException):
        esp.set(traj_mode=2)             # no such trajectory mode
    with pytest.raises(FMICallException):
        esp.set(K_p=-1.0)
    esp.initialize(Ts=2e-3)
    for bad in (float("nan"), float("inf")):
        with pytest.raises(FMICallException):
            esp.set(q=bad)
        with pytest.raises(FMICallException):
            esp.set(S_d=bad)
    with pytest.raises(FMICallException):
        esp.step(0.0, 1e-3)   # Ts / 2
    esp.step(0.0, 6e-3)
    assert esp.get("time") == pytest.approx(6e-3)
    assert esp.get("enable") == 1 and esp.get("faults") == 0


@pytest.mark.parametrize(("params", "words"), [
    ({"M_link": 0.0}, "M > 0"),
    ({"B_motor": -0.3}, "B > 0"),
    ({"K_p": 0.0}, "K_p > 0"),
    ({"gamma_link": 0.0}, "gamma_link"),
    ({"T_sigma": 0.0}, "T_sigma > 0"),
    ({"mag_gap_A": 0.0}, "gap_A > 0"),
    ({"mag_c": 0.0}, "mag_c > 0"),
    ({"traj_T": 0.0}, "traj_T > 0"),
    ({"mag_n_poles": 35}, "even"),
])
@pytest.mark.parametrize("version", ["2", "3"])
def test_rejects_invalid_parameters(params: dict[str, float], words: str, version: str) -> None:
    s = slave("VsamcImpedance", version)
    try:
        s.set(**params)
        with pytest.raises(FMICallException):
            s.initialize()
        assert any(words in msg for msg in s.messages), s.messages
    finally:
        s.close()


# ---------------------------------------------------------------------------------------
# a second tool


def test_closed_loop_in_libcosim() -> None:
    """VsamcEsp and MagneticVSAJoint (FMI 2.0) connected in libcosim, 1 ms fixed step: the step
    settles (q_d constant pi/18 from t = 0) with the stiffness set; and the controller alone gives
    in libcosim what it gives in FMPy, the value of Eqs. 17-20 at rest."""
    libcosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    ex = libcosim.CosimExecution.from_step_size(step_size=int(TS * 1e9))
    ci = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu_file("VsamcEsp", "2"),
                                            instance_name="ctl"))
    ji = ex.add_local_slave(CosimLocalSlave(fmu_path=fmu_file("MagneticVSAJoint", "2"),
                                            instance_name="joint"))
    cvr = {v.name: v.valueReference
           for v in read_model_description(fmu_file("VsamcEsp", "2")).modelVariables}
    jvr = {v.name: v.valueReference
           for v in read_model_description(fmu_file("MagneticVSAJoint", "2")).modelVariables}
    for n in MEAS:
        assert ex.connect_real_variables(ji, jvr[n], ci, cvr[n]) == 0     # 0: success
    for n in ("tau_m", "tau_sigma"):
        assert ex.connect_real_variables(ci, cvr[n], ji, jvr[n]) == 0
    ex.real_initial_value(ci, cvr["q_d"], Q_STEP)
    ex.real_initial_value(ci, cvr["S_d"], 500.0)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    rows = []
    for _ in range(1000):
        assert ex.step(1)
        rows.append(obs.last_real_values(ji, [jvr["q"], jvr["sigma"]])
                    + obs.last_integer_values(ci, [cvr["faults"]])
                    + obs.last_integer_values(ji, [jvr["slip_count"]]))
    a = np.array(rows)
    assert np.all(a[:, 2] == 0) and np.all(a[:, 3] == 0)
    assert abs(a[-1, 0] - Q_STEP) < 1e-3
    assert a[-1, 1] == pytest.approx(gap_for(500.0) * RS, rel=1e-2)
    assert np.max(a[:, 0]) < Q_STEP * 1.005
    # FMPy runs the controller alone on a fixed input: the same as libcosim's controller
    res = simulate_fmu(fmu_file("VsamcEsp", "2"), fmi_type="CoSimulation", stop_time=0.01,
                       step_size=TS, output_interval=TS,
                       start_values={"q_d": Q_STEP, "S_d": 500.0})
    ex2 = libcosim.CosimExecution.from_step_size(step_size=int(TS * 1e9))
    c2 = ex2.add_local_slave(CosimLocalSlave(fmu_path=fmu_file("VsamcEsp", "2"),
                                             instance_name="c"))
    ex2.real_initial_value(c2, cvr["q_d"], Q_STEP)
    ex2.real_initial_value(c2, cvr["S_d"], 500.0)
    obs2 = CosimObserver.create_last_value()
    ex2.add_observer(obs2)
    for k in range(10):
        assert ex2.step(1)
        tau_m, sigma_d = obs2.last_real_values(c2, [cvr["tau_m"], cvr["sigma_d"]])
        assert tau_m == pytest.approx(float(res["tau_m"][k + 1]), rel=1e-12, abs=1e-12)
        assert sigma_d == pytest.approx(float(res["sigma_d"][k + 1]), rel=1e-12)
    # at rest at q = theta = 0: phi2 = 0 (Eq. 14), eta = -q_d, psi2/psi1 = 1, g(0) = 0, so
    # Eqs. 17-20 give tau_m = K_p q_d; sigma_d = Delta_d r_sigma (Eq. 28)
    assert tau_m == pytest.approx(LIB_DEFAULTS["K_p"] * Q_STEP, rel=1e-5)
    assert sigma_d == pytest.approx(gap_for(500.0) * RS, rel=1e-4)


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_model_follows_the_full_pitch_convention(name: str) -> None:
    """The controller's coupler model uses the joint's 100 % convention (mag_full_pitch):
    Eq. 8's x = n phi / (2 pi f) and Eq. 11's S_0 = tau_max c n / (2 pi f), re-derived for
    f = 1 (as printed) and f = 0.5 (half a pitch) at a motor-side deflection of 0.05 rad."""
    for f in (1.0, 0.5):
        ctl = slave(name, "3")
        try:
            ctl.initialize(mag_full_pitch=f)
            ctl.set_reals(MEAS, [0.0, 0.0, 0.05, 0.0, 0.0, 0.0])
            ctl.step(0.0, TS)
            assert ctl.get("phi_equiv") == pytest.approx(NP * 0.05 / (2 * math.pi * f), rel=1e-5)
            assert ctl.get("S_0") == pytest.approx(TMAX_A * 1.5 * NP / (2 * math.pi * f), rel=1e-5)
        finally:
            ctl.close()
