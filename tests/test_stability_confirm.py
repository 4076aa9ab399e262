"""Nonlinear confirmation (orchestrator/stability_confirm.py): the growth verdict on analytic
signals, and co-simulated grid points against the linear engine's eigenvalues."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator import stability as st
from orchestrator import stability_confirm as sc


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
