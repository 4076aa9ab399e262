"""Nonlinear confirmation of the stability grids (issue 6): a random sample of grid points run as
time-domain co-simulations, batch through :mod:`orchestrator.sweeps.sweep`, and the agreement of the
linear and nonlinear verdicts.

Supported schemes (each a system file of ExoskeletonPlant (Model Exchange) + HumanArm impedance
arm (``arm_model = 2``, Eq. 3.34) + a controller FMU of the firmware C, Ts = 1 ms, released from
a small link perturbation: theta_p = 0.03 rad, VSM unloaded, no voluntary torque):

* ``exo_payload`` (section 5.1.1): ``examples/systems/exo_gslqr_impedance_arm.toml``,
  GsLqrConstant; the point's m_h, b_h, k_h, M_a, B_a, G_a and payload M (plant.M_payload).
* ``adaptive`` (section 5.1.2): ``examples/systems/exo_gslqr_adaptive_arm.toml``, GsLqrAdaptive;
  m_h, b_h, k_h, B_a, advantage and M (plant.M_payload, and the estimator's start
  ctl.tau_pay_init = (M l_M + m_p l_p) g, the true payload torque the linear model schedules
  and adapts at).  The grid has no M_a / G_a: both the linear model and the FMU compute them,
  M_a = clamp((1 - advantage) J_p, 0.001, 0.1), G_a = clamp((1 - advantage) tau_pay, 0, 10)
  (Eqs. 5.7-5.9 as admittance.h implements them).  Same J_p (0.0013, Table 3.4, the C default
  the linear model reads) and the same clamps; the difference: the FMU's tau_pay is its running
  estimate (started at the true value), the linear model's the true value.
* ``human_payload`` (section 5.2.1): ``examples/systems/exo_gslqr_modified_hand_payload_arm.toml``,
  GsLqrModified; m_h, b_h, k_h, M_a, B_a, G_a, advantage (k_0) and the hand payload M as the
  controller's ctl.tau_pay_hand = M hand_lever g (Eq. 5.11) and the arm's hand load
  arm.m_hand_load = M hand_lever / FA (the arm FMU's lever is its forearm FA, Table 3.5, the
  linear model's hand_lever = 0.185 m, an assumption; with the arm's g = 9.82 of the system file
  the arm's hand-load stiffness is exactly the linear model's M g hand_lever, Eq. 5.15).  No
  payload on the exoskeleton; the estimator starts at (m_p l_p + M hand_lever) g, the linear
  model's scheduling point (what Eq. 4.20 converges to when the VSM also holds the hand load
  through the cuff) and then runs.
* adaptive, M_a: the controller FMU adapts with its constant J_p = 0.0013 (it has no parameter
  for the payload inertia), so the linear verdicts compared here use that rule
  (``Engine(adaptive_payload_inertia=False)``); the grid itself uses J_p + M l_M^2.

The VSM is the plant's default Eq. 3.10 fit, which the controller's own stiffness estimate
(Eq. 3.11) also uses, so the loop runs at K_vsm(0) = ``poly_c1`` = 1.596 N m/rad near rest: the
linear verdicts compared are those of :class:`orchestrator.analysis.stability.Engine` at that k_L (the
grid's k_crit axis is not re-run in the time domain).

Verdict from the run (``growth_rate``): the peaks of |theta_p| in 0.25 s windows from 0.5 s to the
end, fitted as ``log(peak) = a + rate t`` by least squares; **stable** when the rate is negative,
the last window's peak is below the first's, and the controller raised no fault (a safety trip
disables the motor, which would make a diverging loop look like a decaying one).

Differences the comparison keeps (they are what a time-domain run adds to the linear model):
the controller's own payload and stiffness estimates (the linear model schedules the gains at
the true values, as the thesis does), sin(theta_p), the VSM cubic, the cuff spring (k_cuff =
2000 N m/rad instead of the rigid attachment), current saturation.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.analysis.stability import Engine, StabilityError, _arrays
from orchestrator.common.paths import REPO_ROOT

SYSTEMS = {
    "exo_payload": REPO_ROOT / "examples" / "systems" / "exo_gslqr_impedance_arm.toml",
    "adaptive": REPO_ROOT / "examples" / "systems" / "exo_gslqr_adaptive_arm.toml",
    "human_payload": REPO_ROOT / "examples" / "systems" / "exo_gslqr_modified_hand_payload_arm.toml",
}
SYSTEM = SYSTEMS["exo_payload"]
SCHEMES = tuple(SYSTEMS)
# grid parameters each scheme's co-simulation takes (the others of stability.PARAMS are not
# parameters of that scheme's loop; M_a / G_a of the adaptive scheme are computed, see above)
SCHEME_PARAMETERS = {
    "exo_payload": ("m_h", "b_h", "k_h", "M_a", "B_a", "G_a", "M"),
    "adaptive": ("m_h", "b_h", "k_h", "B_a", "advantage", "M"),
    "human_payload": ("m_h", "b_h", "k_h", "M_a", "B_a", "G_a", "advantage", "M", "hand_lever"),
}
# grid parameter -> system variable where the map is one to one (exo_payload)
PARAMETER_MAP = {"m_h": "arm.m_h", "b_h": "arm.b_h", "k_h": "arm.k_h", "M_a": "ctl.M_a",
                 "B_a": "ctl.B_a", "G_a": "ctl.G_a", "M": "plant.M_payload"}
WINDOW = 0.25      # s, envelope window
T_SKIP = 0.5       # s, initial transient left out of the fit


def rest_stiffness(system: Path = SYSTEM) -> float:
    """K_vsm at zero deflection of the system's plant (poly_c1 of Eq. 3.11; overrides in the
    system file win over the FMU's start value)."""
    from orchestrator.cosim.system import load_system

    s = load_system(system)
    plant = s.fmus["plant"]
    if "poly_c1" in plant.parameters:
        return float(plant.parameters["poly_c1"])
    return float(plant.variables["poly_c1"].start)


def growth_verdict(t: np.ndarray, theta: np.ndarray, faults: np.ndarray | None = None
                   ) -> dict[str, float]:
    """Envelope growth rate of ``theta`` (module docstring) and the stable/unstable verdict."""
    t = np.asarray(t, float)
    y = np.abs(np.asarray(theta, float))
    if len(t) < 2 or t[-1] - t[0] < T_SKIP + 2 * WINDOW:
        raise StabilityError(f"run of {t[-1] - t[0]:.3f} s is too short for the growth verdict "
                             f"(needs > {T_SKIP + 2 * WINDOW} s)")
    if not np.all(np.isfinite(y)):
        return {"growth_rate": float("inf"), "peak_ratio": float("inf"), "stable": 0.0,
                "faulted": 0.0}
    edges = np.arange(t[0] + T_SKIP, t[-1] + 1e-12, WINDOW)
    centres, peaks = [], []
    for lo, hi in itertools.pairwise(edges):
        sel = (t >= lo) & (t < hi)
        if sel.any():
            centres.append(0.5 * (lo + hi))
            peaks.append(max(float(y[sel].max()), 1e-15))
    rate = float(np.polyfit(np.asarray(centres), np.log(np.asarray(peaks)), 1)[0])
    ratio = peaks[-1] / peaks[0]
    faulted = bool(faults is not None and np.any(np.asarray(faults) != 0))
    stable = rate < 0.0 and ratio < 1.0 and not faulted
    return {"growth_rate": rate, "peak_ratio": float(ratio), "stable": float(stable),
            "faulted": float(faulted)}


def _start(system: Any, fmu: str, name: str) -> float:
    """A parameter's value in a loaded system: the system file's override, else the FMU's
    start value."""
    inst = system.fmus[fmu]
    if name in inst.parameters:
        return float(inst.parameters[name])
    start = inst.variables[name].start
    if start is None:
        raise StabilityError(f"{fmu}.{name} has no start value")
    return float(start)


def system_overrides(scheme: str, params: dict[str, Any], system: Any) -> list[str]:
    """The ``--set`` overrides that put grid point ``params`` (grid parameter names) into the
    scheme's system (module docstring); ``system`` is the loaded system file (constants read
    from it: l_M, m_p, l_p of the plant, FA and g of the arm)."""
    from orchestrator.analysis.stability import DEFAULTS, G

    if scheme not in SYSTEMS:
        raise StabilityError(f"nonlinear confirmation supports {SCHEMES}, not {scheme!r}")
    known = SCHEME_PARAMETERS[scheme]
    for k in params:
        if k not in known:
            raise StabilityError(f"nonlinear confirmation ({scheme}): parameter {k!r} has no "
                                 f"system variable; known: {sorted(known)}")
    p = {k: float(v) for k, v in params.items()}
    out: dict[str, float] = {}
    for k in ("m_h", "b_h", "k_h", "M_a", "B_a", "G_a"):
        if k in p and k in known:
            out[PARAMETER_MAP[k]] = p[k]
    if scheme == "exo_payload":
        M = p.get("M", _start(system, "plant", "M_payload"))
        out["plant.M_payload"] = M
        # the estimator starts at the true payload torque amplitude (M l_M + m_p l_p) g, where
        # the linear model schedules the gains: near theta_p = 0 the bounded Eq. 4.20 update
        # holds its estimate (payload not observable), so it would stay at its start
        out["ctl.tau_pay_init"] = (M * _start(system, "plant", "l_M") + _start(system, "plant", "m_p")
                                   * _start(system, "plant", "l_p")) * G
        return [f"{k}={v!r}" for k, v in out.items()]
    if "advantage" in p:
        out["ctl.advantage"] = p["advantage"]
    if scheme == "adaptive":
        M = p.get("M", _start(system, "plant", "M_payload"))
        out["plant.M_payload"] = M
        # true payload torque amplitude (M l_M + m_p l_p) g, as PlantLinearisation.tau_pay
        out["ctl.tau_pay_init"] = (M * _start(system, "plant", "l_M") + _start(system, "plant", "m_p")
                                   * _start(system, "plant", "l_p")) * G
    else:  # human_payload
        M = p.get("M", 0.0)
        lever = p.get("hand_lever", DEFAULTS["hand_lever"])
        fa = _start(system, "arm", "fa_length_ratio") * _start(system, "arm", "body_height")
        g_arm = _start(system, "arm", "g")
        out["plant.M_payload"] = 0.0
        out["ctl.tau_pay_hand"] = M * lever * G                   # Eq. 5.11
        out["arm.m_hand_load"] = M * lever * G / (g_arm * fa)     # arm: m g FA = M g hand_lever
        # the estimator starts where the linear model schedules the gains: what Eq. 4.20
        # converges to with the hand load carried through the rigid cuff, (m_p l_p + M l) g
        out["ctl.tau_pay_init"] = (_start(system, "plant", "m_p") * _start(system, "plant", "l_p")
                                   + M * lever) * G
    return [f"{k}={v!r}" for k, v in out.items()]


def run_point(params: dict[str, Any], scheme: str = "exo_payload") -> dict[str, float]:
    """One grid point as a co-simulation (a sweep ``function`` target): ``params`` holds grid
    parameter names (SCHEME_PARAMETERS) and optionally ``system`` (path) and ``stop`` [s]."""
    from orchestrator.cosim.master import simulate
    from orchestrator.cosim.system import load_system

    system = Path(params.get("system", SYSTEMS.get(scheme, SYSTEM)))
    grid_params = {k: v for k, v in params.items()
                   if k not in ("system", "stop") and not k.startswith("label.")}
    overrides = system_overrides(scheme, grid_params, load_system(system))
    if "stop" in params:
        overrides.append(f"system.stop={float(params['stop'])!r}")
    res = simulate(load_system(system, overrides))
    out = growth_verdict(res.time, res["plant.theta_p"], res["ctl.faults"])
    out["theta_p_max_abs"] = float(np.max(np.abs(res["plant.theta_p"])))
    out["tau_pay_hat_final"] = float(res["ctl.tau_pay_hat"][-1])
    out["k_sched_final"] = float(res["ctl.k_sched"][-1])
    for name in ("M_a_used", "G_a_used"):
        if f"ctl.{name}" in res.values:
            out[f"{name}_final"] = float(res[f"ctl.{name}"][-1])
    out["sim_wall_time_s"] = float(res.wall_time)
    return out


def run_point_adaptive(params: dict[str, Any]) -> dict[str, float]:
    """run_point for the ``adaptive`` scheme (sweep ``function`` target)."""
    return run_point(params, "adaptive")


def run_point_human_payload(params: dict[str, Any]) -> dict[str, float]:
    """run_point for the ``human_payload`` scheme (sweep ``function`` target)."""
    return run_point(params, "human_payload")


TARGETS = {"exo_payload": "run_point", "adaptive": "run_point_adaptive",
           "human_payload": "run_point_human_payload"}


def sample_points(cfg: dict[str, np.ndarray], n: int, seed: int, scheme: str = "exo_payload"
                  ) -> list[dict[str, float]]:
    """``n`` distinct configurations drawn (seeded) from the grid's configuration arrays (the
    parameters the scheme's co-simulation takes; a grid parameter it does not take is an
    error, so no grid axis is silently left out of the time domain)."""
    known = SCHEME_PARAMETERS.get(scheme)
    if known is None:
        raise StabilityError(f"nonlinear confirmation supports {SCHEMES}, not {scheme!r}")
    extra = sorted(k for k in cfg if k not in known and k != "k_L")
    if extra:
        raise StabilityError(f"nonlinear confirmation ({scheme}): grid parameter(s) {extra} "
                             f"have no system variable; known: {sorted(known)}")
    names = [k for k in cfg if k in known]
    size = len(next(iter(cfg.values())))
    rng = np.random.default_rng(seed)
    idx = rng.choice(size, size=min(n, size), replace=False)
    return [{k: float(cfg[k][i]) for k in names} for i in sorted(idx)]


def confirm(scheme: str, cfg: dict[str, np.ndarray], out: Path, samples: int = 24,
            seed: int = 1, workers: int | None = None, progress: bool = False,
            ts: float | None = None) -> dict[str, Any]:
    """Run ``samples`` grid points through a sweep (``out/sweep.toml``, resumable) and compare
    with the linear verdicts at the rest stiffness; returns the metrics.json block."""
    import pyarrow.parquet as pq

    from orchestrator.sweeps.sweep import run_sweep

    if scheme not in SCHEMES:
        raise StabilityError(f"nonlinear confirmation supports {SCHEMES}, not {scheme!r}")
    if samples < 1:
        raise StabilityError("nonlinear confirmation needs samples >= 1")
    points = sample_points(cfg, samples, seed, scheme)
    out.mkdir(parents=True, exist_ok=True)
    spec = out / "sweep.toml"
    cases = ",\n".join("  { " + ", ".join(f'"{k}" = {v!r}' for k, v in p.items()) + " }"
                       for p in points)
    spec.write_text(
        "# generated by orchestrator/analysis/confirm.py (nonlinear confirmation)\n"
        "[sweep]\n"
        f'name = "{out.parent.name}.nonlinear"\n'
        f'function = "orchestrator.analysis.confirm:{TARGETS[scheme]}"\n\n'
        f"[[axes]]\nname = \"point\"\ncases = [\n{cases},\n]\n")
    summary = run_sweep(spec, out, workers=workers, progress=progress)
    table = pq.read_table(summary["table"]).to_pylist()
    names = list(points[0])
    k_rest = rest_stiffness(SYSTEMS[scheme])
    lin_cfg = {k: np.array([p[k] for p in points]) for k in names}
    # the controller FMU adapts M_a with its own constant J_p (admittance_adapt_params gets
    # p->J_p; the FMU has no parameter for it), so the linear verdict compared uses the same
    # rule, not the grid's J_p + M l_M^2 (stability.Engine, adaptive_payload_inertia)
    eng = Engine(scheme, ts=ts, adaptive_payload_inertia=False)
    lin = eng.margins({**lin_cfg, "k_L": k_rest})
    # the admittance parameters the linear model uses (the adaptive rule computes them)
    lin_parts = eng._parts(_arrays({**lin_cfg, "k_L": k_rest}))
    key = {tuple(round(p[k], 12) for k in names): i for i, p in enumerate(points)}
    rows = []
    for r in table:
        i = key.get(tuple(round(float(r[f"param.{k}"]), 12) for k in names))
        if i is None:
            continue
        row: dict[str, Any] = {k: points[i][k] for k in names}
        row["status"] = r["status"]
        row["linear.continuous.max_real"] = float(lin["max_real"][i])
        row["linear.sampled.max_abs_z"] = float(lin["max_abs_z"][i])
        row["linear.continuous.stable"] = bool(lin["max_real"][i] < 0)
        row["linear.sampled.stable"] = bool(lin["max_abs_z"][i] < 1)
        row["linear.sampled.rate"] = float(np.log(lin["max_abs_z"][i]) / eng.c.ts)
        if scheme == "adaptive":
            row["linear.M_a"] = float(lin_parts["M_a"][i])
            row["linear.G_a"] = float(lin_parts["G_a"][i])
        if r["status"] == "ok":
            for m in ("growth_rate", "peak_ratio", "stable", "faulted", "tau_pay_hat_final",
                      "k_sched_final", "M_a_used_final", "G_a_used_final"):
                if r.get(f"metric.{m}") is not None:
                    row[f"nonlinear.{m}"] = float(r[f"metric.{m}"])
            row["nonlinear.stable"] = bool(row["nonlinear.stable"])
        else:
            row["error"] = r.get("error")
        rows.append(row)
    ok = [r for r in rows if r["status"] == "ok"]
    block: dict[str, Any] = {
        "status": "run", "scheme": scheme, "system": str(SYSTEMS[scheme].relative_to(REPO_ROOT)),
        "k_L": k_rest, "samples": len(points), "seed": seed, "completed": len(ok),
        "failed": len(rows) - len(ok), "sweep": str(out),
        "verdict": "nonlinear stable = |theta_p| envelope decays (fitted rate < 0, last peak < "
                   "first) and no controller fault; linear verdicts of stability.Engine at k_L",
    }
    for mode in ("continuous", "sampled"):
        agree = [r[f"linear.{mode}.stable"] == r["nonlinear.stable"] for r in ok]
        block[f"agreement_{mode}"] = float(np.mean(agree)) if agree else None
    block["linear_sampled_stable_fraction"] = (
        float(np.mean([r["linear.sampled.stable"] for r in ok])) if ok else None)
    block["nonlinear_stable_fraction"] = (
        float(np.mean([r["nonlinear.stable"] for r in ok])) if ok else None)
    block["points"] = rows
    (out / "confirmation.json").write_text(json.dumps(block, indent=2, default=float))
    return block
