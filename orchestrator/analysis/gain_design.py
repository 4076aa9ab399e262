"""The project's own gain schedule for the gain-scheduled LQR (thesis section 4.3, Appendix B),
and the measurements that relate the thesis' Appendix B set to an LQR on the same plant.

Design (``python -m orchestrator.analysis.gain_design`` writes ``firmware/control/gainsets/project_lqr.toml``):

1. The linear model of thesis Eq. 4.3, state ``x = [omega_p, theta_p, omega_m, theta_m]``, built
   from the defaults of the plant manifest ``fmus/models/ExoskeletonPlant/manifest.toml`` (read
   through :mod:`codegen.manifest`, no value retyped here):

   - link:  J_link omega_p' = -(B_vsm + B_p) omega_p - (G_p + k) theta_p + (k / n) theta_m
   - motor: J_tot omega_m'  = n beta k theta_p - (B_m + beta B_vsm) omega_m - beta k theta_m
            + k_t i
   with k the VSM stiffness (k_L of Eq. 4.2, the scheduling variable K_vsm), G_p the gravity
   torque amplitude of link and payload (the scheduling variable tau_pay: the estimator of
   Eq. 4.20 measures tau_vsm / sin(theta_p), i.e. the whole gravity term
   (M l_M + m_p l_p) g), beta of Eqs. 3.12/3.13 exactly as the plant FMU computes it
   (model.c ``efficiency()``/``beta_of()``: the manifest's efficiency_convention 1 =
   1/(eta n^2), 2 = eta/n^2, efficiency_source 1 = eta_wg, 2 = eta_wg eta_mg, 3 = eta_g; the
   default is 1/(eta_wg n^2)), and J_link = J_p + M l_M^2 with
   M = (G_p - m_p l_p g) / (g l_M) (the plant's default payload_adds_inertia; Eq. 4.3 writes
   J_p only).
2. The input is the motor current i [A] (B = k_t / J_tot), so the gains are in A per state
   unit and u = -K x is the current command, as in the thesis code (Appendix C ``I = u``).
3. LQR with Q = diag(0, 100, 0, 0), R = 0.0331 (Eq. 4.22), python-control ``lqr``, over a grid
   of 280 points (Section 4.3): 20 payloads M = 0 .. 5 kg (the thesis' test range) times 14
   stiffnesses from K_vsm(0) = poly_c1 (Eq. 3.11) to K_vsm at a 0.55 rad deflection
   (assumption: the usable deflection; 15.3 N m/rad with the Eq. 3.10 fit - which is also
   where the Appendix B polynomials stop following the LQR, see :func:`stiffness_fit_limit`).
4. Each gain fitted by least squares to a 2-D polynomial, powers x^0..x^7 and y^0..y^5 of total
   degree <= 7 (33 terms, Appendix B monomial order, :func:`codegen.gains.monomials`; the
   thesis' poly55 leaves a large part of the range as error at the knee of small payloads,
   where the link inertia grows 27-fold), written in the schema ``exo-gainset/1`` of
   firmware/control/README.md. See orchestrator/analysis/GAIN_DESIGN.md for both sets compared.

``python -m orchestrator.analysis.gain_design --compare`` prints the comparison with Appendix B
(orchestrator/analysis/GAIN_DESIGN.md, "What the Appendix B set follows from"); ``--check`` compares the
committed project_lqr.toml with a fresh design at the tolerance of :func:`compare_gainset`.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import control
import numpy as np
from scipy import optimize, signal
from threadpoolctl import threadpool_limits

from codegen.gains import GAINSETS_DIR, GainSet, load_gainset, monomials
from codegen.manifest import load_manifest
from orchestrator.common.paths import MODELS_DIR, REPO_ROOT

PLANT_MANIFEST = MODELS_DIR / "ExoskeletonPlant" / "manifest.toml"
VSM_PARAMETERS = REPO_ROOT / "fmus" / "physics" / "vsm_parameters.toml"
OUTPUT = GAINSETS_DIR / "project_lqr.toml"
THESIS_SET = GAINSETS_DIR / "thesis_appendix_b.toml"

Q = np.diag([0.0, 100.0, 0.0, 0.0])   # Eq. 4.22
R = np.array([[0.0331]])              # Eq. 4.22
N_PAYLOAD, N_STIFFNESS = 20, 14        # 280 grid points (section 4.3)
PAYLOAD_MAX_KG = 5.0                   # thesis test payloads 0 .. 5 kg (sections 4.2, 4.3)
DEFLECTION_MAX = 0.55                  # assumption: largest deflection of the schedule [rad]
X_DEGREE, Y_DEGREE = 7, 5                # x^0..x^7, y^0..y^5 (see fit_polynomial)

# model.c efficiency() / beta_of(): the names of the manifest's integer choices
EFFICIENCY_SOURCES = {1: "eta_wg", 2: "eta_wg eta_mg", 3: "eta_g"}
EFFICIENCY_CONVENTIONS = {1: "1/(eta n^2)", 2: "eta/n^2"}


# Many small matrices (4x4 Riccati equations, eigenvalues): BLAS threads only contend, as in
# analysis.stability (measured: the Appendix B domain search 95 s with the default threads
# on a loaded 2-core machine, 9 s with one).
_one_blas_thread = threadpool_limits.wrap(limits=1)


@dataclass(frozen=True)
class PlantParameters:
    """The plant defaults the linear model needs (thesis Table 3.4, Appendix C)."""

    J_tot: float
    B_m: float
    B_vsm: float
    J_p: float
    B_p: float
    m_p: float
    l_p: float
    l_M: float
    g: float
    n: float
    k_t: float
    payload_adds_inertia: bool
    poly_c1: float
    poly_c3: float
    eta_wg: float              # Table 3.4 worm gear
    eta_mg: float              # Table 3.4 motor gearbox
    eta_g: float               # Appendix C code's efficiency (the controllers' constant)
    efficiency_source: int     # manifest efficiency_source (1 eta_wg, 2 eta_wg eta_mg, 3 eta_g)
    efficiency_convention: int  # manifest efficiency_convention (1 1/(eta n^2), 2 eta/n^2)

    def __post_init__(self) -> None:
        if self.efficiency_source not in EFFICIENCY_SOURCES:
            raise ValueError(f"efficiency_source {self.efficiency_source} not one of "
                             f"{sorted(EFFICIENCY_SOURCES)}")
        if self.efficiency_convention not in EFFICIENCY_CONVENTIONS:
            raise ValueError(f"efficiency_convention {self.efficiency_convention} not one of "
                             f"{sorted(EFFICIENCY_CONVENTIONS)}")

    @property
    def eta(self) -> float:
        """The efficiency efficiency_source selects (model.c efficiency())."""
        return {1: self.eta_wg, 2: self.eta_wg * self.eta_mg,
                3: self.eta_g}[self.efficiency_source]

    @property
    def beta(self) -> float:
        """beta of Eqs. 3.12/3.13 as the plant computes it (model.c beta_of())."""
        if self.efficiency_convention == 2:
            return self.eta / self.n**2
        return 1.0 / (self.eta * self.n**2)

    @property
    def eta_table(self) -> float:
        """Table 3.4's two stages, eta_wg eta_mg."""
        return self.eta_wg * self.eta_mg

    @property
    def gravity_arm(self) -> float:
        """m_p l_p g: the gravity torque amplitude of the empty link [N m]."""
        return self.m_p * self.l_p * self.g

    def describe_beta(self) -> str:
        return (f"beta = {EFFICIENCY_CONVENTIONS[self.efficiency_convention]} with eta = "
                f"{EFFICIENCY_SOURCES[self.efficiency_source]} = {self.eta:.6g}")


def plant_parameters(path: Path = PLANT_MANIFEST) -> PlantParameters:
    """Read the defaults from the plant manifest (and the VSM parameters it includes)."""
    m = load_manifest(path)

    def start(name: str) -> float:
        value = m.variable(name).start
        assert value is not None, name
        return float(value)

    return PlantParameters(
        J_tot=start("J_tot"), B_m=start("B_m"), B_vsm=start("B_vsm"), J_p=start("J_p"),
        B_p=start("B_p"), m_p=start("m_p"), l_p=start("l_p"), l_M=start("l_M"), g=start("g"),
        n=start("n_gear"), k_t=start("k_t"),
        payload_adds_inertia=bool(m.variable("payload_adds_inertia").start),
        poly_c1=start("poly_c1"), poly_c3=start("poly_c3"),
        eta_wg=start("eta_wg"), eta_mg=start("eta_mg"), eta_g=start("eta_g"),
        efficiency_source=int(start("efficiency_source")),
        efficiency_convention=int(start("efficiency_convention")),
    )


def linear_model(p: PlantParameters, tau_pay: float, k_vsm: float,
                 beta: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A, B of Eq. 4.3 (state [omega_p, theta_p, omega_m, theta_m], input current [A]) at the
    gravity torque amplitude ``tau_pay`` = G_p [N m] and the stiffness ``k_vsm`` [N m/rad];
    ``beta`` replaces the plant's beta (for the free fit of :func:`fit_beta_n2`)."""
    mass = max(0.0, tau_pay - p.gravity_arm) / (p.g * p.l_M)
    j_link = p.J_p + (mass * p.l_M**2 if p.payload_adds_inertia else 0.0)
    beta = p.beta if beta is None else beta
    n, k = p.n, k_vsm
    a = np.array([
        [-(p.B_vsm + p.B_p) / j_link, -(tau_pay + k) / j_link, 0.0, k / (j_link * n)],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, n * beta * k / p.J_tot, -(p.B_m + beta * p.B_vsm) / p.J_tot, -beta * k / p.J_tot],
        [0.0, 0.0, 1.0, 0.0],
    ])
    b = np.array([[0.0], [0.0], [p.k_t / p.J_tot], [0.0]])
    return a, b


def lqr_gains(p: PlantParameters, tau_pay: float, k_vsm: float,
              beta: float | None = None) -> np.ndarray:
    """K (4,) of u = -K x minimising Eq. 4.21 with Q, R of Eq. 4.22."""
    a, b = linear_model(p, tau_pay, k_vsm, beta)
    k, _, _ = control.lqr(a, b, Q, R)
    return np.asarray(k, dtype=float).reshape(4)


def payload_torque(p: PlantParameters, mass: float | np.ndarray) -> float | np.ndarray:
    """The scheduling variable x for a payload mass M: (M l_M + m_p l_p) g [N m]."""
    return mass * p.l_M * p.g + p.gravity_arm


def design_grid(p: PlantParameters) -> tuple[np.ndarray, np.ndarray]:
    """The 280-point grid: gravity torque amplitudes (payload 0 .. 5 kg) and stiffnesses."""
    tau_pay = payload_torque(p, np.linspace(0.0, PAYLOAD_MAX_KG, N_PAYLOAD))
    k_max = 3.0 * p.poly_c3 * DEFLECTION_MAX**2 + p.poly_c1   # Eq. 3.11
    k_vsm = np.linspace(p.poly_c1, k_max, N_STIFFNESS)
    return np.asarray(tau_pay), k_vsm


@_one_blas_thread
def lqr_grid(p: PlantParameters, xs: Sequence[float], ys: Sequence[float],
             beta: float | None = None) -> np.ndarray:
    """(len(xs), len(ys), 4) LQR gains."""
    return np.array([[lqr_gains(p, x, y, beta) for y in ys] for x in xs])


def gainset_grid(s: GainSet, xs: Sequence[float], ys: Sequence[float],
                 clamp: bool = True) -> np.ndarray:
    """(len(xs), len(ys), 4) gains of a gain set (double precision, clamped like the C code)."""
    return np.array([[s.evaluate(x, y, clamp=clamp) for y in ys] for x in xs])


def fit_polynomial(x: np.ndarray, y: np.ndarray, values: np.ndarray,
                   terms: list[tuple[int, int]]) -> np.ndarray:
    """Least-squares coefficients of sum c_j x^px_j y^py_j (columns scaled for conditioning,
    coefficients returned for the unscaled x, y)."""
    sx, sy = float(np.max(np.abs(x))), float(np.max(np.abs(y)))
    cols = np.column_stack([(x / sx) ** px * (y / sy) ** py for px, py in terms])
    c, *_ = np.linalg.lstsq(cols, values, rcond=None)
    return np.array([cj / (sx**px * sy**py) for cj, (px, py) in zip(c, terms)])


def evaluate_polynomial(coeffs: np.ndarray, terms: list[tuple[int, int]], x: np.ndarray,
                        y: np.ndarray) -> np.ndarray:
    return sum(c * x**px * y**py for c, (px, py) in zip(coeffs, terms))


@dataclass(frozen=True)
class Design:
    tau_pay: np.ndarray          # grid axes
    k_vsm: np.ndarray
    gains: np.ndarray            # (N_PAYLOAD, N_STIFFNESS, 4) LQR gains at the grid points
    terms: list[tuple[int, int]]
    coefficients: np.ndarray     # (4, n_terms)

    @property
    def degrees(self) -> tuple[int, int]:
        """The highest powers of x and of y among the fitted terms."""
        return max(px for px, _ in self.terms), max(py for _, py in self.terms)

    def fitted(self) -> np.ndarray:
        xx, yy = np.meshgrid(self.tau_pay, self.k_vsm, indexing="ij")
        return np.stack([evaluate_polynomial(c, self.terms, xx, yy)
                         for c in self.coefficients], axis=-1)

    def evaluate(self, x: float, y: float) -> np.ndarray:
        """The fitted polynomials at (x, y), clamped into the grid like the C code."""
        x = min(max(x, float(self.tau_pay[0])), float(self.tau_pay[-1]))
        y = min(max(y, float(self.k_vsm[0])), float(self.k_vsm[-1]))
        return np.array([evaluate_polynomial(c, self.terms, np.float64(x), np.float64(y))
                         for c in self.coefficients], dtype=float)


@_one_blas_thread
def design(p: PlantParameters | None = None) -> Design:
    p = p or plant_parameters()
    tau_pay, k_vsm = design_grid(p)
    gains = lqr_grid(p, tau_pay, k_vsm)
    xx, yy = np.meshgrid(tau_pay, k_vsm, indexing="ij")
    terms = monomials(X_DEGREE, Y_DEGREE)
    coeffs = np.array([fit_polynomial(xx.ravel(), yy.ravel(), gains[..., i].ravel(), terms)
                       for i in range(4)])
    return Design(tau_pay, k_vsm, gains, terms, coeffs)


_GAIN_META = (("K1", "omega_p", "A.s/rad"), ("K2", "theta_p", "A/rad"),
              ("K3", "omega_m", "A.s/rad"), ("K4", "theta_m", "A/rad"))


def render_toml(d: Design, p: PlantParameters) -> str:
    """The gain set in the schema exo-gainset/1 (firmware/control/README.md)."""
    fit = d.fitted()
    x_degree, y_degree = d.degrees
    rel = np.max(np.abs(fit - d.gains), axis=(0, 1)) / np.max(np.abs(d.gains), axis=(0, 1))
    lines = [
        "# The project's gain set: python-control LQR on the linear model of thesis Eq. 4.3 built",
        "# from the plant manifest defaults, fitted to 2-D polynomials. GENERATED by",
        "# `python -m orchestrator.analysis.gain_design` (orchestrator/analysis/gain_design.py); do not edit by hand.",
        "# tests/test_gain_design.py compares it with a fresh design at a tolerance on the",
        "# closed-loop eigenvalues (orchestrator/analysis/GAIN_DESIGN.md), not character by character.",
        "#",
        "# Conventions of THIS set:",
        "#   state order  x = [omega_p, theta_p, omega_m, theta_m] (Eq. 4.3), SI units (rad, rad/s);",
        "#                theta_m is the motor angle, theta_m / n the link-side angle (Eq. 4.15)",
        "#   law          u = -(K1 omega_p + K2 theta_p + K3 omega_m + K4 theta_m) + F theta_ref",
        f"#   output       u is the motor current [A]: LQR input matrix B = k_t / J_tot (k_t = {p.k_t})",
        "#   scheduling   x = tau_pay_hat: gravity torque amplitude of link and payload,",
        "#                (M l_M + m_p l_p) g [N m] (what Eq. 4.20 estimates); y = K_vsm_hat [N m/rad]",
        f"#   model        J_tot = {p.J_tot}, B_m = {p.B_m}, B_vsm = {p.B_vsm}, J_p = {p.J_p},",
        f"#                B_p = {p.B_p}, n = {p.n}, {p.describe_beta()}",
        (f"#                (the plant's efficiency_convention {p.efficiency_convention}, "
         f"efficiency_source {p.efficiency_source}), beta = {p.beta:.6g},"),
        "#                link inertia J_p + M l_M^2 (plant default payload_adds_inertia),",
        "#                Coulomb friction and self-locking left out (Section 4.1)",
        "#   design       Q = diag(0, 100, 0, 0), R = 0.0331 (Eq. 4.22); grid 20 payloads",
        (f"#                M = 0..{PAYLOAD_MAX_KG} kg x 14 stiffnesses K_vsm(0) .. "
         f"K_vsm({DEFLECTION_MAX} rad) (Eq. 3.11)"),
        (f"#   fit          least squares, x^0..x^{x_degree} y^0..y^{y_degree} "
         "(Appendix B monomial order); max |fit - LQR| / max|K|"),
        "#                at the grid points: " + ", ".join(
            f"{name} {r:.2e}" for (name, _, _), r in zip(_GAIN_META, rel)),
        "",
        'schema = "exo-gainset/1"',
        'name = "project_lqr"',
        "id = 2",
        ('description = "Project LQR schedule: python-control lqr on Eq. 4.3 (plant manifest '
         f'defaults, current input, {p.describe_beta()}), Q, R of Eq. 4.22, 280 points, '
         f'polynomial degrees {x_degree}/{y_degree}"'),
        'source = "orchestrator/analysis/gain_design.py"',
        'output = "current"',
        'feedforward = "appendix_c"',
        'state_order = ["omega_p", "theta_p", "omega_m", "theta_m"]',
        'monomial_order = "total_degree_then_falling_x"',
        "",
        "[scheduling]",
        'x = "tau_pay_hat"',
        'x_unit = "N.m"',
        f"x_min = {float(d.tau_pay[0])!r}",
        f"x_max = {float(d.tau_pay[-1])!r}",
        'y = "k_vsm_hat"',
        'y_unit = "N.m/rad"',
        f"y_min = {float(d.k_vsm[0])!r}",
        f"y_max = {float(d.k_vsm[-1])!r}",
    ]
    for (name, state, unit), coeffs in zip(_GAIN_META, d.coefficients):
        lines += ["", "[[gain]]", f'name = "{name}"', f'state = "{state}"', f'unit = "{unit}"',
                  f"x_degree = {x_degree}", f"y_degree = {y_degree}", "coefficients = ["]
        lines += [f"  {float(c)!r}," for c in coeffs]
        lines.append("]")
    return "\n".join(lines) + "\n"


# ---- closed loop ----------------------------------------------------------------------------

def closed_loop_margins(gains: Sequence[float] | np.ndarray, p: PlantParameters, tau_pay: float,
                        k_vsm: float, ts: float) -> tuple[float, float]:
    """(largest real part of eig(A - B K), largest |eig(Ad - Bd K)|) of the linear model with
    u = -K x, continuous and sampled with zero-order hold at ``ts``."""
    cont, (disc,) = _margins(gains, p, tau_pay, k_vsm, (ts,))
    return cont, disc


def _margins(gains: Sequence[float] | np.ndarray, p: PlantParameters, tau_pay: float,
             k_vsm: float, ts: Sequence[float]) -> tuple[float, list[float]]:
    """:func:`closed_loop_margins` for several sample periods: the model and the continuous
    eigenvalues once, the zero-order-hold discretisation per period."""
    a, b = linear_model(p, tau_pay, k_vsm)
    k = np.asarray(gains, dtype=float).reshape(1, 4)
    cont = float(np.max(np.linalg.eigvals(a - b @ k).real))
    disc = []
    for t in ts:
        ad, bd, *_ = signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), t, method="zoh")
        disc.append(float(np.max(np.abs(np.linalg.eigvals(ad - bd @ k)))))
    return cont, disc


def closed_loop_eigenvalues(gains: np.ndarray, p: PlantParameters, tau_pay: float,
                            k_vsm: float) -> np.ndarray:
    a, b = linear_model(p, tau_pay, k_vsm)
    return np.linalg.eigvals(a - b @ np.asarray(gains, dtype=float).reshape(1, 4))


def eigenvalue_sensitivity(gains: np.ndarray, p: PlantParameters, tau_pay: float,
                           k_vsm: float) -> tuple[np.ndarray, np.ndarray]:
    """(eigenvalues lambda_j of A - B K, |d lambda_j / d K_i| (4, 4)): first-order perturbation
    of a simple eigenvalue, d lambda = w^H (-B dK) v / (w^H v) with right/left eigenvectors
    v, w."""
    a, b = linear_model(p, tau_pay, k_vsm)
    acl = a - b @ np.asarray(gains, dtype=float).reshape(1, 4)
    lam, vr = np.linalg.eig(acl)
    wl = np.linalg.inv(vr).conj().T            # columns: left eigenvectors, w_j^H v_j = 1
    wb = wl.conj().T @ b                       # (4, 1): w_j^H B
    return lam, np.abs(wb * vr.T)              # d lambda_j / d K_i = -(w_j^H B) v_j[i]


def evaluation_points(d: Design) -> list[tuple[float, float]]:
    """The design grid and the midpoints between its lines (527 points)."""
    xm = 0.5 * (d.tau_pay[1:] + d.tau_pay[:-1])
    ym = 0.5 * (d.k_vsm[1:] + d.k_vsm[:-1])
    return ([(float(x), float(y)) for x in d.tau_pay for y in d.k_vsm]
            + [(float(x), float(y)) for x in xm for y in ym])


EIGENVALUE_RTOL = 1e-3   # committed vs fresh design: closed-loop eigenvalues within 0.1 %


@_one_blas_thread
def gain_tolerance(d: Design, p: PlantParameters, eig_rtol: float = EIGENVALUE_RTOL) -> float:
    """The largest r such that a deviation of every gain by up to r max|K_i| (its range over
    the grid) moves no closed-loop eigenvalue by more than ``eig_rtol`` |lambda| (first order,
    worst case over the evaluation points and the signs)."""
    scale = np.max(np.abs(d.gains), axis=(0, 1))
    worst = math.inf
    for x, y in evaluation_points(d):
        lam, sens = eigenvalue_sensitivity(d.evaluate(x, y), p, x, y)
        worst = min(worst, float(np.min(eig_rtol * np.abs(lam) / (sens @ scale))))
    return worst


@_one_blas_thread
def compare_gainset(s: GainSet, d: Design, p: PlantParameters,
                    eig_rtol: float = EIGENVALUE_RTOL) -> list[str]:
    """Differences that matter between a committed gain set and a fresh design (empty: the
    same schedule). Checked at the grid points and between them: each gain within
    :func:`gain_tolerance` of its range, and every closed-loop eigenvalue of the linear model
    within ``eig_rtol`` of its own magnitude. LAPACK's rounding (1e-12 or so) is far inside;
    a change of the plant or of Q, R is far outside."""
    problems: list[str] = []
    if (s.name, s.id, s.output, s.feedforward) != ("project_lqr", 2, "current", "appendix_c"):
        problems.append(f"metadata {(s.name, s.id, s.output, s.feedforward)}")
    for label, have, want in (("x_min", s.x_min, d.tau_pay[0]), ("x_max", s.x_max, d.tau_pay[-1]),
                              ("y_min", s.y_min, d.k_vsm[0]), ("y_max", s.y_max, d.k_vsm[-1])):
        if not math.isclose(have, float(want), rel_tol=1e-9):
            problems.append(f"domain {label} = {have!r}, the design gives {float(want)!r}")
    r = gain_tolerance(d, p, eig_rtol)
    scale = np.max(np.abs(d.gains), axis=(0, 1))
    worst_gain = np.zeros(4)
    worst_eig = 0.0
    for x, y in evaluation_points(d):
        kc, kf = np.asarray(s.evaluate(x, y)), d.evaluate(x, y)
        worst_gain = np.maximum(worst_gain, np.abs(kc - kf) / scale)
        lc = closed_loop_eigenvalues(kc, p, x, y)
        lf = closed_loop_eigenvalues(kf, p, x, y)
        dist = np.abs(lc[:, None] - lf[None, :])
        rows, cols = optimize.linear_sum_assignment(dist)
        worst_eig = max(worst_eig, float(np.max(dist[rows, cols] / np.abs(lf[cols]))))
    for (name, _, _), w in zip(_GAIN_META, worst_gain):
        if w > r:
            problems.append(f"{name} differs by {w:.3g} of its range (tolerance {r:.3g})")
    if worst_eig > eig_rtol:
        problems.append(f"closed-loop eigenvalues differ by {worst_eig:.3g} (tolerance {eig_rtol})")
    return problems


# ---- the Appendix B set compared with an LQR on the same plant ------------------------------

COMPARE_MASSES = (0.0, 1.1, 2.5, 5.0)          # kg: empty, section 7 payloads, the test maximum
COMPARE_STIFFNESSES = (1.596, 5.0, 10.0, 15.0)   # N m/rad: K_vsm(0) .. the design grid's top


@dataclass(frozen=True)
class Agreement:
    """How close a gain set is to an LQR (Eq. 4.22) on the design grid."""

    label: str
    beta_n2: float
    median_rel: np.ndarray     # (4,) median over the grid of |K_set / K_lqr - 1|, K1..K4
    median_all: float          # the same over all gains
    k2_nk4: float              # median |(K2 + n K4)_set / (K2 + n K4)_lqr - 1|
    sign_flips: int            # gains of opposite sign
    count: int                 # gains compared


def agreement(set_gains: np.ndarray, lqr: np.ndarray, n: float, label: str,
              beta_n2: float) -> Agreement:
    rel = np.abs(set_gains - lqr) / np.abs(lqr)
    s_set = set_gains[..., 1] + n * set_gains[..., 3]
    s_lqr = lqr[..., 1] + n * lqr[..., 3]
    return Agreement(label, beta_n2, np.median(rel.reshape(-1, 4), axis=0), float(np.median(rel)),
                     float(np.median(np.abs(s_set / s_lqr - 1.0))),
                     int(np.sum(np.sign(set_gains) != np.sign(lqr))), int(set_gains.size))


FIT_OBJECTIVES = ("scaled", "log", "median")


@_one_blas_thread
def fit_beta_n2(set_gains: np.ndarray, p: PlantParameters, xs: Sequence[float],
                ys: Sequence[float], bounds: tuple[float, float] = (0.3, 30.0),
                objective: str = "scaled") -> float:
    """The beta n^2 whose LQR comes closest to ``set_gains`` (len(xs), len(ys), 4); bounded
    scalar search in log(beta n^2). beta n^2 = 1/eta for beta = 1/(eta n^2), eta for
    beta = eta/n^2. Objectives: "scaled" least squares of the differences, each gain scaled
    by its RMS over the grid (so K1..K4 weigh alike; the default); "log" least squares of
    ln|K_set / K_lqr|; "median" the median relative error (robust to the knee at M = 0)."""
    if objective not in FIT_OBJECTIVES:
        raise ValueError(f"objective {objective!r} not one of {FIT_OBJECTIVES}")
    rms = np.sqrt(np.mean(set_gains**2, axis=(0, 1)))

    def cost(log_bn2: float) -> float:
        lqr = lqr_grid(p, xs, ys, beta=math.exp(log_bn2) / p.n**2)
        if objective == "log":
            return float(np.sum(np.log(np.abs(set_gains / lqr)) ** 2))
        if objective == "median":
            return float(np.median(np.abs(set_gains - lqr) / np.abs(lqr)))
        return float(np.sum(((set_gains - lqr) / rms) ** 2))

    res = optimize.minimize_scalar(cost, bounds=(math.log(bounds[0]), math.log(bounds[1])),
                                   method="bounded", options={"xatol": 1e-4})
    return math.exp(float(res.x))


@dataclass(frozen=True)
class FitLimit:
    """Where a gain set's polynomials stop following the LQR in K_vsm (see stiffness_fit_limit)."""

    y_limit: float             # [N m/rad]
    tolerance: float           # the deviation that defines it
    interior: tuple[float, float]
    y: np.ndarray              # profile: stiffnesses and the deviation e(y)
    deviation: np.ndarray


def k2_nk4_deviation(s: GainSet, p: PlantParameters, xs: Sequence[float], y: float) -> float:
    """e(y) = max over xs of |(K2 + n K4)_set / (K2 + n K4)_lqr - 1| (unclamped polynomials)."""
    worst = 0.0
    for x in xs:
        ks = s.evaluate(x, y, clamp=False)
        kl = lqr_gains(p, x, y)
        worst = max(worst, abs((ks[1] + p.n * ks[3]) / (kl[1] + p.n * kl[3]) - 1.0))
    return worst


@_one_blas_thread
def stiffness_fit_limit(s: GainSet, p: PlantParameters, step: float = 0.05,
                        y_stop: float = 40.0) -> FitLimit:
    """The K_vsm up to which the polynomials of ``s`` follow the LQR (Eq. 4.22) on plant p.

    Measure: K2 + n K4 (the position gain the loop applies to theta_p with theta_m = n theta_p,
    i.e. the closed loop's static stiffness; Appendix C F_pre uses the same sum). The LQR fixes
    it tightly while trading K2 against K4, so it separates the polynomials' extrapolation
    from the model details that move K2 and K4 alone. e(y) = max over the design payloads of
    the relative deviation. Tolerance: twice the largest e(y) in the central half of the
    design grid's stiffness range (well inside any plausible fitted range). The limit is the
    first stiffness above that central half at which e(y) exceeds the tolerance (linear
    interpolation between the ``step`` samples)."""
    xs, ys = design_grid(p)
    span = float(ys[-1] - ys[0])
    interior = (float(ys[0]) + 0.25 * span, float(ys[-1]) - 0.25 * span)
    y_in = np.arange(interior[0], interior[1] + 1e-9, step)
    e_in = [k2_nk4_deviation(s, p, xs, y) for y in y_in]
    tol = 2.0 * max(e_in)
    prof_y, prof_e = [], []
    y_prev, e_prev = float(y_in[-1]), e_in[-1]
    limit = math.nan
    y = y_prev
    while y < y_stop:
        y = y_prev + step
        e = k2_nk4_deviation(s, p, xs, y)
        prof_y.append(y)
        prof_e.append(e)
        if e > tol:
            limit = y_prev + (tol - e_prev) / (e - e_prev) * step
            break
        y_prev, e_prev = y, e
    return FitLimit(limit, tol, interior, np.array(prof_y), np.array(prof_e))


@_one_blas_thread
def stability_over(evaluate: Callable[[float, float], Sequence[float]], p: PlantParameters,
                   masses: np.ndarray, stiffnesses: np.ndarray, ts: Sequence[float] = (1e-3, 5e-3)
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(largest Re eig continuous (M, K), largest |z| (len(ts), M, K)) of the linear model with
    the gains ``evaluate(tau_pay, k_vsm)``."""
    cont = np.empty((masses.size, stiffnesses.size))
    disc = np.empty((len(ts), masses.size, stiffnesses.size))
    for i, m in enumerate(masses):
        x = float(payload_torque(p, m))
        for j, y in enumerate(stiffnesses):
            cont[i, j], disc[:, i, j] = _margins(evaluate(x, float(y)), p, x, float(y), ts)
    return cont, disc


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) >= 1e-3 else f"{v:.2e}"


@_one_blas_thread
def comparison_report(p: PlantParameters | None = None, s: GainSet | None = None) -> str:
    """The numbers of orchestrator/analysis/GAIN_DESIGN.md "What the Appendix B set follows from" (markdown)."""
    p = p or plant_parameters()
    s = s or load_gainset(THESIS_SET)
    out: list[str] = [(f"Plant: {p.describe_beta()}, beta n^2 = {p.beta * p.n**2:.4g}; LQR Q, R "
                      "of Eq. 4.22, current input, link inertia J_p + M l_M^2."), ""]
    out += [("| M [kg] | x = tau_pay [N m] | K_vsm [N m/rad] | K1 thesis / LQR (ratio) | "
            "K2 thesis / LQR (ratio) | K3 thesis / LQR (ratio) | K4 thesis / LQR (ratio) | "
            "K2 + n K4 thesis / LQR |"),
            "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for m in COMPARE_MASSES:
        x = float(payload_torque(p, m))
        for y in COMPARE_STIFFNESSES:
            kt = np.asarray(s.evaluate(x, y, clamp=False))
            kl = lqr_gains(p, x, y)
            cells = [f"{_fmt(a)} / {_fmt(b)} ({a / b:.2f})" for a, b in zip(kt, kl)]
            out.append(f"| {m} | {x:.3f} | {y} | " + " | ".join(cells)
                       + f" | {kt[1] + p.n * kt[3]:.2f} / {kl[1] + p.n * kl[3]:.2f} |")
    xs, ys = design_grid(p)
    thesis = gainset_grid(s, xs, ys, clamp=False)
    bn2_fit = fit_beta_n2(thesis, p, xs, ys)
    cases = [(label, _with_efficiency(p, src, conv)) for label, src, conv in (
        ("plant default: 1/(eta_wg n^2)", 1, 1), ("1/(eta_wg eta_mg n^2)", 2, 1),
        ("before issue 12: eta_g/n^2", 3, 2))]
    out += ["", f"Design grid ({xs.size} x {ys.size} points, K_vsm {ys[0]:.3f}..{ys[-1]:.2f}):", "",
            ("| beta | beta n^2 | median rel. error K1, K2, K3, K4 | all gains | K2 + n K4 | "
            "opposite sign |"), "| --- | --- | --- | --- | --- | --- |"]
    for label, q in cases:
        out.append(_agreement_row(label, agreement(thesis, lqr_grid(q, xs, ys), q.n, label,
                                                   q.beta * q.n**2)))
    out.append(_agreement_row("free fit", agreement(
        thesis, lqr_grid(p, xs, ys, beta=bn2_fit / p.n**2), p.n, "free fit", bn2_fit)))
    lqr_default = lqr_grid(p, xs, ys)
    out.append(_agreement_row(
        f"default, without the M = 0 row (payload >= {PAYLOAD_MAX_KG / (xs.size - 1):.2f} kg)",
        agreement(thesis[1:], lqr_default[1:], p.n, "", p.beta * p.n**2)))
    # the other reading of x: the payload torque alone, M g l_M (the set evaluated at x - m_p l_p g)
    shifted = np.array([[s.evaluate(float(x) - p.gravity_arm, float(y), clamp=False) for y in ys]
                        for x in xs])
    out.append(_agreement_row("default, x read as the payload torque M g l_M",
                              agreement(shifted, lqr_default, p.n, "", p.beta * p.n**2)))
    for label, q in (("default, but link inertia J_p only", replace(p, payload_adds_inertia=False)),
                     ("default, but torque input (k_t = 1)", replace(p, k_t=1.0))):
        out.append(_agreement_row(label, agreement(thesis, lqr_grid(q, xs, ys), q.n, label,
                                                   q.beta * q.n**2)))
    out += ["", (f"Free fit: beta n^2 = {bn2_fit:.3f}, i.e. eta = {1.0 / bn2_fit:.3f} if "
            f"beta = 1/(eta n^2) (eta_wg = {p.eta_wg}, eta_wg eta_mg = {p.eta_table:.3f}), or "
            f"eta = {bn2_fit:.2f} if beta = eta/n^2 (eta_g = {p.eta_g}).")]
    others = {o: fit_beta_n2(thesis, p, xs, ys, objective=o) for o in FIT_OBJECTIVES[1:]}
    out += ["Other objectives: " + ", ".join(
        f"{o}: beta n^2 = {v:.3f} (eta = {1.0 / v:.3f})" for o, v in others.items()) + "."]
    flips = np.argwhere(np.sign(thesis) != np.sign(lqr_default))
    out += ["", "Opposite signs (default plant): " + ", ".join(
        f"K{g + 1} at M = {(xs[i] - p.gravity_arm) / (p.g * p.l_M):.2f} kg, "
        f"K_vsm = {ys[j]:.2f}" for i, j, g in flips) + "."]
    lim = stiffness_fit_limit(s, p)
    out += ["", (f"Fitted stiffness range: tolerance {100 * lim.tolerance:.2f} % (2 x the largest "
            f"e(y) for K_vsm {lim.interior[0]:.2f}..{lim.interior[1]:.2f}); e(y) exceeds it at "
            f"K_vsm = {lim.y_limit:.2f} N m/rad."), "",
            "| K_vsm [N m/rad] | e(y) = max over payloads of abs((K2 + n K4) / LQR - 1) |",
            "| --- | --- |"]
    for y in (5.0, 10.0, 12.0, 14.0, 15.0, 15.5, 16.0, 17.0, 18.0, 20.0, 25.0, 30.0, 39.0):
        out.append(f"| {y} | {100 * k2_nk4_deviation(s, p, xs, y):.2f} % |")
    out += ["", ("| K_vsm [N m/rad] | K2 over the payloads, polynomial [A/rad] | "
            "K2 LQR [A/rad] |"), "| --- | --- | --- |"]
    for y in (15.0, 20.0, 25.0, 30.0, 39.0):
        k2 = [s.evaluate(float(x), y, clamp=False)[1] for x in xs]
        k2l = [lqr_gains(p, float(x), y)[1] for x in xs]
        out.append(f"| {y} | {min(k2):.3g} .. {max(k2):.3g} | {min(k2l):.3g} .. {max(k2l):.3g} |")
    out += ["", "In x (beyond the payload range too): abs((K2 + n K4) / LQR - 1) at",
            "", "| x [N m] | K_vsm = 4 | K_vsm = 8 | K_vsm = 12 |", "| --- | --- | --- | --- |"]
    for x in (0.0, float(xs[0]), 3.0, 6.0, float(xs[-1]), 11.0, 12.0, 14.0):
        cells = []
        for y in (4.0, 8.0, 12.0):
            ks, kl = s.evaluate(x, y, clamp=False), lqr_gains(p, max(x, p.gravity_arm), y)
            cells.append(f"{100 * abs((ks[1] + p.n * ks[3]) / (kl[1] + p.n * kl[3]) - 1):.2f} %")
        out.append(f"| {x:.3f} | " + " | ".join(cells) + " |")
    masses = np.linspace(0.0, PAYLOAD_MAX_KG, 12)
    stiff = np.linspace(p.poly_c1, s.y_max, 11)
    out += ["", (f"Stability of the Appendix B set (clamped as in the C code) on the linear model, "
            f"{masses.size} payloads 0..{PAYLOAD_MAX_KG} kg x {stiff.size} K_vsm "
            f"{stiff[0]}..{stiff[-1]} (the set's domain):"), "",
            ("| plant beta | unstable (continuous) | max Re [1/s] | max abs(z) 1 ms | "
            "max abs(z) 5 ms |"), "| --- | --- | --- | --- | --- |"]
    for label, (_, q) in zip(("1/(eta_wg n^2) (default)", "1/(eta_wg eta_mg n^2)",
                              "eta_g/n^2 (before issue 12)"), cases):
        cont, disc = stability_over(s.evaluate, q, masses, stiff)
        out.append(f"| {label} | {int(np.sum(cont >= 0.0))} of {cont.size} | "
                   f"{np.max(cont):+.2f} | {np.max(disc[0]):.4f} | {np.max(disc[1]):.4f} |")
    return "\n".join(out) + "\n"


def _with_efficiency(p: PlantParameters, source: int, convention: int) -> PlantParameters:
    return replace(p, efficiency_source=source, efficiency_convention=convention)


def _agreement_row(label: str, a: Agreement) -> str:
    """One row of the comparison table: | label | beta n^2 | medians | K2 + n K4 | signs |."""
    return (f"| {label} | {a.beta_n2:.3f} | " + ", ".join(f"{100 * v:.1f} %" for v in a.median_rel)
            + f" | {100 * a.median_all:.1f} % | {100 * a.k2_nk4:.2f} % | "
            f"{a.sign_flips} of {a.count} |")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m orchestrator.analysis.gain_design", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUTPUT, help="gain-set file to write")
    parser.add_argument("--compare", action="store_true",
                        help="print the comparison with Appendix B (GAIN_DESIGN.md) and exit")
    parser.add_argument("--check", action="store_true",
                        help="compare the committed --out file with a fresh design; exit 1 if stale")
    args = parser.parse_args(argv)
    p = plant_parameters()
    if args.compare:
        print(comparison_report(p), end="")
        return 0
    d = design(p)
    if args.check:
        problems = compare_gainset(load_gainset(args.out), d, p)
        for line in problems:
            print(f"{args.out}: {line}")
        print(f"{args.out}: {'stale' if problems else 'matches the design'} "
              f"(gain tolerance {gain_tolerance(d, p):.3g} of range, eigenvalues "
              f"{EIGENVALUE_RTOL})")
        return 1 if problems else 0
    args.out.write_text(render_toml(d, p))
    worst = np.max(np.abs(d.fitted() - d.gains)) / np.max(np.abs(d.gains))
    print(f"{args.out}: 280 LQR designs, largest fit error {worst:.3g} of max |K|")
    return 0 if math.isfinite(worst) else 1


if __name__ == "__main__":
    raise SystemExit(main())
