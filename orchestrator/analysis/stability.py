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
  defaults through the host build of the control library (orchestrator.common.control_lib).

Three verdicts per configuration (MODES):

* **continuous** (the thesis' method): ideal state measurement, continuous admittance;
  stable when all eigenvalues of the 6x6 closed-loop matrix have negative real part;
  margin = max real part;
* **zoh**: the same loop with nothing added but the sample-and-hold: plant + arm + the
  continuous admittance discretised exactly at the controller's sample period, the GS-LQR law
  on the exact states at the sample instants, current held (6x6 transition matrix); it
  separates the effect of the hold from that of the firmware's filters;
* **sampled**: plant + arm discretised exactly with zero-order hold at the controller's
  sample period, the controller as the C code runs it per sample: EWMA on theta_p, the
  recursive averaging differentiators for omega_p and omega_m (the Appendix C constants
  alpha = 0.1, windows 8 and 2, chosen for the thesis' 5 ms board and run here at the
  controller's period), the Tustin (or Appendix C Euler) admittance step, gains, current held
  until the next sample; stable when all eigenvalues of the closed-loop transition matrix lie
  inside the unit circle; margin = max |z|.

Gains are scheduled at the ideal estimates (the thesis' assumption): x = what the payload
estimator of Eq. 4.20 converges to, (M l_M + m_p l_p) g on the exoskeleton, (m_p l_p + M l) g
with the payload M in the hand (section 5.2: the VSM holds the hand load through the cuff);
y = k_L.  The adaptive admittance (Eqs. 5.7/5.8) uses the link inertia with the payload,
J_p + M l_M^2 (the plant's payload_adds_inertia).  Every k_L where a verdict changes is found by
:func:`stability_intervals` (the comment above it says why none is missed).

Everything is vectorised: matrices are stacked along a leading batch axis and
``numpy.linalg.eigvals`` / ``scipy.linalg.expm`` work on the whole stack.  The controller's
linear maps are obtained by applying its (batched, linear) update to unit vectors, so the
matrices are exactly the update the C code performs.
"""

from __future__ import annotations

import ctypes
import itertools
from collections.abc import Mapping
from dataclasses import dataclass, fields
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg
from threadpoolctl import threadpool_limits

from orchestrator.common.errors import ExoError
from orchestrator.common.paths import fmu_path

SCHEMES = ("exo_payload", "adaptive", "human_payload")
# verdicts: continuous (the thesis' method), zoh (the same loop with a 1-sample hold of the
# current and nothing else), sampled (the firmware as it runs: filters, differentiators,
# discrete admittance, hold)
MODES = ("continuous", "zoh", "sampled")
MARGIN_KEY = {"continuous": "max_real", "zoh": "max_abs_z_zoh", "sampled": "max_abs_z"}
G = 9.82  # Table 3.4


def margin_stable(margin: np.ndarray, mode: str) -> np.ndarray:
    """The verdict of a margin (MARGIN_KEY): max real part < 0 (continuous), max |z| < 1."""
    return (margin < 0.0) if mode == "continuous" else (margin < 1.0)


# plant state order of the FMU (derivatives listed in modelDescription order)
PLANT_STATES = ("theta_m", "omega_m", "theta_p", "omega_p")
PLANT_INPUTS = ("i_cmd", "tau_act")
# FMU parameters that make the plant the linear model of thesis section 4.1 / Eq. 4.3
LINEARISATION_PARAMETERS: dict[str, float | int | bool] = {
    "vsm_type": 1, "poly_c3": 0.0, "poly_c2": 0.0, "poly_c0": 0.0,
    "T_cg": 0.0, "T_cp": 0.0, "eta_back": 1.0, "input_mode": 1, "init_mode": 0,
}


class StabilityError(ExoError, ValueError):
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
        start = self.vars[name].start
        if isinstance(start, str) and start.lower() in ("true", "false"):
            return float(start.lower() == "true")
        return float(start)

    def payload_inertia(self, M: np.ndarray) -> np.ndarray:
        """The inertia the plant adds to J_p for payload M: M l_M^2 when payload_adds_inertia
        (the FMU's J_link, Eq. 3.14 with the point payload), else 0."""
        adds = bool(self.value("payload_adds_inertia"))
        return np.asarray(M, float) * self.value("l_M") ** 2 * (1.0 if adds else 0.0)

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
    from the host build of the control library (orchestrator.common.control_lib)."""
    from orchestrator.common.control_lib import struct_defaults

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
                 gainset_id: int | None = None, adaptive_payload_inertia: bool = True,
                 human_schedule: str = "hand_load") -> None:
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
        # adaptive scheme: M_a = f J with J the link inertia the plant has at payload M
        # (J_p + M l_M^2 when the plant's payload_adds_inertia; Eq. 5.7 reads J_p as "the
        # exoskeleton forearm inertia", a varying parameter of Eq. 5.3).  False: J_p alone, the
        # C controller's constant (admittance_adapt_params gets p->J_p), for comparisons with
        # the controller FMU.
        self.adaptive_payload_inertia = bool(adaptive_payload_inertia)
        # human_payload gain schedule: "hand_load" x = (m_p l_p + M l) g (what Eq. 4.20
        # converges to; default) or "arm_only" x = m_p l_p g (the engine before issue 12)
        if human_schedule not in ("hand_load", "arm_only"):
            raise StabilityError(f"human_schedule must be 'hand_load' or 'arm_only', not "
                                 f"{human_schedule!r}")
        self.human_schedule = human_schedule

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
        # gain scheduling point x: the payload torque amplitude the estimator of Eq. 4.20
        # converges to (ideal estimate, as the thesis assumes): the VSM holds the link's gravity
        # and, with the payload in the hand of a rigidly attached arm (section 5.2), the hand
        # load as well, tau_vsm / sin(theta_p) -> (m_p l_p + M l) g.  (Scheduling the
        # human-payload loop at m_p l_p g alone contradicted this - and what the controller
        # FMU's estimator does in orchestrator/analysis/confirm.py.)
        x_sched = tau_pay_exo + (tau_hand if self.human_schedule == "hand_load" else 0.0)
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
        K = eval_gains(self.gains, x_sched, p["k_L"])
        F = feedforward(self.gains, K, x_sched, p["k_L"], c)
        k_scale = 1.0 / c.k_t if self.gains.output == "motor_torque" else 1.0
        # admittance parameters and the extra stiffness term of the admittance input
        M_a, B_a, G_a = p["M_a"].copy(), p["B_a"].copy(), p["G_a"].copy()
        extra = np.zeros_like(M_a)
        if self.scheme == "adaptive":
            f = 1.0 - p["advantage"]
            J = c.J_p + (self.plant.payload_inertia(exo_M) if self.adaptive_payload_inertia
                         else 0.0)
            M_a = np.clip(f * J, c.M_a_min, c.M_a_max)
            G_a = np.clip(f * tau_pay_exo, c.G_a_min, c.G_a_max)
        elif self.scheme == "human_payload":
            extra = p["advantage"] * tau_hand + G_a  # Eqs. 5.11/5.12, sin theta ~ theta
        return {"A": A_ph, "B": B_ph, "c_tau": c_tau, "K": K * k_scale, "F": F * k_scale,
                "M_a": M_a, "B_a": B_a, "G_a": G_a, "extra": extra, "x_sched": x_sched}

    # ---- continuous closed loop ------------------------------------------------------

    def continuous(self, p: dict[str, np.ndarray], parts: dict[str, np.ndarray] | None = None
                   ) -> np.ndarray:
        q = parts or self._parts(p)
        n = len(p["k_L"])
        if np.any(q["M_a"] <= 0):
            raise StabilityError("the continuous admittance needs M_a > 0")
        Kx = self._state_gains(q)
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

    @staticmethod
    def _state_gains(q: dict[str, np.ndarray]) -> np.ndarray:
        """K in the controller's state order [omega_p, theta_p, omega_m, theta_m] -> FMU order."""
        Kx = np.zeros((len(q["K"]), 4))
        order = {"omega_p": 0, "theta_p": 1, "omega_m": 2, "theta_m": 3}
        for j, s in enumerate(PLANT_STATES):
            Kx[:, j] = q["K"][:, order[s]]
        return Kx

    # ---- pure zero-order hold --------------------------------------------------------

    def zoh(self, p: dict[str, np.ndarray], parts: dict[str, np.ndarray] | None = None
            ) -> np.ndarray:
        """(N, 6, 6) transition matrix of the loop with nothing but the sample-and-hold: the
        continuous loop's plant + arm + admittance (Eqs. 4.3, 3.34, 5.1) discretised exactly at
        the sample period, the GS-LQR law ``i = -K x + F theta_ref`` evaluated on the exact
        states at the sample instants and held (ZOH) until the next one.  Differs from
        :meth:`continuous` only by the hold; :meth:`sampled` adds the firmware's filters."""
        q = parts or self._parts(p)
        n = len(p["k_L"])
        ts = self.c.ts
        A_ol = self.continuous(p, {**q, "K": np.zeros_like(q["K"]),
                                   "F": np.zeros_like(q["F"])})
        K6 = np.zeros((n, 6))
        K6[:, :4] = self._state_gains(q)
        K6[:, 4] = -q["F"]
        aug = np.zeros((n, 7, 7))
        aug[:, :6, :6] = A_ol * ts
        aug[:, :4, 6] = q["B"] * ts
        E = scipy.linalg.expm(aug)
        return E[:, :6, :6] - E[:, :6, 6][:, :, None] * K6[:, None, :]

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

    def matrix(self, p: dict[str, np.ndarray], mode: str,
               parts: dict[str, np.ndarray] | None = None) -> np.ndarray:
        """The closed-loop matrix of ``mode`` (MODES) for flat configuration arrays ``p``."""
        if mode not in MODES:
            raise StabilityError(f"mode must be one of {MODES}, not {mode!r}")
        return {"continuous": self.continuous, "zoh": self.zoh,
                "sampled": self.sampled}[mode](p, parts)

    def margins(self, cfg: Mapping[str, Any], sampled: bool = True, continuous: bool = True,
                zoh: bool = False) -> dict[str, np.ndarray]:
        """Stability margins for configurations (dict of broadcastable arrays): max real
        part of the continuous loop's eigenvalues (``max_real``), max |z| of the sampled
        loop's with the firmware filters (``max_abs_z``) and of the pure-ZOH loop's
        (``max_abs_z_zoh``)."""
        p = _arrays(cfg)
        out: dict[str, np.ndarray] = {}
        # many small matrices: BLAS threads only contend (measured 10-300x slower on 2 cores)
        with threadpool_limits(limits=1):
            q = self._parts(p)
            if continuous:
                out["max_real"] = np.linalg.eigvals(self.continuous(p, q)).real.max(axis=1)
            if sampled:
                out["max_abs_z"] = np.abs(np.linalg.eigvals(self.sampled(p, q))).max(axis=1)
            if zoh:
                out["max_abs_z_zoh"] = np.abs(np.linalg.eigvals(self.zoh(p, q))).max(axis=1)
        return out

    def margin(self, cfg: Mapping[str, Any], mode: str) -> np.ndarray:
        """The margin of one mode: max real part (continuous), max |z| (zoh, sampled)."""
        m = self.margins(cfg, sampled=mode == "sampled", continuous=mode == "continuous",
                         zoh=mode == "zoh")
        return m[MARGIN_KEY[mode]]

    def stable(self, cfg: Mapping[str, Any], mode: str) -> np.ndarray:
        if mode not in MODES:
            raise StabilityError(f"mode must be one of {MODES}, not {mode!r}")
        return margin_stable(self.margin(cfg, mode), mode)

    def critical_stiffness(self, cfg: Mapping[str, Any], mode: str, k_min: float = 1.0,
                           k_max: float = 39.0, tol: float = 1e-9) -> dict[str, Any]:
        """Every stability change in k_L in [k_min, k_max] (thesis Figs. 5.5/5.6/5.13), for
        each configuration in ``cfg`` (k_L in cfg is ignored): see :func:`stability_intervals`.

        Returns ``k_crit`` (smallest unstable k_L; k_max when stable on the whole range, the
        thesis' plane at 39 N m/rad), ``stable_all``, ``unstable_all``, ``changes`` (number of
        verdict changes: > 1 means stability is not monotonic in k_L), ``crossings`` and
        ``stable_intervals`` (per configuration: lists), ``unresolved`` (configurations whose
        interpolant did not converge; always False for the continuous verdict)."""
        return stability_intervals(self, cfg, mode, k_min, k_max, tol=tol)

    def critical_stiffness_scan(self, cfg: Mapping[str, Any], mode: str, k_min: float = 1.0,
                           k_max: float = 39.0, scan: int = 20, tol: float = 1e-3
                           ) -> dict[str, np.ndarray]:
        """The search before issue 12, kept to show what it misses (tests): smallest k_L in
        [k_min, k_max] at which the loop is unstable, from a log scan and one bisection.

        It is not complete: a window of instability between two scan points is not seen
        (tests/test_stability.py shows one).  Use :meth:`critical_stiffness`.

        Bracketing: the verdict is evaluated on ``scan`` log-spaced stiffnesses; the first
        unstable scan point and the stable one before it bracket the boundary, which is
        bisected to ``tol``.  ``k_crit = k_max`` and ``stable_all`` when no scan point is
        unstable (the thesis' plane at 39 N m/rad); ``k_crit = k_min`` and ``unstable_all``
        when already k_min is unstable.  ``changes`` counts verdict changes along the scan
        (> 1: stability is not monotonic in k_L there).
        """
        if mode not in MODES:
            raise StabilityError(f"mode must be one of {MODES}, not {mode!r}")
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


# ---------------------------------------------------------------------------------------
# every stability change in k_L
#
# Stability can change with k_L only where an eigenvalue of the closed loop crosses the
# stability boundary.  On each segment of [k_min, k_max] where the gain schedule is not
# clamped (or clamped throughout), the loop matrix is an analytic function of k_L, and so are
# the coefficients a_0..a_n of its characteristic polynomial p(s; k).
#
# * continuous: A(k) = [plant + arm (affine in k: Eq. 4.3's k_L terms, the rigid arm row)]
#   + [the GS-LQR row of the motor, polynomial in k (the Appendix B monomials in y = k_L) plus
#   F's K4 n x / k term].  A(k) is therefore not affine in k (it is affine only where the
#   schedule is clamped), but k a_j(k) is a polynomial of degree <= max_y_power + 2 (the
#   determinant-type coefficients are linear in the motor row; the rows of omega_p and
#   omega_ref are affine with proportional k parts).  The coefficients are interpolated
#   exactly at Chebyshev points (an extra two points check the degree bound).  A real
#   eigenvalue crosses 0 only where a_0(k) = 0; a pair crosses the imaginary axis only where
#   lambda_i + lambda_j = 0, i.e. where det(2 A (.) I) = 0 (bialternate sum), which by Orlando's
#   formula is (up to sign and a power of a_n) the Hurwitz determinant Delta_{n-1}(k).  Both are
#   polynomials in k of known degree: all their real roots on the segment are the eigenvalues
#   of their Chebyshev colleague matrices.  This is the guardian-map argument (Saydy, Tits and
#   Abed 1990) with an exact polynomial guardian: no crossing can lie elsewhere.
# * zoh / sampled: the transition matrix contains expm(A(k) ts), so the coefficients are
#   analytic but not polynomial.  They are interpolated at 17, 33 or 65 Chebyshev points until
#   the Chebyshev tail is below 1e-10 of the largest coefficient (geometric decay of an analytic
#   function's Chebyshev coefficients, Trefethen ATAP ch. 8: the interpolant then equals the
#   true coefficients to that accuracy everywhere on the segment).  The Schur-Cohn test
#   (all reflection coefficients |gamma_m| < 1) on the interpolant is evaluated on a dense grid
#   of the segment, every change of its verdict is bisected on the interpolant.
#
# Every candidate crossing splits the range; the verdict of each sub-interval is then taken
# from the eigenvalues of the true loop matrix at its midpoint (so a spurious candidate only
# costs an evaluation), and the crossings are where adjacent sub-interval verdicts differ.

_DENSE = 256          # Schur-Cohn grid points per segment (sampled modes)
_SAMPLED_FITS = (9, 13, 17, 33, 65)
_TAIL_TOL = 1e-10


def _cheb_nodes(n: int) -> np.ndarray:
    """Chebyshev points of the first kind on [-1, 1], ascending."""
    return np.cos(np.pi * (np.arange(n) + 0.5) / n)[::-1].copy()


@cache
def _cheb_fit(n: int) -> np.ndarray:
    """Matrix taking values at the n first-kind points to Chebyshev coefficients."""
    return np.linalg.inv(np.polynomial.chebyshev.chebvander(_cheb_nodes(n), n - 1))


def charpoly(ev: np.ndarray) -> np.ndarray:
    """Real coefficients a_0..a_n (ascending) of prod (s - lambda_i) for eigenvalues (N, n)."""
    N, n = ev.shape
    c = np.zeros((N, n + 1), dtype=complex)
    c[:, 0] = 1.0
    for i in range(n):
        new = np.zeros_like(c)
        new[:, 1:] = c[:, :-1]
        new -= ev[:, i:i + 1] * c
        c = new
    return c.real


def hurwitz_det(a: np.ndarray) -> np.ndarray:
    """Hurwitz determinant Delta_{n-1} of the polynomials with ascending coefficients
    a (..., n+1): zero exactly where two roots add up to zero (Orlando's formula,
    Delta_{n-1} = (-1)^{n(n-1)/2} a_n^{n-1} prod_{i<j} (lambda_i + lambda_j))."""
    n = a.shape[-1] - 1
    i = np.arange(1, n)[:, None]
    j = np.arange(1, n)[None, :]
    idx = n - 2 * j + i                        # H_ij = a_{n - 2j + i} (1-based)
    valid = (idx >= 0) & (idx <= n)
    H = np.where(valid, a[..., np.clip(idx, 0, n)], 0.0)
    return np.linalg.det(H)


def schur_stable(a: np.ndarray) -> np.ndarray:
    """Schur-Cohn test: all roots of the real polynomials a (..., n+1) (ascending) strictly
    inside the unit circle <=> every reflection coefficient gamma_m = a_0 / a_m of the
    reduction p_{m-1}(z) = (a_m p_m(z) - a_0 z^m p_m(1/z)) / z has |gamma_m| < 1."""
    a = np.array(a, dtype=float)
    ok = np.ones(a.shape[:-1], dtype=bool)
    for m in range(a.shape[-1] - 1, 0, -1):
        a0, am = a[..., 0], a[..., m]
        with np.errstate(divide="ignore", invalid="ignore"):
            ok &= np.abs(a0) < np.abs(am)
        d = am[..., None] * a[..., 1:m + 1] - a0[..., None] * a[..., m - 1::-1][..., :m]
        scale = (np.abs(d[..., :1]) + np.abs(d[..., -1:]))   # cheap rescaling, ratios kept
        a = d / np.where(scale > 0, scale, 1.0)
    return ok


def _colleague_base(d: int) -> tuple[np.ndarray, np.ndarray]:
    mat = np.zeros((d, d))
    off = np.full(d - 1, 0.5)
    off[0] = np.sqrt(0.5)
    mat[np.arange(1, d), np.arange(d - 1)] = off
    mat[np.arange(d - 1), np.arange(1, d)] = off
    scl = np.array([1.0] + [np.sqrt(0.5)] * (d - 1))
    return mat, scl


def cheb_real_roots(c: np.ndarray, imag_tol: float = 1e-4) -> np.ndarray:
    """Real roots in [-1, 1] of the Chebyshev series c (N, d+1) (NaN-padded, (N, d)), from
    the eigenvalues of the colleague matrix (the batched numpy.polynomial.chebyshev.chebroots);
    nearly real roots (|Im| <= imag_tol (1 + |Re|), e.g. a double root split by rounding) count
    as real."""
    N, m = c.shape
    out = np.full((N, max(m - 1, 1)), np.nan)
    scale = np.abs(c).max(axis=1, keepdims=True)
    cn = c / np.where(scale > 0, scale, 1.0)
    big = np.abs(cn) > 1e-13
    deg = np.where(big.any(axis=1), m - 1 - np.argmax(big[:, ::-1], axis=1), 0)
    for d in np.unique(deg):
        if d < 1:
            continue
        sel = np.flatnonzero(deg == d)
        cc = cn[sel, :d + 1]
        if d == 1:
            r = (-cc[:, 0] / cc[:, 1])[:, None].astype(complex)
        else:
            base, scl = _colleague_base(d)
            mat = np.repeat(base[None], len(sel), axis=0)
            mat[:, :, -1] -= (cc[:, :-1] / cc[:, -1:]) * (scl / scl[-1]) * 0.5
            r = np.linalg.eigvals(mat)
        keep = ((np.abs(r.imag) <= imag_tol * (1.0 + np.abs(r.real)))
                & (r.real >= -1.0 - 1e-9) & (r.real <= 1.0 + 1e-9))
        out[sel, :d] = np.where(keep, np.clip(r.real, -1.0, 1.0), np.nan)
    return out


def _segments(eng: Engine, k_min: float, k_max: float) -> list[tuple[float, float, bool]]:
    """[k_min, k_max] split where the gain schedule starts/stops clamping (the gain set's own
    y domain, read from its file); the flag says whether the schedule is polynomial there."""
    g = eng.gains
    cuts = sorted({k_min, k_max, *(v for v in (g.y_min, g.y_max) if k_min < v < k_max)})
    return [(a, b, bool(g.y_min <= 0.5 * (a + b) <= g.y_max))
            for a, b in itertools.pairwise(cuts)]


def _max_y_power(eng: Engine) -> int:
    return max((py for g in eng.gains.gains for _, py in g.terms), default=0)


def _charpoly_at(eng: Engine, p0: dict[str, np.ndarray], k: np.ndarray, mode: str
                 ) -> np.ndarray:
    """Characteristic-polynomial coefficients (N, len(k), n+1) of the mode's loop at the
    stiffnesses k (same for every configuration of p0)."""
    n, m = len(p0["k_L"]), len(k)
    rep = {key: np.repeat(v, m) for key, v in p0.items()}
    rep["k_L"] = np.tile(k, n)
    ev = np.linalg.eigvals(eng.matrix(rep, mode))
    return charpoly(ev).reshape(n, m, -1)


def _continuous_candidates(eng: Engine, p0: dict[str, np.ndarray], a: float, b: float,
                           polynomial: bool) -> np.ndarray:
    """All k in [a, b] where a_0(k) = 0 or Delta_{n-1}(k) = 0 (module comment), (N, R)."""
    n_cfg = len(p0["k_L"])
    deg = _max_y_power(eng) + 2 if polynomial else 3
    out = []
    todo = np.arange(n_cfg)
    for _attempt in range(3):
        n_fit = deg + 3
        t = _cheb_nodes(n_fit)
        k = a + 0.5 * (t + 1.0) * (b - a)
        sub = {key: v[todo] for key, v in p0.items()}
        cp = _charpoly_at(eng, sub, k, "continuous") * k[None, :, None]   # k a_j(k)
        coef = np.einsum("nps,qp->nqs", cp, _cheb_fit(n_fit))
        tail = np.abs(coef[:, deg + 1:, :]).max(axis=(1, 2))
        ok = tail <= 1e-8 * np.abs(coef).max(axis=(1, 2))
        if _attempt == 2:
            ok[:] = True
        if ok.any():
            c = coef[ok, :deg + 1, :]
            # balance the polynomial (s = sigma mu) so that the Hurwitz matrix is well scaled;
            # the zero set of Delta_{n-1} does not change
            mid = np.polynomial.chebyshev.chebval(0.0, np.moveaxis(c, 1, 0))  # (n_ok, n+1)
            nst = c.shape[2] - 1
            sigma = (np.abs(mid[:, 0]) / np.abs(mid[:, -1])) ** (1.0 / nst)
            sigma = np.where(np.isfinite(sigma) & (sigma > 0), sigma, 1.0)
            c = c * sigma[:, None, None] ** np.arange(nst + 1)[None, None, :]
            # the guardians are polynomials on the whole segment; they are interpolated on
            # geometric pieces (ratio <= 3) so that their dynamic range (Delta grows like
            # k^9 here) stays within what double precision resolves
            m = (nst - 1) * deg + 3
            nodes = _cheb_nodes(m)
            edges = np.geomspace(a, b, max(1, int(np.ceil(np.log(b / a) / np.log(5.0)))) + 1)
            roots = []
            for pa, pb in itertools.pairwise(edges):
                ta, tb = (2.0 * (pa - a) / (b - a) - 1.0), (2.0 * (pb - a) / (b - a) - 1.0)
                for g_nodes, is_a0 in ((_cheb_nodes(deg + 1), True), (nodes, False)):
                    tm = ta + 0.5 * (g_nodes + 1.0) * (tb - ta)
                    vals = np.einsum("qd,nds->nqs",
                                     np.polynomial.chebyshev.chebvander(tm, deg), c)
                    g = vals[:, :, 0] if is_a0 else hurwitz_det(vals)   # a_0; Delta_{n-1}
                    rt = cheb_real_roots(g @ _cheb_fit(len(g_nodes)).T)
                    roots.append(pa + 0.5 * (rt + 1.0) * (pb - pa))
            out.append((todo[ok], np.concatenate(roots, axis=1)))
        todo = todo[~ok]
        if not len(todo):
            break
        deg += 4
    width = max(r.shape[1] for _, r in out)
    res = np.full((n_cfg, width), np.nan)
    for idx, r in out:
        res[idx, :r.shape[1]] = r
    return res


def _sampled_candidates(eng: Engine, p0: dict[str, np.ndarray], a: float, b: float,
                        mode: str) -> tuple[np.ndarray, np.ndarray]:
    """k in [a, b] where the Schur-Cohn verdict of the certified interpolant of the
    characteristic polynomial changes (module comment), (N, R); and the unresolved flags."""
    n_cfg = len(p0["k_L"])
    coefs: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    unresolved = np.zeros(n_cfg, dtype=bool)
    todo = np.arange(n_cfg)
    for n_fit in _SAMPLED_FITS:
        t = _cheb_nodes(n_fit)
        k = a + 0.5 * (t + 1.0) * (b - a)
        sub = {key: v[todo] for key, v in p0.items()}
        coef = np.einsum("nps,qp->nqs", _charpoly_at(eng, sub, k, mode), _cheb_fit(n_fit))
        scale = np.abs(coef).max(axis=(1, 2))          # the polynomial's size on the segment
        tail = np.abs(coef[:, -2:, :]).max(axis=(1, 2)) / np.where(scale > 0, scale, 1.0)
        ok = tail <= _TAIL_TOL
        if n_fit == _SAMPLED_FITS[-1]:
            unresolved[todo[~ok]] = True
            ok[:] = True
        coefs[n_fit] = (todo[ok], coef[ok])
        todo = todo[~ok]
        if not len(todo):
            break
    td = np.linspace(-1.0, 1.0, _DENSE + 1)
    res = np.full((n_cfg, 8), np.nan)
    res_extra: list[tuple[np.ndarray, np.ndarray]] = []
    for idx, coef in coefs.values():
        if not len(idx):
            continue

        def verdict(tt: np.ndarray, rows: np.ndarray, _c: np.ndarray = coef) -> np.ndarray:
            """Schur-Cohn verdict of the interpolant at tt (rows, pts)."""
            Tv = np.polynomial.chebyshev.chebvander(tt, _c.shape[1] - 1)  # (rows, pts, d+1)
            vals = np.einsum("rpd,rds->rps", Tv, _c[rows])
            return schur_stable(vals)

        # real eigenvalues through z = 1 or z = -1: p(1; t) = sum_j c_j(t), p(-1; t) =
        # sum_j (-1)^j c_j(t) are polynomials of the interpolant's degree: exact roots
        real_roots = [cheb_real_roots(coef @ (sign ** np.arange(coef.shape[2])))
                      for sign in (1.0, -1.0)]
        res_extra.append((idx, a + 0.5 * (np.concatenate(real_roots, axis=1) + 1.0) * (b - a)))
        rows = np.arange(len(idx))
        st = verdict(np.broadcast_to(td, (len(idx), len(td))), rows)
        ch_r, ch_i = np.nonzero(st[:, 1:] != st[:, :-1])
        if not len(ch_r):
            continue
        lo, hi = td[ch_i].copy(), td[ch_i + 1].copy()
        s_lo = st[ch_r, ch_i]
        for _ in range(8):     # to 1/256 of a grid cell; the true verdict bisects further
            mid = 0.5 * (lo + hi)
            s = verdict(mid[:, None], ch_r)[:, 0]
            same = s == s_lo
            lo = np.where(same, mid, lo)
            hi = np.where(same, hi, mid)
        roots = a + 0.5 * (0.5 * (lo + hi) + 1.0) * (b - a)
        cfg_idx = idx[ch_r]
        counts = np.bincount(cfg_idx, minlength=n_cfg)
        if counts.max() > res.shape[1]:
            res = np.concatenate([res, np.full((n_cfg, counts.max() - res.shape[1]), np.nan)],
                                 axis=1)
        order = np.argsort(cfg_idx, kind="stable")
        cfg_sorted = cfg_idx[order]
        first = np.searchsorted(cfg_sorted, cfg_sorted)
        slot = np.arange(len(cfg_sorted)) - first
        res[cfg_sorted, slot] = roots[order]
    for idx, rr in res_extra:
        full = np.full((n_cfg, rr.shape[1]), np.nan)
        full[idx] = rr
        res = np.concatenate([res, full], axis=1)
    return res, unresolved


def stability_intervals(eng: Engine, cfg: Mapping[str, Any], mode: str, k_min: float = 1.0,
                        k_max: float = 39.0, tol: float = 1e-9) -> dict[str, Any]:
    """Every k_L in [k_min, k_max] where the verdict of ``mode`` changes, and the stable
    intervals, for each configuration of ``cfg`` (k_L in cfg is ignored); see the comment
    above :data:`_DENSE` for why no crossing is missed (continuous: exact polynomial guardians;
    zoh/sampled: certified interpolants, Schur-Cohn on a dense grid)."""
    if mode not in MODES:
        raise StabilityError(f"mode must be one of {MODES}, not {mode!r}")
    if not (0 < k_min < k_max):
        raise StabilityError("k_L search needs 0 < k_min < k_max")
    base = {k: v for k, v in cfg.items() if k != "k_L"}
    p0 = _arrays({**base, "k_L": 1.0})
    n = len(p0["k_L"])
    segs = _segments(eng, k_min, k_max)
    cands = [np.array([[s[0] for s in segs] + [k_max]] * n)]
    unresolved = np.zeros(n, dtype=bool)
    with threadpool_limits(limits=1):
        for a, b, poly in segs:
            if mode == "continuous":
                cands.append(_continuous_candidates(eng, p0, a, b, poly))
            else:
                r, u = _sampled_candidates(eng, p0, a, b, mode)
                cands.append(r)
                unresolved |= u
        pts = np.sort(np.concatenate(cands, axis=1), axis=1)    # NaN last
        lo, hi = pts[:, :-1], pts[:, 1:]
        valid = np.isfinite(lo) & np.isfinite(hi) & (hi - lo > tol * np.maximum(1.0, hi))
        r_idx, c_idx = np.nonzero(valid)
        mid = 0.5 * (lo[r_idx, c_idx] + hi[r_idx, c_idx])
        sub = {key: v[r_idx] for key, v in p0.items()}
        sub["k_L"] = mid
        st = eng.stable(sub, mode) if len(mid) else np.zeros(0, dtype=bool)
        # each verdict change lies between two adjacent midpoints with one candidate between
        # them: bisect it on the true verdict (locates it to tol, whatever the candidate's
        # accuracy)
        same_cfg = r_idx[1:] == r_idx[:-1]
        chg = np.flatnonzero(same_cfg & (st[1:] != st[:-1]))
        b_lo, b_hi = mid[chg].copy(), mid[chg + 1].copy()
        s_lo = st[chg]
        sub_c = {key: v[r_idx[chg]] for key, v in p0.items()}
        while len(chg) and np.max(b_hi - b_lo) > tol * max(1.0, k_max):
            m_ = 0.5 * (b_lo + b_hi)
            s_ = eng.stable({**sub_c, "k_L": m_}, mode) == s_lo
            b_lo = np.where(s_, m_, b_lo)
            b_hi = np.where(s_, b_hi, m_)
    refined = dict(zip(chg.tolist(), (0.5 * (b_lo + b_hi)).tolist()))
    k_crit = np.full(n, k_max)
    stable_all = np.zeros(n, dtype=bool)
    unstable_all = np.zeros(n, dtype=bool)
    changes = np.zeros(n, dtype=int)
    crossings: list[list[float]] = [[] for _ in range(n)]
    intervals: list[list[list[float]]] = [[] for _ in range(n)]
    bounds = np.searchsorted(r_idx, np.arange(n + 1))
    for i in range(n):
        s0, s1 = bounds[i], bounds[i + 1]
        verdicts = st[s0:s1]
        los, his = lo[i, c_idx[s0:s1]].copy(), hi[i, c_idx[s0:s1]].copy()
        for j in range(s1 - s0 - 1):
            if s0 + j in refined:   # move the shared bound to the located crossing
                his[j] = los[j + 1] = refined[s0 + j]
        cur: list[float] | None = None
        for v, a, b in zip(verdicts, los, his):
            if v:
                if cur is None:
                    cur = [float(a), float(b)]
                else:
                    cur[1] = float(b)
            else:
                if cur is not None:
                    intervals[i].append(cur)
                    cur = None
        if cur is not None:
            intervals[i].append(cur)
        ch = np.flatnonzero(verdicts[1:] != verdicts[:-1])
        crossings[i] = [float(his[j]) for j in ch]
        changes[i] = len(ch)
        unst = np.flatnonzero(~verdicts)
        stable_all[i] = not len(unst)
        unstable_all[i] = len(unst) == len(verdicts)
        if len(unst):
            k_crit[i] = float(los[unst[0]])
    return {"k_crit": k_crit, "stable_all": stable_all, "unstable_all": unstable_all,
            "changes": changes, "crossings": crossings, "stable_intervals": intervals,
            "unresolved": unresolved}
