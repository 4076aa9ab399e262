"""Top-level exo_controller_step: parameter validation, safety faults, raw/engineering modes and the
GS-LQR law re-composed from the thesis equations."""

from __future__ import annotations

import ctypes as C
import math

import numpy as np
import pytest

from tests import control_lib as cl
from tests.reference import APPENDIX_B_PRINTED, appendix_b_polynomial

lib = cl.load()
N = 270.0


def eng(theta_p: float, theta_d: float, tau_act: float = 0.0, ref: float = 0.0) -> cl.ExoInputs:
    return cl.ExoInputs(0.0, 0.0, 0.0, theta_p, N * (theta_p + theta_d), tau_act, ref)


def test_every_preset_validates_and_bad_parameters_are_named() -> None:
    for preset in range(1, 9):
        p = cl.exo_params(preset)
        assert lib.exo_params_validate(C.byref(p)) == 0, preset
    assert lib.exo_params_set_preset(C.byref(cl.ExoParams()), 99) == -1
    for field, value, word in [("ts", 0.0, b"ts"), ("I_max", -1.0, b"I_max"),
                               ("gainset_id", 42, b"gainset_id"), ("M_a", float("nan"), b"NaN"),
                               ("advantage", 1.5, b"advantage")]:
        p = cl.exo_params()
        setattr(p, field, value)
        code = lib.exo_params_validate(C.byref(p))
        assert code != 0 and word in lib.exo_params_describe(code), field
        out = cl.Exo(p).step(eng(1.0, 0.0))        # invalid parameters: safe output
        assert out.enable == 0 and out.i_cmd == 0.0 and out.faults & 0x0080


@pytest.mark.parametrize("bad,flag", [
    ({"theta_p": float("nan")}, 0x0001), ({"tau_act": float("inf")}, 0x0001),
    ({"theta_p": 3.5}, 0x0004), ({"theta_m": N * 2.0}, 0x0008), ({"tau_act": 40.0}, 0x0010)])
def test_faults_force_the_safe_state_and_latch(bad: dict, flag: int) -> None:
    p = cl.exo_params()
    p.input_units = 1
    ctl = cl.Exo(p)
    good = eng(1.0, 0.02)
    assert ctl.step(good).enable == 1
    x = eng(1.0, 0.02)
    for k, v in bad.items():
        setattr(x, k, v)
    out = ctl.step(x)
    assert out.faults & flag
    assert (out.enable, out.i_cmd, out.duty_counts) == (0, 0.0, int(0.1 * 4095))
    assert ctl.step(good).enable == 0          # latched until re-initialisation


def test_raw_count_range_fault() -> None:
    ctl = cl.Exo(cl.exo_params())
    out = ctl.step(cl.ExoInputs(5000.0, 0.0, 0.0, 0, 0, 0, 0))
    assert out.faults & 0x0002 and out.enable == 0


def test_raw_mode_equals_engineering_mode_through_the_same_calibration() -> None:
    p_raw, p_eng = cl.exo_params(), cl.exo_params()
    p_eng.input_units = 1
    a, b = cl.Exo(p_raw), cl.Exo(p_eng)
    f = np.float32
    for k in range(50):
        raw = (f(2700 + k), f(-90000 - 3 * k), f(-2000 + 10 * k))
        th_p = f(f(1.5201e-3) * raw[0] + f(-3.0754))
        th_m = f(f(-1.8021e-3) * raw[1] + f(2.1791))
        tau = f(f(4.626e-5) * raw[2] + f(0.2458))
        o1 = a.step(cl.ExoInputs(*map(float, raw), 0, 0, 0, 0))
        o2 = b.step(cl.ExoInputs(0, 0, 0, float(th_p), float(th_m), float(tau), 0))
        assert (o1.duty_counts, o1.dir, o1.u) == (o2.duty_counts, o2.dir, o2.u)


def test_gslqr_law_recomposed_from_the_equations() -> None:
    p = cl.exo_params(8)        # position control, theta_ref external
    p.input_units = 1
    ctl = cl.Exo(p)
    for _ in range(20):
        out = ctl.step(eng(1.0, 0.1, ref=1.2))
    td = out.theta_d
    assert td == pytest.approx(0.1, abs=1e-4)
    assert out.tau_vsm == pytest.approx(15.13 * td**3 + 1.596 * td, rel=1e-4)   # Eq. 3.10
    assert out.k_sched == pytest.approx(45.39 * td**2 + 1.596, rel=1e-4)        # Eq. 3.11
    x, y = out.tau_pay_hat, out.k_sched
    K = [appendix_b_polynomial(n, APPENDIX_B_PRINTED[n], x, y) for n in ("K1", "K2", "K3", "K4")]
    for i in range(4):
        assert out.K[i] == pytest.approx(K[i], rel=1e-3, abs=1e-7)
    beta = 0.65 / N**2
    F = K[1] + K[3] * N * (x / y + 1) + N * beta * x / 0.0281                  # Appendix C F_pre
    assert out.F == pytest.approx(F, rel=1e-3)
    u = -(K[0] * out.omega_p + K[1] * out.theta_p + K[2] * out.omega_m + K[3] * out.theta_m) + F * 1.2
    assert out.u == pytest.approx(u, rel=2e-3, abs=1e-4)
    assert out.i_cmd == pytest.approx(min(max(u, -5.0), 5.0), rel=2e-3, abs=1e-4)


def test_modified_interaction_and_sensorless_paths() -> None:
    p = cl.exo_params(6)        # sensorless + modified interaction
    p.input_units = 1
    out = cl.Exo(p).step(eng(0.9, 0.05, tau_act=3.0))    # the load cell value is ignored
    tau_vsm = 15.13 * 0.05**3 + 1.596 * 0.05
    tau_hat = p.tau_arm * math.sin(0.9) - tau_vsm
    assert out.tau_act == pytest.approx(tau_hat, rel=1e-3)
    tau_b = tau_hat + (p.advantage * p.tau_pay_hand + p.G_a) * math.sin(0.9)   # Eqs. 5.11/5.12
    assert out.tau_adm == pytest.approx(tau_b, rel=1e-3)


def test_lqri_integrates_the_error_trapezoidally() -> None:
    p = cl.exo_params(5)
    p.input_units, p.high_level = 1, 0
    ctl = cl.Exo(p)
    us = [ctl.step(eng(1.0, 0.0, ref=1.1)).u for _ in range(30)]
    # constant state and error 0.1 rad: u grows by -K5 Ts e per sample
    d = np.diff(us[10:])
    assert np.allclose(d, -p.lqri_K[4] * p.ts * 0.1, rtol=1e-2)
