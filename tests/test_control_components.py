"""Sensor conversion, VSM model, payload estimation, gain sets and the output stage of
firmware/control against re-derivations of the thesis equations (not the C's own output)."""

from __future__ import annotations

import ctypes as C
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest
from scipy import signal

from codegen import gains
from tests import control_lib as cl
from tests.project_data import PLANT_MANIFEST, gainset, manifest_starts
from tests.reference import APPENDIX_B_PRINTED, appendix_b_polynomial

lib = cl.load()
F32 = np.float32


def rel(a: float, b: float) -> float:
    return abs(a - b) / max(abs(b), 1e-12)


# ---- sensors (section 6.3, Appendix C) ------------------------------------------------------

def test_default_calibrations_are_the_appendix_c_and_eq_6_6_values() -> None:
    p = cl.exo_params()
    # Appendix C: 1.5201/1000 raw - 3.0754 ; -1802.1/1e6 raw + 2.1791 ; Eq. 6.6 4.626e-5 raw + 0.2458
    expect = {"arm_gain": 1.5201e-3, "arm_offset": -3.0754, "motor_gain": -1802.1e-6,
              "motor_offset": 2.1791, "loadcell_gain": 4.626e-5, "loadcell_offset": 0.2458}
    for k, v in expect.items():
        assert getattr(p, k) == pytest.approx(v, rel=1e-6), k
    # the plant FMU uses the same defaults (its manifest)
    starts = manifest_starts(PLANT_MANIFEST)
    for ours, theirs in [("arm_gain", "arm_enc_gain"), ("arm_offset", "arm_enc_offset"),
                         ("motor_gain", "motor_enc_gain"), ("motor_offset", "motor_enc_offset"),
                         ("loadcell_gain", "loadcell_gain"), ("loadcell_offset", "loadcell_offset")]:
        assert getattr(p, ours) == pytest.approx(starts[theirs], rel=1e-6)


@pytest.mark.parametrize("gain,offset,raw", [(0.001564, -3.131, 2048.0), (-0.001802, 2.179, -1.5e5),
                                             (4.626e-5, 0.2458, -3.0e4)])
def test_calibration_is_linear(gain: float, offset: float, raw: float) -> None:
    cal = cl.Calibration(gain, offset)
    assert lib.sensors_apply_calibration(C.byref(cal), raw) == pytest.approx(gain * raw + offset,
                                                                             rel=1e-6, abs=1e-6)


def test_ewma_matches_first_order_iir() -> None:
    rng = np.random.default_rng(1)
    x = rng.normal(size=300).astype(F32)
    f = cl.Ewma()
    lib.sensors_init_ewma(C.byref(f), 0.1)
    y = np.array([lib.sensors_update_ewma(C.byref(f), float(v)) for v in x])
    # y_k = 0.1 x_k + 0.9 y_{k-1}, y_0 = x_0: lfilter with the initial condition y_{-1} = x_0
    ref, _ = signal.lfilter([0.1], [1.0, -0.9], x.astype(float), zi=[0.9 * x[0]])
    np.testing.assert_allclose(y, ref, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("window", [8, 2])
def test_recursive_average_and_differentiator(window: int) -> None:
    ts = 0.005
    t = np.arange(400) * ts
    x = (0.8 * np.sin(2.0 * t) * (t > 0)).astype(F32)   # x_0 = 0: primed history = zero state
    d = cl.AvgDiff()
    lib.sensors_init_avgdiff(C.byref(d), window)
    avg = C.c_float()
    v, a = [], []
    for xv in x:
        v.append(lib.sensors_update_avgdiff(C.byref(d), float(xv), ts, C.byref(avg)))
        a.append(avg.value)
    # Appendix C: a_k = (x_k + a_{k-1} + ... + a_{k-N+1}) / N  ->  N a_k - sum a_{k-i} = x_k
    den = [float(window)] + [-1.0] * (window - 1)
    a_ref = signal.lfilter([1.0], den, x.astype(float))
    v_ref = np.diff(np.concatenate([[0.0], a_ref])) / ts
    np.testing.assert_allclose(a, a_ref, atol=2e-6)
    np.testing.assert_allclose(v, v_ref, atol=2e-3)
    # unit DC gain: a ramp's derivative converges to the slope
    lib.sensors_init_avgdiff(C.byref(d), window)
    for k in range(300):
        vel = lib.sensors_update_avgdiff(C.byref(d), 0.5 * k * ts, ts, None)
    assert vel == pytest.approx(0.5, rel=1e-3)


# ---- VSM model (Eqs. 4.15, 3.10, 3.11) ------------------------------------------------------

def test_vsm_model_matches_eq_3_10_and_3_11() -> None:
    vp = cl.VsmParams(15.13, 2.319e-16, 1.596, -5.151e-17)
    poly = np.array([15.13, 2.319e-16, 1.596, -5.151e-17])
    stiff = np.array([45.39, 4.6380e-16, 1.596])   # Eq. 3.11 as printed
    for td in np.linspace(-0.7, 0.7, 29):
        assert lib.vsmctl_eval_torque(C.byref(vp), td) == pytest.approx(np.polyval(poly, td),
                                                                         rel=1e-5, abs=1e-6)
        assert lib.vsmctl_eval_stiffness(C.byref(vp), td) == pytest.approx(
            np.polyval(stiff, td), rel=1e-4)
    # Eq. 4.15
    assert lib.vsmctl_compute_deflection(270.0 * 0.6, 0.5, 270.0) == pytest.approx(0.1, rel=1e-5)


# ---- payload (Eq. 4.20, Appendix C) ---------------------------------------------------------

def test_static_payload_estimate_and_guard() -> None:
    g = C.c_int32(-1)
    assert lib.payload_estimate_static(1.2, 0.7, 0.1, 9.0, C.byref(g)) == pytest.approx(
        1.2 / math.sin(0.7), rel=1e-5)
    assert g.value == 0
    # near theta_p = 0 the previous estimate is held instead of dividing by ~0
    assert lib.payload_estimate_static(0.01, 0.05, 0.1, 2.5, C.byref(g)) == pytest.approx(2.5)
    assert g.value == 1


def test_incremental_estimator_converges_to_tau_vsm_over_sin() -> None:
    e = cl.PayloadInc()
    lib.payload_init_incremental(C.byref(e), 0.0)
    theta_p, tau_pay = 1.1, 2.40          # section 7.1 payload with M = 1.1 kg
    tau_vsm = tau_pay * math.sin(theta_p)  # Eq. 4.19 in steady state
    ref = 0.0
    for _ in range(400):
        est = lib.payload_update_incremental(C.byref(e), tau_vsm, theta_p, 0.05)
        ref = ref + 0.05 * (abs(tau_vsm) - abs(ref * math.sin(theta_p)))
        assert est == pytest.approx(ref, rel=1e-4, abs=1e-6)
    assert est == pytest.approx(tau_pay, rel=1e-4)


# ---- gain sets (Appendix B) -----------------------------------------------------------------

def thesis_set() -> gains.GainSet:
    return gainset("thesis_appendix_b")


def test_toml_coefficients_agree_with_appendix_b_as_printed() -> None:
    s = thesis_set()
    for g in s.gains:
        printed = APPENDIX_B_PRINTED[g.name]
        assert len(printed) == len(g.coefficients)
        for a, b in zip(g.coefficients, printed):
            assert a == pytest.approx(b, rel=1e-8, abs=1e-15), g.name


@pytest.mark.parametrize("x,y", [(0.35, 1.596), (2.40, 2.1), (5.0, 8.0), (7.5, 15.0), (9.0, 16.0),
                                 (1.0, 16.4)])   # inside the fitted domain (y <= 16.4)
def test_c_gains_match_appendix_b_polynomials(x: float, y: float) -> None:
    ptr = lib.gainsets_find(1)
    assert ptr
    K = cl.farr([0.0] * 4)
    assert lib.gainsched_eval_gains(ptr, x, y, K) == 0
    for i, name in enumerate(("K1", "K2", "K3", "K4")):
        ref = appendix_b_polynomial(name, APPENDIX_B_PRINTED[name], x, y)
        # float32 evaluation of a polynomial with cancelling terms: relative to the term magnitude
        scale = appendix_b_polynomial(name, [abs(c) for c in APPENDIX_B_PRINTED[name]],
                                      abs(x), abs(y))
        assert abs(K[i] - ref) <= 2e-6 * scale + 1e-9, (name, K[i], ref)


class _Poly(C.Structure):
    """gainsched_poly of gainsched.h (Horner layout)."""
    _fields_ = [("top_x", C.c_int8), ("top_y", C.c_int8 * 8), ("c", (C.c_float * 8) * 8)]


@pytest.mark.parametrize("terms", [
    [(0, 0)],
    [(7, 7), (0, 0)],                                   # highest powers, empty rows between
    [(3, 1), (1, 4), (1, 0), (0, 2)],                   # gaps in x and in y
    [(2, 0), (2, 3), (5, 1)],                           # no constant term, rows 0, 1, 3, 4 empty
    gains.monomials(5, 3),
])
def test_sparse_polynomial_in_horner_layout_matches_the_monomial_sum(terms) -> None:
    rng = np.random.default_rng(len(terms))
    coeffs = tuple(float(c) for c in rng.uniform(-2.0, 2.0, len(terms)))
    g = gains.Gain("K1", "omega_p", "-", tuple(terms), coeffs)
    top_x, top_y, rows = gains.horner_layout(g)
    p = _Poly()
    p.top_x = top_x
    for i in range(8):
        p.top_y[i] = top_y[i]
        for j in range(8):
            p.c[i][j] = rows[i][j] if i < len(rows) else 0.0
    lib.gainsched_eval_poly.restype = C.c_float
    lib.gainsched_eval_poly.argtypes = [C.POINTER(_Poly), C.c_float, C.c_float]
    for x, y in [(0.0, 0.0), (0.7, -1.3), (-1.1, 0.9), (1.05, 1.02)]:
        ref = g.evaluate(x, y)                            # double, monomial by monomial
        scale = sum(abs(c) * abs(x) ** a * abs(y) ** b for c, (a, b) in zip(coeffs, terms))
        assert abs(lib.gainsched_eval_poly(C.byref(p), x, y) - ref) <= 1e-6 * scale + 1e-30


def test_gains_clamp_outside_the_domain() -> None:
    ptr = lib.gainsets_find(1)
    K, Kc = cl.farr([0.0] * 4), cl.farr([0.0] * 4)
    assert lib.gainsched_eval_gains(ptr, 50.0, 0.5, K) == 1
    lib.gainsched_eval_gains(ptr, 9.3, 1.596, Kc)
    assert list(K) == list(Kc)
    # above the fitted stiffness range (16.4 N m/rad, orchestrator/analysis/GAIN_DESIGN.md) the gains are
    # those at its edge, not the extrapolated polynomials (K2 ~ 7e3 A/rad at 39 N m/rad)
    assert lib.gainsched_eval_gains(ptr, 1.0, 39.0, K) == 1
    lib.gainsched_eval_gains(ptr, 1.0, 16.4, Kc)
    assert list(K) == list(Kc)
    assert abs(K[1] - appendix_b_polynomial("K2", APPENDIX_B_PRINTED["K2"], 1.0, 16.4)) < 1e-3
    assert lib.gainsets_find(999) is None


def test_feedforward_gives_zero_steady_state_error_on_the_linear_model() -> None:
    # Linear model Eq. 4.3 with gravity term G and stiffness k; closed loop u = -K x + F ref.
    n, eta, kt = 270.0, 0.65, 0.0281
    beta = eta / n**2
    Jp, Jt, Bv, Bm = 0.0013, 1.5702e-6, 0.012, 1.86e-5
    for G, k in [(0.35, 1.6), (2.4, 3.0), (6.0, 10.0)]:
        K = cl.farr([0.0] * 4)
        lib.gainsched_eval_gains(lib.gainsets_find(1), G, k, K)
        Kv = np.array(list(K), dtype=float)
        F = lib.gainsched_compute_feedforward(K, G, k, n, beta, kt)
        A = np.array([[-Bv / Jp, -(G + k) / Jp, 0.0, k / (Jp * n)],
                      [1.0, 0.0, 0.0, 0.0],
                      [0.0, n * beta * k / Jt, -(Bm + beta * Bv) / Jt, -beta * k / Jt],
                      [0.0, 0.0, 1.0, 0.0]])
        B = np.array([0.0, 0.0, kt / Jt, 0.0])
        Acl = A - np.outer(B, Kv)
        xs = np.linalg.solve(Acl, -B * F * 1.0)    # steady state for theta_ref = 1 rad
        assert xs[1] == pytest.approx(1.0, rel=1e-4)


def test_monomial_order_and_schema_errors(tmp_path: Path) -> None:
    assert gains.monomials(5, 3)[:10] == [(0, 0), (1, 0), (0, 1), (2, 0), (1, 1), (0, 2), (3, 0),
                                          (2, 1), (1, 2), (0, 3)]
    assert len(gains.monomials(5, 3)) == 18 and len(gains.monomials(5, 5)) == 21
    src = (gains.GAINSETS_DIR / "thesis_appendix_b.toml").read_text()
    cases = {
        "coefficients": src.replace("  3.00955479863725, ", "  ", 1),
        "schema": src.replace('schema = "exo-gainset/1"', 'schema = "other"'),
        "state": src.replace('state = "theta_p"', 'state = "theta_m"', 1),
        "x_min < x_max": src.replace("x_max = 9.3", "x_max = -1.0"),
    }
    for needle, text in cases.items():
        d = tmp_path / needle.replace(" ", "_").replace("<", "lt")
        d.mkdir()
        (d / "thesis_appendix_b.toml").write_text(text)
        with pytest.raises(gains.GainSetError, match=needle.split()[0]):
            gains.load_all(d)


def test_generated_header_is_compiled_into_the_library() -> None:
    assert lib.gainsets_count() == len(gains.load_all())


# ---- output stage (Eq. 6.2, Appendix C) -----------------------------------------------------

def duty_reference(u: float, I_max: float = 5.0) -> tuple[int, int, float]:
    """Eq. 6.2 with the 10 % offset, 4095 full scale, truncation and the 4030 clamp."""
    current = min(max(u, -I_max), I_max)
    direction = 1 if current >= 0 else 0
    counts = int((abs(current) / I_max + 0.1) * 4095)
    return min(counts, 4030), direction, current


@pytest.mark.parametrize("u", [0.0, 1e-6, -1e-6, 0.5, -0.5, 2.5, 4.4, 4.5, 4.9, 5.0, 7.0, -12.0])
def test_duty_mapping_edge_cases(u: float) -> None:
    op = cl.OutputParams(5.0, 0.1, 4095.0, 4030.0)
    oc = cl.OutputCommand()
    lib.output_map_current(C.byref(op), u, 1, C.byref(oc))
    counts, direction, current = duty_reference(u)
    assert (oc.duty_counts, oc.dir, oc.enable) == (counts, direction, 1)
    assert oc.i_cmd == pytest.approx(current, rel=1e-6)
    assert oc.duty == pytest.approx(counts / 4095.0, rel=1e-6)
    # the 10 % offset keeps the duty above the ESCON's 1.59 % detection threshold (section 6.1.2)
    assert oc.duty >= 0.0159
    # the clamp at 4030 counts limits the deliverable current to (4030/4095 - 0.1) I_max
    assert abs(oc.i_duty) <= (4030 / 4095 - 0.1) * 5.0 + 1e-5


def test_disabled_and_nan_give_safe_output() -> None:
    op = cl.OutputParams(5.0, 0.1, 4095.0, 4030.0)
    for u, en in [(2.0, 0), (float("nan"), 1), (float("inf"), 1)]:
        oc = cl.OutputCommand()
        lib.output_map_current(C.byref(op), u, en, C.byref(oc))
        assert (oc.enable, oc.i_cmd, oc.duty_counts) == (0, 0.0, int(0.1 * 4095))


# ---- payload estimate near theta_p = 0: Appendix C winds up, the bounded form does not --------

def _appendix_c_update(tau_pay: float, tau_vsm: float, theta_p: float, gain: float) -> float:
    """Appendix C lines 376-377, re-typed: e = |T_vsm| - |T_pay sin(theta_p)|; T_pay += 0.05 e."""
    return tau_pay + gain * (abs(tau_vsm) - abs(tau_pay * math.sin(theta_p)))


def test_appendix_c_incremental_estimate_winds_up_at_theta_p_zero() -> None:
    # 0.43 N m of VSM torque held with the link hanging (theta_p = 0), 5 s at 1 ms: the update
    # integrates |tau_vsm| at 0.05 per sample, 0.05 x 0.43 x 5000 = 107.5 N m (the loose end).
    e = cl.PayloadInc()
    lib.payload_init_incremental(C.byref(e), 0.0)
    ref = 0.0
    for _ in range(5000):
        est = lib.payload_update_incremental(C.byref(e), 0.43, 0.0, 0.05)
        ref = _appendix_c_update(ref, 0.43, 0.0, 0.05)
    assert ref == pytest.approx(0.05 * 0.43 * 5000, rel=1e-9)
    assert est == pytest.approx(ref, rel=1e-4) and est > 100.0
    # and below zero its fixed point is unstable: a negative estimate runs away
    lib.payload_init_incremental(C.byref(e), -1.0)
    for _ in range(200):
        est = lib.payload_update_incremental(C.byref(e), 0.43, 1.0, 0.05)
    assert est < -10.0


def test_bounded_incremental_estimate_is_frozen_where_unobservable_and_clamped() -> None:
    e = cl.PayloadInc()
    frozen = C.c_int32(-1)
    sin_min, tau_max = 0.1, 9.23
    # the same 5 s at theta_p = 0: held at its initial value, flagged
    lib.payload_init_incremental(C.byref(e), 0.35)
    for _ in range(5000):
        est = lib.payload_update_incremental_bounded(C.byref(e), 0.43, 0.0, 0.05, sin_min, tau_max,
                                                     C.byref(frozen))
    assert est == pytest.approx(0.35) and frozen.value == 1
    # just inside the guard (|sin| < 0.1, either sign of theta_p): still frozen
    for th in (0.0999, -0.0999):
        est = lib.payload_update_incremental_bounded(C.byref(e), 2.0, th, 0.05, sin_min, tau_max,
                                                     C.byref(frozen))
        assert est == pytest.approx(0.35) and frozen.value == 1
    # observable: the Appendix C recurrence exactly, converging to Eq. 4.20's tau_vsm / sin
    theta_p, tau_pay = 1.1, 2.40
    ref = 0.35
    for _ in range(400):
        est = lib.payload_update_incremental_bounded(C.byref(e), tau_pay * math.sin(theta_p),
                                                     theta_p, 0.05, sin_min, tau_max,
                                                     C.byref(frozen))
        ref = _appendix_c_update(ref, tau_pay * math.sin(theta_p), theta_p, 0.05)
        assert est == pytest.approx(ref, rel=1e-4) and frozen.value == 0
    assert est == pytest.approx(tau_pay, rel=1e-4)
    # Eq. 4.20's fixed point beyond the schedule's domain (2.69 N m at sin = 0.12 -> 22 N m):
    # clamped to tau_max, not beyond
    for _ in range(5000):
        est = lib.payload_update_incremental_bounded(C.byref(e), 2.69, 0.12, 0.05, sin_min,
                                                     tau_max, C.byref(frozen))
        assert est <= tau_max
    assert 2.69 / math.sin(0.12) > tau_max and est == pytest.approx(tau_max)
    # a magnitude: never below 0 (Appendix C from -1 runs away, see above)
    lib.payload_init_incremental(C.byref(e), -1.0)
    est = lib.payload_update_incremental_bounded(C.byref(e), 0.43, 1.0, 0.05, sin_min, tau_max,
                                                 C.byref(frozen))
    assert est == 0.0


def test_controller_payload_estimate_stays_bounded_with_the_link_hanging() -> None:
    # GS-LQR + constant admittance (incremental estimator) on engineering inputs: link hanging
    # at theta_p = 0 with a VSM deflection that holds 0.43 N m (Eq. 3.10 solved for theta_d).
    p = cl.exo_params(1)
    p.input_units = 1
    c3, c1 = p.vsm_c3, p.vsm_c1

    def deflection(tau: float) -> float:    # the real root of Eq. 3.10 (c2, c0 ~ 0)
        return float(np.real(next(r for r in np.roots([c3, 0.0, c1, -tau]) if abs(r.imag) < 1e-12)))

    theta_d = deflection(0.43)
    sets = [tomllib.loads(f.read_text()) for f in (cl.CONTROL / "gainsets").glob("*.toml")]
    x_max = next(s["scheduling"]["x_max"] for s in sets if s.get("id") == p.gainset_id)
    ctl = cl.Exo(p)
    for _ in range(5000):
        out = ctl.step(cl.ExoInputs(0.0, 0.0, 0.0, 0.0, 270.0 * theta_d, 0.0, 0.0))
    assert out.tau_vsm == pytest.approx(0.43, rel=1e-3)
    assert out.tau_pay_hat == pytest.approx(p.tau_pay_init) and out.status & 0x0004
    # arm at 0.12 rad (observable) with 2.69 N m: Eq. 4.20 asks 22 N m, clamped at x_max
    theta_d = deflection(2.69)
    for _ in range(3000):
        out = ctl.step(cl.ExoInputs(0.0, 0.0, 0.0, 0.12, 270.0 * (0.12 + theta_d), 0.0, 0.0))
    assert out.tau_pay_hat == pytest.approx(x_max, rel=1e-6) and not out.status & 0x0004


def test_feedforward_secant_variant_uses_tau_vsm_over_theta_d() -> None:
    """ff_stiffness = 1: the deflection term of Appendix C's F_pre, n K4 tau_pay / k, takes the
    secant tau_vsm/theta_d = c3 theta_d^2 + c1 of Eq. 3.10 instead of the tangent K_tot = 3 c3
    theta_d^2 + c1 (Eq. 3.11); the gains stay scheduled on the tangent. Default: the tangent."""
    n, beta, k_t = 270.0, 0.65 / 270.0**2, 0.0281
    outs = {}
    for mode in (0, 1):
        p = cl.exo_params(8)         # GS-LQR position control
        p.input_units = 1
        p.ff_stiffness = mode
        ctl = cl.Exo(p)
        for _ in range(20):
            out = ctl.step(cl.ExoInputs(0.0, 0.0, 0.0, 1.0, n * (1.0 + 0.3), 0.0, 1.2))
        outs[mode] = out
    td = outs[0].theta_d
    assert td == pytest.approx(0.3, abs=1e-4)
    tangent, secant = 3 * 15.13 * td**2 + 1.596, 15.13 * td**2 + 1.596
    for mode, k in ((0, tangent), (1, secant)):
        out = outs[mode]
        assert out.k_sched == pytest.approx(tangent, rel=1e-4)      # schedule: tangent in both
        K, x = list(out.K), out.tau_pay_hat
        F = K[1] + K[3] * n * (x / k + 1.0) + n * beta * x / k_t
        assert out.F == pytest.approx(F, rel=1e-4), mode
    assert list(outs[0].K) == pytest.approx(list(outs[1].K), rel=1e-6)
    assert abs(outs[1].F - outs[0].F) > 0.05 * abs(outs[0].F)         # the variants differ
    p = cl.exo_params()
    p.ff_stiffness = 2
    code = lib.exo_params_validate(C.byref(p))
    assert code != 0 and b"ff_stiffness" in lib.exo_params_describe(code)
