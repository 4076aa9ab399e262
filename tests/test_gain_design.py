"""The project's gain design (orchestrator/analysis/gain_design.py), the closed-loop stability of both gain sets
(firmware/control/gainsets) on the linear model of thesis Eq. 4.3 and on the plant FMU's own
linearisation, and how the Appendix B set relates to an LQR on the corrected plant (issue 12)."""

from __future__ import annotations

import dataclasses
import math
import shutil
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla
from fmpy import extract

from codegen.gains import GainSet, load_gainset
from orchestrator.analysis import gain_design as gd
from orchestrator.common.paths import fmu_path
from tests.fmi_helpers import Instance
from tests.project_data import PLANT_MANIFEST, gainset, manifest_starts

REPO = Path(__file__).resolve().parent.parent


def plant_starts() -> dict:
    """Start values of the plant manifest and the VSM parameters it includes, read as plain
    TOML (not through codegen.manifest, which gain_design uses)."""
    return manifest_starts(PLANT_MANIFEST, "fmus/physics/vsm_parameters.toml")


def beta_reference(starts: dict, source: int, convention: int) -> float:
    """beta of Eqs. 3.12/3.13 re-derived from the manifest's descriptions: efficiency_source
    1 = eta_wg, 2 = eta_wg eta_mg (Table 3.4), 3 = eta_g (Appendix C); efficiency_convention
    1 = 1/(eta n^2) (the dividing convention that gives Table 3.4's J_tot), 2 = eta/n^2."""
    eta = {1: starts["eta_wg"], 2: starts["eta_wg"] * starts["eta_mg"], 3: starts["eta_g"]}[source]
    n2 = starts["n_gear"] ** 2
    return 1.0 / (eta * n2) if convention == 1 else eta / n2


@pytest.fixture(scope="module")
def plant() -> gd.PlantParameters:
    return gd.plant_parameters()


@pytest.fixture(scope="module")
def design(plant: gd.PlantParameters) -> gd.Design:
    return gd.design(plant)


# ---- the plant model of the design ---------------------------------------------------------

def test_parameters_come_from_the_plant_manifest(plant: gd.PlantParameters) -> None:
    starts = plant_starts()
    assert plant.J_tot == starts["J_tot"] and plant.J_p == starts["J_p"]
    assert plant.n == starts["n_gear"] and plant.k_t == starts["k_t"]
    assert (plant.eta_wg, plant.eta_mg, plant.eta_g) == (starts["eta_wg"], starts["eta_mg"],
                                                         starts["eta_g"])
    assert plant.efficiency_source == starts["efficiency_source"]
    assert plant.efficiency_convention == starts["efficiency_convention"]
    assert plant.poly_c1 == starts["poly_c1"]
    assert plant.payload_adds_inertia is starts["payload_adds_inertia"]
    # the default since issue 12: beta = 1/(eta_wg n^2)
    assert plant.beta == pytest.approx(1.0 / (starts["eta_wg"] * starts["n_gear"] ** 2),
                                       rel=1e-15)


@pytest.mark.parametrize("source", [1, 2, 3])
@pytest.mark.parametrize("convention", [1, 2])
def test_beta_follows_the_plant_fmu(plant: gd.PlantParameters, source: int,
                                    convention: int) -> None:
    """The design's beta for every efficiency_source/efficiency_convention equals the
    re-derivation from the manifest and the plant FMU's own calculated parameter beta."""
    p = dataclasses.replace(plant, efficiency_source=source, efficiency_convention=convention)
    ref = beta_reference(plant_starts(), source, convention)
    assert p.beta == pytest.approx(ref, rel=1e-14)
    inst = Instance("ExoskeletonPlant", "2", "ME")
    try:
        inst.set({"efficiency_source": source, "efficiency_convention": convention})
        inst.initialize()
        assert inst.get("beta") == pytest.approx(ref, rel=1e-14)
    finally:
        inst.close()


def test_invalid_efficiency_choices_are_rejected(plant: gd.PlantParameters) -> None:
    with pytest.raises(ValueError, match="efficiency_source"):
        dataclasses.replace(plant, efficiency_source=4)
    with pytest.raises(ValueError, match="efficiency_convention"):
        dataclasses.replace(plant, efficiency_convention=0)


def test_linear_model_is_eq_4_3(plant: gd.PlantParameters) -> None:
    """Eq. 4.3 written out with Table 3.4 symbols; payload without inertia, input torque/k_t."""
    p = dataclasses.replace(plant, payload_adds_inertia=False)
    tau_pay_extra, k = 2.0, 3.5
    g_p = p.m_p * p.l_p * p.g + tau_pay_extra
    beta = beta_reference(plant_starts(), 1, 1)
    a_ref = np.array([
        [-(p.B_vsm + p.B_p) / p.J_p, -(p.m_p * p.l_p * p.g + tau_pay_extra + k) / p.J_p, 0,
         k / (p.J_p * p.n)],
        [1, 0, 0, 0],
        [0, p.n * beta * k / p.J_tot, -(p.B_m + beta * p.B_vsm) / p.J_tot, -beta * k / p.J_tot],
        [0, 0, 1, 0],
    ])
    a, b = gd.linear_model(p, g_p, k)
    np.testing.assert_allclose(a, a_ref, rtol=1e-14)
    np.testing.assert_allclose(b[:, 0], [0, 0, p.k_t / p.J_tot, 0], rtol=1e-14)
    # with the plant default the payload mass M = tau_pay_extra/(g l_M) adds M l_M^2
    a2, _ = gd.linear_model(plant, g_p, k)
    j_link = p.J_p + tau_pay_extra / (p.g * p.l_M) * p.l_M**2
    assert a2[0, 1] == pytest.approx(-(g_p + k) / j_link, rel=1e-13)
    # an explicit beta replaces the plant's (used by the free fit)
    a3, _ = gd.linear_model(p, g_p, k, beta=2.0 * beta)
    assert a3[2, 3] == pytest.approx(2.0 * a_ref[2, 3], rel=1e-14)


def test_lqr_gains_solve_the_riccati_equation(plant: gd.PlantParameters) -> None:
    a, b = gd.linear_model(plant, 3.0, 6.0)
    p_are = sla.solve_continuous_are(a, b, gd.Q, gd.R)
    k_ref = np.linalg.solve(gd.R, b.T @ p_are).ravel()
    np.testing.assert_allclose(gd.lqr_gains(plant, 3.0, 6.0), k_ref, rtol=1e-6)


def test_grid_has_280_points_over_the_payload_and_stiffness_range(
        plant: gd.PlantParameters) -> None:
    x, y = gd.design_grid(plant)
    assert x.size * y.size == 280
    assert x[0] == pytest.approx(plant.m_p * plant.l_p * plant.g)
    assert x[-1] == pytest.approx((5.0 * plant.l_M + plant.m_p * plant.l_p) * plant.g)
    assert y[0] == plant.poly_c1 and y[-1] == pytest.approx(3 * plant.poly_c3 * 0.55**2 + 1.596)


# ---- the committed project set against a fresh design (issue 12 part 8) ------------------------

def _written(d: gd.Design, p: gd.PlantParameters, directory: Path) -> GainSet:
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / "project_lqr.toml"
    path.write_text(gd.render_toml(d, p))
    return load_gainset(path)


def test_project_gainset_matches_a_fresh_design(design: gd.Design,
                                                plant: gd.PlantParameters) -> None:
    """Numbers, not characters: the committed file's gains equal a fresh LQR design within a
    tolerance that keeps every closed-loop eigenvalue within 0.1 % (gain_design.compare_gainset);
    a different LAPACK's rounding passes, a stale file does not (next test)."""
    problems = gd.compare_gainset(gainset("project_lqr"), design, plant)
    assert not problems, ("project_lqr.toml is stale: run python -m orchestrator.analysis.gain_design\n"
                          + "\n".join(problems))


@pytest.mark.slow   # a second full design (280-point LQR grid and fit)
def test_the_comparison_tolerates_rounding_but_not_a_change(design: gd.Design,
                                                            plant: gd.PlantParameters,
                                                            tmp_path: Path) -> None:
    rng = np.random.default_rng(12)
    # rounding at 1e-10 relative in every coefficient (far above LAPACK differences between
    # builds, ~1e-13): still the same schedule
    noisy = dataclasses.replace(design, coefficients=design.coefficients
                                * (1.0 + 1e-10 * rng.standard_normal(design.coefficients.shape)))
    assert gd.compare_gainset(_written(noisy, plant, tmp_path / "noisy"), design, plant) == []
    # K2 one per cent higher: the eigenvalues move by more than 0.1 %
    k2 = design.coefficients.copy()
    k2[1] *= 1.01
    problems = gd.compare_gainset(_written(dataclasses.replace(design, coefficients=k2), plant,
                                           tmp_path / "k2"), design, plant)
    assert any(p.startswith("K2") for p in problems)
    assert any("eigenvalues" in p for p in problems)
    # a set designed on the plant before issue 12 (beta = eta_g/n^2)
    old = dataclasses.replace(plant, efficiency_source=3, efficiency_convention=2)
    assert gd.compare_gainset(_written(gd.design(old), old, tmp_path / "old"), design, plant)


def test_gain_tolerance_bounds_the_eigenvalue_shift(design: gd.Design,
                                                    plant: gd.PlantParameters) -> None:
    """The first-order sensitivity behind gain_tolerance against finite differences: moving
    every gain by +-r max|K_i| (all sign patterns) shifts no eigenvalue by more than about
    0.1 % of its magnitude (1.2: second-order terms)."""
    r = gd.gain_tolerance(design, plant)
    assert 1e-7 < r < 1e-3      # room above rounding, well below a design change
    scale = np.max(np.abs(design.gains), axis=(0, 1))
    signs = np.array(np.meshgrid(*[[-1.0, 1.0]] * 4)).reshape(4, -1).T
    points = gd.evaluation_points(design)
    worst = 0.0
    for x, y in points[::23]:
        k = design.evaluate(x, y)
        lam = gd.closed_loop_eigenvalues(k, plant, x, y)
        for s in signs:
            lp = gd.closed_loop_eigenvalues(k + s * r * scale, plant, x, y)
            shift = np.min(np.abs(lam[:, None] - lp[None, :]), axis=1) / np.abs(lam)
            worst = max(worst, float(np.max(shift)))
        # and the analytic derivative itself, per gain, against a central difference
        _, sens = gd.eigenvalue_sensitivity(k, plant, x, y)
        for i in range(4):
            h = 1e-7 * scale[i]
            dk = np.zeros(4)
            dk[i] = h
            lp = gd.closed_loop_eigenvalues(k + dk, plant, x, y)
            lm = gd.closed_loop_eigenvalues(k - dk, plant, x, y)
            for j, lj in enumerate(lam):
                fd = (lp[np.argmin(np.abs(lp - lj))] - lm[np.argmin(np.abs(lm - lj))]) / (2 * h)
                assert abs(fd) == pytest.approx(sens[j, i], rel=1e-3, abs=1e-9 * np.abs(lj) / h)
    assert worst < 1.2 * gd.EIGENVALUE_RTOL


def test_project_gainset_fits_the_design(design: gd.Design) -> None:
    s = gainset("project_lqr")
    fit = np.array([[s.evaluate(x, y) for y in design.k_vsm] for x in design.tau_pay])
    err = np.abs(fit - design.gains) / np.max(np.abs(design.gains), axis=(0, 1))
    # the knee at small payloads (the link inertia grows 27-fold over the range) is the
    # hardest part of the fit: largest error 8.3 % of the gain's range (K2), typical 0.3 %;
    # higher powers of y (total degree <= 7) do not reduce it. The closed loop of the fitted
    # polynomials is what the stability tests below check.
    assert np.max(err) < 0.09
    assert np.median(err) < 0.01
    # float32 evaluation as on the DUE changes nothing that matters
    x32 = np.float32(design.tau_pay[7])
    y32 = np.float32(design.k_vsm[5])
    for g, ref in zip(s.gains, fit[7, 5]):
        acc = np.float32(0.0)
        for c, (px, py) in zip(g.coefficients, g.terms):
            acc = np.float32(acc + np.float32(c) * x32 ** np.float32(px) * y32 ** np.float32(py))
        assert float(acc) == pytest.approx(ref, rel=1e-3, abs=1e-6)


# ---- closed-loop stability on the linear model ---------------------------------------------

def _margins(s: GainSet, p: gd.PlantParameters, xs: np.ndarray, ys: np.ndarray,
             ts: float) -> tuple[np.ndarray, np.ndarray]:
    cont = np.empty((xs.size, ys.size))
    disc = np.empty_like(cont)
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            cont[i, j], disc[i, j] = gd.closed_loop_margins(s.evaluate(x, y), p, x, y, ts)
    return cont, disc


# the FMU default and what the thesis ran (the second grid run only in the slow suite)
@pytest.mark.parametrize("ts", [1e-3, pytest.param(5e-3, marks=pytest.mark.slow)])
def test_project_gainset_is_stable_over_the_grid(plant: gd.PlantParameters, ts: float) -> None:
    """Measured: largest Re -4.38 1/s (grid) / -4.30 (between), |z| 0.9957 at 1 ms, 0.979 at
    5 ms; with the gains clamped at K_vsm(0.55 rad), stiffer VSM up to K_vsm(0.8 rad) = 30.6
    N m/rad (the deflection fault) stays stable too."""
    xs, ys = gd.design_grid(plant)
    fine_x = np.linspace(xs[0], xs[-1], 29)     # between the grid points too
    fine_y = np.linspace(ys[0], ys[-1], 19)
    beyond_y = np.linspace(ys[-1], 3 * plant.poly_c3 * 0.8**2 + plant.poly_c1, 6)
    for gx, gy in ((xs, ys), (fine_x, fine_y), (xs[::3], beyond_y)):
        cont, disc = _margins(gainset("project_lqr"), plant, gx, gy, ts)
        assert np.max(cont) < -1.0
        assert np.max(disc) < 1.0


# ---- the Appendix B set: its fitted domain and its stability (issue 12 part 2) ----------------

@pytest.mark.slow   # the fit-limit search: LQRs along the stiffness axis, minutes
def test_appendix_b_polynomials_follow_the_lqr_up_to_their_domain(
        plant: gd.PlantParameters) -> None:
    """The rule of stiffness_fit_limit (K2 + n K4 against the LQR, tolerance 2x its level in
    the central half of the design range) gives 16.44 N m/rad for Appendix B; the set's clamp
    y_max is that value rounded down. Checked on a known answer: on the project set, whose
    polynomials were fitted up to 15.33 N m/rad, the rule returns 15.88 (the rule runs about
    0.5 N m/rad past the last fitted stiffness). Beyond, Appendix B's K2 grows to 1e3-8e3 A/rad
    at K_vsm 30-39 while the LQR's stays within +-34 A/rad."""
    s = gainset("thesis_appendix_b")
    lim = gd.stiffness_fit_limit(s, plant)
    assert 16.0 < lim.y_limit < 17.0
    assert lim.y_limit - 0.1 <= s.y_max <= lim.y_limit
    own = gd.stiffness_fit_limit(gainset("project_lqr"), plant)
    fitted_to = float(gd.design_grid(plant)[1][-1])
    assert fitted_to < own.y_limit < fitted_to + 1.0
    xs, _ = gd.design_grid(plant)
    for y in (30.0, 39.0):
        k2 = np.array([s.evaluate(float(x), y, clamp=False)[1] for x in xs])
        k2_lqr = np.array([gd.lqr_gains(plant, float(x), y)[1] for x in xs])
        assert np.min(k2) > 1e3 and np.max(np.abs(k2_lqr)) < 40.0
    # x: the payload range 0 .. 5 kg (gravity amplitude up to 9.23 N m), clamped at 9.3
    assert (s.x_min, s.x_max) == (0.0, 9.3) and s.y_min == plant.poly_c1


def test_thesis_gainset_stability_on_the_linear_model(plant: gd.PlantParameters) -> None:
    """The Appendix B set on the corrected linear model over its domain (payload 0..5 kg x
    K_vsm 1.596..y_max): stable continuous and at 1 ms; at 5 ms only the empty arm (M = 0) is
    marginally outside the unit circle (|z| <= 1.0056, measured), as without the plant change.
    Beyond y_max the clamped gains stay stable up to K_vsm(0.8 rad); the unclamped
    polynomials are unstable at most of those points."""
    s = gainset("thesis_appendix_b")
    masses = np.linspace(0.0, 5.0, 12)
    stiff = np.linspace(s.y_min, s.y_max, 11)
    cont, disc = gd.stability_over(s.evaluate, plant, masses, stiff)
    assert np.max(cont) < -1.0
    assert np.max(disc[0]) < 1.0
    assert 1.0 < np.max(disc[1, 0]) < 1.01 and np.max(disc[1, 1:]) < 1.0
    beyond = np.linspace(s.y_max, 3 * plant.poly_c3 * 0.8**2 + plant.poly_c1, 8)
    cont_c, _ = gd.stability_over(s.evaluate, plant, masses, beyond, ts=(1e-3,))
    assert np.max(cont_c) < 0.0

    def unclamped(x: float, y: float) -> list[float]:
        return s.evaluate(x, y, clamp=False)

    cont_u, _ = gd.stability_over(unclamped, plant, masses, beyond, ts=(1e-3,))
    assert np.mean(cont_u >= 0.0) > 0.5


@pytest.fixture(scope="module")
def plant_unzipped() -> Iterator[str]:
    d = extract(str(fmu_path("ExoskeletonPlant", "2")))
    yield d
    shutil.rmtree(d, ignore_errors=True)


# the plant FMU as the linear model of section 4.1: linear VSM k = poly_c1, no Coulomb friction,
# no self-locking (eta_back = 1), current input, at rest
FMU_LINEAR = {"vsm_type": 1, "poly_c3": 0.0, "poly_c2": 0.0, "poly_c0": 0.0, "T_cg": 0.0,
              "T_cp": 0.0, "eta_back": 1.0, "input_mode": 1, "init_mode": 0}
EQ43_ORDER = ("omega_p", "theta_p", "omega_m", "theta_m")


def fmu_linearisation(unzipdir: str, mass: float, k: float,
                      extra: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A, B (input i_cmd) from the plant FMU's directional derivatives at rest, in the state
    order of Eq. 4.3."""
    inst = Instance("ExoskeletonPlant", "2", "ME", unzipdir=unzipdir)
    try:
        inst.set({**FMU_LINEAR, **(extra or {}), "poly_c1": k, "M_payload": mass})
        inst.initialize()
        ders = [d.variable for d in inst.md.derivatives]
        states = [d.variable.derivative for d in inst.md.derivatives]
        order = [[s.name for s in states].index(n) for n in EQ43_ORDER]
        unknown = [ders[i].valueReference for i in order]
        known = [states[i].valueReference for i in order] + [inst.vr("i_cmd")]
        jac = np.column_stack([inst.fmu.getDirectionalDerivative(unknown, [vr], [1.0])
                               for vr in known])
    finally:
        inst.close()
    return jac[:, :4], jac[:, 4:]


def fmu_unstable_points(unzipdir: str, evaluate: Callable[[float, float], list[float]],
                        masses: np.ndarray, stiff: np.ndarray, extra: dict | None = None
                        ) -> tuple[int, float]:
    """(how many linearisations are unstable with u = -K x, largest real part)."""
    starts = plant_starts()
    unstable, worst = 0, -math.inf
    for m in masses:
        x = (m * starts["l_M"] + starts["m_p"] * starts["l_p"]) * starts["g"]  # Eq. 4.20's G_p
        for k in stiff:
            a, b = fmu_linearisation(unzipdir, float(m), float(k), extra)
            gains = np.asarray(evaluate(x, float(k))).reshape(1, 4)
            re = float(np.max(np.linalg.eigvals(a - b @ gains).real))
            unstable += int(re >= 0.0)
            worst = max(worst, re)
    return unstable, worst


@pytest.mark.slow   # FMU linearisations over the domain, twice
def test_appendix_b_stabilises_every_fmu_linearisation_in_its_domain(
        plant_unzipped: str) -> None:
    """Issue 12, "done when": the Appendix B gains (clamped to their fitted domain) stabilise
    all 132 linearisations of the default plant FMU, payload 0..5 kg x K_vsm over the domain;
    with the plant before issue 12 (beta = eta_g/n^2: efficiency_convention 2, source 3) the
    same gains do not (measured: 10 of 132 unstable, largest Re +0.99 1/s)."""
    s = gainset("thesis_appendix_b")
    masses = np.linspace(0.0, 5.0, 12)
    stiff = np.linspace(s.y_min, s.y_max, 11)
    # the FMU's Jacobian is Eq. 4.3 re-derived (Table 3.4 symbols, beta = 1/(eta_wg n^2))
    st = plant_starts()
    m, k = 2.5, 7.0
    a, b = fmu_linearisation(plant_unzipped, m, k)
    beta = beta_reference(st, 1, 1)
    j_link = st["J_p"] + m * st["l_M"] ** 2
    g_p = (m * st["l_M"] + st["m_p"] * st["l_p"]) * st["g"]
    n, jt = st["n_gear"], st["J_tot"]
    a_ref = np.array([
        [-(st["B_vsm"] + st["B_p"]) / j_link, -(g_p + k) / j_link, 0.0, k / (j_link * n)],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, n * beta * k / jt, -(st["B_m"] + beta * st["B_vsm"]) / jt, -beta * k / jt],
        [0.0, 0.0, 1.0, 0.0]])
    np.testing.assert_allclose(a, a_ref, rtol=1e-6, atol=1e-9 * np.max(np.abs(a_ref)))
    np.testing.assert_allclose(b[:, 0], [0.0, 0.0, st["k_t"] / jt, 0.0], rtol=1e-9)

    unstable, worst = fmu_unstable_points(plant_unzipped, s.evaluate, masses, stiff)
    assert unstable == 0 and worst < -1.0
    old = {"efficiency_convention": 2, "efficiency_source": 3}
    unstable_old, worst_old = fmu_unstable_points(plant_unzipped, s.evaluate, masses, stiff, old)
    assert unstable_old >= 5 and worst_old > 0.5


# ---- how close an LQR comes to Appendix B (orchestrator/analysis/GAIN_DESIGN.md) -----------------------------

@pytest.mark.slow   # three 280-point LQR grids
def test_appendix_b_is_close_to_an_lqr_on_the_corrected_plant(plant: gd.PlantParameters) -> None:
    """Median relative error over the 280-point grid: 4.9 % for beta = 1/(eta_wg n^2)
    (K2 + n K4 0.76 %), 8.4 % for 1/(eta_wg eta_mg n^2), 21 % for the old eta_g/n^2 (K2 63 %)."""
    s = gainset("thesis_appendix_b")
    xs, ys = gd.design_grid(plant)
    thesis = gd.gainset_grid(s, xs, ys, clamp=False)

    def agree(source: int, convention: int) -> gd.Agreement:
        p = dataclasses.replace(plant, efficiency_source=source, efficiency_convention=convention)
        return gd.agreement(thesis, gd.lqr_grid(p, xs, ys), p.n, "", p.beta * p.n**2)

    wg, both, old = agree(1, 1), agree(2, 1), agree(3, 2)
    assert wg.median_all < 0.06 and wg.k2_nk4 < 0.01 and np.max(wg.median_rel) < 0.13
    assert wg.median_all < both.median_all < old.median_all
    assert old.median_all > 0.15 and old.median_rel[1] > 0.5 and old.k2_nk4 > 0.03


@pytest.mark.slow   # beta fit over LQR grids
def test_free_fit_of_beta_n2(plant: gd.PlantParameters) -> None:
    """The fit recovers a known beta n^2 from LQR gains; on Appendix B it returns ~5.5
    (eta = 0.18 with the dividing convention), near 1/eta_wg = 5.26, far from
    1/(eta_wg eta_mg) = 7.5 and from the old eta_g = 0.65 (every 2nd grid line, for time)."""
    xs, ys = gd.design_grid(plant)
    xs, ys = xs[::2], ys[::2]
    known = gd.lqr_grid(plant, xs, ys, beta=3.0 / plant.n**2)
    assert gd.fit_beta_n2(known, plant, xs, ys) == pytest.approx(3.0, rel=1e-3)
    thesis = gd.gainset_grid(gainset("thesis_appendix_b"), xs, ys, clamp=False)
    bn2 = gd.fit_beta_n2(thesis, plant, xs, ys)
    assert 4.8 < bn2 < 6.2
    assert abs(math.log(bn2 * plant.eta_wg)) < abs(math.log(bn2 * plant.eta_table))
