"""The project's own gain schedule for the gain-scheduled LQR (thesis section 4.3, Appendix B).

Design (``python -m codegen.gain_design`` writes ``firmware/control/gainsets/project_lqr.toml``):

1. The linear model of thesis Eq. 4.3, state ``x = [omega_p, theta_p, omega_m, theta_m]``, built
   from the defaults of the plant manifest ``fmus/models/ExoskeletonPlant/manifest.toml`` (read
   through :mod:`codegen.manifest`, no value retyped here):

   - link:  J_link omega_p' = -(B_vsm + B_p) omega_p - (G_p + k) theta_p + (k / n) theta_m
   - motor: J_tot omega_m'  = n beta k theta_p - (B_m + beta B_vsm) omega_m - beta k theta_m
            + k_t i
   with k the VSM stiffness (k_L of Eq. 4.2, the scheduling variable K_vsm), G_p the gravity
   torque amplitude of link and payload (the scheduling variable tau_pay: the estimator of
   Eq. 4.20 measures tau_vsm / sin(theta_p), i.e. the whole gravity term
   (M l_M + m_p l_p) g), beta = eta_g / n^2 (the plant's default efficiency_source 1), and
   J_link = J_p + M l_M^2 with M = (G_p - m_p l_p g) / (g l_M) (the plant's default
   payload_adds_inertia; Eq. 4.3 writes J_p only).
2. The input is the motor current i [A] (B = k_t / J_tot), so the gains are in A per state
   unit and u = -K x is the current command, as in the thesis code (Appendix C ``I = u``).
3. LQR with Q = diag(0, 100, 0, 0), R = 0.0331 (Eq. 4.22), python-control ``lqr``, over a grid
   of 280 points (Section 4.3): 20 payloads M = 0 .. 5 kg (the thesis' test range) times 14
   stiffnesses from K_vsm(0) = poly_c1 (Eq. 3.11) to K_vsm at a 0.55 rad deflection
   (assumption: the usable deflection; 15.3 N m/rad with the Eq. 3.10 fit).
4. Each gain fitted by least squares to a 2-D polynomial, powers x^0..x^7 and y^0..y^5 of total
   degree <= 7 (33 terms, Appendix B monomial order, :func:`codegen.gains.monomials`; the
   thesis' poly55 leaves 17 % of the range as error at the knee of small payloads, where the
   link inertia grows 27-fold), written in the schema ``exo-gainset/1`` of
   firmware/control/README.md. See codegen/GAIN_DESIGN.md for both sets compared.

:func:`lqr_gains` and :func:`linear_model` are also what the tests use to check closed-loop
stability of every gain set over the grid.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import control
import numpy as np
from scipy import signal

from codegen.gains import GAINSETS_DIR, monomials
from codegen.manifest import load_manifest

REPO_ROOT = Path(__file__).resolve().parent.parent
PLANT_MANIFEST = REPO_ROOT / "fmus" / "models" / "ExoskeletonPlant" / "manifest.toml"
VSM_PARAMETERS = REPO_ROOT / "fmus" / "physics" / "vsm_parameters.toml"
OUTPUT = GAINSETS_DIR / "project_lqr.toml"

Q = np.diag([0.0, 100.0, 0.0, 0.0])   # Eq. 4.22
R = np.array([[0.0331]])              # Eq. 4.22
N_PAYLOAD, N_STIFFNESS = 20, 14        # 280 grid points (section 4.3)
PAYLOAD_MAX_KG = 5.0                   # thesis test payloads 0 .. 5 kg (sections 4.2, 4.3)
DEFLECTION_MAX = 0.55                  # assumption: largest deflection of the schedule [rad]
X_DEGREE, Y_DEGREE = 7, 5                # x^0..x^7, y^0..y^5 (see fit_polynomial)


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
    eta: float                 # the efficiency the manifest's efficiency_source selects
    k_t: float
    payload_adds_inertia: bool
    poly_c1: float
    poly_c3: float
    eta_g: float               # Appendix C code's efficiency (manifest eta_g)
    eta_table: float           # Table 3.4's eta_wg eta_mg (manifest eta_wg * eta_mg)

    @property
    def beta(self) -> float:
        return self.eta / self.n**2

    @property
    def gravity_arm(self) -> float:
        """m_p l_p g: the gravity torque amplitude of the empty link [N m]."""
        return self.m_p * self.l_p * self.g


def plant_parameters(path: Path = PLANT_MANIFEST) -> PlantParameters:
    """Read the defaults from the plant manifest (and the VSM parameters it includes)."""
    m = load_manifest(path)

    def start(name: str) -> float:
        value = m.variable(name).start
        assert value is not None, name
        return float(value)

    source = int(start("efficiency_source"))
    eta = start("eta_g") if source == 1 else start("eta_wg") * start("eta_mg")
    return PlantParameters(
        J_tot=start("J_tot"), B_m=start("B_m"), B_vsm=start("B_vsm"), J_p=start("J_p"),
        B_p=start("B_p"), m_p=start("m_p"), l_p=start("l_p"), l_M=start("l_M"), g=start("g"),
        n=start("n_gear"), eta=eta, k_t=start("k_t"),
        payload_adds_inertia=bool(m.variable("payload_adds_inertia").start),
        poly_c1=start("poly_c1"), poly_c3=start("poly_c3"),
        eta_g=start("eta_g"), eta_table=start("eta_wg") * start("eta_mg"),
    )


def linear_model(p: PlantParameters, tau_pay: float, k_vsm: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A, B of Eq. 4.3 (state [omega_p, theta_p, omega_m, theta_m], input current [A]) at the
    gravity torque amplitude ``tau_pay`` = G_p [N m] and the stiffness ``k_vsm`` [N m/rad]."""
    mass = max(0.0, tau_pay - p.gravity_arm) / (p.g * p.l_M)
    j_link = p.J_p + (mass * p.l_M**2 if p.payload_adds_inertia else 0.0)
    beta, n, k = p.beta, p.n, k_vsm
    a = np.array([
        [-(p.B_vsm + p.B_p) / j_link, -(tau_pay + k) / j_link, 0.0, k / (j_link * n)],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, n * beta * k / p.J_tot, -(p.B_m + beta * p.B_vsm) / p.J_tot, -beta * k / p.J_tot],
        [0.0, 0.0, 1.0, 0.0],
    ])
    b = np.array([[0.0], [0.0], [p.k_t / p.J_tot], [0.0]])
    return a, b


def lqr_gains(p: PlantParameters, tau_pay: float, k_vsm: float) -> np.ndarray:
    """K (4,) of u = -K x minimising Eq. 4.21 with Q, R of Eq. 4.22."""
    a, b = linear_model(p, tau_pay, k_vsm)
    k, _, _ = control.lqr(a, b, Q, R)
    return np.asarray(k, dtype=float).reshape(4)


def design_grid(p: PlantParameters) -> tuple[np.ndarray, np.ndarray]:
    """The 280-point grid: gravity torque amplitudes (payload 0 .. 5 kg) and stiffnesses."""
    masses = np.linspace(0.0, PAYLOAD_MAX_KG, N_PAYLOAD)
    tau_pay = (masses * p.l_M + p.m_p * p.l_p) * p.g
    k_max = 3.0 * p.poly_c3 * DEFLECTION_MAX**2 + p.poly_c1   # Eq. 3.11
    k_vsm = np.linspace(p.poly_c1, k_max, N_STIFFNESS)
    return tau_pay, k_vsm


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

    def fitted(self) -> np.ndarray:
        xx, yy = np.meshgrid(self.tau_pay, self.k_vsm, indexing="ij")
        return np.stack([evaluate_polynomial(c, self.terms, xx, yy)
                         for c in self.coefficients], axis=-1)


def design(p: PlantParameters | None = None) -> Design:
    p = p or plant_parameters()
    tau_pay, k_vsm = design_grid(p)
    gains = np.array([[lqr_gains(p, x, y) for y in k_vsm] for x in tau_pay])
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
    rel = np.max(np.abs(fit - d.gains), axis=(0, 1)) / np.max(np.abs(d.gains), axis=(0, 1))
    lines = [
        "# The project's gain set: python-control LQR on the linear model of thesis Eq. 4.3 built",
        "# from the plant manifest defaults, fitted to poly55 polynomials. GENERATED by",
        "# `python -m codegen.gain_design` (codegen/gain_design.py); do not edit by hand.",
        "#",
        "# Conventions of THIS set:",
        "#   state order  x = [omega_p, theta_p, omega_m, theta_m] (Eq. 4.3), SI units (rad, rad/s);",
        "#                theta_m is the motor angle, theta_m / n the link-side angle (Eq. 4.15)",
        "#   law          u = -(K1 omega_p + K2 theta_p + K3 omega_m + K4 theta_m) + F theta_ref",
        f"#   output       u is the motor current [A]: LQR input matrix B = k_t / J_tot (k_t = {p.k_t})",
        "#   scheduling   x = tau_pay_hat: gravity torque amplitude of link and payload,",
        "#                (M l_M + m_p l_p) g [N m] (what Eq. 4.20 estimates); y = K_vsm_hat [N m/rad]",
        f"#   model        J_tot = {p.J_tot}, B_m = {p.B_m}, B_vsm = {p.B_vsm}, J_p = {p.J_p},",
        f"#                B_p = {p.B_p}, n = {p.n}, beta = eta_g/n^2 with eta = {p.eta},",
        "#                link inertia J_p + M l_M^2 (plant default payload_adds_inertia),",
        "#                Coulomb friction and self-locking left out (Section 4.1)",
        "#   design       Q = diag(0, 100, 0, 0), R = 0.0331 (Eq. 4.22); grid 20 payloads",
        (f"#                M = 0..{PAYLOAD_MAX_KG} kg x 14 stiffnesses K_vsm(0) .. "
         f"K_vsm({DEFLECTION_MAX} rad) (Eq. 3.11)"),
        (f"#   fit          least squares, x^0..x^{X_DEGREE} y^0..y^{Y_DEGREE} "
         "(Appendix B monomial order); max |fit - LQR| / max|K|"),
        "#                at the grid points: " + ", ".join(
            f"{name} {r:.2e}" for (name, _, _), r in zip(_GAIN_META, rel)),
        "",
        'schema = "exo-gainset/1"',
        'name = "project_lqr"',
        "id = 2",
        ('description = "Project LQR schedule: python-control lqr on Eq. 4.3 (plant manifest '
         f'defaults, current input), Q, R of Eq. 4.22, 280 points, polynomial degrees '
         f'{X_DEGREE}/{Y_DEGREE}"'),
        'source = "codegen/gain_design.py"',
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
                  f"x_degree = {X_DEGREE}", f"y_degree = {Y_DEGREE}", "coefficients = ["]
        lines += [f"  {float(c)!r}," for c in coeffs]
        lines.append("]")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m codegen.gain_design", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=OUTPUT, help="gain-set file to write")
    args = parser.parse_args(argv)
    p = plant_parameters()
    d = design(p)
    args.out.write_text(render_toml(d, p))
    worst = np.max(np.abs(d.fitted() - d.gains)) / np.max(np.abs(d.gains))
    print(f"{args.out}: 280 LQR designs, largest fit error {worst:.3g} of max |K|")
    return 0 if math.isfinite(worst) else 1


if __name__ == "__main__":
    raise SystemExit(main())


def closed_loop_margins(gains: list[float] | np.ndarray, p: PlantParameters, tau_pay: float,
                        k_vsm: float, ts: float) -> tuple[float, float]:
    """(largest real part of eig(A - B K), largest |eig(Ad - Bd K)|) of the linear model with
    u = -K x, continuous and sampled with zero-order hold at ``ts``."""
    a, b = linear_model(p, tau_pay, k_vsm)
    k = np.asarray(gains, dtype=float).reshape(1, 4)
    cont = float(np.max(np.linalg.eigvals(a - b @ k).real))
    ad, bd, *_ = signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), ts, method="zoh")
    disc = float(np.max(np.abs(np.linalg.eigvals(ad - bd @ k))))
    return cont, disc


def lqr_agreement(evaluate: Callable[[float, float], list[float]], p: PlantParameters,
                  stride: int = 1) -> tuple[float, int]:
    """How close a gain schedule is to the LQR of :func:`lqr_gains` for plant parameters p on
    the design grid (every ``stride``-th point of each axis): (mean over grid points and gains
    of |ln(K_set / K_lqr)|, number of gains of opposite sign)."""
    tau_pay, k_vsm = design_grid(p)
    logs, flips = [], 0
    for x in tau_pay[::stride]:
        for y in k_vsm[::stride]:
            ks, kl = np.asarray(evaluate(x, y)), lqr_gains(p, x, y)
            logs += list(np.abs(np.log(np.abs(ks / kl))))
            flips += int(np.sum(np.sign(ks) != np.sign(kl)))
    return float(np.mean(logs)), flips
