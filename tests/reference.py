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
