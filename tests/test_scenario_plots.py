"""Scenario figures (orchestrator/scenarios/plots.py): what a reviewer must read at a glance,
checked on the drawn matplotlib objects of synthetic series whose answers are known."""

from __future__ import annotations

import math

import matplotlib
import numpy as np
import pytest

from orchestrator.scenarios.definition import MetricSpec, Scenario, check_plot
from orchestrator.scenarios.plots import fault_latch, scenario_figures, split_curves


def _scenario(metrics: list[MetricSpec], plots: list[dict]) -> Scenario:
    return Scenario(name="t", title="t", source="s", description="", note="", fast=True,
                    path=None, system_raw={}, runs=[("main", [])], derived=[],
                    metrics=metrics, plots=plots)


@pytest.fixture()
def ns() -> dict[str, np.ndarray]:
    t = np.linspace(0.0, 10.0, 1001)
    return {"time": t, "x": np.sin(t), "ref": np.cos(t), "err": 0.1 * np.sin(3 * t),
            "tau": np.sin(0.5 * t), "adv": 0.2 + 0.0 * t,
            "div": np.exp(t),                               # range 2.2e4 against 2
            "ctl.faults": np.where(t >= 6.0, 8.0, 0.0)}


def _legend(ax) -> list[str]:
    leg = ax.get_legend()
    return [x.get_text() for x in leg.get_texts()] if leg else []


def test_seed_requirement_faults_and_guides_are_drawn_with_legend_entries(ns) -> None:
    mae = MetricSpec(key="mae", kind="mean_abs", expr="err", after=2.0, unit="rad", seed=0.09,
                     agree={"abs": 0.0005}, agree_why="printed resolution",
                     requirement={"value": 0.05, "relation": "<=", "text": "Table 2.1"})
    sc = _scenario([mae], [{"file": "a.png", "panels": [
        {"y": ["err"], "hlines": [0.7, {"y": -0.7, "label": "-3 dB"}]}]}])
    [(name, fig)] = scenario_figures(sc, ns, {"mae": 0.0637})
    ax = fig.axes[0]
    labels = _legend(ax)
    assert name == "a.png"
    assert "seed mae: mean |.| +-0.09 rad" in labels and "seed mae: tolerance +-0.0005" in labels
    assert "requirement mae: <= 0.05 rad" in labels and "ours mae: mean |.| +-0.0637 rad" in labels
    assert "guide y = 0.7" in labels and "-3 dB" in labels
    assert "fault latched: ctl.faults = 8 (0x8) at 6 s" in labels
    # the seed line lies at +-0.09 over the metric's window [2, 10] s only
    seed = next(c for c in ax.collections if c.get_label().startswith("seed m"))
    (x0, y0), (x1, y1) = seed.get_segments()[0]
    assert (x0, x1) == (2.0, 10.0) and y0 == y1 == pytest.approx(0.09)
    # the fault span starts where ctl.faults first becomes non-zero
    span = next(p for p in ax.patches if p.get_label().startswith("fault latched"))
    assert span.get_x() == pytest.approx(6.0) and span.get_x() + span.get_width() == 10.0
    matplotlib.pyplot.close(fig)


def test_one_colour_per_signal_across_panels_and_figures(ns) -> None:
    sc = _scenario([], [
        {"file": "a.png", "panels": [{"y": ["ref", "x"]}, {"y": ["err", "x"]}]},
        {"file": "b.png", "panels": [{"y": ["x", "tau"]}]}])
    figs = scenario_figures(sc, ns)
    colour: dict[str, set] = {}
    for _, fig in figs:
        for ax in fig.axes:
            for line in ax.get_lines():
                if line.get_label() in ("ref", "x", "err", "tau"):
                    colour.setdefault(line.get_label(), set()).add(
                        matplotlib.colors.to_hex(line.get_color()))
    assert all(len(c) == 1 for c in colour.values()), colour
    assert len({next(iter(c)) for c in colour.values()}) == 4      # distinct signals differ
    for _, fig in figs:
        matplotlib.pyplot.close(fig)


def test_a_diverging_run_gets_its_own_axis_and_the_stable_ones_keep_theirs(ns) -> None:
    assert split_curves([ns["x"], ns["ref"], ns["div"]]) == 2
    assert split_curves([ns["x"], ns["ref"]]) is None                # comparable ranges
    sc = _scenario([], [{"file": "a.png", "panels": [{"y": ["x", "ref", "div"]}]}])
    [(_, fig)] = scenario_figures(sc, ns)
    left, right = fig.axes                                          # a twin axis was added
    assert [ln.get_label() for ln in left.get_lines()
            if not ln.get_label().startswith("_")] == ["x", "ref"]
    assert right.get_lines()[0].get_label().startswith("div (right axis")
    lo, hi = left.get_ylim()
    assert -1.5 < lo < -0.9 and 0.9 < hi < 1.5                       # not flattened by 2.2e4
    assert any("right axis" in s for s in _legend(left))            # one legend for both
    matplotlib.pyplot.close(fig)


def test_a_series_is_drawn_only_where_its_metric_mask_holds(ns) -> None:
    adv = MetricSpec(key="adv_mean", kind="mean", expr="adv", mask="abs(tau) > 0.5")
    sc = _scenario([adv], [{"file": "a.png", "panels": [{"y": ["adv"]}]}])
    [(_, fig)] = scenario_figures(sc, ns)
    line = fig.axes[0].get_lines()[0]
    y = np.asarray(line.get_ydata(), dtype=float)
    keep = np.abs(ns["tau"]) > 0.5
    assert np.all(np.isnan(y[~keep])) and np.all(np.isfinite(y[keep]))
    assert line.get_label() == "adv (where abs(tau) > 0.5)"
    matplotlib.pyplot.close(fig)


def test_a_requirement_on_the_size_of_a_signed_error_is_drawn_at_both_signs(ns) -> None:
    pct = MetricSpec(key="pct", kind="mean", expr="adv", scale=100.0, unit="%", seed=27.4,
                     agree={"abs": 4.1}, agree_why="two readings",
                     requirement={"value": 10.0, "relation": "<=", "magnitude": True})
    sc = _scenario([pct], [{"file": "a.png", "panels": [{"y": ["adv"]}]}])
    [(_, fig)] = scenario_figures(sc, ns)
    ax = fig.axes[0]
    req = [c for c in ax.collections if c.get_linestyle() and "requirement" in
           (c.get_label() or "")]
    lines = [c for c in ax.collections if hasattr(c, "get_segments")]
    levels = sorted(seg[0][1] for c in lines for seg in c.get_segments()
                    if matplotlib.colors.to_hex(c.get_colors()[0])
                    == matplotlib.colors.to_hex("tab:red"))
    assert req and levels == pytest.approx([-0.1, 0.1])             # 10 % / scale 100
    seed = next(c for c in ax.collections if c.get_label().startswith("seed pct: mean"))
    assert seed.get_segments()[0][0][1] == pytest.approx(0.274)      # in the series' units
    matplotlib.pyplot.close(fig)


def test_chirp_bandwidth_marks_are_vertical_lines_at_the_chirp_instants(ns) -> None:
    bw = MetricSpec(key="bw", kind="chirp_bandwidth", expr="x", signal="ctl.ref",
                    agree={"above": 2 * math.pi}, agree_why="bound",
                    requirement={"value": 2 * math.pi, "relation": ">"})
    chirp = {"type": "chirp", "f0": 0.0, "f1": 2.0, "duration": 10.0, "amplitude": 1.0}
    sc = _scenario([bw], [{"file": "a.png", "panels": [{"y": ["x"]}]}])
    [(_, fig)] = scenario_figures(sc, ns, {"bw": 4 * math.pi}, {"ctl.ref": chirp})
    ax = fig.axes[0]
    # f(t) = 0.2 t Hz: 2 pi rad/s (1 Hz) at 5 s, 4 pi rad/s at 10 s
    xs = {ln.get_label().split(" (")[0]: ln.get_xdata()[0] for ln in ax.get_lines()
          if ln.get_label().startswith(("ours", "seed", "requirement"))}
    assert xs["ours bw = 12.6 rad/s"] == pytest.approx(10.0)
    assert xs["requirement bw > 6.28319 rad/s"] == pytest.approx(5.0)
    assert xs["seed: bw > 6.28319 rad/s"] == pytest.approx(5.0)
    matplotlib.pyplot.close(fig)
    # not reached: the lower bound is drawn, dashed, and said so
    [(_, fig)] = scenario_figures(sc, ns, {"bw": float("nan"), "bw_status": 0.0,
                                           "bw_bound_rad_s": 3 * math.pi}, {"ctl.ref": chirp})
    [line] = [ln for ln in fig.axes[0].get_lines() if ln.get_label().startswith("ours")]
    assert line.get_label().startswith("ours bw: not reached, > 9.42 rad/s")
    assert line.get_xdata()[0] == pytest.approx(7.5) and line.get_linestyle() == "--"
    matplotlib.pyplot.close(fig)


def test_fault_latch_is_the_first_non_zero_sample() -> None:
    t = np.array([0.0, 0.1, 0.2, 0.3])
    assert fault_latch(t, np.array([0.0, 0.0, 40.0, 40.0])) == (0.2, 40)
    assert fault_latch(t, np.zeros(4)) is None


def test_plot_keys_are_validated_with_clear_errors() -> None:
    bad = {"file": "x.txt", "colour": "red", "faults": "ctl.faults", "panels": [
        {"y": ["a", "b"], "labels": ["only one"], "hline": [1.0]},
        {"y": ["a"], "hlines": [{"y": "high"}], "metrics": ["nope"], "split": "yes",
         "ylim": [2, 1]}]}
    text = "\n".join(check_plot(bad, "plots[0]", ["mae_rad"]))
    assert "plots[0]: unknown key 'colour'" in text
    assert "'file' must be a .png file name" in text
    assert "'faults' must be a list of expressions" in text
    assert "plots[0].panels[0]: unknown key 'hline'" in text
    assert "'labels' must be a list of 2 strings" in text
    assert "'hlines' entries are numbers or" in text
    assert "'metrics' names 'nope', which is not a metric of this scenario (mae_rad)" in text
    assert "'split' must be true or false" in text
    assert "'ylim' must be [low, high] with low < high" in text
    assert check_plot({"file": "a.png", "panels": [{"y": ["a"]}]}, "p", []) == []


def test_chirp_gain_panel_draws_the_per_cycle_gain_of_a_known_lag() -> None:
    """A first-order lag 1/(1 + s/wc), wc = 2 rad/s, driven by a slow chirp: the panel's gain
    per cycle follows |G| = 1/sqrt(1 + (w/wc)^2) at each cycle's chirp frequency (to 3 %, the
    quasi-steady sweep), and the -3 dB level is a labelled guide."""
    from scipy import signal

    wc, f0, f1, dur = 2.0, 0.01, 1.0, 200.0
    t = np.arange(0.0, dur, 2e-3)
    ref = 1.0 + np.sin(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / dur * t**2))
    _, y, _ = signal.lsim(([1.0], [1.0 / wc, 1.0]), ref - 1.0, t)
    ns = {"time": t, "plant.theta_p": y + 1.0, "ctl.theta_ref_ext": ref}
    chirp = {"type": "chirp", "f0": f0, "f1": f1, "duration": dur, "amplitude": 1.0,
             "bias": 1.0}
    bw = MetricSpec(key="bw", kind="chirp_bandwidth", expr="plant.theta_p",
                    signal="ctl.theta_ref_ext", after=20.0)
    sc = _scenario([bw], [{"file": "a.png", "panels": [{"chirp_gain": "bw"}]}])
    [(_, fig)] = scenario_figures(sc, ns, {"bw": wc}, {"ctl.theta_ref_ext": chirp})
    ax = fig.axes[0]
    gain = next(ln for ln in ax.get_lines() if ln.get_label().startswith("gain per cycle"))
    tc, g = np.asarray(gain.get_xdata()), np.asarray(gain.get_ydata())
    assert tc.min() >= 20.0                                   # the metric's window
    w = 2 * np.pi * (f0 + (f1 - f0) * tc / dur)
    np.testing.assert_allclose(g, 1 / np.sqrt(1 + (w / wc) ** 2), rtol=0.03)
    assert "-3 dB (0.708)" in _legend(ax)
    matplotlib.pyplot.close(fig)
    # the loader's check: chirp_gain names a chirp metric and replaces y
    text = "\n".join(check_plot({"file": "a.png", "panels": [
        {"chirp_gain": "mae", "y": ["x"]}]}, "p", {"mae": "mean_abs"}))
    assert "leave out 'y'" in text and "needs a chirp_bandwidth metric" in text
