"""Nonlinear confirmation of the stability grids (issue 6): a random sample of grid points run as
time-domain co-simulations, batch through :mod:`orchestrator.sweep`, and the agreement of the
linear and nonlinear verdicts.

Supported scheme: ``exo_payload`` (thesis section 5.1.1).  Each point runs the system
``examples/systems/exo_gslqr_impedance_arm.toml`` - ExoskeletonPlant (Model Exchange) +
HumanArm impedance arm (``arm_model = 2``, Eq. 3.34) + the GsLqrConstant controller FMU (the
firmware C, Ts = 1 ms) - with the point's m_h, b_h, k_h, M_a, B_a, G_a and payload M, released
from a small link perturbation (theta_p = 0.03 rad, VSM unloaded, no voluntary torque).

The VSM is the plant's default Eq. 3.10 fit, which the controller's own stiffness estimate
(Eq. 3.11) also uses, so the loop runs at K_vsm(0) = ``poly_c1`` = 1.596 N m/rad near rest: the
linear verdicts compared are those of :class:`orchestrator.stability.Engine` at that k_L (the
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

from orchestrator.paths import REPO_ROOT
from orchestrator.stability import Engine, StabilityError

SYSTEM = REPO_ROOT / "examples" / "systems" / "exo_gslqr_impedance_arm.toml"
SCHEMES = ("exo_payload",)
# grid parameter -> system variable (the others of stability.PARAMS do not apply to exo_payload)
PARAMETER_MAP = {"m_h": "arm.m_h", "b_h": "arm.b_h", "k_h": "arm.k_h", "M_a": "ctl.M_a",
                 "B_a": "ctl.B_a", "G_a": "ctl.G_a", "M": "plant.M_payload"}
WINDOW = 0.25      # s, envelope window
T_SKIP = 0.5       # s, initial transient left out of the fit


def rest_stiffness(system: Path = SYSTEM) -> float:
    """K_vsm at zero deflection of the system's plant (poly_c1 of Eq. 3.11; overrides in the
    system file win over the FMU's start value)."""
    from orchestrator.system import load_system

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


def run_point(params: dict[str, Any]) -> dict[str, float]:
    """One grid point as a co-simulation (a sweep ``function`` target): ``params`` holds grid
    parameter names (PARAMETER_MAP) and optionally ``system`` (path) and ``stop`` [s]."""
    from orchestrator.master import simulate
    from orchestrator.system import load_system

    system = Path(params.get("system", SYSTEM))
    overrides = []
    for k, v in params.items():
        if k in ("system", "stop") or k.startswith("label."):
            continue
        if k not in PARAMETER_MAP:
            raise StabilityError(f"nonlinear confirmation: parameter {k!r} has no system "
                                 f"variable; known: {sorted(PARAMETER_MAP)}")
        overrides.append(f"{PARAMETER_MAP[k]}={float(v)!r}")
    if "stop" in params:
        overrides.append(f"system.stop={float(params['stop'])!r}")
    res = simulate(load_system(system, overrides))
    out = growth_verdict(res.time, res["plant.theta_p"], res["ctl.faults"])
    out["theta_p_max_abs"] = float(np.max(np.abs(res["plant.theta_p"])))
    out["tau_pay_hat_final"] = float(res["ctl.tau_pay_hat"][-1])
    out["k_sched_final"] = float(res["ctl.k_sched"][-1])
    out["sim_wall_time_s"] = float(res.wall_time)
    return out


def sample_points(cfg: dict[str, np.ndarray], n: int, seed: int) -> list[dict[str, float]]:
    """``n`` distinct configurations drawn (seeded) from the grid's configuration arrays."""
    names = [k for k in cfg if k in PARAMETER_MAP]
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

    from orchestrator.sweep import run_sweep

    if scheme not in SCHEMES:
        raise StabilityError(f"nonlinear confirmation supports {SCHEMES}, not {scheme!r}")
    if samples < 1:
        raise StabilityError("nonlinear confirmation needs samples >= 1")
    points = sample_points(cfg, samples, seed)
    out.mkdir(parents=True, exist_ok=True)
    spec = out / "sweep.toml"
    cases = ",\n".join("  { " + ", ".join(f'"{k}" = {v!r}' for k, v in p.items()) + " }"
                       for p in points)
    spec.write_text(
        "# generated by orchestrator/stability_confirm.py (nonlinear confirmation)\n"
        "[sweep]\n"
        f'name = "{out.parent.name}.nonlinear"\n'
        'function = "orchestrator.stability_confirm:run_point"\n\n'
        f"[[axes]]\nname = \"point\"\ncases = [\n{cases},\n]\n")
    summary = run_sweep(spec, out, workers=workers, progress=progress)
    table = pq.read_table(summary["table"]).to_pylist()
    names = list(points[0])
    k_rest = rest_stiffness()
    lin_cfg = {k: np.array([p[k] for p in points]) for k in names}
    eng = Engine(scheme, ts=ts)
    lin = eng.margins({**lin_cfg, "k_L": k_rest})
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
        if r["status"] == "ok":
            for m in ("growth_rate", "peak_ratio", "stable", "faulted", "tau_pay_hat_final",
                      "k_sched_final"):
                row[f"nonlinear.{m}"] = float(r[f"metric.{m}"])
            row["nonlinear.stable"] = bool(row["nonlinear.stable"])
        else:
            row["error"] = r.get("error")
        rows.append(row)
    ok = [r for r in rows if r["status"] == "ok"]
    block: dict[str, Any] = {
        "status": "run", "scheme": scheme, "system": str(SYSTEM.relative_to(REPO_ROOT)),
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
