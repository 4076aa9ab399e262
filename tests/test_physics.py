"""Physics of the model FMUs against independent references re-derived in the tests
(tests/reference.py): the thesis' VSM polynomials and geometric model, energy balance,
linearisation, the arm's mass matrix and gravity, the driver and sensor equations, and the
magnetic coupler of the VSA-MC paper."""

from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException

from orchestrator.common.paths import fmu_path
from tests import reference as ref
from tests.fmi_helpers import evaluate, instance

THETAS = np.linspace(-0.6, 0.6, 13)


# ---- VSM ----------------------------------------------------------------------------------


@pytest.mark.parametrize("version", ["2", "3"])
def test_vsm_polynomial_matches_eqs_3_10_3_11(version: str) -> None:
    for th in THETAS:
        out = evaluate("VSM", {"vsm_type": 1, "theta_in": float(th), "theta_out": 0.0},
                       ["tau_vsm", "k_vsm", "theta_d"], version)
        assert out["theta_d"] == pytest.approx(th, abs=1e-15)
        assert out["tau_vsm"] == pytest.approx(float(ref.vsm_poly_torque(th)), rel=1e-12,
                                               abs=1e-15)
        assert out["k_vsm"] == pytest.approx(float(ref.vsm_poly_stiffness(th)), rel=1e-12)


def test_vsm_deflection_convention_eq_4_15() -> None:
    """theta_d = theta_m / n - theta_p; positive deflection drives the link positive."""
    out = evaluate("VSM", {"theta_in": 0.3, "theta_out": 0.5}, ["theta_d", "tau_vsm"])
    assert out["theta_d"] == pytest.approx(-0.2)
    assert out["tau_vsm"] < 0.0


def test_vsm_geometric_matches_eqs_3_1_3_9() -> None:
    for th in THETAS:
        out = evaluate("VSM", {"vsm_type": 2, "theta_in": float(th)}, ["tau_vsm", "k_vsm"])
        assert out["tau_vsm"] == pytest.approx(ref.vsm_geometric_torque(float(th)), rel=1e-9,
                                               abs=1e-12)
        assert out["k_vsm"] == pytest.approx(ref.vsm_geometric_stiffness(float(th)), rel=1e-6)


def test_vsm_geometric_zero_deflection_stiffness_is_N_F0_dJ() -> None:
    k0 = evaluate("VSM", {"vsm_type": 2, "theta_in": 0.0}, ["k_vsm"])["k_vsm"]
    assert k0 == pytest.approx(ref.vsm_geometric_stiffness_zero(), rel=1e-6)
    # docs/architecture.md (reading the seeds): the geometric model is slightly stiffer than
    # the fit near zero deflection
    assert 1.0 < k0 / 1.596 < 1.3


def test_vsm_geometric_sections_scale_linearly() -> None:
    base = evaluate("VSM", {"vsm_type": 2, "theta_in": 0.3}, ["tau_vsm"])["tau_vsm"]
    for n in (1, 3, 8):
        tau = evaluate("VSM", {"vsm_type": 2, "N_sections": n, "theta_in": 0.3},
                       ["tau_vsm"])["tau_vsm"]
        assert tau == pytest.approx(base * n / 6, rel=1e-12)   # Eq. 3.1


# ---- magnetic coupler (VSA-MC Eqs. 6-11) ----------------------------------------------------

MAG = {"vsm_type": 3, "mag_n_poles": 4, "mag_tau_max_a": 4.0, "mag_gap_A": 3e-3,
       "mag_gap_delta": 7.8e-4}


def coupler_reference(phi: float, n: int, tau_max_a: float, A: float, delta: float,
                      k: int) -> tuple[float, float]:
    """Eqs. 6-11 with the cubic tau_bar = 1.5 x - 0.5 x^3 (documented assumption: odd,
    tau_bar(1) = 1, zero slope at 100 %), x the equivalent deflection of Eq. 8 measured from
    pole pair k (period 2 in x)."""
    K = tau_max_a * A**3                      # Eq. 9's coefficient
    tau_max = K / (A + delta) ** 3            # Eq. 9
    x = n / (2 * math.pi) * phi - 2 * k       # Eq. 8
    tau = (1.5 * x - 0.5 * x**3) * tau_max    # Eqs. 6, 7
    S = tau_max * (3 * -0.5 * x**2 + 1.5) * n / (2 * math.pi)   # Eq. 11
    return tau, S


def test_coupler_torque_and_stiffness_match_eqs_6_11() -> None:
    n = 4
    for phi in np.linspace(-0.95, 0.95, 9) * 2 * math.pi / n:
        for delta in (0.0, 7.8e-4, 2e-3):
            out = evaluate("VSM", {**MAG, "mag_gap_delta": delta, "theta_in": float(phi)},
                           ["tau_vsm", "k_vsm"])
            tau, S = coupler_reference(float(phi), n, 4.0, 3e-3, delta, 0)
            assert out["tau_vsm"] == pytest.approx(tau, rel=1e-12, abs=1e-14)
            assert out["k_vsm"] == pytest.approx(S, rel=1e-12)


def test_coupler_peak_at_100_percent_and_air_gap_scaling() -> None:
    n = 4
    phi100 = 2 * math.pi / n
    t0 = evaluate("VSM", {**MAG, "mag_gap_delta": 0.0, "theta_in": 0.999999 * phi100},
                  ["tau_vsm"])["tau_vsm"]
    assert t0 == pytest.approx(4.0, rel=1e-6)           # tau_max at Delta = 0
    t1 = evaluate("VSM", {**MAG, "mag_gap_delta": 3e-3, "theta_in": 0.999999 * phi100},
                  ["tau_vsm"])["tau_vsm"]
    assert t1 == pytest.approx(4.0 / 8.0, rel=1e-6)     # (A / (A + A))^3 = 1/8


@pytest.mark.parametrize("fmi_type", ["ModelExchange", "CoSimulation"])
def test_coupler_slips_to_next_pole_pair(fmi_type: str) -> None:
    """Drive the input flange through 3.25 pole pairs: the coupler pushes through past
    100 % each time (counted), and the torque is that of the pole pair it sits in."""
    n = 4
    period = 4 * math.pi / n          # two equivalent-deflection units per pole pair
    t_end = 1.0
    phi_end = 3.25 * period
    sig = np.array([(0.0, 0.0), (t_end, phi_end)], dtype=[("time", float), ("theta_in", float)])
    res = simulate_fmu(str(fmu_path("VSM", "2")), fmi_type=fmi_type, stop_time=t_end,
                       start_values=MAG, input=sig, output_interval=1e-3, step_size=1e-3,
                       output=["theta_d", "tau_vsm", "slip_count", "pole_index"])
    # slips happen at x = 1, 3, 5, ... i.e. phi = (2j + 1) * period / 2
    expected_slips = math.floor((phi_end / (period / 2) + 1) / 2)
    assert res["slip_count"][-1] == expected_slips
    for row in res[5::50]:
        k = math.floor(0.5 * (n / (2 * math.pi) * row["theta_d"] + 1.0))
        if abs(n / (2 * math.pi) * row["theta_d"] - 2 * k) > 0.99:
            continue  # too close to a push-through to compare sample timing
        assert row["pole_index"] == k
        tau, _ = coupler_reference(float(row["theta_d"]), n, 4.0, 3e-3, 7.8e-4, k)
        assert row["tau_vsm"] == pytest.approx(tau, rel=1e-9, abs=1e-9)


# ---- exoskeleton plant ------------------------------------------------------------------------

LOSSLESS = {"T_cg": 0.0, "T_cp": 0.0, "B_m": 0.0, "B_vsm": 0.0, "B_p": 0.0, "eta_wg": 1.0,
            "eta_back": 1.0, "init_mode": 0}


def plant_energy(res: np.ndarray, p: dict) -> np.ndarray:
    """Kinetic + VSM (integral of Eq. 3.10) + gravity energy, with eta_wg = 1 so that the
    motor sees tau_vsm / n (Eq. 3.12 with beta = 1/(eta n^2) = 1/n^2)."""
    J_link = p["J_p"] + p["M_payload"] * p["l_M"] ** 2
    th = res["theta_m"] / p["n_gear"] - res["theta_p"]
    V_vsm = 15.13 / 4 * th**4 + 2.319e-16 / 3 * th**3 + 1.596 / 2 * th**2 - 5.151e-17 * th
    G = (p["M_payload"] * p["l_M"] + p["m_p"] * p["l_p"]) * p["g"]
    return (0.5 * p["J_tot"] * res["omega_m"] ** 2 + 0.5 * J_link * res["omega_p"] ** 2
            + V_vsm + G * (1 - np.cos(res["theta_p"])))


TABLE_3_4 = {"J_tot": 1.5702e-6, "J_p": 0.0013, "n_gear": 270.0, "m_p": 0.07493, "l_p": 0.2,
             "l_M": 0.185, "g": 9.82}


@pytest.mark.parametrize("payload", [0.0, 1.1])
def test_plant_conserves_energy_without_friction_and_damping(payload: float) -> None:
    p = {**TABLE_3_4, "M_payload": payload}
    start = {**LOSSLESS, "M_payload": payload, "theta_p": 0.5, "theta_m": 270 * 0.2,
             "cs_rtol": 1e-10, "cs_atol": 1e-12}
    res = simulate_fmu(str(fmu_path("ExoskeletonPlant", "2")), fmi_type="CoSimulation",
                       stop_time=2.0, start_values=start, output_interval=1e-3, step_size=1e-3,
                       output=["theta_m", "omega_m", "theta_p", "omega_p"])
    E = plant_energy(res, p)
    assert E[0] > 0.1
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-6
    assert np.ptp(res["theta_p"]) > 0.3   # it really moved


def test_plant_loses_energy_with_friction() -> None:
    p = {**TABLE_3_4, "M_payload": 0.0}
    start = {"init_mode": 0, "eta_wg": 1.0, "eta_back": 1.0, "theta_p": 0.5, "theta_m": 54.0}
    res = simulate_fmu(str(fmu_path("ExoskeletonPlant", "2")), fmi_type="CoSimulation",
                       stop_time=2.0, start_values=start, output_interval=1e-3, step_size=1e-3,
                       output=["theta_m", "omega_m", "theta_p", "omega_p"])
    E = plant_energy(res, p)
    assert np.all(np.diff(E) < 1e-9)   # dissipation only
    assert E[-1] < 0.5 * E[0]


@pytest.mark.parametrize("payload", [0.0, 1.1])
def test_free_vibration_frequency_matches_linearisation(payload: float) -> None:
    """Motor side held (a very large J_tot stands in for the locked worm gear), link
    released from a small angle: the link oscillates at
    omega^2 = (k_vsm(0) + (m_p l_p + M l_M) g) / (J_p + M l_M^2)  (Eq. 3.14 about 0)."""
    start = {**LOSSLESS, "J_tot": 1e3, "M_payload": payload, "theta_p": 0.01,
             "cs_rtol": 1e-10}
    res = simulate_fmu(str(fmu_path("ExoskeletonPlant", "2")), fmi_type="CoSimulation",
                       stop_time=3.0, start_values=start, output_interval=5e-4,
                       step_size=5e-4, output=["theta_p"])
    t, y = res["time"], res["theta_p"]
    up = np.nonzero((y[:-1] < 0) & (y[1:] >= 0))[0]
    tc = t[up] - y[up] * (t[up + 1] - t[up]) / (y[up + 1] - y[up])
    f_sim = (len(tc) - 1) / (tc[-1] - tc[0])
    k = 1.596 + (TABLE_3_4["m_p"] * TABLE_3_4["l_p"] + payload * TABLE_3_4["l_M"]) * 9.82
    J = TABLE_3_4["J_p"] + payload * TABLE_3_4["l_M"] ** 2
    assert f_sim == pytest.approx(math.sqrt(k / J) / (2 * math.pi), rel=2e-3)


def test_plant_jacobian_matches_linear_model_eq_4_3() -> None:
    """The FMU's directional derivatives about rest equal the state matrix of Eq. 4.3
    (k_L = 1.596, friction off, tau_pay linearised as (m_p l_p + M l_M) g theta_p)."""
    import ctypes

    M = 0.5
    with instance("ExoskeletonPlant", "2", "ME",
                  params={**LOSSLESS, "eta_wg": 0.19, "M_payload": M}) as inst:
        md = inst.md
        ders = [d.variable for d in md.derivatives]
        states = [d.variable.derivative for d in md.derivatives]
        names = [s.name for s in states]
        jac = np.column_stack([
            inst.fmu.getDirectionalDerivative([d.valueReference for d in ders],
                                              [s.valueReference], [1.0]) for s in states])
        nx = len(states)
        dx = (ctypes.c_double * nx)()
        inst.fmu.getDerivatives(dx, nx)
    n, kL, beta = 270.0, 1.596, 1.0 / (0.19 * 270.0**2)   # default: beta = 1/(eta_wg n^2)
    J_link = 0.0013 + M * 0.185**2
    G = (0.07493 * 0.2 + M * 0.185) * 9.82
    J_tot = 1.5702e-6
    # order in Eq. 4.3: [omega_p, theta_p, omega_m, theta_m]; map to the FMU's order
    A = {("omega_p", "theta_p"): -(G + kL) / J_link, ("omega_p", "theta_m"): kL / (J_link * n),
         ("theta_p", "omega_p"): 1.0, ("omega_m", "theta_p"): n * beta * kL / J_tot,
         ("omega_m", "theta_m"): -beta * kL / J_tot, ("theta_m", "omega_m"): 1.0}
    expected = np.array([[A.get((r, c), 0.0) for c in names] for r in names])
    scale = np.maximum(1.0, np.abs(expected))
    # eta_back = 1: no self-locking blend, so Eq. 4.3 holds exactly
    np.testing.assert_allclose(jac / scale, expected / scale, atol=1e-5)


# Table 3.4's motor-side components (kg m^2), gear ratios and efficiencies
J_M, J_VSM, J_MG, J_WG, J_WW = 1.108e-6, 2.7e-5, 4.8e-6, 4.56e-6, 2.4e-5
N1, N_TOT, ETA_WG, ETA_MG = 5.4, 270.0, 0.19, 0.7


def test_table_3_4_j_tot_follows_from_eq_3_13_only_with_the_dividing_convention() -> None:
    """Eq. 3.13 with every reflected inertia divided by its stage's efficiency gives Table
    3.4's J_tot = 1.5702e-6 (to its 5 printed digits); multiplying (beta = eta/n^2) does not.
    This is what decides the plant's default efficiency convention."""
    divide = J_M + (J_MG + J_WG) / (ETA_MG * N1**2) + (J_VSM + J_WW) / (ETA_WG * N_TOT**2)
    multiply = J_M + (J_MG + J_WG) * ETA_MG / N1**2 + (J_VSM + J_WW) * ETA_WG / N_TOT**2
    starts = {v.name: v.start for v in read_model_description(
        str(fmu_path("ExoskeletonPlant", "2"))).modelVariables}
    j_tot = float(starts["J_tot"])
    assert abs(divide - j_tot) < 0.5e-10          # half a unit of the last printed digit
    assert abs(multiply - j_tot) > 100 * 0.5e-10  # 15 % off
    assert (int(starts["efficiency_convention"]), int(starts["efficiency_source"])) == (1, 1)


@pytest.mark.parametrize("convention, source, expected", [
    (1, 1, 1.0 / (ETA_WG * N_TOT**2)),            # default: Table 3.4 eta_wg, dividing
    (1, 2, 1.0 / (ETA_WG * ETA_MG * N_TOT**2)),
    (2, 3, 0.65 / N_TOT**2),                      # the plant before issue 12 (Appendix C)
    (2, 2, ETA_WG * ETA_MG / N_TOT**2)])
def test_beta_follows_the_selected_convention(convention: int, source: int,
                                              expected: float) -> None:
    beta = evaluate("ExoskeletonPlant", {"efficiency_convention": convention,
                                          "efficiency_source": source}, ["beta"])["beta"]
    assert beta == pytest.approx(expected, rel=1e-12)


def test_dividing_convention_refuses_zero_efficiency() -> None:
    with pytest.raises(FMICallException):
        evaluate("ExoskeletonPlant", {"eta_wg": 0.0}, ["beta"])
    # the multiplying convention accepts it (a gear that passes nothing)
    assert evaluate("ExoskeletonPlant", {"eta_wg": 0.0, "efficiency_convention": 2},
                    ["beta"])["beta"] == 0.0


@pytest.mark.parametrize("convention, source, settles", [(1, 1, True), (2, 3, False)])
def test_motor_input_1A_settles(convention: int, source: int, settles: bool) -> None:
    """Section 3.2.3's motor-input test (1 A, M = 1.1 kg, from rest): with beta = 1/(eta n^2)
    the arm rises and settles below the horizontal, where the motor torque through the gear
    balances the payload (k_t i eta_wg n = 1.44 N m against a 2.15 N m gravity amplitude:
    sin(theta_p) ~ 0.6-0.7); with the old beta = eta_g/n^2 it swings over the top."""
    res = simulate_fmu(str(fmu_path("ExoskeletonPlant", "2")), stop_time=3.0,
                       output_interval=5e-3,
                       start_values={"M_payload": 1.1, "input_mode": 1, "init_mode": 1,
                                     "i_cmd": 1.0, "efficiency_convention": convention,
                                     "efficiency_source": source}, output=["theta_p"])
    th = res["theta_p"]
    if settles:
        assert 0.5 < th[-1] < math.pi / 2 and np.max(th) < 1.0
        assert np.ptp(th[res["time"] > 2.0]) < 0.02
    else:
        assert np.max(th) > math.pi


def test_worm_gear_self_locks() -> None:
    """With eta_back = 0 the loaded link does not back-drive the motor (sections 3.2.3,
    6.1); with eta_back = 1 it does."""
    common = {"M_payload": 1.1, "theta_p": 1.0, "init_mode": 2}
    out = {}
    for eta_back in (0.0, 1.0):
        res = simulate_fmu(str(fmu_path("ExoskeletonPlant", "2")), fmi_type="CoSimulation",
                           stop_time=2.0, start_values={**common, "eta_back": eta_back},
                           output_interval=1e-2, step_size=1e-2, output=["theta_p"])
        out[eta_back] = res["theta_p"][-1]
    assert abs(out[0.0] - 1.0) < 5e-3
    assert out[1.0] < 0.8   # back-driven: the link sinks under the payload


def test_payload_torque_and_gravity() -> None:
    for th in (-1.0, 0.3, 1.2):
        for M in (0.0, 1.1, 4.0):
            got = evaluate("ExoskeletonPlant", {"M_payload": M, "theta_p": th},
                           ["tau_pay"])["tau_pay"]
            assert got == pytest.approx((M * 0.185 + 0.07493 * 0.2) * 9.82 * math.sin(th),
                                        rel=1e-12)


def test_current_mode_torque_and_saturation() -> None:
    for i_cmd in (-7.0, -1.0, 0.25, 1.0, 9.0):
        out = evaluate("ExoskeletonPlant", {"input_mode": 1, "i_cmd": i_cmd},
                       ["i_motor", "tau_m"])
        i = max(-5.0, min(5.0, i_cmd))                           # I_max = 5 A
        assert out["i_motor"] == pytest.approx(i)
        assert out["tau_m"] == pytest.approx(0.0281 * i)          # Eq. 6.1


def test_pwm_driver_eq_6_2() -> None:
    """duty = (u / u_max + 10 %) on 12 bits; below 1.59 % the ESCON registers nothing."""
    for duty, direction in ((0.1, True), (0.3, True), (0.3, False), (0.55, True),
                            (0.012, True), (1.0, True)):
        out = evaluate("ExoskeletonPlant", {"input_mode": 2, "duty": duty, "dir": direction},
                       ["i_motor"])
        lsb = 5.0 / 4095
        if duty < 0.0159:
            expected = 0.0
        else:
            expected = min(5.0, max(0.0, (duty - 0.1) * 5.0)) * (1 if direction else -1)
        assert out["i_motor"] == pytest.approx(expected, abs=lsb)
    off = evaluate("ExoskeletonPlant", {"input_mode": 2, "duty": 0.6, "enable": False},
                   ["i_motor"])
    assert off["i_motor"] == 0.0


def test_raw_sensor_readings_section_6_3() -> None:
    """Counts are the calibrations inverted (Appendix C arm encoder 1.5201e-3 raw - 3.0754,
    motor encoder -1.8021e-3 raw + 2.1791, load cell Eq. 6.6), quantised to integers."""
    for th, tau in ((0.0, 0.0), (0.7, 1.5), (-0.4, -2.0)):
        out = evaluate("ExoskeletonPlant", {"theta_p": th, "tau_act": tau, "init_mode": 1},
                       ["arm_encoder_raw", "motor_encoder_raw", "loadcell_raw", "theta_m"])
        assert out["arm_encoder_raw"] == pytest.approx((th + 3.0754) / 1.5201e-3, abs=0.5)
        assert out["arm_encoder_raw"] == round(out["arm_encoder_raw"])
        assert out["loadcell_raw"] == pytest.approx((tau - 0.2458) / 4.626e-5, abs=0.5)
        assert out["motor_encoder_raw"] == pytest.approx(
            (out["theta_m"] - 2.1791) / -1.8021e-3, abs=1.0)


@pytest.mark.parametrize("version", ["2", "3"])
def test_physically_invalid_parameters_rejected_with_the_variable_named(version: str) -> None:
    for bad in ({"J_tot": 0.0}, {"J_p": -1e-3}, {"n_gear": 0.0}, {"k_t": 0.0}):
        (name,) = bad
        with instance("ExoskeletonPlant", version, "ME", params=bad, initialize=False) as inst:
            with pytest.raises(FMICallException):
                inst.initialize()
            assert any(name in m for m in inst.messages), inst.messages


# ---- human arm --------------------------------------------------------------------------------


@pytest.mark.parametrize("mass,height", [(75.0, 1.75), (50.0, 1.55), (110.0, 1.95)])
def test_arm_mass_matrix_and_gravity_eqs_3_29_3_33(mass: float, height: float) -> None:
    a = ref.arm_parameters(mass, height)
    for th1, th2 in ((0.0, 0.0), (0.4, 1.0), (-0.3, 2.0)):
        out = evaluate("HumanArm", {"body_mass": mass, "body_height": height, "theta_1": th1,
                                    "theta_2": th2},
                       ["X11", "X12", "X22", "G1", "G2"])
        X11, X12, X22 = ref.arm_mass_matrix(th2, a)
        G1, G2 = ref.arm_gravity(th1, th2, a)
        assert out["X11"] == pytest.approx(X11, rel=1e-12)
        assert out["X12"] == pytest.approx(X12, rel=1e-12)
        assert out["X22"] == pytest.approx(X22, rel=1e-12)
        assert out["G1"] == pytest.approx(G1, rel=1e-12, abs=1e-12)
        assert out["G2"] == pytest.approx(G2, rel=1e-12, abs=1e-12)


def test_arm_impedance_variant_eq_3_34_ranges() -> None:
    with instance("HumanArm", "2", "CS", initialize=False) as inst:
        for name, lo, hi in (("m_h", 0.001, 0.1), ("b_h", 0.1, 7.5), ("k_h", 0.1, 75.0)):
            v = inst.vars[name]
            assert float(v.min) == pytest.approx(lo) and float(v.max) == pytest.approx(hi)
            with pytest.raises(FMICallException):
                inst.set({name: hi * 1.5})


def test_arm_impedance_free_response_is_the_damped_oscillator() -> None:
    """Eq. 3.34 alone (cuff and hand load off): m_h th'' + b_h th' + k_h th = 0 from th0."""
    m_h, b_h, k_h, th0 = 0.05, 0.1, 5.0, 0.3
    res = simulate_fmu(str(fmu_path("HumanArm", "2")), fmi_type="CoSimulation", stop_time=2.0,
                       start_values={"arm_model": 2, "m_h": m_h, "b_h": b_h, "k_h": k_h,
                                     "k_cuff": 0.0, "b_cuff": 0.0, "theta_2": th0,
                                     "cs_rtol": 1e-10, "cs_atol": 1e-12},
                       output_interval=1e-3, step_size=1e-3, output=["theta_2"])
    wn = math.sqrt(k_h / m_h)
    zeta = b_h / (2 * math.sqrt(k_h * m_h))
    wd = wn * math.sqrt(1 - zeta**2)
    t = res["time"]
    exact = th0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    np.testing.assert_allclose(res["theta_2"], exact, atol=1e-7)


def test_arm_2dof_elbow_conserves_energy_with_shoulder_fixed() -> None:
    """Second row of Eq. 3.27 with theta_1 fixed, no muscle, no cuff: the elbow is a rigid
    pendulum, 1/2 X22 w^2 - FA_m g dFA cos(theta_1 + theta_2) is constant."""
    th1 = 0.3
    res = simulate_fmu(str(fmu_path("HumanArm", "2")), fmi_type="CoSimulation", stop_time=2.0,
                       start_values={"arm_model": 1, "k_muscle": 0.0, "b_muscle": 0.0,
                                     "k_cuff": 0.0, "b_cuff": 0.0, "theta_1": th1,
                                     "theta_2": 1.2, "cs_rtol": 1e-10, "cs_atol": 1e-12},
                       output_interval=1e-3, step_size=1e-3, output=["theta_2", "omega_2"])
    a = ref.arm_parameters(75.0, 1.75)
    X22 = ref.arm_mass_matrix(0.0, a)[2]
    E = 0.5 * X22 * res["omega_2"] ** 2 - a["FA_m"] * 9.81 * a["dFA"] * np.cos(
        th1 + res["theta_2"])
    assert np.ptp(res["theta_2"]) > 1.0
    assert np.max(np.abs(E - E[0])) < 1e-8 * max(1.0, abs(E[0]))


# ---- magnetic VSA joint ------------------------------------------------------------------------


def test_joint_stiffness_range_table_1() -> None:
    """Table 1: stiffness 100 : 1000 N m/rad over the air-gap travel (Eq. 11 at x = 0)."""
    lo = evaluate("MagneticVSAJoint", {"sigma": 0.0}, ["stiffness", "delta"])
    hi = evaluate("MagneticVSAJoint", {"sigma": 1e3}, ["stiffness", "delta"])   # past travel
    assert lo["delta"] == 0.0
    assert lo["stiffness"] == pytest.approx(1000.0, rel=0.01)
    assert hi["stiffness"] == pytest.approx(100.0, rel=0.01)


def test_joint_conserves_energy() -> None:
    """Eq. 12 without damping, torques or gravity (g = 0): kinetic + coupler energy
    (integral of Eqs. 6-7) is constant while the coupler oscillates inside one pole pair."""
    n, tau_max_a = 36, 116.4
    start = {"g": 0.0, "D_link": 0.0, "D_motor": 0.0, "theta": 0.05, "cs_rtol": 1e-10,
             "cs_atol": 1e-12}
    res = simulate_fmu(str(fmu_path("MagneticVSAJoint", "2")), fmi_type="CoSimulation",
                       stop_time=0.5, start_values=start, output_interval=1e-4, step_size=1e-4,
                       output=["q", "dq", "theta", "dtheta", "slip_count"])
    assert res["slip_count"][-1] == 0
    with instance("MagneticVSAJoint", "2", "CS", initialize=False) as inst:
        M, B = inst.get("M_link"), inst.get("B_motor")
    x = n / (2 * math.pi) * (res["theta"] - res["q"])
    V = tau_max_a * (2 * math.pi / n) * (0.75 * x**2 - 0.125 * x**4)
    E = 0.5 * M * res["dq"] ** 2 + 0.5 * B * res["dtheta"] ** 2 + V
    assert np.max(np.abs(E - E[0])) / E[0] < 1e-6


def test_joint_coupler_slips_under_overload() -> None:
    """An external torque beyond the push-through torque makes the coupler slip (safety
    coupling of the VSA-MC), counted by the event mechanism, in ME and CS alike."""
    start = {"tau_ext": 150.0, "g": 0.0}
    counts = []
    for fmi_type in ("ModelExchange", "CoSimulation"):
        res = simulate_fmu(str(fmu_path("MagneticVSAJoint", "2")), fmi_type=fmi_type,
                           stop_time=0.1, start_values=start, output_interval=1e-4,
                           step_size=1e-4, output=["slip_count", "tau_elastic"])
        counts.append(int(res["slip_count"][-1]))
        assert np.max(np.abs(res["tau_elastic"])) <= 116.4 * (1 + 1e-9)
    assert counts[0] == counts[1] and counts[0] >= 2


# ---- magnetic coupler: what 100 % deflection is (mag_full_pitch) -------------------------------


def _half_pitch_reference(phi: float, n: int, tau_max: float, k: int) -> tuple[float, float]:
    """Eqs. 6, 7, 11 with 100 % at half a pole pitch, pi/n ("the rotor pole exactly between
    the stator magnets"): x = n phi/pi - 2k, period 2 pi/n in phi; tau_bar = 1.5 x - 0.5 x^3."""
    x = n * phi / math.pi - 2 * k
    return (1.5 * x - 0.5 * x**3) * tau_max, tau_max * (1.5 - 1.5 * x**2) * n / math.pi


def test_coupler_full_pitch_default_is_eq_8_as_printed_half_pitch_selectable() -> None:
    n, tau_max = 4, 4.0                 # MAG at Delta = 0: tau_max = mag_tau_max_a
    base = {**MAG, "mag_gap_delta": 0.0}
    # default (1): the peak (100 %) one pitch 2 pi/n away, as Eq. 8 is printed
    with instance("VSM", "2", "ME", initialize=False) as inst:
        assert inst.get("mag_full_pitch") == 1.0
    peak = evaluate("VSM", {**base, "theta_in": 0.999999 * 2 * math.pi / n}, ["tau_vsm"])
    assert peak["tau_vsm"] == pytest.approx(tau_max, rel=1e-6)
    # 0.5: the peak at pi/n, twice the stiffness, the next stable position one pitch away
    half = {**base, "mag_full_pitch": 0.5}
    for frac, k in ((0.0, 0), (0.3, 0), (0.5, 0), (0.999999, 0), (-0.7, 0), (1.2, 1), (1.9, 1)):
        phi = frac * math.pi / n
        out = evaluate("VSM", {**half, "theta_in": phi}, ["tau_vsm", "k_vsm", "pole_index"])
        tau, S = _half_pitch_reference(phi, n, tau_max, k)
        assert out["pole_index"] == k, frac
        assert out["tau_vsm"] == pytest.approx(tau, rel=1e-12, abs=1e-12), frac
        assert out["k_vsm"] == pytest.approx(S, rel=1e-12, abs=1e-12), frac
    k0 = evaluate("VSM", {**half, "theta_in": 0.0}, ["k_vsm"])["k_vsm"]
    k1 = evaluate("VSM", {**base, "theta_in": 0.0}, ["k_vsm"])["k_vsm"]
    assert k0 == pytest.approx(2.0 * k1, rel=1e-12)


@pytest.mark.parametrize("model", ["VSM", "MagneticVSAJoint"])
def test_coupler_full_pitch_outside_0_1_rejected(model: str) -> None:
    """0 passes the manifest's [0, 1] range and is refused by the model's validation, named;
    beyond the range the setter already refuses (FMI error status)."""
    extra = {"vsm_type": 3} if model == "VSM" else {}
    with instance(model, "2", "ME", params={"mag_full_pitch": 0.0, **extra},
                  initialize=False) as inst:
        with pytest.raises(FMICallException):
            inst.initialize()
        assert any("mag_full_pitch" in m for m in inst.messages), inst.messages
    for value in (-0.5, 1.5):
        with pytest.raises(FMICallException), instance(
                model, "2", "ME", params={"mag_full_pitch": value, **extra}, initialize=False):
            pass


def test_joint_half_pitch_reading_needs_half_the_poles_for_table_1() -> None:
    """Table 1 fixes the 100 % angle, not n: S(0) = tau_max c / phi_100 (Eq. 11 at x = 0).
    With the joint's 36 poles and 116.4 N m, one pitch (10 deg) gives Table 1's 1000 N m/rad;
    the half-pitch reading doubles it (2000, outside 100 : 1000), and 18 poles at half a pitch
    give the same 10 deg and 1000 N m/rad again."""
    one = evaluate("MagneticVSAJoint", {"sigma": 0.0}, ["stiffness"])["stiffness"]
    half = evaluate("MagneticVSAJoint", {"sigma": 0.0, "mag_full_pitch": 0.5},
                    ["stiffness"])["stiffness"]
    half18 = evaluate("MagneticVSAJoint", {"sigma": 0.0, "mag_full_pitch": 0.5, "mag_n_poles": 18},
                      ["stiffness"])["stiffness"]
    phi100 = 2 * math.pi / 36
    assert one == pytest.approx(116.4 * 1.5 / phi100, rel=1e-9)
    assert half == pytest.approx(2.0 * one, rel=1e-9)
    assert half18 == pytest.approx(one, rel=1e-9)
