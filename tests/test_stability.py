"""Stability engine (orchestrator/analysis/stability.py) against independent references.

* plant: thesis Eq. 4.3 written out here from Table 3.4 (not from the FMU);
* continuous loop: the descriptor form of Eqs. 5.2-5.4 + Eq. 3.34 (human inertia kept on the
  left-hand side) solved as a generalised eigenvalue problem (scipy), and python-control
  ``ss(...).poles()``;
* sampled loop: the C controller itself (host build of firmware/control, exo_controller_step)
  stepped against the plant discretised by scipy.signal.cont2discrete; the trajectory must
  grow or decay as the engine's max |z| says;
* critical k_L: a brute-force scan of the verdict on a fine k_L grid.
"""

from __future__ import annotations

import ctypes as C
import json

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.signal

from codegen import gains
from orchestrator.analysis import stability as st
from orchestrator.analysis.grid import load_grid, run_grid
from tests import control_lib as cl
from tests.project_data import gainset

# Table 3.4 and Appendix C values, written here independently of the FMU and the C
N, J_TOT, B_M, B_VSM, ETA_WG, ETA_G = 270.0, 1.5702e-6, 1.86e-5, 0.012, 0.19, 0.65
J_P, M_P, L_P, L_M, G, K_T = 0.0013, 0.07493, 0.2, 0.185, 9.82, 0.0281
BETA = 1.0 / (ETA_WG * N**2)   # the plant: Eq. 3.13 divides by eta_wg (Table 3.4's J_tot)
BETA_C = ETA_G / N**2          # the controller's feed-forward constant (Appendix C)


def eq_4_3(k: float, M: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 4.3 in the thesis state order [omega_p, theta_p, omega_m, theta_m]; link inertia
    with the point payload (fmus/models/README.md); inputs: current, tau_act."""
    J = J_P + M * L_M**2
    tau_pay = (M * L_M + M_P * L_P) * G
    A = np.array([[-B_VSM / J, -(tau_pay + k) / J, 0.0, k / (J * N)],
                  [1.0, 0.0, 0.0, 0.0],
                  [0.0, N * BETA * k / J_TOT, -(B_M + BETA * B_VSM) / J_TOT, -BETA * k / J_TOT],
                  [0.0, 0.0, 1.0, 0.0]])
    b_i = np.array([0.0, 0.0, K_T / J_TOT, 0.0])
    b_tau = np.array([1.0 / J, 0.0, 0.0, 0.0])
    return A, b_i, b_tau


def thesis_set() -> gains.GainSet:
    """The Appendix B set (id 1), read once for every thesis_gains call."""
    return gainset(1)


def thesis_gains(tau_pay: float, k: float) -> tuple[np.ndarray, float]:
    gs = thesis_set()
    K = np.array(gs.evaluate(tau_pay, k))
    x = min(max(tau_pay, gs.x_min), gs.x_max)
    y = min(max(k, gs.y_min), gs.y_max)
    F = K[1] + K[3] * N * (x / y + 1.0) + N * BETA_C * x / K_T  # Appendix C F_pre
    return K, F


def descriptor(cfg: dict, scheme: str) -> tuple[np.ndarray, np.ndarray]:
    """E z' = A z for z = [omega_p, theta_p, omega_m, theta_m, omega_ref, theta_ref, tau_act]
    with the human's algebraic equation m_h omega_p' + b_h omega_p + k_h theta_p + tau_act = 0."""
    k, M = cfg["k_L"], cfg["M"]
    M_exo = 0.0 if scheme == "human_payload" else M
    A4, b_i, b_tau = eq_4_3(k, M_exo)
    tau_pay = (M_exo * L_M + M_P * L_P) * G
    tau_hand = M * 0.185 * G if scheme == "human_payload" else 0.0
    # ideal payload estimate (Eq. 4.20 at equilibrium): the torque the VSM holds, with the
    # hand load of the rigidly attached arm in the human-payload scheme
    K, F = thesis_gains(tau_pay + tau_hand, k)
    M_a, B_a, G_a = cfg["M_a"], cfg["B_a"], cfg["G_a"]
    extra, k_h = 0.0, cfg["k_h"]
    if scheme == "adaptive":  # Eqs. 5.7-5.9 as admittance.h (f = 1 - advantage, clamped)
        f = 1.0 - cfg["advantage"]
        M_a = min(max(f * (J_P + M * L_M**2), 0.001), 0.1)   # J of the link with the payload
        G_a = min(max(f * tau_pay, 0.0), 10.0)
    if scheme == "human_payload":  # Eqs. 5.11/5.12 and 5.15
        k_h += tau_hand
        extra = cfg["advantage"] * tau_hand + G_a
    E = np.eye(7)
    A = np.zeros((7, 7))
    A[:4, :4] = A4 - np.outer(b_i, K)
    A[:4, 5] = b_i * F
    A[:4, 6] = b_tau
    E[4, 4] = M_a                       # M_a omega_ref' = tau_adm - B_a omega_ref - G_a theta_ref
    A[4, 4], A[4, 5], A[4, 6] = -B_a, -G_a, 1.0
    A[4, 1] = extra
    A[5, 4] = 1.0
    E[6, :] = 0.0                       # 0 = -(m_h omega_p' + b_h omega_p + k_h theta_p) - tau_act
    E[6, 0] = cfg["m_h"]
    A[6, 0], A[6, 1], A[6, 6] = -cfg["b_h"], -k_h, -1.0
    return E, A


def random_configs(rng: np.random.Generator, n: int) -> list[dict]:
    out = []
    for _ in range(n):
        out.append({"m_h": 10 ** rng.uniform(-3, -1), "b_h": 10 ** rng.uniform(-1, np.log10(7.5)),
                    "k_h": 10 ** rng.uniform(-1, np.log10(75)), "M_a": 10 ** rng.uniform(-3, -1),
                    "B_a": rng.uniform(0.1, 5), "G_a": rng.uniform(0, 10), "M": rng.uniform(0, 5),
                    "k_L": rng.uniform(1, 39), "advantage": rng.uniform(0, 1)})
    return out


def test_plant_jacobian_is_eq_4_3_and_affine_in_k() -> None:
    plant = st.PlantLinearisation()
    perm = [st.PLANT_STATES.index(s) for s in ("omega_p", "theta_p", "omega_m", "theta_m")]
    for M, k in [(0.0, 1.596), (1.1, 7.3), (5.0, 39.0)]:
        A_ref, b_i, b_tau = eq_4_3(k, M)
        A_fmu, B_fmu = plant.jacobian(M, k)
        A = A_fmu[np.ix_(perm, perm)]
        np.testing.assert_allclose(A, A_ref, rtol=1e-6, atol=1e-6 * np.abs(A_ref).max())
        np.testing.assert_allclose(B_fmu[perm, 0], b_i, rtol=1e-6)
        np.testing.assert_allclose(B_fmu[perm, 1], b_tau, rtol=1e-6)
        A_aff, _ = plant.matrices(np.array([M]), np.array([k]))  # from k = 1 and k = 2
        np.testing.assert_allclose(A_aff[0], A_fmu, rtol=1e-6, atol=1e-6 * np.abs(A_fmu).max())


@pytest.mark.parametrize("scheme", st.SCHEMES)
def test_continuous_verdicts_against_descriptor_and_python_control(scheme: str) -> None:
    rng = np.random.default_rng(6 + st.SCHEMES.index(scheme))
    cfgs = random_configs(rng, 40)
    eng = st.Engine(scheme)
    batch = {k: np.array([c[k] for c in cfgs]) for k in cfgs[0]}
    got = eng.margins(batch, sampled=False)["max_real"]
    n_stable = 0
    for c, g in zip(cfgs, got):
        E, A = descriptor(c, scheme)
        lam = scipy.linalg.eigvals(A, E)
        ref = lam[np.isfinite(lam)].real.max()
        assert g == pytest.approx(ref, rel=1e-5, abs=1e-6), c
        # python-control on the explicit form (the algebraic row eliminated by hand)
        sys_ref = _explicit(E, A)
        poles = control.ss(sys_ref, np.zeros((6, 1)), np.zeros((1, 6)), 0).poles()
        assert (poles.real.max() < 0) == (g < 0)
        n_stable += g < 0
    assert 0 < n_stable < len(cfgs) or scheme == "adaptive"  # both verdicts are exercised


def _explicit(E: np.ndarray, A: np.ndarray) -> np.ndarray:
    """Eliminate tau_act (last, algebraic) from E z' = A z: tau = row6 of A with omega_p'."""
    # 0 = m_h w' + A[6,:6] z + A[6,6] tau -> tau = (A[6,:6] z + m_h w') / 1 (A[6,6] = -1)
    # substitute w' = (A[0] z6 + A[0,6] tau) / E[0,0] (E[0,0] = 1)
    m_h = E[6, 0]
    a0, a06 = A[0, :6], A[0, 6]
    tau_row = (A[6, :6] - m_h * a0) / (1.0 + m_h * a06) * 1.0
    Ar = A[:6, :6] + np.outer(A[:6, 6], tau_row)
    return np.linalg.solve(E[:6, :6], Ar)


def _dense_crossings(eng, cfg: dict, mode: str, fine: np.ndarray) -> np.ndarray:
    stable = eng.stable({**cfg, "k_L": fine}, mode)
    ch = np.flatnonzero(stable[1:] != stable[:-1])
    return 0.5 * (fine[ch] + fine[ch + 1])


@pytest.mark.slow   # a dense stiffness scan per scheme
@pytest.mark.parametrize("scheme", st.SCHEMES)
def test_every_crossing_against_a_dense_scan(scheme: str) -> None:
    """All verdict changes in k_L (not only the first) equal those of a dense scan of the
    eigenvalue verdict (3801 points, 0.01 N m/rad), for every mode."""
    eng = st.Engine(scheme)
    rng = np.random.default_rng(11 + st.SCHEMES.index(scheme))
    cfgs = random_configs(rng, 12)
    batch = {k: np.array([c[k] for c in cfgs]) for k in cfgs[0] if k != "k_L"}
    fine = np.linspace(1.0, 39.0, 3801)
    seen_change = 0
    for mode in st.MODES:
        res = eng.critical_stiffness(batch, mode, 1.0, 39.0)
        for i in range(len(cfgs)):
            cfg = {k: v[i] for k, v in batch.items()}
            want = _dense_crossings(eng, cfg, mode, fine)
            got = np.array(res["crossings"][i])
            assert len(got) == len(want), (mode, cfg, got, want)
            np.testing.assert_allclose(got, want, atol=0.006)
            seen_change += len(want) > 0
            if len(want) and eng.stable({**cfg, "k_L": 1.0}, mode)[0]:
                assert res["k_crit"][i] == pytest.approx(want[0], abs=0.006)
        assert not res["unresolved"].any()
    assert seen_change > 0


class _Synthetic:
    """A loop whose stability changes only in a narrow window: eigenvalues
    sigma(k) +- i w with sigma(k) = -1 + 25 (k - 20.0)(20.6 - k) (continuous), and |z| =
    exp(sigma ts) (sampled): unstable exactly for k in (20.0 + d, 20.6 - d), d = 0.0198."""

    def __init__(self) -> None:
        from types import SimpleNamespace

        self.gains = SimpleNamespace(y_min=1.596, y_max=39.0,
                                     gains=[SimpleNamespace(terms=[(0, 2)])])

    @staticmethod
    def sigma(k: np.ndarray) -> np.ndarray:
        return -1.0 + 25.0 * (k - 20.0) * (20.6 - k)

    def matrix(self, p: dict, mode: str) -> np.ndarray:
        k = np.asarray(p["k_L"], float)
        w = 3.0
        if mode == "continuous":
            A = np.zeros((len(k), 2, 2))
            A[:, 0, 0] = A[:, 1, 1] = self.sigma(k)
            A[:, 0, 1], A[:, 1, 0] = w, -w
            return A
        ts = 1e-3
        r = np.exp(self.sigma(k) * ts)
        A = np.zeros((len(k), 2, 2))
        A[:, 0, 0] = A[:, 1, 1] = r * np.cos(w * ts)
        A[:, 0, 1], A[:, 1, 0] = r * np.sin(w * ts), -r * np.sin(w * ts)
        return A

    def stable(self, cfg: dict, mode: str) -> np.ndarray:
        ev = np.linalg.eigvals(self.matrix(cfg, mode))
        return ev.real.max(axis=1) < 0 if mode == "continuous" else np.abs(ev).max(axis=1) < 1


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_narrow_window_the_old_scan_misses(mode: str) -> None:
    """The window (20.02, 20.58) lies between two points of the old 16-point log scan (18.8,
    24.0): the old search reports 'stable up to 39', the new one finds both crossings."""
    syn = _Synthetic()
    d = 0.5 * (0.6 - np.sqrt(0.36 - 4.0 / 25.0))
    old = st.Engine.critical_stiffness_scan(syn, {"M": np.zeros(1)}, mode, 1.0, 39.0, 16, 0.01)
    assert old["k_crit"][0] == 39.0 and old["stable_all"][0]          # the old method fails
    new = st.stability_intervals(syn, {"M": np.zeros(1)}, mode, 1.0, 39.0)
    np.testing.assert_allclose(new["crossings"][0], [20.0 + d, 20.6 - d], atol=1e-6)
    assert new["k_crit"][0] == pytest.approx(20.0 + d, abs=1e-6)
    assert new["changes"][0] == 2 and not new["stable_all"][0]
    iv = new["stable_intervals"][0]
    assert iv[0][0] == 1.0 and iv[0][1] == pytest.approx(20.0 + d, abs=1e-6)
    assert iv[1][0] == pytest.approx(20.6 - d, abs=1e-6) and iv[1][1] == 39.0


def test_scheduling_domain_comes_from_the_gainset_file(tmp_path) -> None:
    """The search splits k_L where the gain set's own y domain ends (read from the file, not
    assumed): a set bounded at y_max = 18 (as the Appendix B domain is being bounded) is
    clamped beyond 18, the loop is affine in k_L there, and every crossing still matches a
    dense scan."""
    import tomllib
    from dataclasses import replace

    eng = st.Engine("exo_payload")
    sched = tomllib.loads((gains.GAINSETS_DIR / "thesis_appendix_b.toml").read_text())
    assert (eng.gains.y_min, eng.gains.y_max) == (sched["scheduling"]["y_min"],
                                                  sched["scheduling"]["y_max"])
    assert st._segments(eng, 1.0, 39.0)[-1][1] == 39.0
    assert [b for _, b, _ in st._segments(eng, 1.0, 39.0)][:-1] == \
        sorted(v for v in (eng.gains.y_min, eng.gains.y_max) if 1.0 < v < 39.0)
    eng.gains = replace(eng.gains, y_max=18.0)
    assert st._segments(eng, 1.0, 39.0) == [(1.0, eng.gains.y_min, False),
                                            (eng.gains.y_min, 18.0, True), (18.0, 39.0, False)]
    K18 = st.eval_gains(eng.gains, 3.0, 18.0)
    np.testing.assert_array_equal(st.eval_gains(eng.gains, 3.0, 30.0), K18)
    cfg = {"m_h": 0.01, "b_h": 0.866, "k_h": 2.739, "M_a": 0.01, "B_a": 0.707, "G_a": 2.0,
           "M": 1.0}
    fine = np.linspace(1.0, 39.0, 3801)
    for mode in ("continuous", "sampled"):
        res = eng.critical_stiffness(cfg, mode, 1.0, 39.0)
        want = _dense_crossings(eng, cfg, mode, fine)
        np.testing.assert_allclose(res["crossings"][0], want, atol=0.006)


def test_guardians_against_their_definitions() -> None:
    """Orlando: Delta_{n-1} = (-1)^{n(n-1)/2} prod_{i<j} (l_i + l_j) (monic); Schur-Cohn
    verdict = all |roots| < 1 (numpy roots); colleague roots = numpy chebroots."""
    rng = np.random.default_rng(2)
    lam = rng.normal(size=(50, 6)) + 1j * 0.0
    lam[:, :2] = (rng.normal(size=(50, 1)) + 1j * rng.normal(size=(50, 1))) * [1, 1]
    lam[:, 1] = lam[:, 0].conj()
    a = st.charpoly(lam)
    iu = np.triu_indices(6, 1)
    want = (-1) ** (6 * 5 // 2) * np.prod(lam[:, iu[0]] + lam[:, iu[1]], axis=1).real
    np.testing.assert_allclose(st.hurwitz_det(a), want, rtol=1e-8)
    z = rng.uniform(0.2, 1.3, size=(200, 5)) * np.exp(1j * rng.uniform(0, np.pi, (200, 5)))
    zz = np.concatenate([z[:, :2], z[:, :2].conj(), rng.uniform(-1.2, 1.2, (200, 1))], axis=1)
    stable = np.abs(zz).max(axis=1) < 1
    assert 0 < stable.sum() < len(stable)
    np.testing.assert_array_equal(st.schur_stable(st.charpoly(zz)), stable)
    c = rng.normal(size=(20, 9))
    got = st.cheb_real_roots(c)
    for row, g in zip(c, got):
        r = np.polynomial.chebyshev.chebroots(row)
        want_r = np.sort(r[(np.abs(r.imag) < 1e-9) & (np.abs(r.real) <= 1)].real)
        np.testing.assert_allclose(np.sort(g[np.isfinite(g)]), want_r, atol=1e-9)


def test_zoh_loop_against_scipy_discretisation() -> None:
    """The pure-ZOH verdict: the continuous open loop (descriptor of Eqs. 5.2-5.4 + 3.34 with
    the gains removed) discretised by scipy's ZOH and closed with the sampled GS-LQR law,
    i = -K x + F theta_ref on the exact states; it tends to exp(max_real ts) for a short
    period and differs from the continuous verdict when the period is long."""
    cfg = {"m_h": 0.05, "b_h": 1.0, "k_h": 5.0, "M_a": 0.02, "B_a": 2.0, "G_a": 1.0, "M": 2.0,
           "k_L": 7.0, "advantage": 0.3}
    for ts in (1e-3, 5e-3):
        eng = st.Engine("exo_payload", ts=ts)
        E, A = descriptor(cfg, "exo_payload")
        Acl = _explicit(E, A)
        # the open loop: the same with K = F = 0 (the motor row loses the controller terms)
        K, F = thesis_gains((cfg["M"] * L_M + M_P * L_P) * G, cfg["k_L"])
        b = np.zeros(6)
        b[2] = K_T / J_TOT
        K6 = np.concatenate([K, [0.0, -F]])          # i = -K6 z, z = [w_p, th_p, w_m, th_m, w_r, th_r]
        Aol = Acl + np.outer(b, K6)
        Phi, Gam, *_ = scipy.signal.cont2discrete((Aol, b[:, None], np.eye(6), 0), ts, "zoh")
        want = np.abs(np.linalg.eigvals(Phi - Gam @ K6[None, :])).max()
        got = eng.margins(cfg, sampled=False, zoh=True)
        assert got["max_abs_z_zoh"][0] == pytest.approx(want, rel=1e-9)
    eng = st.Engine("exo_payload", ts=1e-5)
    m = eng.margins(cfg, sampled=False, zoh=True)
    assert m["max_abs_z_zoh"][0] == pytest.approx(np.exp(m["max_real"][0] * 1e-5), rel=1e-6)
    # the hold alone can decide: a configuration stable in continuous time, not at 40 ms
    slow = st.Engine("exo_payload", ts=0.04)
    m = slow.margins({**cfg, "M": 0.0}, sampled=False, zoh=True)
    assert m["max_real"][0] < 0 and m["max_abs_z_zoh"][0] > 1


def _c_params(cfg: dict, scheme: str, tau_pay: float) -> cl.ExoParams:
    p = cl.exo_params()
    p.input_units = 1                         # EXO_INPUT_ENGINEERING
    p.high_level = {"exo_payload": 1, "adaptive": 2, "human_payload": 3}[scheme]
    p.payload_gain = 0.0                      # frozen, ideal payload estimate
    p.tau_pay_init = tau_pay
    p.vsm_c3 = p.vsm_c2 = p.vsm_c0 = 0.0      # linear VSM model: k_sched = k_L
    p.vsm_c1 = cfg["k_L"]
    p.M_a, p.B_a, p.G_a = cfg["M_a"], cfg["B_a"], cfg["G_a"]
    p.advantage = cfg["advantage"]
    p.tau_pay_hand = cfg["M"] * 0.185 * G if scheme == "human_payload" else 0.0
    p.I_max = 1e6                              # linear: no saturation
    p.omega_p_max, p.omega_m_max, p.tau_act_max, p.theta_d_max = 1e6, 1e9, 1e6, 1e3
    p.theta_p_min, p.theta_p_max = -1e3, 1e3
    return p


def test_controller_step_equals_the_c_code() -> None:
    """The engine's linear controller update, run on a random measurement sequence, gives the
    C exo_controller_step's current (float32) to 1e-4 relative."""
    eng = st.Engine("human_payload")
    cfg = {"m_h": 0.05, "b_h": 1.0, "k_h": 5.0, "M_a": 0.02, "B_a": 2.0, "G_a": 1.5, "M": 2.0,
           "k_L": 7.0, "advantage": 0.3, "hand_lever": 0.185}
    p = st._arrays(cfg)
    q = eng._parts(p)
    # scheduling point: link gravity + the hand load (Eq. 4.20's ideal estimate)
    tau_pay = float(eng.plant.tau_pay(0.0)) + cfg["M"] * 0.185 * G
    exo = cl.Exo(_c_params(cfg, "human_payload", tau_pay))
    rng = np.random.default_rng(1)
    na, nm = eng.controller_dims()
    z = np.zeros((1, 1 + na + nm + 3))
    errs = []
    for k in range(300):
        y = np.zeros(3) if k == 0 else rng.normal(0, 1e-3, 3) * [1, 270, 1]
        inp = cl.ExoInputs()
        inp.theta_p, inp.theta_m, inp.tau_act = float(y[0]), float(y[1]), float(y[2])
        out = exo.step(inp)
        assert out.faults == 0
        z, i = eng.controller_step(z, y[None, :], q)
        errs.append(abs(out.u - i[0]) / max(1e-3, abs(i[0])))
    assert max(errs) < 1e-3 and np.median(errs) < 1e-4


@pytest.mark.parametrize("scheme", ["exo_payload", "human_payload"])
def test_sampled_verdict_against_c_controller_on_discretised_plant(scheme: str) -> None:
    """Step the C controller against the plant + arm discretised with scipy's ZOH: the state
    must grow where the engine says max |z| > 1 and decay where it says < 1."""
    eng = st.Engine(scheme)
    ts = eng.c.ts
    cases = [{"m_h": 0.05, "b_h": 1.0, "k_h": 5.0, "M_a": 0.01, "B_a": 3.0, "G_a": 10.0,
              "M": 2.0, "k_L": 2.0, "advantage": 0.3},
             {"m_h": 0.05, "b_h": 1.0, "k_h": 5.0, "M_a": 0.05, "B_a": 3.0, "G_a": 1.0,
              "M": 5.0, "k_L": 30.0, "advantage": 0.3},
             {"m_h": 0.01, "b_h": 0.1, "k_h": 1.0, "M_a": 0.001, "B_a": 0.1, "G_a": 0.0,
              "M": 2.0, "k_L": 3.0, "advantage": 0.9},
             {"m_h": 0.05, "b_h": 1.0, "k_h": 5.0, "M_a": 0.01, "B_a": 2.0, "G_a": 0.0,
              "M": 2.0, "k_L": 2.0, "advantage": 0.3}]
    seen = set()
    for cfg in cases:
        zmax = float(eng.margins({**cfg, "hand_lever": 0.185}, continuous=False)["max_abs_z"][0])
        if abs(zmax - 1.0) < 2e-3:
            continue
        # plant + arm only (controller removed): states [w_p, th_p, w_m, th_m], tau eliminated
        M_exo = 0.0 if scheme == "human_payload" else cfg["M"]
        A4, b_i, b_tau = eq_4_3(cfg["k_L"], M_exo)
        k_h = cfg["k_h"] + (cfg["M"] * 0.185 * G if scheme == "human_payload" else 0.0)
        tau_row = -(cfg["m_h"] * A4[0] + np.array([cfg["b_h"], k_h, 0, 0])) / (1 + cfg["m_h"] * b_tau[0])
        Ap = A4 + np.outer(b_tau, tau_row)
        Phi, Gam, *_ = scipy.signal.cont2discrete((Ap, b_i[:, None], np.eye(4), 0), ts, "zoh")
        tau_pay = (M_exo * L_M + M_P * L_P) * G
        if scheme == "human_payload":
            tau_pay += cfg["M"] * 0.185 * G
        exo = cl.Exo(_c_params(cfg, scheme, tau_pay))
        x = np.zeros(4)
        steps = 6000
        amp = []
        for k in range(steps):
            inp = cl.ExoInputs()
            inp.theta_p, inp.theta_m = float(x[1]), float(x[3])
            inp.tau_act = float(tau_row @ x)
            out = exo.step(inp)
            i = out.u
            if k == 0:
                i = 0.0
                x = np.array([0.0, 1e-3, 0.0, 0.0])  # a kick after the filters are primed
            else:
                x = Phi @ x + Gam[:, 0] * i
            amp.append(np.abs(x[1]) + abs(x[3]) / N)
            if amp[-1] > 1.0:
                break
        amp = np.array(amp)
        late = amp[-500:].max()
        if zmax > 1.0:
            assert late > 1e-2, (cfg, zmax)
            seen.add("unstable")
        else:
            assert late < 1e-3 * 0.5, (cfg, zmax, late)
            seen.add("stable")
    assert seen == {"stable", "unstable"}


def test_grid_run_small(tmp_path) -> None:
    spec = tmp_path / "g.toml"
    spec.write_text("""
[grid]
name = "test.small"
scheme = "exo_payload"
source = "test"
k_L = { min = 1.0, max = 39.0 }
k_required = 5.0
[axes]
B_a = [0.1, 5.0]
G_a = { min = 0.0, max = 4.0, n = 3 }
M = [0.0, 5.0]
[[ranges]]
name = "G_a_max"
param = "G_a"
where = { M = 0.0, B_a = 5.0 }
thesis = 2.0
[plot]
x = "G_a"
lines = "M"
""")
    res = run_grid(str(spec), tmp_path / "out", progress=False)
    out = tmp_path / "out"
    assert (out / "grid.parquet").is_file() and (out / "stability_map.png").is_file()
    assert (out / "continuous_vs_sampled.png").is_file()
    assert (out / "thesis_method.png").is_file()
    m = json.loads((out / "metrics.json").read_text())["metrics"]
    assert m["configurations"] == 12
    # configurations (not configuration x mode) per second of the engine's wall time
    assert m["configurations_per_second"] == pytest.approx(12 / m["wall_time_s"], rel=1e-9)
    tm = m["thesis_method"]
    assert tm["extremes_axes"]["B_a"] == [0.1, 5.0] and len(tm["extremes_axes"]["G_a"]) == 3
    assert [r["name"] for r in m["seed_comparison"]] == ["G_a_max"]
    # the reported range is the definition applied to an independent per-point evaluation
    eng = st.Engine("exo_payload")
    for mode in st.MODES:
        ok = [bool(np.all(eng.stable({"B_a": 5.0, "G_a": g, "M": 0.0,
                                      "k_L": np.linspace(1.0, 5.0, 400)}, mode)))
              for g in (0.0, 2.0, 4.0)]
        want = None
        for g, s in zip((0.0, 2.0, 4.0), ok):
            if not s:
                break
            want = g
        assert res["metrics"]["ranges"][0][mode] == want


def test_bad_input_is_named(tmp_path) -> None:
    with pytest.raises(st.StabilityError, match="scheme"):
        st.Engine("nope")
    with pytest.raises(st.StabilityError, match="B_a"):
        st.Engine("exo_payload").margins({"B_a": -1.0})
    with pytest.raises(st.StabilityError, match="unknown stability parameter"):
        st.Engine("exo_payload").margins({"Ba": 1.0})
    p = tmp_path / "bad.toml"
    p.write_text('[grid]\nname = "x"\nscheme = "exo_payload"\n[axes]\nk_L = [1.0]\n')
    with pytest.raises(st.StabilityError, match="k_L is searched"):
        load_grid(p)
    assert C.sizeof(C.c_float) == 4
