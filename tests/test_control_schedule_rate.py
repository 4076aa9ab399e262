"""exo_params.gain_update_every: the GS-LQR gain schedule evaluated one polynomial per sample in
rotation (firmware/control/exo_controller.h), checked against the Appendix B polynomials
evaluated in Python at the scheduling point of the sample on which each gain was due."""

from __future__ import annotations

import math

import pytest

from tests import control_lib as cl
from tests.reference import APPENDIX_B_PRINTED, appendix_b_polynomial

lib = cl.load()
N = 270.0
NAMES = ("K1", "K2", "K3", "K4")


def _run(every: int, steps: int = 23) -> list:
    p = cl.exo_params(1)        # GS-LQR + constant admittance, incremental payload estimator
    p.input_units = 1
    p.gain_update_every = every
    ctl = cl.Exo(p)
    outs = []
    for k in range(steps):
        # the scheduling point moves every sample (deflection -> stiffness, payload estimate)
        theta_p = 0.6 + 0.4 * math.sin(0.3 * k)
        theta_d = 0.05 + 0.04 * math.sin(0.7 * k)
        o = ctl.step(cl.ExoInputs(0.0, 0.0, 0.0, theta_p, N * (theta_p + theta_d), 0.1, 0.0))
        outs.append((o.tau_pay_hat, o.k_sched, list(o.K), o.F, o.status))
    return outs


def _poly(name: str, x: float, y: float) -> float:
    return appendix_b_polynomial(name, APPENDIX_B_PRINTED[name], x, y)


@pytest.mark.parametrize("every", [1, 3, 4, 10])
def test_each_gain_is_the_polynomial_at_the_sample_it_was_due(every: int) -> None:
    outs = _run(every)
    beta = 0.65 / N**2
    for k, (_x, _y, K, F, _status) in enumerate(outs):
        for i, name in enumerate(NAMES):
            # due at k' = 0 (first sample: all four) and at every k' with k' mod N == i mod N
            due = max(j for j in range(k + 1) if j == 0 or j % every == i % every)
            xs, ys = outs[due][0], outs[due][1]
            ref = _poly(name, xs, ys)
            scale = appendix_b_polynomial(name, [abs(c) for c in APPENDIX_B_PRINTED[name]], xs, ys)
            assert abs(K[i] - ref) <= 2e-6 * scale + 1e-9, (every, k, name, due)
        # F (Appendix C) is re-computed with K4, at K4's scheduling point, from the gains held then
        due4 = max(j for j in range(k + 1) if j == 0 or j % every == 3 % every)
        x4, y4, K4 = outs[due4][0], outs[due4][1], outs[due4][2]  # the gains held then
        F_ref = K4[1] + K4[3] * N * (x4 / y4 + 1) + N * beta * x4 / 0.0281
        assert F == pytest.approx(F_ref, rel=1e-4), (every, k)
    if every > 1:  # the hold is real: some gain differs from the per-sample evaluation
        per_sample = _run(1)
        assert any(a[2] != b[2] for a, b in zip(outs, per_sample))


def test_rate_parameter_is_validated_and_named() -> None:
    for bad in (0, -1, 1001):
        p = cl.exo_params(1)
        p.gain_update_every = bad
        code = lib.exo_params_validate(p)
        assert code != 0
        assert b"gain_update_every" in lib.exo_params_describe(code)
    p = cl.exo_params(1)
    assert p.gain_update_every == 1 and lib.exo_params_validate(p) == 0
