"""Running scenarios: every run of a scenario through the native master, its metrics and
verdicts, plots, and the results folder (Parquet time series + metrics.json)."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator import __version__
from orchestrator.common.paths import BUILD_DIR
from orchestrator.cosim.system import apply_overrides, build_system
from orchestrator.scenarios.definition import Scenario, ScenarioError, evaluate, load_scenario
from orchestrator.scenarios.evaluation import compare, compute_metric


def run_scenario(scenario: Scenario | str, out: Path | None = None,
                 overrides: Sequence[str] = (), progress: Any = None,
                 plots: bool = True) -> dict[str, Any]:
    """Run a scenario (every run through the native master), write its results, metrics.json
    and plots into ``out`` (default ``build/scenarios/<name>``); return the metrics document.
    The folder is held (``.exo.lock``) for the whole run: one run at a time per folder."""
    from orchestrator.common.results import output_lock

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)
    if isinstance(scenario, Scenario) and overrides:
        sc = load_scenario(sc.path or sc.name, [*sc.overrides, *overrides])
    out = Path(out) if out else BUILD_DIR / "scenarios" / sc.name
    with output_lock(out):
        return _run_into(sc, out, progress, plots)


def _run_into(sc: Scenario, out: Path, progress: Any, plots: bool) -> dict[str, Any]:
    """:func:`run_scenario` with the output folder ``out`` held."""
    import pyarrow as pa

    from orchestrator.common.results import _atomic_write, source_revision, write_timeseries
    from orchestrator.cosim.master import run_config, simulate

    ns: dict[str, np.ndarray] = {}
    configs: dict[str, Any] = {}
    signals: dict[str, dict[str, Any]] = {}
    stats: dict[str, float] = {}
    t_start = time.perf_counter()
    sim_time = 0.0
    wall_sim = 0.0
    for run, sets in sc.runs:
        system = build_system(apply_overrides(sc.system_raw, [*sets, *sc.overrides]),
                              source=sc.path)
        result = simulate(system)
        sim_time += float(result.time[-1] - result.time[0])
        wall_sim += result.wall_time
        cfg = run_config(system, result)
        cfg["scenario"] = {"name": sc.name, "run": run, "set": [*sets, *sc.overrides]}
        configs[run] = cfg
        write_timeseries(out, run, pa.table({"time": result.time, **result.values}), cfg)
        prefix = "" if len(sc.runs) == 1 else f"{run}."
        if "time" in ns and len(ns["time"]) != len(result.time):
            raise ScenarioError(sc.name, [(f"run {run!r} has {len(result.time)} rows, the "
                                          f"first run {len(ns['time'])}: runs must share "
                                          "stop time and output interval")])
        ns["time"] = result.time
        ns.update({prefix + k: v for k, v in result.values.items()})
        for ref, _, spec in system.signals:
            signals.setdefault(str(ref), spec)
        stats[f"{prefix}real_time_factor"] = result.real_time_factor
        if progress is not None:
            progress.update(1)
    for name, expr, _unit in sc.derived:
        ns[name] = evaluate(expr, ns)
    values: dict[str, float] = {}
    rows = []
    for spec in sc.metrics:
        got, info = compute_metric(spec, ns, signals)
        values.update(got)
        rows.append(compare(spec, got[spec.key], info))
    values["wall_time_s"] = time.perf_counter() - t_start
    values["simulated_time_s"] = sim_time
    values["real_time_factor"] = sim_time / wall_sim if wall_sim > 0 else float("inf")
    if len(sc.runs) > 1:
        values.update({k: v for k, v in stats.items()})
    figures = []
    if plots:
        from orchestrator.scenarios.plots import plot_scenario

        figures = [p.name for p in plot_scenario(sc, ns, out, values, signals)]
    clean = {k: (float(v) if v is not None and math.isfinite(float(v)) else None)
             for k, v in values.items()}
    doc = {
        "metrics": clean,
        "comparison": {"name": sc.name, "title": sc.title, "source": sc.source,
                       "description": sc.description, "note": sc.note, "rows": rows,
                       "figures": figures, "runs": [r for r, _ in sc.runs]},
        "config": {"scenario": sc.name, "file": str(sc.path) if sc.path else None,
                   "overrides": sc.overrides, "runs": configs,
                   "provenance": {"date": _now(), "exo": __version__,
                                  "git": source_revision()}},
    }
    text = json.dumps(_finite_or_null(doc), indent=2, sort_keys=True, default=_json_default,
                      allow_nan=False) + "\n"
    _atomic_write(out / "metrics.json", lambda p: p.write_text(text))
    doc["out"] = str(out)
    return doc


def _now() -> str:
    """The current time, UTC, ISO 8601 to the second."""
    return datetime.now(UTC).isoformat(timespec="seconds")


def _finite_or_null(obj: Any) -> Any:
    """NaN and infinities as JSON null (strict JSON; the row's status says why)."""
    if isinstance(obj, dict):
        return {k: _finite_or_null(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite_or_null(v) for v in obj]
    if isinstance(obj, (float, np.floating)) and not math.isfinite(float(obj)):
        return None
    return obj


def _json_default(obj: Any) -> Any:
    """What json cannot write itself (floats never reach here: NaN is _finite_or_null's)."""
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return str(obj)


def run_many(names: Sequence[str], out_root: Path, overrides: Sequence[str] = (),
             progress: bool = True, single_dir: bool = False) -> dict[str, dict[str, Any]]:
    """Run several scenarios into ``out_root/<name>`` with one progress bar over all runs;
    a scenario that fails is recorded (``{"error": ...}``) and the others still run.
    ``single_dir``: one scenario, written into ``out_root`` itself."""
    if single_dir and len(names) != 1:
        raise ValueError("single_dir needs exactly one scenario")
    scenarios = [load_scenario(n, overrides) for n in names]
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sum(len(s.runs) for s in scenarios), unit="run", desc="scenarios")
    docs: dict[str, dict[str, Any]] = {}
    try:
        for sc in scenarios:
            if bar is not None:
                bar.set_postfix_str(sc.name)
            out = out_root if single_dir else out_root / sc.name
            try:
                docs[sc.name] = run_scenario(sc, out, progress=bar)
            except (RuntimeError, ValueError, KeyError) as exc:
                docs[sc.name] = {"error": str(exc)}
                out.mkdir(parents=True, exist_ok=True)
                (out / "error.txt").write_text(str(exc) + "\n")
    finally:
        if bar is not None:
            bar.close()
    return docs
