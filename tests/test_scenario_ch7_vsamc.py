"""Thesis chapter 7 (sections 7.1-7.3) and the VSA-MC paper's simulations (Figs. 15-22) as
scenarios: each run through the native master, checked against bounds re-derived here from the
seeds' equations (Eq. 7.1 with Table 3.4, Eq. 7.2, the paper's Eqs. 13-38 setup) and against the
seed's values where the physics of our model has to reproduce them. The scenario files state
where and why our numbers differ from the thesis' measured ones; these tests do not assert the
thesis' measured numbers where the files explain a legitimate difference."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from orchestrator.scenarios.definition import load_scenario
from orchestrator.scenarios.run import run_scenario

G = 9.82          # Table 3.4
L_P, L_M = 0.2, 0.185
M_ACT_CUFF = 0.1782              # the scenarios' m_p: Eq. 7.1 (m_act + m_cuff) g l_p = 0.35 N m

CH7 = ["thesis.payload_estimation_m0", "thesis.payload_estimation_m1_1",
       "thesis.robot_compensation", "thesis.low_impedance", "thesis.assistive"]


def _series(doc: dict, run: str = "main") -> dict[str, np.ndarray]:
    table = pq.read_table(Path(doc["out"]) / f"{run}.parquet").to_pydict()
    return {k: np.asarray(v, dtype=float) for k, v in table.items()}


@pytest.fixture(scope="module")
def ch7(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    root = tmp_path_factory.mktemp("ch7")
    return {n: run_scenario(n, root / n) for n in CH7}


def test_ch7_scenarios_are_fast_and_carry_seed_and_requirement() -> None:
    """Every chapter-7 metric with a seed value keeps it beside ours; the Table 7.2
    requirements are the printed ones."""
    req = {"thesis.robot_compensation": ("tau_act_error_nm", 0.25, 0.24),
           "thesis.low_impedance": ("tau_vsm_mae_nm", 0.3, 0.21),
           "thesis.assistive": ("advantage_error_percent", 10.0, 27.4)}
    for name in CH7:
        sc = load_scenario(name)
        assert sc.fast, name
        if name in req:
            key, value, seed = req[name]
            spec = next(m for m in sc.metrics if m.key == key)
            assert spec.requirement is not None and spec.requirement["value"] == value
            assert spec.seed == seed


@pytest.mark.slow   # whole-scenario runs (the ch7 fixture)
@pytest.mark.parametrize("tag,mass", [("m0", 0.0), ("m1_1", 1.1)])
def test_payload_estimation_plant_payload_is_eq_7_1(ch7: dict[str, dict], tag: str,
                                                    mass: float) -> None:
    """The plant's payload torque is (m_act + m_cuff) g l_p sin + M g l_M sin (Eq. 7.1 with
    Table 3.4's l_M): its amplitude, re-derived here, is 0.35 N m and 2.348 N m. The estimate
    (Eq. 4.20) is a gravity amplitude: finite, non-negative, within the 0..20 N m range of the
    estimator, and no fault is latched."""
    doc = ch7[f"thesis.payload_estimation_{tag}"]
    s = _series(doc)
    sin = np.sin(s["plant.theta_p"])
    sel = sin > 0.3
    assert sel.sum() > 1000                       # the reference lifts the arm
    amp = s["plant.tau_pay"][sel] / sin[sel]
    expect = (M_ACT_CUFF * L_P + mass * L_M) * G
    assert np.allclose(amp, expect, rtol=1e-9)
    assert abs(M_ACT_CUFF * G * L_P - 0.35) < 1e-3 * 0.35   # 4 significant figures
    m = doc["metrics"]
    assert m["faults"] == 0
    assert 0.0 <= m["tau_pay_hat_mean"] <= 20.0


@pytest.mark.slow   # whole-scenario runs (the ch7 fixture)
def test_payload_estimate_without_a_user_is_the_dead_weight(ch7: dict[str, dict]) -> None:
    """Section 7.1 as Eq. 7.1 counts it: the force sensor and cuff are payload, no user in the
    cuff, so tau_act = 0 and the quasi-static link balance (Eq. 4.17) is tau_vsm = tau_pay sin
    theta_p: Eq. 4.20 returns the Eq. 7.1 amplitude up to the link's dynamics. Checked: no
    interaction torque; the plant's own tau_vsm / sin theta_p averages within 10 % of the
    amplitude (the quasi-static balance holds); the estimate is not above it by more than 2 % and
    not more than 10 % below ('slightly underestimates', Fig. 7.1); heavier payload, larger
    estimate. (With a user pushing, Eq. 4.18 makes it tau_pay - tau_act/sin theta_p: the scenario
    notes give the measured numbers.)"""
    m0 = ch7["thesis.payload_estimation_m0"]["metrics"]
    m1 = ch7["thesis.payload_estimation_m1_1"]["metrics"]
    assert m1["tau_pay_hat_mean"] > m0["tau_pay_hat_mean"]
    for tag, mass in [("m0", 0.0), ("m1_1", 1.1)]:
        doc = ch7[f"thesis.payload_estimation_{tag}"]
        s = _series(doc)
        assert np.max(np.abs(s["arm.tau_act"])) < 1e-9
        sel = (s["time"] > 5.0) & (np.sin(s["plant.theta_p"]) > 0.5)
        amp = (M_ACT_CUFF * L_P + mass * L_M) * G
        quasi = np.mean(s["plant.tau_vsm"][sel] / np.sin(s["plant.theta_p"][sel]))
        assert abs(quasi - amp) < 0.1 * amp, tag
        rel = doc["metrics"]["estimate_error_rel"]
        assert -0.10 < rel < 0.02, tag


@pytest.mark.slow   # whole-scenario runs (the ch7 fixture)
def test_robot_compensation_is_below_the_uncompensated_difference(ch7: dict[str, dict]) -> None:
    """Without any compensation the two runs' interaction torques would differ by the added
    payload torque M g l_M sin theta_p (Eq. 3.14, quasi-static). The compensation must do
    better than that bound re-derived from the recorded angle; the user carries less than all of
    the 1.1 kg payload (Fig. 7.4: tau_act below tau_pay); no fault in either run."""
    doc = ch7["thesis.robot_compensation"]
    m = doc["metrics"]
    assert m["faults_m0"] == 0 and m["faults_m1_1"] == 0
    s0, s1 = _series(doc, "m0"), _series(doc, "m1_1")
    sel = s1["time"] <= 20.0
    uncompensated = np.mean(1.1 * G * L_M * np.abs(np.sin(s1["plant.theta_p"][sel])))
    assert m["tau_act_error_nm"] < 0.5 * uncompensated
    assert 0.0 < m["tau_act_m1_1_over_tau_pay"] < 1.0
    direct = np.mean(np.abs(s0["arm.tau_act"][sel] - s1["arm.tau_act"][sel]))
    assert math.isclose(direct, m["tau_act_error_nm"], rel_tol=1e-12)


@pytest.mark.slow   # whole-scenario runs (the ch7 fixture)
def test_low_impedance_user_feels_part_of_the_payload(ch7: dict[str, dict]) -> None:
    """Advantage 0: the user should feel tau_pay. Physical bounds: the felt fraction lies in
    (0, 1.2] (the VSM cannot push the user beyond the payload on average with k_0 = 0) and the
    mean |tau_vsm| is below the mean payload torque (the VSM never carries more than all of
    it on average); no fault."""
    doc = ch7["thesis.low_impedance"]
    m = doc["metrics"]
    s = _series(doc)
    assert m["faults"] == 0
    assert 0.0 < m["felt_fraction"] <= 1.2
    sel = s["time"] >= 5.0
    assert m["tau_vsm_mae_nm"] < np.mean(np.abs(s["plant.tau_pay"][sel]))


@pytest.mark.slow   # whole-scenario runs (the ch7 fixture)
def test_assistive_advantage_from_eq_7_2(ch7: dict[str, dict]) -> None:
    """Eq. 7.2 re-derived from the recorded series: e = k_0 - tau_vsm/tau_pay, tau_pay the
    arm model's elbow gravity torque; its mean equals the metric, the percentage is
    100 mean(e) / k_0 (signed: the thesis' +27.4 % is an exoskeleton assisting less than k_0), and the effective advantage k_0 - e lies in (0, 1.2) (the exoskeleton
    assists, not more than the whole forearm plus a small overshoot); no fault."""
    doc = ch7["thesis.assistive"]
    m = doc["metrics"]
    s = _series(doc)
    sel = (s["time"] >= 5.0) & (s["arm.tau_grav_elbow"] > 0.5)
    e = 0.73 - s["plant.tau_vsm"][sel] / s["arm.tau_grav_elbow"][sel]
    assert math.isclose(float(np.mean(e)), m["advantage_error_mean"], rel_tol=1e-9)
    assert math.isclose(100.0 * float(np.mean(e)) / 0.73, m["advantage_error_percent"],
                        rel_tol=1e-5)
    assert 0.0 < 0.73 - m["advantage_error_mean"] < 1.2
    assert m["faults"] == 0
    # the hard-coded payload is the arm model's forearm gravity amplitude (Table 3.5)
    fa = 0.146 * 1.75
    amp = 0.016 * 75.0 * 9.81 * 0.43 * fa
    sin = np.sin(s["plant.theta_p"])
    big = sin > 0.5
    assert abs(amp - 1.2934) < 5e-4
    assert np.allclose(s["arm.tau_grav_elbow"][big] / np.sin(
        np.interp(s["time"][big], s["time"], s["plant.theta_p"])), amp, rtol=0.1)


# ---- VSA-MC paper, Figs. 15-22 -----------------------------------------------------------

Q_STEP = math.pi / 18
VSAMC = ["vsamc.step_airgap", "vsamc.trajectory", "vsamc.stiffness_tracking",
         "vsamc.external_load_esp", "vsamc.impedance_trajectory",
         "vsamc.external_load_impedance", "vsamc.virtual_stiffness", "vsamc.inertia_robustness"]
LEVELS = ["s0", "s25", "s50", "s75", "s100"]


@pytest.fixture(scope="module")
def vs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    root = tmp_path_factory.mktemp("vsamc")
    return {n: run_scenario(n, root / n) for n in VSAMC}


@pytest.mark.slow   # whole-scenario runs (the vs fixture)
def test_step_airgap_no_overshoot_and_softer_is_slower(vs: dict[str, dict]) -> None:
    """Fig. 15 text: stable, zero overshoot for the whole stiffness range, the transient rate
    set by the mechanical stiffness. Bounds: overshoot below 1 % of pi/18 and the final error
    below 1e-4 rad for all seven presets, no slip; the 90 % rise time grows from the stiffest
    (S = 0) to the softest (S = 100) gap."""
    doc = vs["vsamc.step_airgap"]
    m = doc["metrics"]
    for r in [*LEVELS, "min_to_max", "max_to_min"]:
        assert m[f"{r}_overshoot_rad"] < 0.01 * Q_STEP, r
        assert m[f"{r}_final_error_rad"] < 1e-4, r
        assert m[f"{r}_slips"] == 0, r
    t90 = []
    for r in LEVELS:
        s = _series(doc, r)
        t90.append(float(s["time"][np.argmax(s["joint.q"] >= 0.9 * Q_STEP)]))
    assert t90[0] < t90[-1]
    assert m["kp_paper_max_phi_equiv"] < 1.0      # 100 % = push-through


@pytest.mark.slow   # whole-scenario runs (the vs fixture)
def test_trajectory_task_is_the_quintic_and_error_grows_with_compliance(vs: dict[str, dict]
                                                                         ) -> None:
    """The recorded task is 10 s^3 - 15 s^4 + 6 s^5 of pi/18 (s = (t - 0.05)/1 s, re-derived);
    ESP tracking error (Fig. 16) below 1 % of pi/18 and growing from S = 0 to S = 100, ES-pi
    (Fig. 19) below 2 %; no overshoot beyond 1 %; no slip."""
    for name, bound in (("vsamc.trajectory", 0.01), ("vsamc.impedance_trajectory", 0.02)):
        doc = vs[name]
        m = doc["metrics"]
        s = _series(doc, "s0")
        tau = np.clip((s["time"] - 0.05) / 1.0, 0.0, 1.0)
        np.testing.assert_allclose(s["ctl.q_d"], Q_STEP * (10 * tau**3 - 15 * tau**4
                                                            + 6 * tau**5), atol=1e-6)
        errs = [m[f"{r}_max_tracking_error_rad"] for r in LEVELS]
        assert max(errs) < bound * Q_STEP, name
        assert errs == sorted(errs), name
        for r in [*LEVELS, "min_to_max", "max_to_min"]:
            assert m[f"{r}_overshoot_rad"] < 0.01 * Q_STEP and m[f"{r}_slips"] == 0


@pytest.mark.slow   # whole-scenario runs (the vs fixture)
def test_stiffness_tracking_lags_more_with_a_slower_pd(vs: dict[str, dict]) -> None:
    """Fig. 17: a larger actuator time constant T tracks the stiffness task more slowly: the
    mean stiffness error grows with T (0.02, 0.05, 0.2 s) and stays below the task's own
    swing of 800 N m/rad; the position task is unaffected (error below 1 % of pi/18)."""
    m = vs["vsamc.stiffness_tracking"]["metrics"]
    e = [m[f"{r}_stiffness_error_mae"] for r in ("t0_02", "t0_05", "t0_2")]
    assert e == sorted(e) and e[-1] < 800.0
    for r in ("t0_02", "t0_05", "t0_2"):
        assert m[f"{r}_max_tracking_error_rad"] < 0.01 * Q_STEP and m[f"{r}_slips"] == 0


@pytest.mark.slow   # whole-scenario runs (the vs fixture)
def test_external_load_esp_deflects_more_as_the_coupler_softens(vs: dict[str, dict]) -> None:
    """Fig. 18: the elastic structure is preserved: under the constant load the deflection grows
    at every softening stage (down) and shrinks at every stiffening stage (up); the coupler
    reaches the stiffest preset S(0) = 1000 N m/rad at the end of 'up' (small deflection there:
    tangent stiffness within 1 % of S(0)); no slip."""
    m = vs["vsamc.external_load_esp"]["metrics"]
    down = [m[f"down_q_stage{k}_rad"] for k in (1, 2, 3, 4)]
    up = [m[f"up_q_stage{k}_rad"] for k in (1, 2, 3, 4)]
    assert down == sorted(down) and up == sorted(up, reverse=True)
    assert m["up_stiffness_stage4"] == pytest.approx(1000.0, rel=0.01)
    assert m["down_slips"] == 0 and m["up_slips"] == 0


@pytest.mark.slow   # whole-scenario runs (the vs fixture)
def test_es_pi_steady_deflection_is_the_closed_form(vs: dict[str, dict]) -> None:
    """ES-pi at rest under tau_ext (Eqs. 32-38, derivation in tests/test_vsamc_fmus.py):
    q = tau_ext / K_q (1 + (D_eta K_D + B K_q) / (K_e M)), K_e = S(0) = 150 N m/rad the
    stiffness task, D_eta = 30, K_D = 20 (the FMU defaults), B = 0.3, M = 0.25. The runs that
    settle (K_q = 200, 1000, 5000) match to 1 %; K_q = 25000 is the unstable one (slips)."""
    m = vs["vsamc.virtual_stiffness"]["metrics"]
    for k in (200, 1000, 5000):
        expect = 10.0 / k * (1.0 + (30.0 * 20.0 + 0.3 * k) / (150.0 * 0.25))
        assert m[f"k{k}_q_final_rad"] == pytest.approx(expect, rel=0.01), k
        assert m[f"k{k}_slips"] == 0
    assert m["k25000_slips"] > 0
    e = vs["vsamc.external_load_impedance"]["metrics"]
    # first stage: K_q = 1000, K_e = S(0) = 1000 -> factor 1 + (600 + 300)/250 = 4.6
    assert e["down_q_stage1_rad"] == pytest.approx(10.0 / 1000.0 * 4.6, rel=0.01)
    assert e["down_slips"] == 0 and e["up_slips"] == 0


@pytest.mark.slow   # whole-scenario runs (the vs fixture)
def test_inertia_robustness_nominal_settles_heavier_overshoots_more(vs: dict[str, dict]
                                                                      ) -> None:
    """Fig. 22: with the model inertia right (1 M) the step settles without overshoot; larger
    actual inertias are underdamped (the model inertia sets only the virtual damping, Eqs. 26,
    27): overshoot grows 1 M < 5 M < 25 M, and 5 M and 25 M settle (error after 3 s < 5 % of
    the step). The light links (0.2 M, 0.04 M) keep the controller enabled (a demand beyond
    the coupler's torque saturates inside its range) and stay bounded: 0.04 M oscillates
    (stated in the scenario), below 30 % of the step after 3 s, instead of swinging freely."""
    m = vs["vsamc.inertia_robustness"]["metrics"]
    for r in ("m0_2", "m0_04"):
        assert m[f"{r}_faults"] == 0 and m[f"{r}_slips"] == 0
        assert m[f"{r}_error_after_3s_rad"] < 0.3 * Q_STEP
    assert m["m1_overshoot_rad"] < 1e-3 * Q_STEP and m["m1_final_error_rad"] < 1e-5
    assert m["m1_overshoot_rad"] < m["m5_overshoot_rad"] < m["m25_overshoot_rad"]
    for r in ("m5", "m25"):
        assert m[f"{r}_error_after_3s_rad"] < 0.05 * Q_STEP
        assert m[f"{r}_slips"] == 0
