"""Linear stability of the coupled human-exoskeleton loop (thesis chapter 5), batched.

The loop is the one of thesis Eqs. 5.2-5.4 (exoskeleton payload, constant admittance),
Eqs. 5.7-5.9 (adaptive admittance) and Eqs. 5.11-5.15 (payload in the hand, modified
interaction torque), closed by the human arm impedance of Eq. 3.34 / 5.15.  It is assembled
from three parts, each taken from the code the simulations and the board run:

* **Plant** (thesis Eq. 4.3): the ``ExoskeletonPlant`` FMU's own Jacobian, read with
  ``fmi2GetDirectionalDerivative`` at rest (theta = omega = 0, i = tau_act = 0) with the
  linearisation assumptions of thesis section 4.1: Coulomb friction off (``T_cg = T_cp = 0``),
  linear VSM (``vsm_type = 1`` with ``poly_c1 = k_L`` and the other coefficients 0, Eq. 4.2),
  and the worm gear passing ``n beta tau_vsm`` in both directions (``eta_back = 1``; the
  self-locking blend of the FMU is not differentiable into Eq. 4.3 at rest, see
  fmus/models/README.md).  At fixed payload the Jacobian is affine in k_L, so two FMU
  linearisations per payload give it for every k_L (checked at a third point by the tests).
* **Human arm** (Eq. 3.34, rigidly attached as the thesis assumes, theta_2 = theta_p):
  ``tau_act = -(m_h theta_p'' + b_h theta_p' + k_h' theta_p)`` with ``k_h' = k_h`` (payload on the
  exoskeleton) or ``k_h + tau_pay`` (payload in the hand, Eq. 5.15); ``theta_p''`` is
  eliminated with the plant's link row, so the human inertia adds to the link's.
* **Controller** (firmware/control/exo_controller.c): the GS-LQR law
  ``u = -K x + F theta_ref`` with the gains of the gain-set file (codegen.gains, the same
  polynomials the C evaluates, clamped to the set's domain) scheduled at the true payload
  torque and at k_L (ideal estimates, as in the thesis), the Appendix C feed-forward F, and
  the admittance filter of Eq. 5.1 with the adaptive (Eqs. 5.7-5.9 as admittance.h
  implements them) or modified-interaction (Eqs. 5.11/5.12) input.  Its constants (sample
  period, filters, gear ratio, efficiency, k_t, adaptive limits) are read from the C
  defaults through the host build of the control library (orchestrator.firmware_build).

Two verdicts per configuration:

* **continuous** (the thesis' method): ideal state measurement, continuous admittance;
  stable when all eigenvalues of the 6x6 closed-loop matrix have negative real part;
  margin = max real part;
* **sampled**: plant + arm discretised exactly with zero-order hold at the controller's
  sample period, the controller as the C code runs it per sample: EWMA on theta_p, the
  recursive averaging differentiators for omega_p and omega_m, the Tustin (or Appendix C
  Euler) admittance step, gains, current held until the next sample; stable when all
  eigenvalues of the closed-loop transition matrix lie inside the unit circle; margin =
  max |z|.

Everything is vectorised: matrices are stacked along a leading batch axis and
``numpy.linalg.eigvals`` / ``scipy.linalg.expm`` work on the whole stack.  The controller's
linear maps are obtained by applying its (batched, linear) update to unit vectors, so the
matrices are exactly the update the C code performs.
"""

from __future__ import annotations

import ctypes
from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

from orchestrator.paths import fmu_path

SCHEMES = ("exo_payload", "adaptive", "human_payload")
G = 9.82  # Table 3.4

# plant state order of the FMU (derivatives listed in modelDescription order)
PLANT_STATES = ("theta_m", "omega_m", "theta_p", "omega_p")
PLANT_INPUTS = ("i_cmd", "tau_act")
# FMU parameters that make the plant the linear model of thesis section 4.1 / Eq. 4.3
LINEARISATION_PARAMETERS: dict[str, float | int | bool] = {
    "vsm_type": 1, "poly_c3": 0.0, "poly_c2": 0.0, "poly_c0": 0.0,
    "T_cg": 0.0, "T_cp": 0.0, "eta_back": 1.0, "input_mode": 1, "init_mode": 0,
}


class StabilityError(ValueError):
    """Bad input to the stability engine (the message names the parameter)."""


# ---------------------------------------------------------------------------------------
# plant: FMU Jacobian


class PlantLinearisation:
    """Jacobians of the ExoskeletonPlant FMU at rest, cached per parameter set.

    ``matrices(M, k_L)`` returns A (N, 4, 4) and B (N, 4, 2) (inputs i_cmd, tau_act) for
    arrays of payload mass M and linear stiffness k_L.
    """

    def __init__(self, fmu: Path | None = None, parameters: Mapping[str, Any] | None = None,
                 ) -> None:
        from fmpy import extract, read_model_description

        self.path = Path(fmu) if fmu else fmu_path("ExoskeletonPlant", "2")
        self.md = read_model_description(str(self.path))
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.parameters = dict(parameters or {})
        for name in [*LINEARISATION_PARAMETERS, *self.parameters]:
            if name not in self.vars:
                raise StabilityError(f"ExoskeletonPlant has no parameter {name!r}")
        self.unzip = extract(str(self.path))
        self._cache: dict[float, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        ders = [v for v in self.md.modelVariables if v.derivative is not None]
        self.der_vr = [v.valueReference for v in ders]
        self.state_names = tuple(v.derivative.name for v in ders)
        if self.state_names != PLANT_STATES:
            raise StabilityError(f"ExoskeletonPlant states are {self.state_names}, "
                                 f"expected {PLANT_STATES}")
        self.known_vr = ([v.derivative.valueReference for v in ders]
                         + [self.vars[n].valueReference for n in PLANT_INPUTS])

    def value(self, name: str) -> float:
        """A parameter's start value from the model description (or the override)."""
        if name in self.parameters:
            return float(self.parameters[name])
        return float(self.vars[name].start)

    def jacobian(self, M: float, k: float) -> tuple[np.ndarray, np.ndarray]:
        """A, B of the FMU at rest for payload M [kg] and linear stiffness k [N m/rad]."""
        from fmpy.fmi2 import FMU2Model

        fmu = FMU2Model(guid=self.md.guid, unzipDirectory=self.unzip,
                        modelIdentifier=self.md.modelExchange.modelIdentifier,
                        instanceName="linearise")
        fmu.instantiate()
        try:
            fmu.setupExperiment(startTime=0.0)
            values = {**LINEARISATION_PARAMETERS, **self.parameters,
                      "poly_c1": float(k), "M_payload": float(M)}
            for name, val in values.items():
                v = self.vars[name]
                if v.type == "Real":
                    fmu.setReal([v.valueReference], [float(val)])
                elif v.type == "Integer":
                    fmu.setInteger([v.valueReference], [int(val)])
                else:
                    fmu.setBoolean([v.valueReference], [bool(val)])
            fmu.enterInitializationMode()
            fmu.exitInitializationMode()
            fmu.enterContinuousTimeMode()
            fmu.setContinuousStates((ctypes.c_double * 4)(), 4)  # at rest
            J = np.zeros((4, 6))
            for j, vr in enumerate(self.known_vr):
                J[:, j] = fmu.getDirectionalDerivative(self.der_vr, [vr], [1.0])
            fmu.terminate()
        finally:
            fmu.freeInstance()
        return J[:, :4].copy(), J[:, 4:].copy()

    def _affine(self, M: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        if M not in self._cache:
            A1, B1 = self.jacobian(M, 1.0)
            A2, B2 = self.jacobian(M, 2.0)
            self._cache[M] = (2.0 * A1 - A2, A2 - A1, 2.0 * B1 - B2, B2 - B1)
        return self._cache[M]

    def matrices(self, M: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        M = np.asarray(M, dtype=float)
        k = np.asarray(k, dtype=float)
        M, k = np.broadcast_arrays(M, k)
        A = np.empty((*M.shape, 4, 4))
        B = np.empty((*M.shape, 4, 2))
        for m in np.unique(M):
            sel = M == m
            A0, A1, B0, B1 = self._affine(float(m))
            A[sel] = A0 + k[sel, None, None] * A1
            B[sel] = B0 + k[sel, None, None] * B1
        return A, B

    def tau_pay(self, M: np.ndarray) -> np.ndarray:
        """Gravity torque amplitude (M l_M + m_p l_p) g of the link with payload M (the
        FMU's tau_pay / sin theta_p; Eq. 3.14) - what the payload estimator converges to."""
        return (np.asarray(M, float) * self.value("l_M")
                + self.value("m_p") * self.value("l_p")) * G


# ---------------------------------------------------------------------------------------
# controller constants (from the C defaults) and gains (from the gain-set file)


@dataclass(frozen=True)
class ControllerConstants:
    ts: float
    arm_ewma_alpha: float
    arm_avg_window: int
    motor_avg_window: int
    n_gear: float
    eta_g: float
    k_t: float
    J_p: float
    M_a_min: float
    M_a_max: float
    G_a_min: float
    G_a_max: float
    admittance_method: int  # 0 Tustin, 1 Euler (admittance.h)
    gainset_id: int


@cache
def controller_defaults() -> ControllerConstants:
    """The constants of ``exo_params_set_defaults`` (firmware/control/exo_controller.c), read
    from the host build of the control library (orchestrator.firmware_build)."""
    from orchestrator.firmware_build import struct_defaults

    names = [f.name for f in fields(ControllerConstants)]
    v = struct_defaults("exo_controller.h", "exo_params", "exo_params_set_defaults",
                        {n: f"p.{n}" for n in names})
    ints = {"arm_avg_window", "motor_avg_window", "admittance_method", "gainset_id"}
    return ControllerConstants(**{n: int(v[n]) if n in ints else v[n] for n in names})


@cache
def gainset(gainset_id: int = 1) -> Any:
    from codegen import gains

    for s in gains.load_all():
        if s.id == gainset_id:
            return s
    raise StabilityError(f"no gain set with id {gainset_id} in firmware/control/gainsets")


def eval_gains(set_: Any, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """K1..K4 (..., 4) of a gain set at scheduling points (x = tau_pay, y = k_vsm), clamped
    into the set's domain as gainsched_eval_gains does."""
    xc = np.clip(np.asarray(x, float), set_.x_min, set_.x_max)
    yc = np.clip(np.asarray(y, float), set_.y_min, set_.y_max)
    out = np.zeros((*xc.shape, 4))
    for i, g in enumerate(set_.gains):
        for c, (px, py) in zip(g.coefficients, g.terms):
            out[..., i] += c * xc**px * yc**py
    return out


def feedforward(set_: Any, K: np.ndarray, tau_pay: np.ndarray, k_vsm: np.ndarray,
                c: ControllerConstants) -> np.ndarray:
    """F of gainsched_compute_feedforward at the clamped scheduling point (exo_controller.c)."""
    if set_.feedforward == "none":
        return np.zeros(K.shape[:-1])
    x = np.clip(tau_pay, set_.x_min, set_.x_max)
    y = np.clip(k_vsm, set_.y_min, set_.y_max)
    beta = c.eta_g / c.n_gear**2
    k_out = 1.0 if set_.output == "motor_torque" else c.k_t
    F = K[..., 1] + K[..., 3] * c.n_gear * (x / y + 1.0) + c.n_gear * beta * x / k_out
    return F


# ---------------------------------------------------------------------------------------
# configurations

PARAMS = ("m_h", "b_h", "k_h", "M_a", "B_a", "G_a", "M", "k_L", "advantage", "hand_lever")
DEFAULTS = {"m_h": 0.05, "b_h": 1.0, "k_h": 5.0, "M_a": 0.06, "B_a": 3.0, "G_a": 1.0, "M": 0.0,
            "k_L": 1.596, "advantage": 0.5, "hand_lever": 0.185}


@dataclass
class LoopModel:
    """Batched closed loops of one scheme for N configurations."""

    A_cont: np.ndarray   # (N, 6, 6) continuous closed loop [theta_m, omega_m, theta_p, omega_p, theta_ref, omega_ref]
    A_samp: np.ndarray   # (N, n, n) sampled closed loop (plant + controller states)


def _arrays(cfg: Mapping[str, Any]) -> dict[str, np.ndarray]:
    unknown = sorted(set(cfg) - set(PARAMS))
    if unknown:
        raise StabilityError(f"unknown stability parameter(s) {unknown}; known: {list(PARAMS)}")
    vals = {k: np.asarray(cfg.get(k, DEFAULTS[k]), dtype=float) for k in PARAMS}
    shape = np.broadcast_shapes(*(v.shape for v in vals.values()))
    out = {k: np.broadcast_to(v, shape).reshape(-1) for k, v in vals.items()}
    for k in ("m_h", "b_h", "k_h", "M_a", "B_a", "G_a", "M", "hand_lever"):
        if np.any(out[k] < 0) or not np.all(np.isfinite(out[k])):
            raise StabilityError(f"parameter {k} must be finite and >= 0")
    if np.any(out["k_L"] <= 0):
        raise StabilityError("parameter k_L must be > 0")
    if np.any((out["advantage"] < 0) | (out["advantage"] > 1)):
        raise StabilityError("parameter advantage (k_0) must be in [0, 1]")
    return out


class Engine:
    """Builds and classifies the closed loops of one scheme (see the module docstring)."""

    def __init__(self, scheme: str, plant: PlantLinearisation | None = None,
                 controller: ControllerConstants | None = None, ts: float | None = None,
                 gainset_id: int | None = None) -> None:
        if scheme not in SCHEMES:
            raise StabilityError(f"unknown scheme {scheme!r}; expected one of {SCHEMES}")
        self.scheme = scheme
        self.plant = plant or _default_plant()
        c = controller or controller_defaults()
        if ts is not None:
            if not (0.0 < ts <= 0.1):
                raise StabilityError(f"sample period ts = {ts} must be in (0, 0.1] s")
            c = ControllerConstants(**{**c.__dict__, "ts": float(ts)})
        if gainset_id is not None:
            c = ControllerConstants(**{**c.__dict__, "gainset_id": int(gainset_id)})
        self.c = c
        self.gains = gainset(c.gainset_id)

    # ---- parts -----------------------------------------------------------------------

    def _parts(self, p: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Plant+arm matrices, gains, admittance parameters for the flat configuration
        arrays ``p``."""
        c = self.c
        exo_M = p["M"] if self.scheme != "human_payload" else np.zeros_like(p["M"])
        A, B = self.plant.matrices(exo_M, p["k_L"])
        tau_pay_exo = self.plant.tau_pay(exo_M)
        # human payload (Eq. 5.15): the hand load's gravity stiffness; assumption: lever
        # hand_lever (default l_M = 0.185 m, as the sensorless preset)
        tau_hand = p["M"] * p["hand_lever"] * G if self.scheme == "human_payload" else 0.0 * p["M"]
        k_h_eff = p["k_h"] + tau_hand
        # rigid human coupling (Eq. 3.34): tau_act = -(m_h a_p + b_h omega_p + k_h theta_p),
        # a_p = row_p x + b_ti i + b_tt tau_act  (row of omega_p)
        ip, iw = PLANT_STATES.index("theta_p"), PLANT_STATES.index("omega_p")
        row = A[:, iw, :]
        b_ti, b_tt = B[:, iw, 0], B[:, iw, 1]
        if np.any(b_ti != 0.0):
            raise StabilityError("the plant's link acceleration depends directly on the motor "
                                 "current; the rigid arm coupling assumes it does not")
        den = 1.0 + p["m_h"] * b_tt
        c_tau = -(p["m_h"][:, None] * row)
        c_tau[:, iw] -= p["b_h"]
        c_tau[:, ip] -= k_h_eff
        c_tau /= den[:, None]
        A_ph = A + B[:, :, 1:2] * c_tau[:, None, :]
        B_ph = B[:, :, 0]
        # gains at the ideal scheduling point (payload torque on the exoskeleton, k_L)
        K = eval_gains(self.gains, tau_pay_exo, p["k_L"])
        F = feedforward(self.gains, K, tau_pay_exo, p["k_L"], c)
        k_scale = 1.0 / c.k_t if self.gains.output == "motor_torque" else 1.0
        # admittance parameters and the extra stiffness term of the admittance input
        M_a, B_a, G_a = p["M_a"].copy(), p["B_a"].copy(), p["G_a"].copy()
        extra = np.zeros_like(M_a)
        if self.scheme == "adaptive":
            f = 1.0 - p["advantage"]
            M_a = np.clip(f * c.J_p, c.M_a_min, c.M_a_max)
            G_a = np.clip(f * tau_pay_exo, c.G_a_min, c.G_a_max)
        elif self.scheme == "human_payload":
            extra = p["advantage"] * tau_hand + G_a  # Eqs. 5.11/5.12, sin theta ~ theta
        return {"A": A_ph, "B": B_ph, "c_tau": c_tau, "K": K * k_scale, "F": F * k_scale,
                "M_a": M_a, "B_a": B_a, "G_a": G_a, "extra": extra}

    # ---- continuous closed loop ------------------------------------------------------

    def continuous(self, p: dict[str, np.ndarray], parts: dict[str, np.ndarray] | None = None
                   ) -> np.ndarray:
        q = parts or self._parts(p)
        n = len(p["k_L"])
        if np.any(q["M_a"] <= 0):
            raise StabilityError("the continuous admittance needs M_a > 0")
        # K in the controller's state order [omega_p, theta_p, omega_m, theta_m] -> FMU order
        Kx = np.zeros((n, 4))
        order = {"omega_p": 0, "theta_p": 1, "omega_m": 2, "theta_m": 3}
        for j, s in enumerate(PLANT_STATES):
            Kx[:, j] = q["K"][:, order[s]]
        Acl = np.zeros((n, 6, 6))
        # i = -Kx x + F theta_ref
        Acl[:, :4, :4] = q["A"] - q["B"][:, :, None] * Kx[:, None, :]
        Acl[:, :4, 4] = q["B"] * q["F"][:, None]
        # admittance: theta_ref' = omega_ref, M_a omega_ref' = tau_adm - B_a omega_ref - G_a theta_ref
        ip = PLANT_STATES.index("theta_p")
        tau_adm = q["c_tau"].copy()
        tau_adm[:, ip] += q["extra"]
        Acl[:, 4, 5] = 1.0
        Acl[:, 5, :4] = tau_adm / q["M_a"][:, None]
        Acl[:, 5, 4] = -q["G_a"] / q["M_a"]
        Acl[:, 5, 5] = -q["B_a"] / q["M_a"]
        return Acl

    # ---- sampled-data closed loop ----------------------------------------------------

    def controller_dims(self) -> tuple[int, int]:
        na = max(self.c.arm_avg_window - 1, 1)
        nm = max(self.c.motor_avg_window - 1, 1)
        return na, nm

    def controller_step(self, z: np.ndarray, y: np.ndarray, q: dict[str, np.ndarray]
                        ) -> tuple[np.ndarray, np.ndarray]:
        """One sample of the linearised C controller for a batch: state z (N, nz), sampled
        measurements y = [theta_p, theta_m, tau_act] (N, 3) -> (z_next, current i).

        z = [ewma, arm averages a_{k-1}.., motor averages .., theta_ref, omega_ref, tau_prev].
        Mirrors exo_controller_step with frozen estimates (sensors.c, admittance.c,
        gainsched.c).
        """
        c = self.c
        na, nm = self.controller_dims()
        ts = c.ts
        ewma = z[:, 0]
        ha = z[:, 1:1 + na]
        hm = z[:, 1 + na:1 + na + nm]
        th, om, tau_prev = z[:, -3], z[:, -2], z[:, -1]
        theta_p_raw, theta_m, tau_act = y[:, 0], y[:, 1], y[:, 2]
        a = c.arm_ewma_alpha
        theta_p = a * theta_p_raw + (1.0 - a) * ewma

        def avgdiff(x: np.ndarray, h: np.ndarray, window: int) -> tuple[np.ndarray, np.ndarray]:
            avg = (x + h[:, :window - 1].sum(axis=1)) / window
            v = (avg - h[:, 0]) / ts
            hn = np.concatenate([avg[:, None], h[:, :-1]], axis=1)
            return v, hn

        omega_p, ha_n = avgdiff(theta_p, ha, c.arm_avg_window)
        omega_m, hm_n = avgdiff(theta_m, hm, c.motor_avg_window)
        tau = tau_act + q["extra"] * theta_p
        M_a, B_a, G_a = q["M_a"], q["B_a"], q["G_a"]
        if c.admittance_method == 1:  # ADMITTANCE_EULER (Appendix C)
            acc = (tau - B_a * om - G_a * th) / M_a
            om_n = om + acc * ts
            th_n = th + om_n * ts
        else:  # ADMITTANCE_TUSTIN
            h = 0.5 * ts
            r0 = th + h * om
            m_r1 = -h * G_a * th + (M_a - h * B_a) * om + h * (tau + tau_prev)
            den = M_a + h * B_a + h * h * G_a
            th_n = ((M_a + h * B_a) * r0 + h * m_r1) / den
            om_n = (-h * G_a * r0 + m_r1) / den
        K, F = q["K"], q["F"]
        i = -(K[:, 0] * omega_p + K[:, 1] * theta_p + K[:, 2] * omega_m + K[:, 3] * theta_m) \
            + F * th_n
        z_n = np.concatenate([theta_p[:, None], ha_n, hm_n, th_n[:, None], om_n[:, None],
                              tau[:, None]], axis=1)
        return z_n, i

    def controller_matrices(self, q: dict[str, np.ndarray], n: int
                            ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(Ac, Bc, Cc, Dc) of the linear controller step, from its action on unit vectors."""
        na, nm = self.controller_dims()
        nz = 1 + na + nm + 3
        Ac = np.zeros((n, nz, nz))
        Bc = np.zeros((n, nz, 3))
        Cc = np.zeros((n, nz))
        Dc = np.zeros((n, 3))
        zeros_y = np.zeros((n, 3))
        zeros_z = np.zeros((n, nz))
        for j in range(nz):
            z = zeros_z.copy()
            z[:, j] = 1.0
            zn, i = self.controller_step(z, zeros_y, q)
            Ac[:, :, j] = zn
            Cc[:, j] = i
        for j in range(3):
            y = zeros_y.copy()
            y[:, j] = 1.0
            zn, i = self.controller_step(zeros_z, y, q)
            Bc[:, :, j] = zn
            Dc[:, j] = i
        return Ac, Bc, Cc, Dc

    def sampled(self, p: dict[str, np.ndarray], parts: dict[str, np.ndarray] | None = None
                ) -> np.ndarray:
        q = parts or self._parts(p)
        n = len(p["k_L"])
        ts = self.c.ts
        # exact ZOH of plant + arm: expm([[A, B], [0, 0]] ts)
        aug = np.zeros((n, 5, 5))
        aug[:, :4, :4] = q["A"] * ts
        aug[:, :4, 4] = q["B"] * ts
        E = scipy.linalg.expm(aug)
        Phi, Gam = E[:, :4, :4], E[:, :4, 4]
        Cy = np.zeros((n, 3, 4))
        Cy[:, 0, PLANT_STATES.index("theta_p")] = 1.0
        Cy[:, 1, PLANT_STATES.index("theta_m")] = 1.0
        Cy[:, 2, :] = q["c_tau"]
        Ac, Bc, Cc, Dc = self.controller_matrices(q, n)
        nz = Ac.shape[1]
        # i_k = Cc z_k + Dc Cy x_k; x_{k+1} = Phi x_k + Gam i_k; z_{k+1} = Ac z_k + Bc Cy x_k
        DcCy = np.einsum("nj,njk->nk", Dc, Cy)
        Acl = np.zeros((n, 4 + nz, 4 + nz))
        Acl[:, :4, :4] = Phi + Gam[:, :, None] * DcCy[:, None, :]
        Acl[:, :4, 4:] = Gam[:, :, None] * Cc[:, None, :]
        Acl[:, 4:, :4] = np.einsum("nij,njk->nik", Bc, Cy)
        Acl[:, 4:, 4:] = Ac
        return Acl

    # ---- verdicts --------------------------------------------------------------------

    def margins(self, cfg: Mapping[str, Any], sampled: bool = True, continuous: bool = True
                ) -> dict[str, np.ndarray]:
        """Stability margins for configurations (dict of broadcastable arrays): max real
        part of the continuous loop's eigenvalues, max |z| of the sampled loop's."""
        p = _arrays(cfg)
        out: dict[str, np.ndarray] = {}
        # many small matrices: BLAS threads only contend (measured 10-300x slower on 2 cores)
        with threadpool_limits(limits=1):
            q = self._parts(p)
            if continuous:
                out["max_real"] = np.linalg.eigvals(self.continuous(p, q)).real.max(axis=1)
            if sampled:
                out["max_abs_z"] = np.abs(np.linalg.eigvals(self.sampled(p, q))).max(axis=1)
        return out

    def stable(self, cfg: Mapping[str, Any], mode: str) -> np.ndarray:
        m = self.margins(cfg, sampled=mode == "sampled", continuous=mode == "continuous")
        return (m["max_real"] < 0.0) if mode == "continuous" else (m["max_abs_z"] < 1.0)

    def critical_stiffness(self, cfg: Mapping[str, Any], mode: str, k_min: float = 1.0,
                           k_max: float = 39.0, scan: int = 20, tol: float = 1e-3
                           ) -> dict[str, np.ndarray]:
        """Smallest k_L in [k_min, k_max] at which the loop is unstable (thesis Figs.
        5.5/5.6/5.13), for each configuration in ``cfg`` (k_L in cfg is ignored).

        Bracketing: the verdict is evaluated on ``scan`` log-spaced stiffnesses; the first
        unstable scan point and the stable one before it bracket the boundary, which is
        bisected to ``tol``.  ``k_crit = k_max`` and ``stable_all`` when no scan point is
        unstable (the thesis' plane at 39 N m/rad); ``k_crit = k_min`` and ``unstable_all``
        when already k_min is unstable.  ``changes`` counts verdict changes along the scan
        (> 1: stability is not monotonic in k_L there).
        """
        if mode not in ("continuous", "sampled"):
            raise StabilityError(f"mode must be 'continuous' or 'sampled', not {mode!r}")
        if not (0 < k_min < k_max) or scan < 2 or tol <= 0:
            raise StabilityError("k_L search needs 0 < k_min < k_max, scan >= 2, tol > 0")
        base = {k: v for k, v in cfg.items() if k != "k_L"}
        p0 = _arrays({**base, "k_L": 1.0})
        n = len(p0["k_L"])
        ks = np.geomspace(k_min, k_max, scan)
        rep = {k: np.repeat(v[:, None], scan, axis=1).reshape(-1) for k, v in p0.items()}
        rep["k_L"] = np.tile(ks, n)
        st = self.stable(rep, mode).reshape(n, scan)
        changes = np.count_nonzero(st[:, 1:] != st[:, :-1], axis=1)
        unstable = ~st
        first = np.where(unstable.any(axis=1), unstable.argmax(axis=1), scan)
        stable_all = first == scan
        unstable_all = first == 0
        k_crit = np.where(stable_all, k_max, k_min).astype(float)
        todo = ~(stable_all | unstable_all)
        if todo.any():
            idx = np.flatnonzero(todo)
            lo = ks[first[idx] - 1]
            hi = ks[first[idx]]
            sub = {k: v[idx] for k, v in p0.items()}
            while np.max(hi - lo) > tol:
                mid = 0.5 * (lo + hi)
                s = self.stable({**sub, "k_L": mid}, mode)
                lo = np.where(s, mid, lo)
                hi = np.where(s, hi, mid)
            k_crit[idx] = hi
        return {"k_crit": k_crit, "stable_all": stable_all, "unstable_all": unstable_all,
                "changes": changes}


@cache
def _default_plant() -> PlantLinearisation:
    return PlantLinearisation()
