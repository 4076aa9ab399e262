"""Honest verdicts (orchestrator/scenarios/definition.py compare, the loader's rule, the report) and the
chirp bandwidth reading (orchestrator/metrics.chirp_bandwidth) against analytic systems.

Every verdict here is shown to fail: a value outside the tolerance, a value of the opposite
sign, a requirement broken by a run with an override, and the report's class for each."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from orchestrator.scenarios.definition import MetricSpec, ScenarioError, build_scenario
from orchestrator.scenarios.evaluation import compare
from orchestrator.scenarios.metrics import Chirp, chirp_bandwidth
from orchestrator.scenarios.run import run_scenario
from tests.project_data import scenario_toml


def _spec(**kw) -> MetricSpec:
    return MetricSpec(key=kw.pop("key", "m"), kind=kw.pop("kind", "mean"), expr="x", **kw)


# ---- the comparison ------------------------------------------------------------------------


def test_a_value_outside_the_seed_tolerance_disagrees_and_inside_agrees() -> None:
    spec = _spec(seed=0.24, agree={"abs": 0.005}, agree_why="printed resolution")
    assert compare(spec, 0.243)["seed_verdict"] == "AGREES"
    row = compare(spec, 0.2451)
    assert row["seed_verdict"] == "DISAGREES" and row["agrees"] is False
    assert row["agree_tolerance"] == pytest.approx(0.005)
    # relative tolerance: max(abs, rel |seed|)
    spec = _spec(seed=-2.0, agree={"rel": 0.1}, agree_why="x")
    assert compare(spec, -2.19)["agrees"] is True and compare(spec, -1.79)["agrees"] is False


def test_a_requirement_that_is_missed_fails() -> None:
    spec = _spec(requirement={"value": 0.25, "relation": "<=", "text": "Table 7.2"})
    assert compare(spec, 0.25)["requirement_verdict"] == "PASS"
    row = compare(spec, 0.2501)
    assert row["requirement_verdict"] == "FAIL" and row["pass"] is False
    # a metric without a value does not meet its requirement
    assert compare(spec, float("nan"))["requirement_verdict"] == "FAIL"
    assert compare(spec, None)["requirement_verdict"] == "FAIL"
    # ... while there is nothing to compare with a seed (the status says why)
    spec = _spec(seed=0.24, agree={"abs": 0.005}, agree_why="r")
    assert compare(spec, float("nan"), {"status": "no sample"})["seed_verdict"] == "UNDETERMINED"


def test_the_sign_is_not_hidden_the_assistive_case() -> None:
    """Thesis section 7.3.3: average percentage error +27.4 % (the exoskeleton assists less than
    k_0). A run with -27.4 % (it assists more) has the same size and must disagree; the Table 7.2
    requirement (10 %, either sign) is on the size and fails for both."""
    spec = _spec(seed=27.4, agree={"abs": 4.1}, agree_why="two readings",
                 requirement={"value": 10.0, "relation": "<=", "magnitude": True})
    row = compare(spec, -27.4)
    assert row["seed_verdict"] == "DISAGREES" and row["requirement_verdict"] == "FAIL"
    assert row["ours"] == -27.4          # the signed value is what is shown
    assert compare(spec, 27.4)["seed_verdict"] == "AGREES"
    assert compare(spec, -9.0)["requirement_verdict"] == "PASS"
    assert compare(spec, -9.0)["seed_verdict"] == "DISAGREES"


def test_no_seed_number_is_said_and_never_compared_to_zero() -> None:
    row = compare(_spec(seed_text="Fig. 5.7: close to zero (no number given)"), 0.4)
    assert row["seed_verdict"] == "no seed value" and row["agrees"] is None
    assert row["seed"] is None
    row = compare(_spec(seed=50.0, seed_text="a different setting"), 150.0)
    assert row["seed_verdict"] == "not compared"
    # a quantity the seed does not speak of (a fault count) has no seed verdict at all
    assert compare(_spec(kind="max_abs"), 0.0)["seed_verdict"] is None


def test_a_stated_bound_or_sign_is_a_verdict_that_can_fail() -> None:
    under = _spec(agree={"below": 0.0}, agree_why="'slightly underestimates'")
    assert compare(under, -0.05)["seed_verdict"] == "AGREES"
    assert compare(under, 0.48)["seed_verdict"] == "DISAGREES"
    assert compare(under, 0.0)["seed_verdict"] == "DISAGREES"      # strict
    more = _spec(agree={"above": 2 * math.pi}, agree_why="'more than 2 pi'")
    assert compare(more, 6.0)["seed_verdict"] == "DISAGREES"


def test_a_bandwidth_not_reached_is_decided_by_its_bound_or_left_undetermined() -> None:
    """A chirp that ends before the -3 dB point bounds the bandwidth from below: enough to pass
    '> 2 pi' when the chirp went past 2 pi, not enough when it ended below (undetermined); a
    seed number inside the excluded range disagrees."""
    req = {"value": 2 * math.pi, "relation": ">", "text": "Table 2.1"}
    spec = _spec(kind="chirp_bandwidth", requirement=req, seed=8.3, agree={"abs": 0.126},
                 agree_why="reading")
    row = compare(spec, float("nan"), {"lower_bound": 12.5, "status": "not reached"})
    assert row["requirement_verdict"] == "PASS" and row["seed_verdict"] == "DISAGREES"
    assert row["bounds"] == [12.5, None] and row["status"] == "not reached"
    row = compare(spec, float("nan"), {"lower_bound": 5.0})
    assert row["requirement_verdict"] == "UNDETERMINED" and row["pass"] is None
    assert row["seed_verdict"] == "UNDETERMINED"
    # below the chirp start: an upper bound
    low = _spec(kind="chirp_bandwidth", requirement=req, agree={"below": 0.063},
                agree_why="'lower than 0.063'")
    row = compare(low, float("nan"), {"upper_bound": 0.9})
    assert row["requirement_verdict"] == "FAIL" and row["seed_verdict"] == "UNDETERMINED"
    assert compare(low, float("nan"), {"upper_bound": 0.05})["seed_verdict"] == "AGREES"


# ---- the loader enforces the rule ----------------------------------------------------------


def test_the_loader_refuses_verdicts_that_hide_a_sign_or_lack_a_reason() -> None:
    raw = scenario_toml("thesis.sensorless_torque")
    base = {"kind": "mean", "expr": "plant.tau_vsm"}
    raw["metrics"] = [
        {**base, "key": "a", "absolute": True, "seed": 1.0, "agree": {"abs": 0.1, "why": "r"}},
        {**base, "key": "b", "seed": 1.0, "agree": {"abs": 0.1}},
        {**base, "key": "c", "scale": -1.0},
        {**base, "key": "d", "agree": {"rel": 0.1, "why": "r"}},
        {**base, "key": "e", "seed": 0.0, "agree": {"above": 1.0, "why": "r"}},
        {**base, "key": "f", "absolute": True,
         "requirement": {"value": 1.0, "relation": "<="}},
        {**base, "key": "g", "requirement": {"value": 1.0, "relation": "<=", "size": True}},
        {**base, "key": "h", "read": "thesis"},
    ]
    with pytest.raises(ScenarioError) as exc:
        build_scenario(raw)
    text = str(exc.value)
    assert text.count("would hide the sign") == 2                    # a and f
    assert "metrics[1]: 'agree' needs 'why'" in text
    assert "'scale' must be positive" in text
    assert "metrics[3]: agree.rel is a tolerance around 'seed', which is missing" in text
    assert "metrics[4]: agree.above is the seed's bound; leave 'seed' out" in text
    assert "requirement: unknown key(s) size" in text
    assert "'read' is for chirp_bandwidth metrics only" in text


def test_every_shipped_agreement_states_its_reason() -> None:
    """The rule applied to every scenario file: each 'agree' says why (the loader refuses it
    otherwise) and none combines 'absolute' with a verdict."""
    from orchestrator.scenarios.definition import load_scenario, scenario_files

    n = 0
    for name in scenario_files():
        for m in load_scenario(name).metrics:
            if m.agree:
                n += 1
                assert m.agree_why.strip(), (name, m.key)
            if m.seed is not None or m.agree or m.requirement:
                assert not m.absolute, (name, m.key)
    assert n > 20


# ---- a broken requirement end to end: metrics.json and the report -------------------------


@pytest.fixture(scope="module")
def broken(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """thesis.sensorless_torque with a link of 1 kg instead of 0.075 kg: the VSM then carries
    the link's own weight too, -tau_vsm and the cuff torque differ by about m_p g l_p sin(theta)
    (1 x 9.82 x 0.2 x sin 0.5 = 0.94 N m), far above the 0.05 N m of section 7.4 and the
    0.04 N m of Table 7.6."""
    root = tmp_path_factory.mktemp("broken")
    out = root / "thesis.sensorless_torque"
    doc = run_scenario("thesis.sensorless_torque", out,
                       overrides=["system.stop=4.0", "plant.m_p=1.0"])
    return root, doc


def test_a_run_that_breaks_its_requirement_shows_fail_in_metrics_json(broken) -> None:
    root, _doc = broken
    saved = json.loads((root / "thesis.sensorless_torque" / "metrics.json").read_text())
    row = next(r for r in saved["comparison"]["rows"] if r["key"] == "tau_error_nm")
    assert row["ours"] > 0.3                      # the physics above: ~ 1 N m, not ~ 0.04
    assert row["requirement_verdict"] == "FAIL" and row["pass"] is False
    assert row["seed_verdict"] == "DISAGREES" and row["agrees"] is False
    assert "printed resolution" in row["agree_why"]


def test_the_report_marks_the_failing_verdicts(broken, tmp_path: Path) -> None:
    from orchestrator.scenarios.report import write_report

    root, _ = broken
    text = write_report(root, tmp_path / "site").read_text()
    m = re.search(r'<tr id="thesis\.sensorless_torque\.tau_error_nm">(.*?)</tr>', text, re.DOTALL)
    assert m, "the metric's row is in the report"
    cells = re.findall(r'<td class="(\w+)">(DISAGREES|FAIL)', m.group(1))
    assert ("fail", "DISAGREES") in cells and ("fail", "FAIL") in cells
    # and the summary line of the scenario is marked too
    assert re.search(r'<td class="fail">0/\d+ requirements met, <b>1 FAIL</b>', text)


def test_the_report_says_no_seed_value_and_not_reached(tmp_path: Path) -> None:
    """Rows written by compare() for a figure-only seed and a chirp that ended before -3 dB."""
    from orchestrator.scenarios.report import write_report

    rows = [compare(_spec(key="adv", seed_text="Fig. 5.7 (no number)"), 0.1),
            compare(_spec(key="bw", kind="chirp_bandwidth", unit="rad/s",
                          requirement={"value": 6.28, "relation": ">"}),
                    float("nan"), {"lower_bound": 3.0, "status": "not reached within the "
                                   "chirp: no cycle below -3 dB up to 3 rad/s"})]
    d = tmp_path / "res" / "x"
    d.mkdir(parents=True)
    doc = {"metrics": {}, "comparison": {"name": "x", "title": "t", "source": "s",
                                         "rows": rows, "figures": [], "runs": ["main"]}}
    (d / "metrics.json").write_text(json.dumps(doc, default=str))
    text = write_report(tmp_path / "res").read_text()
    adv = re.search(r'<tr id="x\.adv">(.*?)</tr>', text, re.DOTALL).group(1)
    assert '<td class="na">no seed value</td>' in adv and 'class="fail"' not in adv
    bw = re.search(r'<tr id="x\.bw">(.*?)</tr>', text, re.DOTALL).group(1)
    assert "not reached within the chirp" in bw and '<td class="undetermined">UNDETERMINED' in bw


# ---- the chirp bandwidth against analytic systems -----------------------------------------


def _chirp(f0: float, f1: float, dur: float, amp: float = 1.0, bias: float = 1.0,
           dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    t = np.arange(0.0, dur, dt)
    return t, bias + amp * np.sin(2 * np.pi * (f0 * t + 0.5 * (f1 - f0) / dur * t**2))


def _respond(num: list[float], den: list[float], t: np.ndarray, ref: np.ndarray,
             bias: float = 1.0) -> np.ndarray:
    from scipy import signal

    _, y, _ = signal.lsim((num, den), ref - bias, t)
    return y + bias


def test_chirp_bandwidth_of_an_underdamped_second_order_system() -> None:
    """G = wn^2/(s^2 + 2 zeta wn s + wn^2), zeta = 0.3: a resonance peak of
    1/(2 zeta sqrt(1 - zeta^2)) = 1.75 first, then |G| = 1/sqrt(2) at
    w_b = wn sqrt(1 - 2 zeta^2 + sqrt((1 - 2 zeta^2)^2 + 1)) = 1.488 wn. The reading must step
    over the peak and find w_b to the chirp's frequency resolution; simulated with scipy."""
    wn, zeta = 3.0, 0.3
    a = 1 - 2 * zeta**2
    wb = wn * math.sqrt(a + math.sqrt(a * a + 1))
    f0, f1, dur = 0.02, 1.2, 600.0
    t, ref = _chirp(f0, f1, dur)
    y = _respond([wn**2], [1.0, 2 * zeta * wn, wn**2], t, ref)
    res = chirp_bandwidth(t, y, ref, Chirp(f0, f1, dur, amplitude=1.0, bias=1.0))
    assert res["status"] == 1.0 and math.isnan(res["bound_rad_s"])
    # one reference cycle at wb spans d(w) = 2 pi (f1 - f0)/dur x (2 pi/wb); quasi-steady lag
    dw = 2 * np.pi * (f1 - f0) / dur * (2 * np.pi / wb)
    assert abs(res["bandwidth_rad_s"] - wb) <= 2 * dw + 0.02 * wb
    assert res["thesis_rule_rad_s"] == res["bandwidth_rad_s"]


@pytest.mark.parametrize("wc", [2.0, 5.0])
def test_chirp_bandwidth_of_a_first_order_lag(wc: float) -> None:
    """1/(1 + s/wc): |G| = 1/sqrt(1 + (w/wc)^2) reaches 0.708 at w = wc."""
    f0, f1, dur = 0.01, 2.0, 200.0
    t, ref = _chirp(f0, f1, dur)
    y = _respond([1.0], [1.0 / wc, 1.0], t, ref)
    res = chirp_bandwidth(t, y, ref, Chirp(f0, f1, dur, amplitude=1.0, bias=1.0))
    assert res["status"] == 1.0
    df = 2 * np.pi * (f1 - f0) / dur * (2 * np.pi / wc)
    assert abs(res["bandwidth_rad_s"] - wc) <= 2 * df + 0.02 * wc


def test_chirp_bandwidth_not_reached_within_the_chirp_is_nan_with_a_lower_bound() -> None:
    """The same lag with wc = 5 rad/s and a chirp that ends at 2 pi x 0.5 = 3.14 rad/s (|G| =
    0.85 there): no -3 dB point; NaN, status 0, and a lower bound just below the chirp's end -
    never the end frequency passed off as the bandwidth."""
    f0, f1, dur = 0.01, 0.5, 100.0
    t, ref = _chirp(f0, f1, dur)
    y = _respond([1.0], [1.0 / 5.0, 1.0], t, ref)
    res = chirp_bandwidth(t, y, ref, Chirp(f0, f1, dur, amplitude=1.0, bias=1.0))
    assert math.isnan(res["bandwidth_rad_s"]) and res["status"] == 0.0
    assert 0.95 * 2 * np.pi * f1 < res["bound_rad_s"] <= 2 * np.pi * f1 < 5.0
    # the thesis' fallback (section 4.3): the frequency of the smallest maximum, near the end
    # here (|G| falls monotonically), with that maximum 1/sqrt(1 + (3.14/5)^2) = 0.85
    assert res["min_peak_rad"] == pytest.approx(1 / math.sqrt(1 + (2 * np.pi * f1 / 5) ** 2),
                                                abs=0.02)
    assert res["thesis_rule_rad_s"] == res["min_peak_frequency_rad_s"]


def test_chirp_bandwidth_below_the_chirp_start_is_an_upper_bound() -> None:
    """A lag with wc = 0.02 rad/s driven from f0 = 0.05 Hz (0.31 rad/s, |G| = 0.06): already the
    first analysed cycle is below -3 dB (the thesis' LQRI at M = 5 kg, 'lower than 0.063
    rad/s'). The reference starts on its bias, so the first complete cycle between upward
    crossings is the second: the bound is the chirp frequency inside it, below the frequency
    at its end (phase 2 x 2 pi: f0 t + k t^2/2 = 2)."""
    f0, f1, dur = 0.05, 0.2, 100.0
    t, ref = _chirp(f0, f1, dur)
    y = _respond([1.0], [1.0 / 0.02, 1.0], t, ref)
    res = chirp_bandwidth(t, y, ref, Chirp(f0, f1, dur, amplitude=1.0, bias=1.0))
    assert math.isnan(res["bandwidth_rad_s"]) and res["status"] == -1.0
    k = (f1 - f0) / dur
    t2 = (-f0 + math.sqrt(f0**2 + 4 * k)) / k
    assert 2 * np.pi * f0 <= res["bound_rad_s"] < 2 * np.pi * (f0 + k * t2)


def test_chirp_bandwidth_thesis_rule_takes_the_smallest_maximum_above_3db() -> None:
    """A dip to 0.9 of the amplitude (above -3 dB) between 40 and 50 s of a followed chirp: the
    thesis' reading picks a cycle in the dip; the -3 dB reading says not reached."""
    f0, f1, dur, amp = 0.01, 1.0, 100.0, 0.8
    t, ref = _chirp(f0, f1, dur, amp)
    env = np.where((t > 40) & (t < 50), 0.9, 1.0)
    res = chirp_bandwidth(t, 1.0 + env * (ref - 1.0), ref,
                          Chirp(f0, f1, dur, amplitude=amp, bias=1.0))
    assert res["status"] == 0.0 and 40.0 < res["min_peak_time_s"] < 50.0
    f_dip = 2 * np.pi * (f0 + (f1 - f0) * res["min_peak_time_s"] / dur)
    assert res["thesis_rule_rad_s"] == pytest.approx(f_dip)


def test_metrics_json_is_strict_json_with_null_for_a_missing_value(tmp_path: Path) -> None:
    """A bandwidth that was not reached is NaN in Python; metrics.json holds null (strict JSON,
    no NaN token) and the row's status says why."""
    from orchestrator.scenarios.run import _finite_or_null

    row = compare(_spec(kind="chirp_bandwidth"), float("nan"), {"status": "not reached"})
    text = json.dumps(_finite_or_null({"rows": [row], "x": [math.inf, 1.0]}), allow_nan=False)
    back = json.loads(text)
    assert back["rows"][0]["ours"] is None and back["rows"][0]["status"] == "not reached"
    assert back["x"] == [None, 1.0]
