"""The thesis-equation reproduction (orchestrator/analysis/thesis_matrices.py) against Eq. 5.3 written out
here, the FMU-based engine, and the low-level loop of Eq. 4.3 re-derived in the test."""

from __future__ import annotations

import numpy as np
import pytest

from orchestrator.analysis import stability as st
from orchestrator.analysis import thesis_matrices as th
from tests.project_data import gainset

# Table 3.4 / Appendix C values, typed here independently of the manifest
N, J_TOT, B_M, B_VSM, ETA_WG, ETA_G = 270.0, 1.5702e-6, 1.86e-5, 0.012, 0.19, 0.65
J_P, M_P, L_P, L_M, G, K_T = 0.0013, 0.07493, 0.2, 0.185, 9.82, 0.0281
BETA = 1.0 / (ETA_WG * N**2)   # default reading: Eq. 3.13 divides (Table 3.4's J_tot)
BETA_OLD = ETA_G / N**2        # the reading before issue 12 (Appendix C's line)
BETA_C = ETA_G / N**2          # the firmware's feed-forward constant


def _gains(x: float, k: float, clamp: bool = True) -> np.ndarray:
    gs = gainset(1)
    return np.array(gs.evaluate(x, k, clamp=clamp))


@pytest.mark.parametrize("variant,beta", [(th.PRINTED, BETA), (th.PRINTED_MULTIPLYING, BETA_OLD)])
def test_printed_matrix_is_eq_5_3_term_by_term(variant: th.Variant, beta: float) -> None:
    """Eq. 5.3 with one beta throughout: 1/(eta_wg n^2) (default) or eta_g/n^2 (old)."""
    BETA = beta
    M, k, M_a, B_a, G_a = 2.0, 5.0, 0.06, 3.0, 1.0
    p = st._arrays({"M": M, "k_L": k, "M_a": M_a, "B_a": B_a, "G_a": G_a,
                    "m_h": 0.0, "b_h": 0.0, "k_h": 0.0})
    A = th.closed_loop("exo_payload", p, variant)[0]
    tau_pay = M * G * L_M                 # Eq. 5.3 row 1: tau_pay + k_L (no m_p l_p g)
    x = tau_pay + M_P * L_P * G           # scheduling point: the estimate of Eq. 4.20
    K1, K2, K3, K4 = _gains(x, k)
    F = K2 + K4 * (x / k + N) + N * BETA * x / K_T   # Eq. 4.13 as printed
    want = np.array([
        [-B_VSM / J_P, -(tau_pay + k) / J_P, 0, k / (N * J_P), 0, 0],
        [1, 0, 0, 0, 0, 0],
        [-K1 * K_T / J_TOT, -(K2 * K_T + N * BETA * k) / J_TOT,
         -(K3 * K_T + B_M + BETA * B_VSM) / J_TOT, -(K4 * K_T + BETA * k) / J_TOT, 0,
         F * K_T / J_TOT],
        [0, 0, 1, 0, 0, 0],
        [0, 0, 0, 0, -B_a / M_a, -G_a / M_a],
        [0, 0, 0, 0, 1, 0]])
    np.testing.assert_allclose(A, want, rtol=1e-6, atol=1e-9)


def test_human_coupling_matches_closing_ys_with_zh() -> None:
    """Poles of (I + m_h B e1^T) X' = (A - B(b_h e1^T + k_h e2^T)) X = roots of
    den(Y_s) + num(Y_s) Z_h, Y_s = C (sI - A)^-1 B (Eq. 5.4), Z_h = m_h s^2 + b_h s + k_h."""
    import scipy.signal

    cfg = {"M": 1.0, "k_L": 3.0, "M_a": 0.05, "B_a": 1.0, "G_a": 2.0, "m_h": 0.02,
           "b_h": 0.5, "k_h": 10.0}
    p = st._arrays(cfg)
    A0 = th.closed_loop("exo_payload", st._arrays({**cfg, "m_h": 0.0, "b_h": 0.0,
                                                   "k_h": 0.0}), th.PRINTED)[0]
    B = np.array([[1.0 / J_P], [0], [0], [0], [1.0 / cfg["M_a"]], [0]])
    C = np.array([[0, 1.0, 0, 0, 0, 0]])
    num, den = scipy.signal.ss2tf(A0, B, C, np.zeros((1, 1)))
    zh = np.array([cfg["m_h"], cfg["b_h"], cfg["k_h"]])
    nm = num[0]
    nm = nm[np.argmax(np.abs(nm) > 1e-9 * np.abs(nm).max()):]  # ss2tf leaves round-off leads
    char = np.polyadd(den, np.polymul(nm, zh))
    want = np.sort_complex(np.roots(char))
    got = np.sort_complex(np.linalg.eigvals(th.closed_loop("exo_payload", p, th.PRINTED)[0]))
    np.testing.assert_allclose(got, want, rtol=1e-5)


@pytest.mark.parametrize("scheme", th.SCHEMES)
def test_physical_reading_equals_the_fmu_engine(scheme: str) -> None:
    rng = np.random.default_rng(4)
    n = 60
    cfg = {"m_h": 10 ** rng.uniform(-3, -1, n), "b_h": rng.uniform(0.1, 7.5, n),
           "k_h": rng.uniform(0.1, 75, n), "M_a": 10 ** rng.uniform(-3, -1, n),
           "B_a": rng.uniform(0.1, 5, n), "G_a": rng.uniform(0, 10, n),
           "M": rng.uniform(0, 5, n), "k_L": rng.uniform(1, 39, n),
           "advantage": rng.uniform(0, 1, n)}
    ours = st.Engine(scheme).margins(cfg, sampled=False)["max_real"]
    theirs = th.ThesisEngine(scheme, th.PHYSICAL).margins(cfg)["max_real"]
    np.testing.assert_allclose(theirs, ours, rtol=1e-5, atol=1e-5)


def test_low_level_loop_alone_against_eq_4_3() -> None:
    """The low-level loop alone (Eq. 4.3 with payload inertia, current input, the Appendix B
    gains; no human, no admittance), re-derived here, equals the physical reading.  On the
    corrected plant (beta = 1/(eta_wg n^2)) it is stable at M = 5 kg, k_L = 20 (before issue 12
    it was not: the reason Table 5.1's M = 5 column could not come out) and at k_L = 30 with the
    gains held at the edge of the set's fitted domain (K_vsm <= 16.4 N m/rad, clamped), while
    the polynomials evaluated at k_L = 30, beyond the range they follow the LQR solution on, make
    it unstable; the literal print (Eq. 5.3, +n beta k_L, no payload inertia) is unstable
    at M = 5 kg, k_L = 20."""
    def eq43_closed(M: float, k: float, clamp: bool = True) -> float:
        J = J_P + M * L_M**2
        gp = (M * L_M + M_P * L_P) * G
        A = np.array([[-B_VSM / J, -(gp + k) / J, 0.0, k / (J * N)], [1.0, 0, 0, 0],
                      [0.0, N * BETA * k / J_TOT, -(B_M + BETA * B_VSM) / J_TOT,
                       -BETA * k / J_TOT], [0, 0, 1.0, 0]])
        b = np.array([0, 0, K_T / J_TOT, 0])
        return float(np.linalg.eigvals(A - np.outer(b, _gains(gp, k, clamp))).real.max())

    pts = [(5.0, 5.0), (5.0, 20.0), (0.0, 30.0)]
    want = [eq43_closed(M, k) for M, k in pts]
    assert want[0] < 0 and want[1] < 0 and want[2] < 0
    assert eq43_closed(0.0, 30.0, clamp=False) > 0
    m = th.low_level_margin("exo_payload", np.array([p[0] for p in pts]),
                            np.array([p[1] for p in pts]), th.PHYSICAL)
    np.testing.assert_allclose(m, want, rtol=1e-4)
    assert th.low_level_margin("exo_payload", 5.0, 20.0, th.PRINTED) > 0


def test_sampled_mode_is_refused() -> None:
    with pytest.raises(st.StabilityError, match="continuous-time only"):
        th.ThesisEngine("exo_payload").margins({"k_L": 2.0}, sampled=True)
    with pytest.raises(st.StabilityError, match="unknown scheme"):
        th.ThesisEngine("nope")
