"""The project's gain design (codegen/gain_design.py) and the closed-loop stability of both gain
sets (firmware/control/gainsets) on the linear model of thesis Eq. 4.3."""

from __future__ import annotations

import dataclasses
import tomllib
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg as sla

from codegen import gain_design as gd
from codegen.gains import GainSet, load_gainset

REPO = Path(__file__).resolve().parent.parent
GAINSETS = REPO / "firmware" / "control" / "gainsets"


@pytest.fixture(scope="module")
def plant() -> gd.PlantParameters:
    return gd.plant_parameters()


@pytest.fixture(scope="module")
def design(plant: gd.PlantParameters) -> gd.Design:
    return gd.design(plant)


def gainset(name: str) -> GainSet:
    return load_gainset(GAINSETS / f"{name}.toml")


def test_parameters_come_from_the_plant_manifest(plant: gd.PlantParameters) -> None:
    data = tomllib.loads((REPO / "fmus/models/ExoskeletonPlant/manifest.toml").read_text())
    starts = {v["name"]: v.get("start") for v in data["variables"]}
    vsm = tomllib.loads((REPO / "fmus/physics/vsm_parameters.toml").read_text())
    starts |= {v["name"]: v.get("start") for v in vsm["variables"]}
    assert plant.J_tot == starts["J_tot"] and plant.J_p == starts["J_p"]
    assert plant.n == starts["n_gear"] and plant.k_t == starts["k_t"]
    assert plant.eta == starts["eta_g"]          # efficiency_source 1 is the default
    assert plant.poly_c1 == starts["poly_c1"]
    assert plant.payload_adds_inertia is starts["payload_adds_inertia"]


def test_linear_model_is_eq_4_3(plant: gd.PlantParameters) -> None:
    """Eq. 4.3 written out with Table 3.4 symbols; payload without inertia, input torque/k_t."""
    p = dataclasses.replace(plant, payload_adds_inertia=False)
    tau_pay_extra, k = 2.0, 3.5
    g_p = p.m_p * p.l_p * p.g + tau_pay_extra
    beta = p.eta / p.n**2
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


def test_project_gainset_is_the_design_and_fits_it(design: gd.Design,
                                                   plant: gd.PlantParameters) -> None:
    text = (GAINSETS / "project_lqr.toml").read_text()
    assert text == gd.render_toml(design, plant), \
        "project_lqr.toml is stale: run python -m codegen.gain_design"
    s = gainset("project_lqr")
    fit = np.array([[s.evaluate(x, y) for y in design.k_vsm] for x in design.tau_pay])
    err = np.abs(fit - design.gains) / np.max(np.abs(design.gains), axis=(0, 1))
    # the knee at small payloads (the link inertia grows 27-fold over the range) is the
    # hardest part of the fit: largest error 7.6 % of the gain's range, typical 0.5 %
    assert np.max(err) < 0.08
    assert np.median(err) < 0.01
    # float32 evaluation as on the DUE changes nothing that matters
    x32 = np.float32(design.tau_pay[7])
    y32 = np.float32(design.k_vsm[5])
    for g, ref in zip(s.gains, fit[7, 5]):
        acc = np.float32(0.0)
        for c, (px, py) in zip(g.coefficients, g.terms):
            acc = np.float32(acc + np.float32(c) * x32 ** np.float32(px) * y32 ** np.float32(py))
        assert float(acc) == pytest.approx(ref, rel=1e-3, abs=1e-6)


def _margins(s: GainSet, p: gd.PlantParameters, xs: np.ndarray, ys: np.ndarray,
             ts: float) -> tuple[np.ndarray, np.ndarray]:
    cont = np.empty((xs.size, ys.size))
    disc = np.empty_like(cont)
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            cont[i, j], disc[i, j] = gd.closed_loop_margins(s.evaluate(x, y), p, x, y, ts)
    return cont, disc


@pytest.mark.parametrize("ts", [1e-3, 5e-3])   # the FMU default and what the thesis ran
def test_project_gainset_is_stable_over_the_grid(plant: gd.PlantParameters, ts: float) -> None:
    xs, ys = gd.design_grid(plant)
    fine_x = np.linspace(xs[0], xs[-1], 29)     # between the grid points too
    fine_y = np.linspace(ys[0], ys[-1], 19)
    for gx, gy in ((xs, ys), (fine_x, fine_y)):
        cont, disc = _margins(gainset("project_lqr"), plant, gx, gy, ts)
        assert np.max(cont) < -1.0
        assert np.max(disc) < 1.0


def test_thesis_gainset_stability_on_the_project_model(plant: gd.PlantParameters) -> None:
    """The Appendix B set on the same linear model: stable on the grid up to K_vsm = 12 N m/rad,
    continuous and at 1 ms; unstable in the corner tau_pay 3.5-5.9 N m, K_vsm > 12 N m/rad
    (15 of 280 points), and at 5 ms marginally unstable (|z| <= 1.01) without payload: findings
    about the thesis set on this model, recorded in codegen/GAIN_DESIGN.md."""
    xs, ys = gd.design_grid(plant)
    s = gainset("thesis_appendix_b")
    soft = ys <= 12.0
    cont, disc = _margins(s, plant, xs, ys, 1e-3)
    assert np.max(cont[:, soft]) < 0.0 and np.max(disc[:, soft]) < 1.0
    unstable = cont >= 0.0
    assert 10 <= int(unstable.sum()) <= 20
    assert np.all(ys[np.nonzero(unstable)[1]] > 12.0)
    _, disc5 = _margins(s, plant, xs[:3], ys[soft], 5e-3)
    assert np.max(disc5[0]) > 1.0 and np.max(disc5[0]) < 1.02     # M = 0
    assert np.max(disc5[1:]) < 1.0                                # M >= 0.26 kg


def test_what_the_thesis_set_follows_from(plant: gd.PlantParameters) -> None:
    """Evidence for the conventions of the Appendix B set: it is close to an LQR whose input is
    the motor current (B = k_t/J_tot) on a model in which the payload adds inertia; a plain LQR
    on Eq. 4.3 (J_p only, torque input) is far off and flips the sign of the gains."""
    def thesis(x: float, y: float) -> list[float]:
        return gainset("thesis_appendix_b").evaluate(x, y)

    close, flips_close = gd.lqr_agreement(thesis, plant, stride=2)
    plain = dataclasses.replace(plant, payload_adds_inertia=False, k_t=1.0)
    far, flips_far = gd.lqr_agreement(thesis, plain, stride=2)
    no_inertia, flips_ni = gd.lqr_agreement(thesis, dataclasses.replace(
        plant, payload_adds_inertia=False), stride=2)
    n = 4 * 10 * 7                                      # gains compared (stride 2)
    assert close < 0.4 and flips_close < 0.02 * n      # within a factor ~1.4 on average
    assert far > 1.0 and flips_far > 0.1 * n
    assert no_inertia > 1.0 and flips_ni > 0.35 * n    # K2 has the opposite sign
    # and on the plain model the thesis set is unstable almost everywhere
    xs, ys = gd.design_grid(plant)
    s = gainset("thesis_appendix_b")
    p0 = dataclasses.replace(plant, payload_adds_inertia=False)
    cont, _ = _margins(s, p0, xs[::4], ys[::3], 1e-3)
    assert np.mean(cont > 0.0) >= 0.8
