"""Admittance filters of firmware/control (thesis Eqs. 5.1, 5.7-5.12) against their transfer
function (scipy.signal), the re-derived Appendix C difference equation and the equations."""

from __future__ import annotations

import ctypes as C
import math

import numpy as np
import pytest
from scipy import signal

from tests import control_lib as cl

lib = cl.load()
TUSTIN, EULER = 0, 1


def run(method: int, M: float, B: float, G: float, u: np.ndarray, ts: float) -> np.ndarray:
    s = cl.AdmState()
    lib.admittance_init(C.byref(s), method, 0.0, 0.0)
    return np.array([lib.admittance_step(C.byref(s), M, B, G, float(v), ts) for v in u])


@pytest.mark.parametrize("M,B,G,ts", [(0.06, 3.0, 1.0, 0.005), (0.01, 2.0, 0.0, 0.001),
                                      (0.001, 5.0, 10.0, 0.005), (0.1, 0.1, 7.0, 0.001)])
def test_tustin_is_the_bilinear_transform_of_eq_5_1(M: float, B: float, G: float, ts: float) -> None:
    rng = np.random.default_rng(3)
    u = rng.normal(size=400)
    num, den, _ = signal.cont2discrete(([1.0], [M, B, G]), ts, method="bilinear")
    ref = signal.lfilter(np.ravel(num), den, u)
    y = run(TUSTIN, M, B, G, u.astype(np.float32), ts)
    np.testing.assert_allclose(y, ref, rtol=2e-3, atol=2e-5 * np.max(np.abs(ref)))
    # impulse response too
    imp = np.zeros(300)
    imp[0] = 1.0
    np.testing.assert_allclose(run(TUSTIN, M, B, G, imp, ts), signal.lfilter(np.ravel(num), den, imp),
                               rtol=2e-3, atol=1e-6)


def test_euler_is_the_appendix_c_difference_equation() -> None:
    M, B, G, ts = 0.06, 3.0, 1.0, 0.005
    u = np.sin(np.arange(500) * 0.03) + 0.5
    th = om = 0.0
    ref = []
    for v in u:   # Appendix C: ddtheta = (t - B dtheta - G theta)/M; dtheta += dd ts; theta += dtheta ts
        acc = (v - B * om - G * th) / M
        om += acc * ts
        th += om * ts
        ref.append(th)
    np.testing.assert_allclose(run(EULER, M, B, G, u, ts), ref, rtol=1e-4, atol=1e-6)


@pytest.mark.parametrize("method", [TUSTIN, EULER])
def test_step_response_converges_to_the_continuous_filter(method: int) -> None:
    M, B, G, ts = 0.06, 3.0, 1.0, 1e-4
    n = 30000
    _, yc = signal.step(signal.lti([1.0], [M, B, G]), T=np.arange(n) * ts)
    y = run(method, M, B, G, np.ones(n), ts)
    # the discrete output at sample k approximates y(t_k) (Tustin) or y(t_{k+1}) (Euler)
    shift = 1 if method == EULER else 0
    np.testing.assert_allclose(y[: n - 1], yc[shift: n - 1 + shift], atol=2e-3 * yc[-1])
    long = run(method, M, B, G, np.ones(30000), 1e-3)   # 30 s = 10 time constants B/G
    assert long[-1] == pytest.approx(1.0 / G, rel=1e-3)  # static gain 1/G_a


def test_tustin_stays_stable_where_euler_diverges() -> None:
    M, B, G, ts = 0.001, 5.0, 1.0, 0.005   # Table 5.1 corner, thesis 5 ms
    u = np.ones(2000)
    assert np.all(np.isfinite(run(TUSTIN, M, B, G, u, ts)))
    _, yc = signal.step(signal.lti([1.0], [M, B, G]), T=[0.0, (len(u) - 1) * ts])
    assert run(TUSTIN, M, B, G, u, ts)[-1] == pytest.approx(yc[-1], rel=1e-2)
    assert not np.isfinite(run(EULER, M, B, G, u, ts)[-1]) or abs(run(EULER, M, B, G, u, ts)[-1]) > 1e6


def test_adaptive_admittance_eq_5_10_example_and_limits() -> None:
    Ma, Ga = C.c_float(), C.c_float()
    Jp, tau_pay = 0.0013 + 4.0 * 0.185**2, 4.0 * 9.82 * 0.185
    # feel half (advantage 0.5): Eq. 5.10 M_a = J_p / 2, G_a = tau_pay / 2
    lib.admittance_adapt_params(0.5, Jp, tau_pay, 0.001, 0.1, 0.0, 10.0, C.byref(Ma), C.byref(Ga))
    assert Ma.value == pytest.approx(Jp / 2, rel=1e-6)
    assert Ga.value == pytest.approx(tau_pay / 2, rel=1e-6)
    # full assistance: M_a clamped to the Table 5.1 lower bound, G_a to 0
    lib.admittance_adapt_params(0.0, Jp, tau_pay, 0.001, 0.1, 0.0, 10.0, C.byref(Ma), C.byref(Ga))
    assert (Ma.value, Ga.value) == (pytest.approx(0.001), 0.0)


@pytest.mark.parametrize("tau_act,tau_pay,k0,Ga,theta", [(0.5, 8.25, 0.73, 1.0, 1.2),
                                                         (-1.0, 3.0, 0.3, 0.0, 0.4),
                                                         (0.0, 2.0, 0.0, 2.0, 2.0)])
def test_modified_interaction_eqs_5_11_5_12(tau_act, tau_pay, k0, Ga, theta) -> None:
    k = k0 + Ga / tau_pay                                   # Eq. 5.12
    ref = tau_act + k * tau_pay * math.sin(theta)           # Eq. 5.11
    assert lib.admittance_modify_interaction(tau_act, tau_pay, k0, Ga, theta) == pytest.approx(
        ref, rel=1e-5, abs=1e-6)


def test_sensorless_estimate_is_the_link_statics() -> None:
    # Eq. 3.14 at rest: tau_vsm + tau_act = tau_arm sin(theta_p)
    tau_arm, theta, tau_vsm = 0.147, 0.9, 0.6
    est = lib.admittance_estimate_interaction(tau_vsm, theta, tau_arm)
    assert est + tau_vsm == pytest.approx(tau_arm * math.sin(theta), rel=1e-5)
    assert lib.admittance_estimate_interaction(tau_vsm, theta, 0.0) == pytest.approx(-tau_vsm)
