"""Scheduled parameter changes ([[events]]) and the native loop's speed options.

- a tunable parameter of a Model Exchange FMU changed at a time between output instants:
  the trajectory against the closed form of x' = -a x + c with c switching at exactly t;
- a tunable parameter of a sampled (CS) controller changed at a sample instant and between
  two: the discrete closed form x_{k+1} = Ad x_k + Bd u_k with the reference switching at
  the first sample at or after the change;
- the loader's errors for bad events (fixed parameter, input, time outside the run, ...);
- the speed options (orchestrator.cosim.master.OPTIONS) against the same closed forms, each option
  alone and all together, and their counters (CVODE): one solver restart per changed sample
  at most, none when the controller's output does not change, Jacobians reused; with the
  Rosenbrock-W solvers no event iteration after a sample that changed only continuous
  inputs.

Test FMUs are built here with codegen (tests/models.py, as in tests/test_master.py).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from orchestrator.cosim.master import ALL_OPTIONS, OPTIONS, simulate
from orchestrator.cosim.system import SystemDescriptionError, build_system
from tests.models import GAIN_C, LIN_C, BuildTestFmus, manifest_text, real_var

BIAS_C = r"""
#include "model_vars.h"

void model_initialize(ModelData *m) { (void)m; }

int model_validate(const ModelData *m, char *msg, size_t len)
{
    (void)m; (void)msg; (void)len;
    return 0;
}

void model_evaluate(ModelData *m)
{
    m->r[R_der_x] = -m->r[R_a] * m->r[R_x] + m->r[R_c];
    m->r[R_y] = m->r[R_x];
}

bool model_event_update(ModelData *m)
{
    model_evaluate(m);
    return false;
}
"""


@pytest.fixture(scope="module")
def fmus(build_test_fmus: BuildTestFmus) -> dict[str, Path]:
    """EvBias: x' = -a x + c (c tunable, a fixed); EvLin: x' = -a x + b u;
    EvGain: u = -K (meas - ref) (ref tunable)."""
    specs = {
        "EvBias": (BIAS_C, "x' = -a x + c (test)", [
            real_var("x", "output", "state x", start=1.0, state=True),
            real_var("der_x", "local", "dx/dt", derivative_of="x"),
            real_var("a", "parameter", "decay rate", variability="fixed", start=1.0),
            real_var("c", "parameter", "bias", variability="tunable", start=0.0),
            real_var("u", "input", "unused input", start=0.0),
            real_var("y", "output", "x", dependencies=["x"]),
        ]),
        "EvLin": (LIN_C, "x' = -a x + b u (test)", [
            real_var("x", "output", "state x", start=1.0, state=True),
            real_var("der_x", "local", "dx/dt", derivative_of="x"),
            real_var("a", "parameter", "decay rate", variability="fixed", start=1.0),
            real_var("b", "parameter", "input gain", variability="fixed", start=1.0),
            real_var("d", "parameter", "feedthrough gain", variability="fixed", start=0.0),
            real_var("u", "input", "input u", start=0.0),
            real_var("y", "output", "x + d u", dependencies=["x", "u"]),
        ]),
        "EvGain": (GAIN_C, "proportional controller (test)", [
            real_var("K", "parameter", "gain", variability="fixed", start=1.0),
            real_var("ref", "parameter", "reference", variability="tunable", start=0.0),
            real_var("meas", "input", "measurement", start=0.0),
            real_var("u", "output", "-K (meas - ref)", dependencies=["meas"]),
        ]),
    }
    built = build_test_fmus("event_fmus", {
        name: {"model.c": code,
               "manifest.toml": manifest_text({"name": name, "description": desc,
                                               "sources": ["model.c"]}, variables)}
        for name, (code, desc, variables) in specs.items()})
    return {name: built[name]["2"] for name in specs}


def _bias_system(fmus: dict, events: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "system": {"stop": 1.0, "output_interval": 0.01, "rtol": 1e-10, "atol": 1e-12},
        "fmus": {"P": {"path": str(fmus["EvBias"]),
                       "parameters": {"a": 3.0, "c": 0.5, "x": 0.2}}},
        "events": events,
        "record": {"variables": ["P.x", "P.c"]},
    }


@pytest.mark.parametrize("options", [0, ALL_OPTIONS])
def test_me_parameter_changes_at_exactly_its_time(fmus: dict, options: int) -> None:
    a, c1, c2, x0, ts = 3.0, 0.5, -1.25, 0.2, 0.3737      # ts between output instants
    sysd = _bias_system(fmus, [{"time": ts, "set": "P.c", "value": c2}])
    res = simulate(build_system(sysd), options=options)
    t = res.time
    # closed form: x = c/a + (x(t_s) - c/a) e^{-a (t - t_s)} on each side of the change
    x_ts = c1 / a + (x0 - c1 / a) * math.exp(-a * ts)
    ref = np.where(t < ts, c1 / a + (x0 - c1 / a) * np.exp(-a * t),
                   c2 / a + (x_ts - c2 / a) * np.exp(-a * (t - ts)))
    np.testing.assert_allclose(res["P.x"], ref, atol=1e-8)
    np.testing.assert_array_equal(res["P.c"], np.where(t < ts, c1, c2))
    assert res.stats["parameter_changes"] == 1
    # a change applied one output step late or early would be off by ~|c2 - c1| * 0.01
    late = np.where(t < ts + 0.01, c1 / a + (x0 - c1 / a) * np.exp(-a * t), ref)
    assert np.abs(res["P.x"] - late).max() > 1e-3


def test_two_changes_in_order_and_cli_config(fmus: dict) -> None:
    a, x0 = 3.0, 0.2
    sysd = _bias_system(fmus, [{"time": 0.7, "set": "P.c", "value": 2.0},
                               {"time": 0.25, "set": "P.c", "value": -1.0}])
    system = build_system(sysd)
    assert [e[0] for e in system.events] == [0.25, 0.7]      # sorted by time
    res = simulate(system)
    t = res.time
    x1 = 0.5 / a + (x0 - 0.5 / a) * math.exp(-a * 0.25)
    x2 = -1.0 / a + (x1 + 1.0 / a) * math.exp(-a * 0.45)
    ref = np.select([t < 0.25, t < 0.7],
                    [0.5 / a + (x0 - 0.5 / a) * np.exp(-a * t),
                     -1.0 / a + (x1 + 1.0 / a) * np.exp(-a * (t - 0.25))],
                    2.0 / a + (x2 - 2.0 / a) * np.exp(-a * (t - 0.7)))
    np.testing.assert_allclose(res["P.x"], ref, atol=1e-8)
    from orchestrator.cosim.master import run_config
    cfg = run_config(system)
    assert cfg["events"] == [{"time": 0.25, "set": "P.c", "value": -1.0},
                             {"time": 0.7, "set": "P.c", "value": 2.0}]


def _sampled(fmus: dict, k_gain: float, events: list[dict[str, Any]]) -> dict[str, Any]:
    return {
        "system": {"stop": 2.0, "output_interval": 0.05, "rtol": 1e-10, "atol": 1e-12},
        "fmus": {"plant": {"path": str(fmus["EvLin"]),
                           "parameters": {"a": 0.8, "b": 2.0, "x": 1.0}},
                 "ctrl": {"path": str(fmus["EvGain"]), "kind": "CS", "period": 0.05,
                          "parameters": {"K": k_gain, "ref": 0.3}}},
        "connections": [{"from": "plant.x", "to": "ctrl.meas"},
                        {"from": "ctrl.u", "to": "plant.u"}],
        "events": events,
        "record": {"variables": ["plant.x", "ctrl.u"]},
    }


def _discrete(n: int, k_gain: float, refs: np.ndarray, a: float = 0.8, b: float = 2.0,
              h: float = 0.05, x0: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    ad = math.exp(-a * h)
    bd = b * (1.0 - ad) / a
    x, u = np.empty(n), np.empty(n)
    x[0] = x0
    for k in range(n):
        u[k] = -k_gain * (x[k] - refs[k])
        if k + 1 < n:
            x[k + 1] = ad * x[k] + bd * u[k]
    return x, u


@pytest.mark.parametrize("solver", ["cvode", "ros23"])
@pytest.mark.parametrize("options", [ALL_OPTIONS, ALL_OPTIONS & ~OPTIONS["sampled_reads"]])
def test_feedthrough_output_read_by_a_sampled_controller(fmus: dict, options: int,
                                                         solver: str) -> None:
    """plant.y = x + d u (not a state, depends on the held input) feeds the controller only:
    with sampled_reads it is read at the sample instants instead of at every right-hand
    side. At sample k the controller sees the input held before it, u_k = -K (x_k + d u_{k-1}
    - ref), x_{k+1} = Ad x_k + Bd u_k (from the u_0 of the initialisation on)."""
    k_gain, d = 1.2, 0.7
    sysd = _sampled(fmus, k_gain, [])
    sysd["fmus"]["plant"]["parameters"]["d"] = d
    sysd["connections"][0] = {"from": "plant.y", "to": "ctrl.meas"}
    res = simulate(build_system(sysd), options=options, solver=solver)
    n = len(res.time)
    ad = math.exp(-0.8 * 0.05)
    bd = 2.0 * (1.0 - ad) / 0.8
    x, u = np.empty(n), np.empty(n)
    x[0], u[0] = 1.0, res["ctrl.u"][0]
    for k in range(1, n):
        x[k] = ad * x[k - 1] + bd * u[k - 1]
        u[k] = -k_gain * (x[k] + d * u[k - 1] - 0.3)
    np.testing.assert_allclose(res["plant.x"], x, atol=1e-8)
    np.testing.assert_allclose(res["ctrl.u"], u, atol=1e-8)


@pytest.mark.parametrize("when, first_k", [(0.5, 10), (0.52, 11)])
def test_cs_parameter_changes_at_its_first_sample(fmus: dict, when: float,
                                                  first_k: int) -> None:
    res = simulate(build_system(_sampled(fmus, 1.2, [
        {"time": when, "set": "ctrl.ref", "value": -0.4}])))
    n = len(res.time)
    refs = np.where(np.arange(n) < first_k, 0.3, -0.4)
    x, u = _discrete(n, 1.2, refs)
    np.testing.assert_allclose(res["plant.x"], x, atol=1e-8)
    np.testing.assert_allclose(res["ctrl.u"], u, atol=1e-8)


def test_event_loader_errors(fmus: dict) -> None:
    def errors(events: Any) -> str:
        with pytest.raises(SystemDescriptionError) as err:
            build_system(_bias_system(fmus, events))
        return str(err.value)

    assert "P.a is not tunable (variability 'fixed')" in errors(
        [{"time": 0.5, "set": "P.a", "value": 1.0}])
    assert "causality mismatch: P.u is a input" in errors(
        [{"time": 0.5, "set": "P.u", "value": 1.0}])
    assert "outside the run" in errors([{"time": 0.0, "set": "P.c", "value": 1.0}])
    assert "outside the run" in errors([{"time": 1.5, "set": "P.c", "value": 1.0}])
    assert "has no variable 'cc'" in errors([{"time": 0.5, "set": "P.cc", "value": 1.0}])
    assert "missing value" in errors([{"time": 0.5, "set": "P.c"}])
    assert "unknown key 'when'" in errors([{"when": 0.5, "time": 0.5, "set": "P.c",
                                            "value": 1.0}])
    assert "type mismatch" in errors([{"time": 0.5, "set": "P.c", "value": "big"}])
    assert "'time' must be a finite number" in errors([{"time": "soon", "set": "P.c",
                                                        "value": 1.0}])
    assert "must be an array of tables" in errors({"time": 0.5})


# ---------------------------------------------------------------------------------------
# the speed options against the closed forms


_OPTION_SETS = [0, *OPTIONS.values(), ALL_OPTIONS]


@pytest.mark.parametrize("options", _OPTION_SETS)
def test_options_keep_the_coupled_linear_closed_form(fmus: dict, options: int) -> None:
    a1, b1, a2, b2 = 0.5, 2.0, 1.5, -3.0
    sysd = {
        "system": {"stop": 2.0, "output_interval": 0.01, "rtol": 1e-9, "atol": 1e-12},
        "fmus": {"A": {"path": str(fmus["EvLin"]), "parameters": {"a": a1, "b": b1, "x": 1.0}},
                 "B": {"path": str(fmus["EvLin"]),
                       "parameters": {"a": a2, "b": b2, "x": -0.5}}},
        "connections": [{"from": "A.x", "to": "B.u"}, {"from": "B.y", "to": "A.u"}],
        "record": {"variables": ["A.x", "B.x"]},
    }
    res = simulate(build_system(sysd), options=options, solver="cvode")
    mat = np.array([[-a1, b1], [b2, -a2]])
    ref = np.array([scipy.linalg.expm(mat * t) @ np.array([1.0, -0.5]) for t in res.time])
    np.testing.assert_allclose(res["A.x"], ref[:, 0], atol=1e-7)
    np.testing.assert_allclose(res["B.x"], ref[:, 1], atol=1e-7)


@pytest.mark.parametrize("options", _OPTION_SETS)
def test_options_keep_the_sampled_closed_form(fmus: dict, options: int) -> None:
    res = simulate(build_system(_sampled(fmus, 1.2, [])), options=options, solver="cvode")
    n = len(res.time)
    x, u = _discrete(n, 1.2, np.full(n, 0.3))
    np.testing.assert_allclose(res["plant.x"], x, atol=1e-8)
    np.testing.assert_allclose(res["ctrl.u"], u, atol=1e-8)
    st = res.stats
    samples = st["cs_steps"]
    if options & OPTIONS["merge_events"]:
        assert st["solver_restarts"] <= samples          # one per sample at most
    else:
        assert st["solver_restarts"] >= 2 * (samples - 1)  # before and after each sample
    if options & OPTIONS["jacobian_cache"]:
        assert st["jacobian_reuses"] > 0
        assert st["jacobian_evaluations"] < st["solver_restarts"]


def test_unchanged_controller_output_needs_no_restart(fmus: dict) -> None:
    """K = 0: the controller's output never changes, so with merge_events the plant is
    integrated in one piece (the closed form is the free decay x0 e^{-a t})."""
    plain = simulate(build_system(_sampled(fmus, 0.0, [])), options=0, solver="cvode")
    fast = simulate(build_system(_sampled(fmus, 0.0, [])), solver="cvode")
    for res in (plain, fast):
        np.testing.assert_allclose(res["plant.x"], np.exp(-0.8 * res.time), atol=1e-8)
    assert fast.stats["solver_restarts"] == 0 and fast.stats["event_iterations"] == 1
    assert plain.stats["solver_restarts"] >= 2 * (plain.stats["cs_steps"] - 1)
    assert fast.stats["rhs_evaluations"] < plain.stats["rhs_evaluations"] / 3


@pytest.mark.parametrize("solver", ["ros34pw2", "ros23"])
@pytest.mark.parametrize("options", [0, ALL_OPTIONS])
def test_rosenbrock_sampled_closed_form_and_skipped_iterations(fmus: dict, solver: str,
                                                              options: int) -> None:
    """The one-step solvers on the sampled closed form; with continuous_inputs (in
    ALL_OPTIONS) a sample that changes only the continuous input u needs no event
    iteration, without it each changed sample has one."""
    system = build_system(_sampled(fmus, 1.2, []))
    assert system.integrator == "ros23"            # "auto" with a sampled CS FMU
    res = simulate(system, options=options, solver=solver)
    n = len(res.time)
    x, u = _discrete(n, 1.2, np.full(n, 0.3))
    np.testing.assert_allclose(res["plant.x"], x, atol=1e-8)
    np.testing.assert_allclose(res["ctrl.u"], u, atol=1e-8)
    st = res.stats
    assert st["solver_restarts"] == 0
    if options & OPTIONS["continuous_inputs"]:
        assert st["skipped_event_iterations"] >= st["cs_steps"] - 2
        assert st["event_iterations"] <= 2
    else:
        assert st["skipped_event_iterations"] == 0
        assert st["event_iterations"] >= st["cs_steps"] - 1


def test_payload_change_of_the_exoskeleton_plant() -> None:
    """thesis.admittance_adaptive's event: M_payload (tunable) 4 kg -> 2 kg at 20 s; on a
    short run of the plant alone the payload gravity torque follows
    tau_pay = (M l_M + m_p l_p) g sin(theta_p) (section 3.2) with M switching at exactly t."""
    from orchestrator.cosim.system import Ref
    from orchestrator.scenarios.definition import load_scenario

    sc = load_scenario("thesis.admittance_adaptive")
    system = build_system(sc.system_raw)
    assert system.events == [(20.0, Ref("plant", "M_payload"), 2.0)]
    ts = 0.1234
    sysd = {
        "system": {"stop": 0.3, "output_interval": 1e-3, "rtol": 1e-8, "atol": 1e-10},
        "fmus": {"plant": {"model": "ExoskeletonPlant",
                           "parameters": {"M_payload": 4.0, "theta_p": 0.5, "init_mode": 0}}},
        "events": [{"time": ts, "set": "plant.M_payload", "value": 2.0}],
        "record": {"variables": ["plant.theta_p", "plant.tau_pay", "plant.M_payload"]},
    }
    res = simulate(build_system(sysd))
    t = res.time
    mass = np.where(t < ts, 4.0, 2.0)
    l_m, m_p, l_p, g = 0.185, 0.07493, 0.2, 9.82           # Table 3.4 (manifest starts)
    np.testing.assert_array_equal(res["plant.M_payload"], mass)
    np.testing.assert_allclose(res["plant.tau_pay"],
                               (mass * l_m + m_p * l_p) * g * np.sin(res["plant.theta_p"]),
                               rtol=1e-12, atol=1e-12)
    assert np.ptp(res["plant.theta_p"]) > 1e-3               # the link moved
