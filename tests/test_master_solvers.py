"""The native master's one-step Rosenbrock-W solvers (orchestrator/cosim/native/rosw.c).

- the coefficients in rosw.c satisfy the order conditions of W-methods (Hairer & Wanner,
  Solving ODEs II, IV.7: the Jacobian in W may be any matrix) to order 3 for ROS34PW2 (the 8
  conditions Rang & Angermann list) and 2 for its embedded solution and for the ode23s
  pair, re-derived here from the stage equations; both are L-stable (R(-inf) = 0),
  evaluated from the scalar test equation;
- state events: a bouncing ball (a state re-initialised at every impact) against its closed
  form, impact times and heights, with each solver (a parabola is integrated exactly by
  methods of order >= 2, so what is measured is the event location);
- "auto" picks the one-step method for sampled systems and CVODE for free-running ones;
  an unknown solver is a clear error.

The master's closed-form tests (tests/test_master.py, test_master_events.py) run every
solver too.
"""

from __future__ import annotations

import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from orchestrator.cosim.master import NATIVE_SRC, MasterError, simulate
from orchestrator.cosim.system import SystemDescriptionError, build_system
from tests.models import BuildTestFmus, manifest_text, real_var

ROSW_C = NATIVE_SRC.parent / "rosw.c"


def _c_array(name: str, text: str) -> np.ndarray:
    """The numbers of the initialiser ``.name = {...}`` in rosw.c (ROS34PW2 block)."""
    block = text[text.index("ROSW_ROS34PW2 = {"):text.index("ROSW_ROS23 = {")]
    m = re.search(rf"\.{name} = (\{{\{{.*?\}}\}}|\{{[^{{}}]*\}}),\n", block, re.DOTALL)
    assert m, name
    nums = [float(x) for x in re.findall(r"-?\d+\.\d+(?:e[-+]\d+)?", m.group(1))]
    return np.array(nums)


def test_ros34pw2_coefficients_satisfy_the_w_method_order_conditions() -> None:
    text = ROSW_C.read_text()
    gamma = float(re.search(r"\.gamma = ([-\d.e+]+),", text).group(1))
    alpha = _c_array("alpha", text).reshape(4, 4)
    gam = _c_array("gam", text).reshape(4, 4) + gamma * np.eye(4)   # diagonal gamma
    b, bhat = _c_array("b", text), _c_array("bhat", text)
    one = np.ones(4)
    a_i = alpha @ one                  # stage times
    g_i = gam @ one                    # row sums including the diagonal

    def conditions(w: np.ndarray, order: int) -> list[float]:
        res = [w @ one - 1.0,                          # order 1
               w @ a_i - 0.5, w @ g_i]                 # order 2 (W: the A terms vanish)
        if order >= 3:
            res += [w @ a_i**2 - 1.0 / 3.0, w @ alpha @ a_i - 1.0 / 6.0,
                    w @ alpha @ g_i, w @ gam @ a_i, w @ gam @ g_i]
        return res

    assert max(abs(c) for c in conditions(b, 3)) < 1e-14
    assert max(abs(c) for c in conditions(bhat, 2)) < 1e-14
    assert abs(bhat @ a_i**2 - 1.0 / 3.0) > 1e-3       # the embedded one is of order 2 only
    # stability function R(z) = 1 + z b^T (I - z (alpha + gam))^-1 1; L-stable: R(-inf) = 0
    beta = alpha + gam
    r_inf = 1.0 - b @ np.linalg.solve(beta, one)
    assert abs(r_inf) < 1e-14
    for z in (-1.0, -10.0, -1e3, -1e6, 1j * 5.0 - 0.0):
        r = 1.0 + z * b @ np.linalg.solve(np.eye(4) - z * beta, one)
        assert abs(r) <= 1.0 + 1e-12                   # A-stable on these points


def _ode23s_step(z: complex, d: float, za: complex | None = None) -> complex:
    """One ode23s step on y' = lambda y from y = 1 (h lambda = z) with h times the matrix of
    W equal to za (the exact Jacobian when None, any other value tests the W property)."""
    za = z if za is None else za
    w = 1.0 - d * za
    k1 = z / w                                         # h k1 (f = lambda y)
    f1 = z * (1.0 + 0.5 * k1)                          # h f(y + h/2 k1)
    k2 = (f1 - k1) / w + k1
    return 1.0 + k2


def test_ros23_constants_and_stability() -> None:
    text = ROSW_C.read_text()
    d = float(re.search(r"ROSW_ROS23 = \{.*?\.gamma = ([-\d.e+]+),", text, re.DOTALL).group(1))
    e32 = float(re.search(r"#define ROS23_E32 ([\d.]+)", text).group(1))
    assert d == pytest.approx(1.0 / (2.0 + math.sqrt(2.0)), rel=1e-15)
    assert e32 == pytest.approx(6.0 + math.sqrt(2.0), rel=1e-15)
    # order 2: y_new = e^z + O(z^3), with the exact Jacobian and with another matrix in W
    for za_factor in (None, 3.0, -2.0):
        for z in (1e-2, 1e-3):
            za = None if za_factor is None else za_factor * z
            assert abs(_ode23s_step(z, d, za) - math.exp(z)) < 2.0 * z**3
        if za_factor is not None:                      # and it is not of order 3
            assert abs(_ode23s_step(1e-2, d, za_factor * 1e-2) - math.exp(1e-2)) > 1e-8
    assert abs(_ode23s_step(-1e9, d)) < 1e-8          # L-stable


# ---------------------------------------------------------------------------------------
# state events: the bouncing ball

BALL_C = r"""
#include "model_vars.h"

void model_initialize(ModelData *m) { m->i[I_bounces] = 0; }

int model_validate(const ModelData *m, char *msg, size_t len)
{
    (void)m; (void)msg; (void)len;
    return 0;
}

void model_evaluate(ModelData *m)
{
    m->r[R_der_h] = m->r[R_v];
    m->r[R_der_v] = -m->r[R_g];
    m->r[R_z] = m->r[R_h];
}

bool model_event_update(ModelData *m)
{
    if (m->r[R_h] <= 0.0 && m->r[R_v] < 0.0) {      /* impact: reflect, lose speed */
        m->r[R_v] = -m->r[R_e] * m->r[R_v];
        m->r[R_h] = -m->r[R_h];
        m->i[I_bounces] += 1;
        model_evaluate(m);
        return true;
    }
    model_evaluate(m);
    return false;
}
"""


@pytest.fixture(scope="module")
def ball_fmu(build_test_fmus: BuildTestFmus) -> Path:
    manifest = manifest_text({"name": "MsBall", "description": "bouncing ball (test)",
                              "sources": ["model.c"]}, [
        real_var("h", "output", "height", start=1.0, state=True),
        real_var("der_h", "local", "dh/dt", derivative_of="h"),
        real_var("v", "output", "speed", start=0.0, state=True),
        real_var("der_v", "local", "dv/dt", derivative_of="v"),
        real_var("z", "local", "impact indicator h", event_indicator=True),
        real_var("g", "parameter", "gravity", variability="fixed", start=9.81),
        real_var("e", "parameter", "restitution", variability="fixed", start=0.8),
        {"name": "bounces", "type": "Integer", "causality": "output",
         "variability": "discrete", "description": "impacts so far"},
    ])
    built = build_test_fmus("ball", {"MsBall": {"model.c": BALL_C, "manifest.toml": manifest}})
    return built["MsBall"]["2"]


def _ball_closed_form(t: np.ndarray, h0: float, g: float, e: float) -> tuple[np.ndarray, ...]:
    t1 = math.sqrt(2.0 * h0 / g)
    impacts = [t1]
    for k in range(1, 12):
        impacts.append(impacts[-1] + 2.0 * e**k * g * t1 / g)
    impacts_a = np.array(impacts)
    count = np.searchsorted(impacts_a, t, side="right")
    h = np.empty_like(t)
    for i, (ti, k) in enumerate(zip(t, count)):
        if k == 0:
            h[i] = h0 - 0.5 * g * ti**2
        else:
            v_up = e**k * g * t1
            s = ti - impacts_a[k - 1]
            h[i] = v_up * s - 0.5 * g * s**2
    return h, count, impacts_a


@pytest.mark.parametrize("solver", ["cvode", "ros34pw2", "ros23"])
def test_bouncing_ball_state_events_match_the_closed_form(ball_fmu: Path, solver: str) -> None:
    h0, g, e = 1.0, 9.81, 0.8
    _, _, impacts = _ball_closed_form(np.zeros(1), h0, g, e)
    stop = 0.5 * (impacts[4] + impacts[5])              # five impacts, half-way to the sixth
    sysd: dict[str, Any] = {
        "system": {"stop": float(stop), "output_interval": 1e-3, "rtol": 1e-10,
                   "atol": 1e-12},
        "fmus": {"ball": {"path": str(ball_fmu), "parameters": {"h": h0, "g": g, "e": e}}},
        "record": {"variables": ["ball.h", "ball.bounces"]},
    }
    res = simulate(build_system(sysd), solver=solver)
    h_ref, count_ref, _ = _ball_closed_form(res.time, h0, g, e)
    assert res["ball.bounces"][-1] == 5
    # away from the impact instants the counts agree exactly, the heights to 1e-7
    far = np.min(np.abs(res.time[:, None] - impacts[None, :5]), axis=1) > 2e-6
    np.testing.assert_array_equal(res["ball.bounces"][far], count_ref[far])
    np.testing.assert_allclose(res["ball.h"], h_ref, atol=1e-7)
    assert res.stats["state_events"] >= 5


def test_auto_solver_and_unknown_solver(ball_fmu: Path) -> None:
    free = build_system({"system": {"stop": 0.1},
                         "fmus": {"ball": {"path": str(ball_fmu)}}})
    assert free.solver == "auto" and free.integrator == "cvode"
    with pytest.raises(SystemDescriptionError, match="'solver' must be one of"):
        build_system({"system": {"stop": 0.1, "solver": "euler"},
                      "fmus": {"ball": {"path": str(ball_fmu)}}})
    with pytest.raises(MasterError, match="unknown solver 'euler'"):
        simulate(free, solver="euler")
    fixed = build_system({"system": {"stop": 0.1, "solver": "ros34pw2"},
                          "fmus": {"ball": {"path": str(ball_fmu)}}})
    assert fixed.integrator == "ros34pw2"

