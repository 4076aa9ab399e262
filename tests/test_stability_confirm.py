"""Nonlinear confirmation (orchestrator/analysis/confirm.py): the growth verdict on analytic
signals, and co-simulated grid points against the linear engine's eigenvalues."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator.analysis import confirm as sc
from orchestrator.analysis import stability as st


def test_growth_verdict_on_analytic_signals() -> None:
    t = np.linspace(0, 3, 1501)
    for rate in (-2.0, -0.3, 0.4, 1.5):
        y = 0.03 * np.exp(rate * t) * np.cos(12 * t)
        v = sc.growth_verdict(t, y)
        assert v["growth_rate"] == pytest.approx(rate, abs=0.12)
        assert v["stable"] == (1.0 if rate < 0 else 0.0)
    # a safety trip counts as not stable even when the motion then decays
    v = sc.growth_verdict(t, 0.03 * np.exp(-t), faults=(t > 1).astype(float))
    assert v["stable"] == 0.0 and v["faulted"] == 1.0
    with pytest.raises(st.StabilityError, match="too short"):
        sc.growth_verdict(t[:100], t[:100])


def test_unknown_parameter_is_named() -> None:
    with pytest.raises(st.StabilityError, match="advantage"):
        sc.run_point({"advantage": 0.5})


def test_cosimulated_points_agree_with_linear_verdicts(tmp_path) -> None:
    """Two clear-cut grid points (linear decay rate -3.8 1/s and growth +6 1/s at the rest
    stiffness), batch through a sweep: the co-simulation's verdict matches and the stable
    point's fitted decay rate is the linear one within 30 %."""
    pts = {"m_h": np.array([0.01, 0.001]), "b_h": np.array([0.866, 7.5]),
           "k_h": np.array([2.739, 2.739]), "M_a": np.array([0.1, 0.01]),
           "B_a": np.array([0.707, 0.1]), "G_a": np.array([2.0, 3.0]),
           "M": np.array([1.0, 4.0])}
    block = sc.confirm("exo_payload", pts, tmp_path / "nl", samples=2, seed=0, workers=1)
    assert block["completed"] == 2 and block["agreement_sampled"] == 1.0
    rows = {r["M"]: r for r in block["points"]}
    stable, unstable = rows[1.0], rows[4.0]
    assert stable["linear.sampled.stable"] and stable["nonlinear.stable"]
    assert stable["nonlinear.growth_rate"] == pytest.approx(stable["linear.sampled.rate"],
                                                            rel=0.3)
    assert not unstable["linear.sampled.stable"] and not unstable["nonlinear.stable"]
    # rerun: the sweep resumes from its records, nothing runs again
    again = sc.confirm("exo_payload", pts, tmp_path / "nl", samples=2, seed=0, workers=1)
    assert again["points"] == block["points"]


def test_scheme_parameter_maps_follow_the_fmus() -> None:
    """Grid point -> FMU parameters, re-derived: adaptive starts the estimator at the true
    payload torque (M l_M + m_p l_p) g (Eq. 3.14, Table 3.4 l_M = 0.185 m); human_payload gives
    the controller tau_pay_hand = M g l (Eq. 5.11) and the arm a hand load whose stiffness
    m_hand_load g FA (FA = 0.146 * 1.75 m, Table 3.5) is the same M g l (Eq. 5.15)."""
    from orchestrator.cosim.system import load_system

    s = load_system(sc.SYSTEMS["adaptive"])
    ov = dict(o.split("=") for o in sc.system_overrides("adaptive", {"M": 2.0, "advantage": 0.5}, s))
    m_p, l_p = (float(s.fmus["plant"].variables[n].start) for n in ("m_p", "l_p"))
    assert float(ov["ctl.tau_pay_init"]) == pytest.approx((2.0 * 0.185 + m_p * l_p) * 9.82)
    assert float(ov["plant.M_payload"]) == 2.0 and float(ov["ctl.advantage"]) == 0.5
    with pytest.raises(st.StabilityError, match="G_a"):
        sc.system_overrides("adaptive", {"G_a": 1.0}, s)   # computed by the adaptive rule
    h = load_system(sc.SYSTEMS["human_payload"])
    ov = dict(o.split("=") for o in sc.system_overrides("human_payload", {"M": 5.0}, h))
    assert float(ov["ctl.tau_pay_hand"]) == pytest.approx(5.0 * 9.82 * 0.185)
    assert float(ov["arm.m_hand_load"]) * 9.82 * 0.146 * 1.75 == pytest.approx(5.0 * 9.82 * 0.185)
    assert float(ov["plant.M_payload"]) == 0.0
    with pytest.raises(st.StabilityError, match="theta_ref"):
        sc.sample_points({"theta_ref": np.zeros(3)}, 1, 0, "human_payload")


def _linear(scheme: str, pt: dict[str, float]) -> tuple[float, float]:
    # the controller FMU adapts M_a with its constant J_p: compare with that rule
    m = st.Engine(scheme, adaptive_payload_inertia=False).margins(
        {**pt, "k_L": sc.rest_stiffness(sc.SYSTEMS[scheme])})
    return float(m["max_real"][0]), float(np.log(m["max_abs_z"][0]) / 1e-3)


def test_adaptive_points_agree_with_linear_verdicts() -> None:
    """A clearly stable (sampled rate -2.4 1/s) and a clearly unstable (+2.2 1/s) point of
    thesis.stability_adaptive at the rest stiffness; the FMU's adaptive M_a, G_a follow Eqs.
    5.7-5.9 re-derived: clamp((1 - k_0) J_p, 0.001, 0.1), clamp((1 - k_0) tau_pay_hat, 0, 10)."""
    stable = {"m_h": 0.001, "b_h": 0.1, "k_h": 0.1, "B_a": 0.1, "M": 5.0, "advantage": 0.0}
    unstable = {"m_h": 0.01, "b_h": 0.1, "k_h": 75.0, "B_a": 0.478, "M": 2.0, "advantage": 0.0}
    re, rate = _linear("adaptive", stable)
    assert re < 0 and rate < -1.0
    out = sc.run_point(stable, "adaptive")
    assert out["stable"] == 1.0
    assert out["growth_rate"] == pytest.approx(rate, rel=0.3)
    assert out["M_a_used_final"] == pytest.approx(0.0013, rel=1e-5)  # f = 1: J_p = 0.0013 (Table 3.4)
    assert out["G_a_used_final"] == pytest.approx(min(out["tau_pay_hat_final"], 10.0), rel=1e-5)
    re, rate = _linear("adaptive", unstable)
    assert re > 0 and rate > 1.0
    assert sc.run_point(unstable, "adaptive")["stable"] == 0.0


def test_human_payload_point_agrees_with_linear_verdict() -> None:
    """A stable point of thesis.stability_human_payload (k_0 = 0.9, 5 kg in the hand; sampled
    rate -0.58 1/s): the co-simulation with GsLqrModified decays as well."""
    pt = {"m_h": 0.01, "b_h": 0.866, "k_h": 2.739, "M_a": 0.01, "B_a": 0.707, "G_a": 0.0,
          "M": 5.0, "advantage": 0.9}
    re, rate = _linear("human_payload", pt)
    assert re < 0 and rate < 0
    out = sc.run_point(pt, "human_payload")
    assert out["stable"] == 1.0 and out["faulted"] == 0.0
