"""Independent references: the seed equations re-derived here, in Python, from the
documents (not from the project's C code)."""

from __future__ import annotations

import math

import numpy as np

# ---- Thesis Eq. 3.10 / 3.11: polynomial fit of the measured VSM curve -------------------


def vsm_poly_torque(theta_d: np.ndarray | float) -> np.ndarray:
    x = np.asarray(theta_d, dtype=float)
    return 15.13 * x**3 + 2.319e-16 * x**2 + 1.596 * x - 5.151e-17


def vsm_poly_stiffness(theta_d: np.ndarray | float) -> np.ndarray:
    x = np.asarray(theta_d, dtype=float)
    return 45.39 * x**2 + 4.6380e-16 * x + 1.596


# ---- Thesis Eqs. 3.1-3.9, Table 3.1: geometric rubber-band model --------------------------
TABLE_3_1 = {"L13": 0.0176, "l1": 0.015, "l3": 0.034, "R": 0.004, "k_s": 4000.0, "N": 6,
             "F0": 7.0}


def band_length(theta_d: complex, L13: float, l1: float, l3: float, R: float) -> complex:
    """Eqs. 3.3-3.5: P = L13 + L1 + L3 + R * 2 pi (complex-safe for complex-step)."""
    s, c = np.sin(theta_d), np.cos(theta_d)
    L1 = np.sqrt((L13 / 2 - l1 * s) ** 2 + (l3 - l1 * c) ** 2)
    L3 = np.sqrt((L13 / 2 + l1 * s) ** 2 + (l3 - l1 * c) ** 2)
    return L13 + L1 + L3 + R * 2.0 * math.pi


def band_jacobian(theta_d: float, p: dict) -> float:
    """J = dP/dtheta_d (Eq. 3.6) by complex-step differentiation of Eq. 3.3 (exact to
    rounding, independent of the closed form of Appendix A)."""
    h = 1e-30
    return float(np.imag(band_length(theta_d + 1j * h, p["L13"], p["l1"], p["l3"], p["R"])) / h)


def vsm_geometric_torque(theta_d: float, p: dict = TABLE_3_1) -> float:
    """Eq. 3.8 with zero deflection at band force F0: P_0 = P(0)."""
    dP = float(np.real(band_length(theta_d, p["L13"], p["l1"], p["l3"], p["R"])
                       - band_length(0.0, p["L13"], p["l1"], p["l3"], p["R"])))
    J = band_jacobian(theta_d, p)
    return p["N"] * (p["k_s"] * dP + p["F0"]) * J


def vsm_geometric_stiffness(theta_d: float, p: dict = TABLE_3_1, h: float = 1e-6) -> float:
    """Eq. 3.9 as the derivative of Eq. 3.8, by central differences of the torque."""
    return (vsm_geometric_torque(theta_d + h, p) - vsm_geometric_torque(theta_d - h, p)) / (2 * h)


def vsm_geometric_stiffness_zero(p: dict = TABLE_3_1, h: float = 1e-5) -> float:
    """N F0 J'(0): at zero deflection J = 0 and Delta P = 0, so Eq. 3.9 reduces to it."""
    dJ = (band_jacobian(h, p) - band_jacobian(-h, p)) / (2 * h)
    return p["N"] * p["F0"] * dJ


# ---- Thesis section 3.3: the 2-DoF arm (Table 3.5, Eqs. 3.15-3.33) -------------------------


def arm_parameters(body_mass: float, body_height: float) -> dict[str, float]:
    """Table 3.5 (Winter): masses, lengths, proximal centre-of-mass distances, and the
    z (frontal) moments of inertia of Eq. 3.15 (I_z = R_F^2 m)."""
    FA_m, UA_m = 0.016 * body_mass, 0.028 * body_mass
    FA, UA = 0.146 * body_height, 0.186 * body_height
    return {
        "FA_m": FA_m, "UA_m": UA_m, "FA": FA, "UA": UA,
        "dFA": 0.43 * FA, "dUA": 0.436 * UA,   # Delta FA = FA - FA_cm (proximal distance)
        "j1z": (0.31 * UA) ** 2 * UA_m, "j2z": (0.284 * FA) ** 2 * FA_m,
    }


def arm_mass_matrix(theta2: float, a: dict[str, float]) -> tuple[float, float, float]:
    """Eqs. 3.29-3.31."""
    c2 = math.cos(theta2)
    X11 = (a["j1z"] + a["j2z"] + a["FA_m"] * a["dFA"] ** 2 + a["FA_m"] * a["UA"] ** 2
           + a["UA_m"] * a["dUA"] ** 2 + 2 * a["dFA"] * a["FA_m"] * a["UA"] * c2)
    X12 = a["j2z"] + a["FA_m"] * a["dFA"] ** 2 + a["dFA"] * a["FA_m"] * a["UA"] * c2
    X22 = a["j2z"] + a["FA_m"] * a["dFA"] ** 2
    return X11, X12, X22


def arm_gravity(theta1: float, theta2: float, a: dict[str, float],
                g: float = 9.81) -> tuple[float, float]:
    """Eq. 3.33."""
    G1 = (a["FA_m"] * g * (a["dFA"] * math.sin(theta1 + theta2) + a["UA"] * math.sin(theta1))
          + a["UA_m"] * g * a["dUA"] * math.sin(theta1))
    G2 = a["FA_m"] * g * a["dFA"] * math.sin(theta1 + theta2)
    return G1, G2


# ---- Thesis Appendix B: the gain-scheduling polynomials (Eqs. B.1-B.8) ---------------------

# Appendix B as printed (rounded, B.7 typo corrected), typed from the thesis.
APPENDIX_B_PRINTED = {
    "K1": [3.00955479863, 2.26948522723, -0.6046405500, -0.44608102976, -0.0378481374048,
           0.050393557205, 0.042720383761, 0.008379105155, -0.000551700986, -0.001505553850,
           -0.0019559224802, -0.00042004441978, -0.0001927435432, 5.6873468403e-05,
           3.404150708e-05, 7.768978178e-06, 3.925977765e-06, 2.1539784905e-06],
    "K2": [0.866660933975961, 16.6549030037834, -2.28615642443827, -6.26309227484011,
           3.90072949202062, -1.14512070267785, 0.758196752918755, -0.287306392844755,
           -0.296035813759342, 0.209449922775070, -0.0393598394194426, 0.0110744916899031,
           0.0114616435068732, 0.0119396616266815, -0.0137439691664128, 0.000741491312478,
           -0.000162036726504, -0.000199182000466, -0.000165152659197, -0.000207185193518,
           0.000320148346465],
    "K3": [0.003269005751, -0.00149016998, 0.000621987586, 0.00034080966757, -5.35407771882e-05,
           -8.5878385351e-05, -3.5938548104e-05, 3.01762836605e-06, 4.2690095203e-06,
           7.1016788301e-06, 1.7377035242e-06, -5.48962421e-08, -1.92130778515e-07,
           -1.51357275267e-07, -3.191406921e-07, -3.12953954467e-08, -3.8600114658e-10,
           3.392442951e-09, 2.70469618135e-09, 2.296794150e-09, 5.89433273531e-09],
    "K4": [0.14706645545, -0.108697066299, 0.0422367250206, 0.028603138492, -0.00781255170,
           -0.0045417378394, -0.00323156584, 0.0007039616055, 0.00047697548685, 0.0003056414877,
           0.00016304279230, -2.811529774e-05, -2.650301471523e-05, -1.4115251339e-05,
           -1.18512062955e-05, -3.023717266075e-06, 4.00331077015e-07, 5.3178771826e-07,
           3.05969379498e-07, 1.8643189677e-07, 1.96492621202e-07],
}


def appendix_b_polynomial(name: str, c: list[float], x: float, y: float) -> float:
    """Eqs. B.2, B.4, B.6, B.8 written out term by term."""
    if name == "K1":
        return (c[0] + c[1]*x + c[2]*y + c[3]*x**2 + c[4]*x*y + c[5]*y**2 + c[6]*x**3
                + c[7]*x**2*y + c[8]*x*y**2 + c[9]*y**3 + c[10]*x**4 + c[11]*x**3*y
                + c[12]*x**2*y**2 + c[13]*x*y**3 + c[14]*x**5 + c[15]*x**4*y + c[16]*x**3*y**2
                + c[17]*x**2*y**3)
    return (c[0] + c[1]*x + c[2]*y + c[3]*x**2 + c[4]*x*y + c[5]*y**2 + c[6]*x**3 + c[7]*x**2*y
            + c[8]*x*y**2 + c[9]*y**3 + c[10]*x**4 + c[11]*x**3*y + c[12]*x**2*y**2
            + c[13]*x*y**3 + c[14]*y**4 + c[15]*x**5 + c[16]*x**4*y + c[17]*x**3*y**2
            + c[18]*x**2*y**3 + c[19]*x*y**4 + c[20]*y**5)
