"""The thesis' own closed-loop matrices (section 5.1 Eq. 5.3, section 5.2 Eq. 5.14), as printed.

An independent reproduction of the thesis' stability method, to tell a modelling error in
:mod:`orchestrator.analysis.stability` (plant Jacobian of the FMU + the C controller) from what the
thesis' equations themselves give.  Everything here is written from the thesis text:

* state ``X = [theta_p', theta_p, theta_m', theta_m, theta_ref', theta_ref]`` (Eq. 5.3);
* **exo_payload / adaptive** (Eq. 5.3)::

      row 1  J_p theta_p''  = -(B_vsm + B_p) theta_p' - (tau_pay + k_L) theta_p
                              + (k_L / n) theta_m + tau_act
      row 3  J_tot theta_m'' = -K1 k_t theta_p' - (K2 k_t + n beta k_L) theta_p
                              - (K3 k_t + B_m + beta B_vsm) theta_m' - (K4 k_t + beta k_L) theta_m
                              + F k_t theta_ref
      row 5  M_a theta_ref'' = -B_a theta_ref' - G_a theta_ref + tau_act

  i.e. the gains K (Appendix B, ampere per state unit) act as ``u = -K x + F theta_ref`` on a
  current ``u`` that becomes torque through ``k_t`` (Eq. 4.14's sign convention; Eq. 4.4 writes
  ``+K_x X`` but Eqs. 4.7, 4.14 and 5.3 and the Appendix C code use ``-K``), F of Eq. 4.13;
* **human_payload** (Eq. 5.14): row 1 with ``m_p l_p g + k_L`` (the payload is in the hand),
  row 5 with the printed extra term ``k (tau_pay + k_h) / M_a`` on theta_p, ``k = k_0 + G_a /
  tau_pay`` (Eq. 5.12), and the hand payload in the arm impedance (Eq. 5.15);
* the coupling (Eqs. 5.2/5.4 closed by Eq. 3.34): ``tau_act = -(m_h theta_p'' + b_h theta_p'
  + k_h' theta_p)`` enters through ``B = [1/J_p, 0, 0, 0, 1/M_a, 0]^T``; theta_p'' is kept on the
  left-hand side (``(I + m_h B e_1^T) X' = (A - B (b_h e_1^T + k_h' e_2^T)) X``), which has the
  same poles as closing ``Y_s(s) = C (sI - A)^-1 B`` with ``Z_h(s) = m_h s^2 + b_h s + k_h'``.

beta (Eqs. 3.12/3.13): every reading divides by default, beta = 1/(eta n^2) with eta = eta_wg
(the plant FMU's default since issue 12: the convention under which Eq. 3.13 gives Table 3.4's
J_tot); ``convention="multiply"`` with ``efficiency="eta_g"`` is the reading before (beta =
eta_g/n^2, Appendix C's line), kept as the variant ``printed+multiplying_eta_g``.  The firmware's
feed-forward keeps Appendix C's eta_g/n^2 (``feedforward_beta="controller"``, the physical
reading); the literal print uses one beta in the plant rows and in F.

Where the print is ambiguous or differs from the physics (Eq. 4.3), a :class:`Variant` flag
selects the reading; :data:`PRINTED` is the literal print, :data:`PHYSICAL` is Eq. 4.3's plant
with the FMU's conventions (which must give what :mod:`orchestrator.analysis.stability` gives in
continuous time - the tests check it), and :func:`variants` lists the single-term changes that
the grid reports side by side.  Numbers: thesis Table 3.4 through the plant manifest defaults
(orchestrator.analysis.gain_design.plant_parameters, one source of truth), Appendix B gains
(firmware/control/gainsets/thesis_appendix_b.toml).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import cache
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from orchestrator.analysis.gain_design import PlantParameters, plant_parameters
from orchestrator.analysis.stability import (
    Engine,
    StabilityError,
    _arrays,
    controller_defaults,
    eval_gains,
    gainset,
)

SCHEMES = ("exo_payload", "adaptive", "human_payload")


@dataclass(frozen=True)
class Variant:
    """One reading of the printed equations (each flag is one term)."""

    name: str
    # row 3, theta_p entry: "printed" -(K2 k_t + n beta k_L)/J_tot (Eqs. 4.14/5.3/5.14) or
    # "eq43" -(K2 k_t - n beta k_L)/J_tot (the plant of Eq. 4.3, +n beta k_L: the VSM reaction)
    motor_coupling: str = "printed"
    # row 1 gravity: "printed" tau_pay only in Eq. 5.3 (m_p l_p g + k_L in Eq. 5.14) or "eq43"
    # m_p l_p g + tau_pay (Eq. 4.3)
    link_gravity: str = "printed"
    # link inertia: J_p (Table 3.4, as printed) or J_p + M l_M^2 (payload inertia, the FMU default)
    payload_inertia: bool = False
    # gain scheduling point x of Appendix B: "gravity" (M l_M + m_p l_p) g (what Eq. 4.20's
    # estimate converges to) or "payload" M g l_M
    schedule_x: str = "gravity"
    # human_payload row 5: "printed" k (tau_pay + k_h)/M_a on theta_p (Eq. 5.14) or "eq511"
    # k tau_pay / M_a (Eq. 5.11 linearised, as admittance.h computes it)
    modified_row: str = "printed"
    # eta of beta: "eta_wg" (Table 3.4 worm gear, default: with the dividing convention it
    # reproduces Table 3.4's J_tot from Eq. 3.13, fmus/models/README.md "Efficiency"),
    # "eta_table" (eta_wg eta_mg, Table 3.4) or "eta_g" (Appendix C's 0.65)
    efficiency: str = "eta_wg"
    # how beta uses eta (Eqs. 3.12/3.13): "divide" beta = 1/(eta n^2) (default, the plant FMU's
    # efficiency_convention 1) or "multiply" beta = eta/n^2 (Appendix C's code line; with
    # eta_g the reading before issue 12)
    convention: str = "divide"
    # beta inside F (Eq. 4.13 / Appendix C F_pre): "model" the same beta as the plant rows (the
    # literal print: one symbol) or "controller" eta_g/n^2 (the Appendix C constant the
    # firmware's feed-forward uses)
    feedforward_beta: str = "model"
    # feed-forward F: "eq413" as printed, K2 + K4 (G_p/k_L + n) + n beta G_p / k_t, or
    # "appendix_c" K2 + K4 n (G_p/k_L + 1) + n beta G_p / k_t (what Eq. 4.9 gives, and the code)
    feedforward: str = "eq413"
    # human coupling sign: tau_act = -Z_h theta_p (Eq. 3.34 as a resisting impedance) or +Z_h
    human_sign: int = -1


PRINTED = Variant("printed")
PHYSICAL = Variant("physical", motor_coupling="eq43", link_gravity="eq43", payload_inertia=True,
                   modified_row="eq511", feedforward="appendix_c", feedforward_beta="controller")
# the reading before issue 12: beta = eta_g / n^2 everywhere
PRINTED_MULTIPLYING = Variant("printed+multiplying_eta_g", efficiency="eta_g",
                              convention="multiply")


def variants() -> list[Variant]:
    """The literal print, the physical reading, and single-term changes of the print."""
    return [
        PRINTED,
        replace(PRINTED, name="printed+eq43_motor_coupling", motor_coupling="eq43"),
        replace(PRINTED, name="printed+payload_inertia", payload_inertia=True),
        replace(PRINTED, name="printed+arm_gravity", link_gravity="eq43"),
        replace(PRINTED, name="printed+schedule_at_payload_torque", schedule_x="payload"),
        replace(PRINTED, name="printed+eta_table_3_4", efficiency="eta_table"),
        PRINTED_MULTIPLYING,
        replace(PRINTED, name="printed+appendix_c_feedforward", feedforward="appendix_c"),
        PHYSICAL,
    ]


@cache
def table_3_4() -> PlantParameters:
    """Table 3.4 / Appendix C values from the plant manifest defaults (the gain design's
    reader, orchestrator.analysis.gain_design.plant_parameters: one source of truth)."""
    return plant_parameters()


# the Variant's names for the plant's efficiency_source / efficiency_convention (model.c)
_SOURCE = {"eta_wg": 1, "eta_table": 2, "eta_g": 3}
_CONVENTION = {"divide": 1, "multiply": 2}


def beta_of(v: Variant) -> float:
    """beta of Eqs. 3.12/3.13 in the reading ``v``: the plant's own rule
    (orchestrator.analysis.gain_design.PlantParameters.beta) with the reading's source and convention."""
    if v.efficiency not in _SOURCE:
        raise StabilityError(f"unknown efficiency {v.efficiency!r}; expected one of "
                             f"{sorted(_SOURCE)}")
    if v.convention not in _CONVENTION:
        raise StabilityError(f"unknown efficiency convention {v.convention!r}")
    return replace(table_3_4(), efficiency_source=_SOURCE[v.efficiency],
                   efficiency_convention=_CONVENTION[v.convention]).beta


def closed_loop(scheme: str, p: Mapping[str, np.ndarray], v: Variant = PRINTED,
                gainset_id: int = 1) -> np.ndarray:
    """(N, 6, 6) closed-loop matrix of Eq. 5.3 / 5.14 coupled with the human (module
    docstring) for the flat configuration arrays ``p`` (stability.PARAMS)."""
    if scheme not in SCHEMES:
        raise StabilityError(f"unknown scheme {scheme!r}; expected one of {SCHEMES}")
    t = table_3_4()
    gs = gainset(gainset_id)
    n_cfg = len(p["k_L"])
    kL, M = p["k_L"], p["M"]
    beta = beta_of(v)
    beta_ff = beta if v.feedforward_beta == "model" else t.eta_g / t.n**2
    arm = t.m_p * t.l_p * t.g
    hand = scheme == "human_payload"
    M_exo = np.zeros_like(M) if hand else M
    tau_pay_exo = M_exo * t.g * t.l_M                       # payload torque on the link
    # hand payload (Eq. 5.15; lever: assumption hand_lever)
    tau_hand = M * p["hand_lever"] * t.g if hand else 0.0 * M
    # scheduling point: "gravity" = what Eq. 4.20's estimate converges to, the torque the VSM
    # holds: link gravity + exo payload, + the hand payload of a rigidly attached arm
    x = (tau_pay_exo + arm + tau_hand) if v.schedule_x == "gravity" else tau_pay_exo + tau_hand
    K = eval_gains(gs, x, kL)
    k_out = 1.0 if gs.output == "motor_torque" else t.k_t   # current gains -> torque by k_t
    xc = np.clip(x, gs.x_min, gs.x_max)
    yc = np.clip(kL, gs.y_min, gs.y_max)
    if gs.feedforward == "none":
        F = np.zeros(n_cfg)
    elif v.feedforward == "eq413":  # Eq. 4.13 as printed: K4 (G_p / k_L + n)
        F = K[:, 1] + K[:, 3] * (xc / yc + t.n) + t.n * beta_ff * xc / t.k_t
    else:  # Appendix C F_pre = Eq. 4.11 re-derived from Eq. 4.9: K4 n (G_p / k_L + 1)
        F = K[:, 1] + K[:, 3] * t.n * (xc / yc + 1.0) + t.n * beta_ff * xc / t.k_t
    J = t.J_p + (M_exo * t.l_M**2 if v.payload_inertia else 0.0)
    if hand:
        grav = arm + 0.0 * M                                 # Eq. 5.14: m_p l_p g + k_L
    else:
        grav = tau_pay_exo + (arm if v.link_gravity == "eq43" else 0.0)
    M_a, B_a, G_a = p["M_a"].copy(), p["B_a"].copy(), p["G_a"].copy()
    if scheme == "adaptive":  # Eqs. 5.7/5.8 with f = 1 - advantage (see stability.py)
        c = controller_defaults()            # the clamps of the C code (admittance.h)
        f = 1.0 - p["advantage"]
        M_a = np.clip(f * J, c.M_a_min, c.M_a_max)   # J: the link inertia of this reading
        G_a = np.clip(f * (tau_pay_exo + arm), c.G_a_min, c.G_a_max)
    if np.any(M_a <= 0):
        raise StabilityError("the admittance needs M_a > 0")
    jt = t.J_tot
    A = np.zeros((n_cfg, 6, 6))
    A[:, 0, 0] = -(t.B_vsm + t.B_p) / J
    A[:, 0, 1] = -(grav + kL) / J
    A[:, 0, 3] = kL / (t.n * J)
    A[:, 1, 0] = 1.0
    s = 1.0 if v.motor_coupling == "printed" else -1.0
    A[:, 2, 0] = -K[:, 0] * k_out / jt
    A[:, 2, 1] = -(K[:, 1] * k_out + s * t.n * beta * kL) / jt
    A[:, 2, 2] = -(K[:, 2] * k_out + t.B_m + beta * t.B_vsm) / jt
    A[:, 2, 3] = -(K[:, 3] * k_out + beta * kL) / jt
    A[:, 2, 5] = F * k_out / jt
    A[:, 3, 2] = 1.0
    A[:, 4, 4] = -B_a / M_a
    A[:, 4, 5] = -G_a / M_a
    A[:, 5, 4] = 1.0
    k_h = p["k_h"].copy()
    if hand:
        k_h = k_h + tau_hand                                 # Eq. 5.15
        with np.errstate(divide="ignore", invalid="ignore"):
            k_mod = np.where(tau_hand > 0, p["advantage"] + G_a / np.where(tau_hand > 0,
                                                                          tau_hand, 1.0), 0.0)
        if v.modified_row == "printed":
            A[:, 4, 1] = k_mod * (tau_hand + p["k_h"]) / M_a  # Eq. 5.14 as printed
        else:
            A[:, 4, 1] = k_mod * tau_hand / M_a               # Eq. 5.11 linearised
    Bv = np.zeros((n_cfg, 6))
    Bv[:, 0] = 1.0 / J
    Bv[:, 4] = 1.0 / M_a
    # tau_act = sign (m_h X1' + b_h X1 + k_h X2)
    sgn = float(v.human_sign)
    E = np.broadcast_to(np.eye(6), (n_cfg, 6, 6)).copy()
    E[:, :, 0] -= sgn * p["m_h"][:, None] * Bv
    Ah = A.copy()
    Ah[:, :, 0] += sgn * p["b_h"][:, None] * Bv
    Ah[:, :, 1] += sgn * k_h[:, None] * Bv
    return np.linalg.solve(E, Ah)


class ThesisEngine(Engine):
    """The thesis' continuous-time verdict (Eq. 5.3/5.14 as read by ``variant``) with the
    interface of :class:`orchestrator.analysis.stability.Engine` (continuous mode only)."""

    def __init__(self, scheme: str, variant: Variant = PRINTED, gainset_id: int = 1) -> None:
        if scheme not in SCHEMES:
            raise StabilityError(f"unknown scheme {scheme!r}; expected one of {SCHEMES}")
        self.scheme = scheme
        self.variant = variant
        self.gainset_id = gainset_id
        self.gains = gainset(gainset_id)

    def matrix(self, p: dict[str, np.ndarray], mode: str,
               parts: dict[str, np.ndarray] | None = None) -> np.ndarray:
        if mode != "continuous":
            raise StabilityError("the thesis' method is continuous-time only")
        return closed_loop(self.scheme, p, self.variant, self.gainset_id)

    def margins(self, cfg: Mapping[str, Any], sampled: bool = False, continuous: bool = True,
                zoh: bool = False) -> dict[str, np.ndarray]:
        if sampled or zoh:
            raise StabilityError("the thesis' method is continuous-time only")
        p = _arrays(cfg)
        with threadpool_limits(limits=1):
            ev = np.linalg.eigvals(closed_loop(self.scheme, p, self.variant, self.gainset_id))
        return {"max_real": ev.real.max(axis=1)}


def low_level_margin(scheme: str, M: np.ndarray, k_L: np.ndarray, v: Variant = PRINTED,
                     gainset_id: int = 1) -> np.ndarray:
    """Max real part of the low-level loop alone (rows/columns 1-4 of Eq. 5.3 / 5.14: plant +
    GS-LQR, no human, no admittance) - the thesis' 'stable for k_vsm < 20' cannot hold where
    this is >= 0 for the weakest arm of the box."""
    M, k_L = np.broadcast_arrays(np.asarray(M, float), np.asarray(k_L, float))
    p = _arrays({"M": M.reshape(-1), "k_L": k_L.reshape(-1), "m_h": 0.0, "b_h": 0.0,
                 "k_h": 0.0})
    A = closed_loop(scheme, p, v, gainset_id)[:, :4, :4]
    with threadpool_limits(limits=1):
        return np.linalg.eigvals(A).real.max(axis=1).reshape(M.shape)
