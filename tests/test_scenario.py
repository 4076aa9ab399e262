"""Scenarios (orchestrator/scenarios/definition.py): loader errors, metrics against independent references,
and the regression of the fast scenarios (tolerances justified per test)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from orchestrator.scenarios.definition import (
    ScenarioError,
    build_scenario,
    evaluate,
    load_scenario,
    scenario_files,
)
from orchestrator.scenarios.metrics import Chirp, chirp_bandwidth
from orchestrator.scenarios.run import run_scenario
from tests.project_data import scenario_toml


def test_every_scenario_file_loads_and_names_are_unique() -> None:
    files = scenario_files()
    assert "thesis.gslqr_robustness_m0" in files
    for name in files:
        sc = load_scenario(name)
        assert sc.name == name and sc.metrics and sc.plots


def test_unknown_scenario_suggests_close_names() -> None:
    with pytest.raises(ScenarioError, match="did you mean .*thesis.gslqr_chirp_m0"):
        load_scenario("thesis.gslqr_chirp_mo")


def test_loader_reports_every_problem() -> None:
    raw = scenario_toml("thesis.sensorless_torque")
    raw["metrics"] = [
        {"key": "a", "kind": "median", "expr": "error"},
        {"key": "b", "expr": "ctl.tau_vsn - 1"},
        {"key": "c", "expr": "__import__('os')"},
        {"key": "d", "kind": "chirp_bandwidth", "expr": "plant.theta_p", "signal": "arm.tau_h"},
        {"key": "e", "expr": "error", "requirement": {"value": 1.0, "relation": "~"}},
    ]
    raw["fmus"]["ctl"]["parameters"]["no_such_parameter"] = 1.0
    with pytest.raises(ScenarioError) as exc:
        build_scenario(raw)
    text = str(exc.value)
    assert "unknown kind 'median'" in text
    assert "'ctl.tau_vsn'" in text and "did you mean ctl.tau_vsm" in text
    assert "Call is not allowed" in text or "not allowed" in text
    assert "needs 'signal' naming an input driven by a chirp" in text
    assert "requirement needs" in text
    assert "no variable 'no_such_parameter'" in text


def test_expressions_follow_arithmetic() -> None:
    ns = {"time": np.array([0.0, 1.0, 2.0]), "a.x": np.array([1.0, -2.0, 3.0]),
          "b": np.array([2.0, 2.0, 2.0])}
    np.testing.assert_allclose(evaluate("abs(a.x) * b - 1", ns), [1.0, 3.0, 5.0])
    np.testing.assert_allclose(evaluate("(a.x > 0) * 1", ns), [1.0, 0.0, 1.0])
    with pytest.raises(KeyError, match="unknown variable 'c'"):
        evaluate("c + 1", ns)


def test_chirp_bandwidth_of_a_followed_chirp_is_not_reached_not_the_end_frequency() -> None:
    """A loop that follows the whole chirp (response = reference, gain 1 everywhere) has no
    -3 dB point inside the sweep: NaN and status 0 ("not reached within the chirp"), with the
    frequency of the last complete cycle as the lower bound - not the end frequency passed off
    as a bandwidth. (Analytic systems with a known -3 dB point: tests/test_verdicts.py.)"""
    f0, f1, dur, amp, bias = 0.01, 1.0, 100.0, 0.8, 1.0
    t = np.arange(0.0, dur, 1e-3)
    ref = bias + amp * np.sin(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / dur * t**2))
    res = chirp_bandwidth(t, ref, ref, Chirp(f0, f1, dur, amplitude=amp, bias=bias))
    assert math.isnan(res["bandwidth_rad_s"]) and res["status"] == 0.0
    assert 0.97 * 2 * np.pi * f1 < res["bound_rad_s"] < 2 * np.pi * f1


@pytest.mark.parametrize("fmi", ["2", "3"])
def test_controller_fmu_reference_and_initial_payload_parameters(fmi: str) -> None:
    """exo_variables.toml parameters added for the scenarios: reference = 1 makes the Lqri FMU
    (whose preset is the admittance) follow theta_ref_ext exactly; tau_pay_init is the
    estimator's start: at theta_p = theta_m = 0 the Appendix C update adds
    0.05 (|tau_vsm| - |tau_pay sin 0|) = 0, so the estimate stays at the given value."""
    from fmpy import simulate_fmu

    build = Path(__file__).resolve().parent.parent / "build" / "fmus" / f"fmi{fmi}"
    r = simulate_fmu(str(build / "Lqri.fmu"), stop_time=0.005, output_interval=1e-3,
                     start_values={"input_units": 1, "reference": 1, "theta_ref_ext": 0.7},
                     output=["theta_ref", "faults"])
    assert np.all(r["faults"] == 0)
    np.testing.assert_allclose(r["theta_ref"][1:], 0.7, rtol=1e-6)   # float32 of 0.7
    r = simulate_fmu(str(build / "Lqri.fmu"), stop_time=0.005, output_interval=1e-3,
                     start_values={"input_units": 1, "theta_ref_ext": 0.7},
                     output=["theta_ref"])
    assert np.all(np.abs(r["theta_ref"]) < 1e-3)    # admittance at rest with no torque
    r = simulate_fmu(str(build / "GsLqrConstant.fmu"), stop_time=0.005, output_interval=1e-3,
                     start_values={"input_units": 1, "tau_pay_init": 3.25},
                     output=["tau_pay_hat", "faults"])
    assert np.all(r["faults"] == 0)
    np.testing.assert_allclose(r["tau_pay_hat"][1:], 3.25, rtol=1e-6)


# ---- regression of the fast scenarios ---------------------------------------------------


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict]:
    root = tmp_path_factory.mktemp("scenarios")
    names = ["thesis.gslqr_robustness_m0", "thesis.human_payload_modified",
             "thesis.sensorless_torque", "thesis.admittance_constant", "thesis.lqri_robustness_m0",
             "thesis.gslqr_chirp_m0"]
    return {n: run_scenario(n, root / n) for n in names}


@pytest.mark.slow   # whole-scenario runs (the runs fixture)
def test_gslqr_robustness_m0_tracks_like_the_thesis(runs: dict[str, dict]) -> None:
    """Table 4.2 disturbance on the link: the thesis' MAE_0 = 0.090 rad. Our model and gains
    differ (see the scenario note); the physically meaningful bound is the same order: no fault,
    MAE below twice the thesis' value, and above the 1-count quantisation of the arm encoder."""
    m = runs["thesis.gslqr_robustness_m0"]["metrics"]
    assert m["faults"] == 0
    assert 0.0015 < m["mae_rad"] < 2 * 0.090


@pytest.mark.slow   # whole-scenario runs (the runs fixture)
def test_admittance_constant_runs_without_fault_and_tracks(runs: dict[str, dict]) -> None:
    """Section 5.1.3, M = 4 kg, Eq. 5.10 admittance, started hanging at rest (the start in
    static equilibrium with the estimator at 0 latched the speed fault at 26 ms): no fault,
    the reference tracked within Table 2.1 (0.05 rad), and the user's share of the payload
    torque tau_act/tau_pay between 0.3 and 0.9 on average (desired 0.5; the low level lags the
    reference at the top of the motion, so the user carries more; bound: the advantage must stay
    a share, neither the exoskeleton nor the user carrying it all)."""
    m = runs["thesis.admittance_constant"]["metrics"]
    assert m["faults"] == 0
    assert m["mae_rad"] < 0.05
    assert 0.3 < 0.5 - m["advantage_error_mean"] < 0.9


@pytest.mark.slow   # whole-scenario runs (the runs fixture)
def test_lqri_robustness_m0_matches_table_4_1(runs: dict[str, dict]) -> None:
    """Section 4.2, Table 4.1: the LQRI cannot reject the 1 N m disturbance, MAE 0.2268 rad at
    M = 0. Our reference is assumed (the thesis does not give its own), so agreement within
    a factor 1.5 is the claim, and the thesis' conclusion (far above Table 2.1's 0.05 rad)."""
    m = runs["thesis.lqri_robustness_m0"]["metrics"]
    assert m["faults"] == 0
    assert 0.2268 / 1.5 < m["mae_rad"] < 0.2268 * 1.5
    assert m["mae_rad"] > 2 * 0.05


@pytest.mark.slow   # whole-scenario runs (the runs fixture)
def test_gslqr_chirp_m0_meets_the_bandwidth_requirement(runs: dict[str, dict]) -> None:
    """Section 4.3's chirp extended at its own sweep rate to 39.6 rad/s with the amplitude the
    motor speed limit allows (0.1 rad): no fault, and no cycle below -3 dB of gain, so the
    bandwidth is "not reached" - NaN with a lower bound just below the chirp's end (one cycle
    at 39.6 rad/s spans 2 pi x 0.0398 Hz/s x 0.16 s = 0.04 rad/s). The bound alone passes
    Table 2.1's 2 pi rad/s and agrees with the thesis' bound (no -3 dB up to 12.57 rad/s)."""
    doc = runs["thesis.gslqr_chirp_m0"]
    m = doc["metrics"]
    assert m["faults"] == 0
    assert m["bandwidth_rad_s"] is None and m["bandwidth_rad_s_status"] == 0.0
    assert 39.0 < m["bandwidth_rad_s_bound_rad_s"] <= 39.59
    row = next(r for r in doc["comparison"]["rows"] if r["key"] == "bandwidth_rad_s")
    assert row["status"].startswith("not reached within the chirp")
    assert row["requirement_verdict"] == "PASS" and row["seed_verdict"] == "AGREES"


@pytest.mark.slow   # whole-scenario runs (the runs fixture)
def test_human_payload_advantage_is_the_desired_one_on_average(runs: dict[str, dict]) -> None:
    """Section 5.2.2: the average advantage is around the desired k_0 = 0.3 (ideal payload
    estimate). Mean Eq. 7.2 error within 0.1 (a third of k_0), position MAE within Table 2.1."""
    m = runs["thesis.human_payload_modified"]["metrics"]
    assert m["faults"] == 0
    assert abs(m["advantage_error_mean"]) < 0.1
    assert m["mae_rad"] < 0.05


@pytest.mark.slow   # whole-scenario runs (the runs fixture)
def test_sensorless_torque_balances_the_link(runs: dict[str, dict], tmp_path: Path) -> None:
    """Motor held: -tau_vsm and tau_act differ by the link's own torques only. Re-derived bound
    from Eq. 4.16 with Table 3.4: |J_p a + B omega + T_cp sign + m_p l_p g sin| <= the recorded
    value of that sum; we check the mean error is below section 7.4's 0.05 N m and below the
    link's static torque bound T_cp + m_p l_p g = 0.033 + 0.147 N m."""
    doc = runs["thesis.sensorless_torque"]
    m = doc["metrics"]
    assert m["tau_error_nm"] < 0.05
    assert m["tau_error_nm"] < 0.033 + 0.07493 * 0.2 * 9.82
    row = next(r for r in doc["comparison"]["rows"] if r["key"] == "tau_error_nm")
    assert row["seed"] == 0.04 and row["pass"] is True
    out = Path(doc["out"])
    assert (out / "main.parquet").is_file() and (out / "fig_7_9.png").is_file()
    saved = json.loads((out / "metrics.json").read_text())
    assert all(v is None or math.isfinite(v) for v in saved["metrics"].values())
    assert saved["config"]["runs"]["main"]["fmus"]["ctl"]["sha256"]


def test_set_overrides_reach_the_run(tmp_path: Path) -> None:
    doc = run_scenario("thesis.sensorless_torque", tmp_path,
                       overrides=["system.stop=3.0", "plant.theta_p=0.6"], plots=False)
    cfg = doc["config"]["runs"]["main"]
    assert cfg["stop"] == 3.0 and cfg["fmus"]["plant"]["parameters"]["theta_p"] == 0.6


def test_cli_single_scenario_by_path_keeps_the_file_and_the_out_directory(tmp_path) -> None:
    """`exo scenario run FILE.toml --out DIR` writes into DIR and touches nothing else: the
    scenario file stays where it is and what DIR already held is kept."""
    import shutil

    from orchestrator.cli import main
    from orchestrator.scenarios.definition import scenario_files

    src = tmp_path / "mine.toml"
    shutil.copy(scenario_files()["thesis.sensorless_torque"], src)
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    assert main(["scenario", "run", str(src), "--out", str(out)]) == 0
    assert src.is_file()
    assert (out / "notes.txt").read_text() == "keep me"
    assert (out / "metrics.json").is_file()
