"""EKF of firmware/control (thesis sections 4.3, 6.4) against a float64 Python EKF written from the
model equations (numerical Jacobian, general matrix inverse) on the same data."""

from __future__ import annotations

import ctypes as C

import numpy as np

from tests import control_lib as cl

lib = cl.load()
N_GEAR, ETA, KT = 270.0, 0.65, 0.0281
BETA = ETA / N_GEAR**2
JP, BL, JT, BM = 0.0013, 0.012, 1.5702e-6, 1.86e-5 + BETA * 0.012
TS = 0.001
Q = np.array([1e-2, 1e-8, 1e2, 1e-6, 1e-5, 1e-4])
R = np.array([1e-6, 1e-6])


def f(x: np.ndarray, i: float, tau_act: float) -> np.ndarray:
    """Eqs. 3.12/3.14 (no Coulomb friction), VSM linear in the deflection with stiffness x[5]."""
    wp, thp, wm, thm, tpay, k = x
    tv = k * (thm / N_GEAR - thp)
    return np.array([(tv + tau_act - BL * wp - tpay * np.sin(thp)) / JP, wp,
                     (KT * i - BM * wm - N_GEAR * BETA * tv) / JT, wm, 0.0, 0.0])


def step_model(x, i, tau_act):
    return x + TS * f(x, i, tau_act)


def jacobian(x, i, tau_act):
    J = np.zeros((6, 6))
    for j in range(6):
        h = 1e-6 * max(1.0, abs(x[j]))
        e = np.zeros(6)
        e[j] = h
        J[:, j] = (step_model(x + e, i, tau_act) - step_model(x - e, i, tau_act)) / (2 * h)
    return J


def python_ekf(z, u, tau, x0, p0):
    x, P = x0.copy(), np.diag(p0)
    H = np.zeros((2, 6))
    H[0, 1] = H[1, 3] = 1.0
    out = []
    for k in range(len(z)):
        if k > 0:
            Fm = jacobian(x, u[k - 1], tau[k - 1])
            x = step_model(x, u[k - 1], tau[k - 1])
            P = Fm @ P @ Fm.T + np.diag(Q)
        S = H @ P @ H.T + np.diag(R)
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (z[k] - H @ x)
        P = (np.eye(6) - K @ H) @ P
        P = 0.5 * (P + P.T)
        x[4] = np.clip(x[4], 0.0, 20.0)
        x[5] = np.clip(x[5], 0.5, 60.0)
        out.append(x.copy())
    return np.array(out)


def synthetic_data(n: int = 3000):
    rng = np.random.default_rng(7)
    truth = np.array([0.0, 0.8, 0.0, N_GEAR * 0.9, 2.4, 2.0])   # tau_pay 2.4 N m, k 2 N m/rad
    t = np.arange(n) * TS
    u = 0.3 * np.sin(2 * np.pi * 0.7 * t) + 0.25
    tau = 0.2 * np.sin(2 * np.pi * 0.3 * t)
    xs, z = [], []
    x = truth.copy()
    for k in range(n):
        if k > 0:
            x = step_model(x, u[k - 1], tau[k - 1])
        xs.append(x.copy())
        z.append(x[[1, 3]] + rng.normal(scale=np.sqrt(R)))
    return np.array(xs), np.array(z), u, tau


def c_ekf(z, u, tau, x0, p0):
    p = cl.EkfParams(JP, BL, JT, BM, N_GEAR, BETA, KT, (C.c_float * 6)(*Q), (C.c_float * 2)(*R),
                     20.0, 0.5, 60.0)
    s = cl.EkfState()
    lib.ekf_init(C.byref(s), cl.farr(x0), cl.farr(p0))
    out = []
    for k in range(len(z)):
        if k > 0:
            lib.ekf_predict(C.byref(s), C.byref(p), u[k - 1], tau[k - 1], TS)
        assert lib.ekf_update(C.byref(s), C.byref(p), z[k][0], z[k][1]) == 0
        assert lib.ekf_check_health(C.byref(s)) == 1
        out.append(list(s.x))
    return np.array(out)


def test_c_ekf_matches_python_ekf_and_tracks_the_truth() -> None:
    xs, z, u, tau = synthetic_data()
    x0 = np.array([0.0, z[0][0], 0.0, z[0][1], 0.5, 1.596])
    p0 = np.array([1.0, 1e-4, 1e2, 1e-2, 1.0, 1.0])
    py = python_ekf(z, u, tau, x0, p0)
    cc = c_ekf(z, u, tau, x0, p0)
    # same filter in float32 vs float64: states and parameters agree to float tolerance
    scale = np.array([1.0, 0.1, 100.0, 10.0, 1.0, 1.0])
    err = np.max(np.abs(cc - py) / scale, axis=0)
    assert np.all(err < 2e-2), err
    # and the estimates converge to the simulated payload and stiffness
    assert abs(cc[-1, 4] - 2.4) < 0.1 * 2.4
    assert abs(cc[-1, 5] - 2.0) < 0.1 * 2.0
    assert np.max(np.abs(cc[-500:, 1] - xs[-500:, 1])) < 5e-3
