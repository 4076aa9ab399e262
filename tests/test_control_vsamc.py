"""VSA-MC controllers of firmware/control (VSA-MC Eqs. 6-11, 13-38) against the paper's equations
and closed-loop behaviour on the plant of Eq. 12 simulated here in Python."""

from __future__ import annotations

import ctypes as C
import math

import numpy as np
import pytest

from tests import control_lib as cl

lib = cl.load()
NP, TMAX_A, A, DMAX, RS = 36.0, 116.4, 0.003, 0.0034633, 6283.185307
M, B, MGL = 0.25, 0.3, 2.0 * 9.81 * 0.3


def coupler() -> cl.Coupler:
    return cl.Coupler(NP, TMAX_A, A, DMAX, RS, -0.5, 0.0, 1.5, 0.0)


def K_ref(phi: float, sigma: float) -> float:
    """Eqs. 6-9, 28."""
    delta = min(max(sigma / RS, 0.0), DMAX)
    tmax = TMAX_A * A**3 / (A + delta) ** 3
    pb = NP * phi / (2 * math.pi)
    return tmax * (-0.5 * pb**3 + 1.5 * pb)


def test_elastic_torque_and_stiffness_eqs_6_to_11() -> None:
    c = coupler()
    e = cl.Elastic()
    for phi in np.linspace(-0.15, 0.15, 13):
        for sigma in (0.0, 5.0, 12.0):
            lib.vsamc_eval_elastic(C.byref(c), phi, sigma, C.byref(e))
            assert e.K == pytest.approx(K_ref(phi, sigma), rel=1e-5, abs=1e-4)
            h = 1e-5
            assert e.psi == pytest.approx((K_ref(phi + h, sigma) - K_ref(phi - h, sigma)) / (2 * h),
                                          rel=1e-3)
            if sigma > 0:
                ds = (K_ref(phi, sigma + 1e-3) - K_ref(phi, sigma - 1e-3)) / 2e-3
                assert e.dK_dsigma == pytest.approx(ds, rel=1e-3, abs=1e-3)
            out = C.c_float()
            assert lib.vsamc_invert_elastic(C.byref(c), e.K, sigma, C.byref(out)) == 0
            assert out.value == pytest.approx(phi, abs=2e-6)
    # S0 spans Table 1's 1000 .. 100 N m/rad over the screw travel
    assert lib.vsamc_eval_stiffness0(C.byref(c), 0.0) == pytest.approx(1000.0, rel=2e-3)
    assert lib.vsamc_eval_stiffness0(C.byref(c), DMAX * RS) == pytest.approx(100.0, rel=2e-3)


@pytest.mark.parametrize("sign", [1.0, -1.0])
@pytest.mark.parametrize("sigma", [0.0, 12.0])
def test_inversion_beyond_the_coupler_range_saturates_where_psi_is_positive(sign: float,
                                                                          sigma: float) -> None:
    """A torque above what the coupler reaches at 95 % deflection returns phi_bar = +-0.95
    (flag 1), where psi = dK/dphi = tau_max 1.5 (1 - phi_bar^2) n / (2 pi) > 0; just inside,
    the inversion is exact (flag 0)."""
    c, out, e = coupler(), C.c_float(), cl.Elastic()
    edge = sign * 0.95 * 2 * math.pi / NP
    for tau in (sign * 1e4, K_ref(sign * 2 * math.pi / NP, sigma), K_ref(edge, sigma) * 1.001):
        assert lib.vsamc_invert_elastic(C.byref(c), tau, sigma, C.byref(out)) == 1
        assert out.value == pytest.approx(edge, rel=1e-6)
        lib.vsamc_eval_elastic(C.byref(c), out.value, sigma, C.byref(e))
        delta = min(max(sigma / RS, 0.0), DMAX)
        psi_ref = TMAX_A * A**3 / (A + delta) ** 3 * 1.5 * (1 - 0.95**2) * NP / (2 * math.pi)
        assert e.psi == pytest.approx(psi_ref, rel=1e-4) and e.psi > 0
    inside = sign * 0.94 * 2 * math.pi / NP
    assert lib.vsamc_invert_elastic(C.byref(c), K_ref(inside, sigma), sigma, C.byref(out)) == 0
    assert out.value == pytest.approx(inside, abs=2e-6)


def test_esp_demand_beyond_the_coupler_range_stays_finite() -> None:
    """A link speed error of 30 rad/s asks (Eq. 14, D dq) for ~950 N m of elastic torque, far
    beyond the coupler's 116 N m: phi2 saturates, the law's outputs stay finite (before, phi2
    at 100 % made psi2 = 0 and eta' infinite, which latched the controller off)."""
    r = esp_tau(cl.Signals(0.0, 30.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    assert r.saturated == 1 and r.psi2 > 0
    assert all(math.isfinite(v) for v in (r.tau_m, r.eta, r.deta))


def esp_tau(sig: cl.Signals, Kp=1000.0) -> cl.EspResult:
    r = cl.EspResult()
    p = cl.EspParams(M, B, MGL, Kp, 1.0, 1.0)
    lib.vsamc_compute_esp(C.byref(coupler()), C.byref(p), C.byref(sig), C.byref(r))
    return r


def test_esp_gains_and_static_equilibrium() -> None:
    q = 0.3
    # find the motor angle that holds the link statically: K(theta - q) = g(q)
    phi = C.c_float()
    lib.vsamc_invert_elastic(C.byref(coupler()), MGL * math.sin(q), 0.0, C.byref(phi))
    r = esp_tau(cl.Signals(q, 0.0, q + phi.value, 0.0, 0.0, 0.0, q, 0.0, 0.0))
    assert r.tau_m == pytest.approx(MGL * math.sin(q), rel=1e-4)    # motor holds the spring
    assert r.eta == pytest.approx(0.0, abs=1e-6)
    S = 1000.0 * (1 - 0.0)
    assert r.K_D == pytest.approx(2 * math.sqrt(B * (1000.0 + S)), rel=2e-3)    # Eq. 26
    assert r.D == pytest.approx(2 * math.sqrt(M * S), rel=2e-3)                 # Eq. 27


def simulate(controller, t_end: float, ts: float = 1e-3, sub: int = 10, tau_ext: float = 0.0):
    """Eq. 12 plant (RK4, sub-steps) with the controller sampled every ts (zero-order hold)."""
    x = np.zeros(4)   # q, dq, theta, dtheta

    def rhs(x, tau):
        k = K_ref(x[2] - x[0], 0.0)
        return np.array([x[1], (k - MGL * math.sin(x[0]) + tau_ext) / M, x[3], (tau - k) / B])

    hist = []
    for k in range(round(t_end / ts)):
        tau = controller(k * ts, x)
        h = ts / sub
        for _ in range(sub):
            k1 = rhs(x, tau)
            k2 = rhs(x + 0.5 * h * k1, tau)
            k3 = rhs(x + 0.5 * h * k2, tau)
            k4 = rhs(x + h * k3, tau)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        hist.append(x.copy())
    return np.array(hist)


def test_esp_regulation_step_settles_without_overshoot() -> None:
    qd = math.pi / 18   # VSA-MC step task

    def ctl(t, x):
        return esp_tau(cl.Signals(x[0], x[1], x[2], x[3], 0.0, 0.0, qd, 0.0, 0.0)).tau_m

    h = simulate(ctl, 1.5)
    assert abs(h[-1, 0] - qd) < 1e-3
    assert np.max(h[:, 0]) < qd * 1.05


def test_esp_tracks_the_quintic_trajectory() -> None:
    q, dq, ddq = C.c_float(), C.c_float(), C.c_float()

    def traj(t):
        lib.vsamc_eval_quintic(t, 0.05, 1.0, 0.0, math.pi / 18, C.byref(q), C.byref(dq),
                               C.byref(ddq))
        return q.value, dq.value, ddq.value

    def ctl(t, x):
        qd, dqd, ddqd = traj(t)
        return esp_tau(cl.Signals(x[0], x[1], x[2], x[3], 0.0, 0.0, qd, dqd, ddqd)).tau_m

    h = simulate(ctl, 1.3)
    t = np.arange(1, len(h) + 1) * 1e-3
    err = np.array([h[i, 0] - traj(t[i])[0] for i in range(len(h))])
    assert np.max(np.abs(err)) < 0.1 * math.pi / 18
    assert abs(err[-1]) < 2e-3


def test_quintic_boundary_conditions() -> None:
    q, dq, ddq = C.c_float(), C.c_float(), C.c_float()
    vals = []
    for t in (0.0, 0.05, 0.55, 1.05, 2.0):
        lib.vsamc_eval_quintic(t, 0.05, 1.0, 0.1, 0.3, C.byref(q), C.byref(dq), C.byref(ddq))
        vals.append((q.value, dq.value, ddq.value))
    assert vals[0] == (pytest.approx(0.1), 0.0, 0.0)
    assert vals[2][0] == pytest.approx(0.2, rel=1e-5)           # midpoint by symmetry
    assert vals[2][1] == pytest.approx(0.2 * 1.875, rel=1e-5)   # peak speed 15/8 h/T
    assert vals[4] == (pytest.approx(0.3), 0.0, 0.0)


def test_espi_has_the_virtual_stiffness_under_external_torque() -> None:
    KP, KD, Deta, tau_ext, qd = 200.0, 20.0, 30.0, 5.0, 0.2

    def ctl(t, x):
        r = cl.EspiResult()
        p = cl.EspiParams(M, B, MGL, KP, KD, Deta)
        s = cl.Signals(x[0], x[1], x[2], x[3], 0.0, 0.0, qd, 0.0, 0.0)
        lib.vsamc_compute_espi(C.byref(coupler()), C.byref(p), C.byref(s), C.byref(r))
        return r.tau_m

    h = simulate(ctl, 4.0, tau_ext=tau_ext)
    # Eqs. 32/33 at rest give K_q (q - q_d) = tau_ext.  The controller takes q'' from the model
    # (Eq. 12 without tau_ext, needed for stability, see vsamc.h), which reads the unmodelled
    # tau_ext as an acceleration -tau_ext/M; at rest that softens the virtual spring to
    # K_q / (1 + (D_eta K_D + B K_q) / (K_e M)).
    Ke = TMAX_A * 1.5 * NP / (2 * math.pi)
    soft = 1.0 + (Deta * KD + B * KP) / (Ke * M)
    assert h[-1, 0] - qd == pytest.approx(tau_ext / KP * soft, rel=2e-2)
    assert np.max(np.abs(h[-200:, 1])) < 1e-3   # at rest


def test_stiffness_pd_eqs_28_to_31() -> None:
    c = coupler()
    sp = cl.StiffnessParams(1e-5, 0.05, 1.0)
    sd, lim = C.c_float(), C.c_int32()
    S_d = 400.0
    t0 = lib.vsamc_compute_stiffness_pd(C.byref(c), C.byref(sp), S_d, 0.0, 0.0, C.byref(sd),
                                        C.byref(lim))
    delta = sd.value / RS
    S = TMAX_A * 1.5 * NP / (2 * math.pi) * (A / (A + delta)) ** 3   # Eqs. 9, 11, zero deflection
    assert S == pytest.approx(S_d, rel=1e-4) and lim.value == 0
    KPs = 1e-5 / 0.05**2                  # Eq. 30
    KDs = 2 * 1.0 * 0.05 * KPs            # Eq. 31
    assert t0 == pytest.approx(KPs * sd.value, rel=1e-5)
    t1 = lib.vsamc_compute_stiffness_pd(C.byref(c), C.byref(sp), S_d, 1.0, 2.0, C.byref(sd),
                                        C.byref(lim))
    assert t1 == pytest.approx(KPs * (sd.value - 1.0) - KDs * 2.0, rel=1e-5)
    lib.vsamc_compute_stiffness_pd(C.byref(c), C.byref(sp), 5000.0, 0.0, 0.0, C.byref(sd),
                                   C.byref(lim))
    assert lim.value == 1 and sd.value == 0.0


def test_top_level_faults_and_safe_state() -> None:
    p = cl.vsamc_params()
    assert load_ok(p)
    v = cl.Vsamc(p)
    good = cl.VsamcInputs(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.1, 0.0, 0.0, 500.0)
    out = v.step(good)
    assert out.enable == 1 and out.faults == 0 and out.tau_m != 0.0
    bad = cl.VsamcInputs(*[getattr(good, f[0]) for f in good._fields_])
    bad.theta = 0.2   # phi_bar = 36*0.2/(2 pi) > 1: push-through
    out = v.step(bad)
    assert out.faults & 0x0200 and out.enable == 0 and out.tau_m == 0.0
    v2 = cl.Vsamc(p)
    bad.theta, bad.dq = 0.0, float("nan")
    out = v2.step(bad)
    assert out.faults & 0x0001 and out.tau_m == 0.0 and out.tau_sigma == 0.0
    out = v2.step(good)                       # latched
    assert out.enable == 0
    p.K_p = -1.0
    code = cl.load().vsamc_params_validate(C.byref(p))
    assert code != 0 and b"K_p" in cl.load().vsamc_params_describe(code)


def load_ok(p: cl.VsamcParams) -> bool:
    return cl.load().vsamc_params_validate(C.byref(p)) == 0
