"""Batch parameter sweeps: ``exo sweep run SPEC [--out DIR] [--workers N] [--scheduler ADDR]``.

A sweep file::

    [sweep]
    name = "vsm_variants"
    description = "..."
    system = "../systems/plant_arm.toml"     # a system file (relative to this file), or
    # scenario = "thesis.robot_compensation"  # a scenario (`exo scenario list`), or
    # function = "package.module:callable"   # any callable(params: dict) -> dict of metrics
    sampling = "grid"                         # grid | random | lhs (continuous axes)
    samples = 16                              # random / lhs: number of samples
    seed = 1
    timeseries = false                        # system runs: also keep each run's time series

    [[axes]]                                  # list axis
    param = "plant.M_payload"
    values = [0.0, 1.1]

    [[axes]]                                  # grid axis (sampling = grid) or sampled range
    param = "arm.b_h"
    min = 0.1
    max = 7.5
    n = 4                                     # grid only; spacing = "log" for log spacing

    [[axes]]                                  # cases: several parameters that change together
    name = "vsm"
    cases = [{ "plant.vsm_type" = 1 }, { "plant.vsm_type" = 2, "plant.N_sections" = 6 }]

    [metrics]                                 # system runs: statistics of recorded variables
    variables = ["plant.theta_p", "plant.tau_vsm"]
    statistics = ["final", "max_abs", "rms", "mean"]
    after = 0.0                               # only samples with t >= after

Parameters named ``label.<name>`` are recorded with the run but not passed to the target
(names for cases, e.g. ``"label.variant" = "rubber band N = 6"``).

Runs are the product of the list, grid and cases axes, crossed with ``samples`` joint draws of
the min/max axes when ``sampling`` is random or lhs (scipy.stats.qmc.LatinHypercube, seeded).

Every run has a key (a hash of its parameters).  A finished run is written at once to
``runs/<key>.json`` (atomic rename), by the worker that ran it (local pool) or by the client as
its future completes (Dask), so killing the sweep or a worker loses no finished run; a rerun
reads ``runs/`` and skips what is there.  A run that raises is recorded with its error
(``status = "failed"``) and the sweep goes on.  A run whose process dies (a signal such as
SIGABRT or SIGSEGV, ``os._exit``, the OOM killer) is recorded as ``status = "crashed"`` with
``signal`` and ``exit_code``; it is not run again and takes no other run with it.  (Dask: after
Dask's own retries, the runs Dask reports as KilledWorker are run again one at a time, and only
one whose worker dies again is recorded as crashed, with Dask's message.)  ``--retry-failed`` runs failed and crashed runs again.  At the end
``results.parquet`` holds one row per run: ``key``, ``status``, ``error``, ``wall_time_s``,
``param.<name>`` and ``metric.<name>`` columns.
"""

from __future__ import annotations

import hashlib
import importlib
import itertools
import json
import math
import multiprocessing
import os
import time
import tomllib
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.common.errors import ExoError, not_utf8
from orchestrator.common.paths import BUILD_DIR, FILE_NAME_RULE, plain_file_name

STATISTICS = ("final", "max_abs", "rms", "mean", "min", "max")


class SweepError(ExoError, ValueError):
    """A sweep file is invalid (the message names the file and the field)."""


@dataclass
class Sweep:
    name: str
    target: dict[str, str]                  # {"system": path} | {"scenario": name} | {"function": ref}
    runs: list[dict[str, Any]]
    description: str = ""
    timeseries: bool = False
    metrics: dict[str, Any] = field(default_factory=dict)
    plot: dict[str, Any] = field(default_factory=dict)
    source: Path | None = None


def run_key(params: Mapping[str, Any]) -> str:
    text = json.dumps({k: params[k] for k in sorted(params)}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _num(v: Any) -> Any:
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    return v


def load_sweep(path: str | Path) -> Sweep:
    path = Path(path)
    where = str(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file {path} does not exist")
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise SweepError(f"{where}: {not_utf8(exc)}") from None
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"{where}: not valid TOML: {exc}") from exc
    s = raw.get("sweep")
    if not isinstance(s, dict) or "name" not in s:
        raise SweepError(f"{where}: needs a [sweep] table with a name")
    if not plain_file_name(s["name"]):
        raise SweepError(f"{where}: sweep 'name' must be a plain file name (it names the "
                         f"results folder; {FILE_NAME_RULE}), got {s['name']!r}")
    targets = [k for k in ("system", "scenario", "function") if k in s]
    if len(targets) != 1:
        raise SweepError(f"{where}: [sweep] needs exactly one of system, scenario, function "
                         f"(got {targets or 'none'})")
    kind = targets[0]
    value = str(s[kind])
    if kind == "system":
        sys_path = (path.parent / value).resolve()
        if not sys_path.is_file():
            raise SweepError(f"{where}: system file {value} ({sys_path}) does not exist")
        value = str(sys_path)
    sampling = s.get("sampling", "grid")
    if sampling not in ("grid", "random", "lhs"):
        raise SweepError(f"{where}: sampling must be grid, random or lhs, not {sampling!r}")
    discrete: list[list[dict[str, Any]]] = []
    ranges: list[tuple[str, float, float, str]] = []
    for i, ax in enumerate(raw.get("axes", [])):
        w = f"{where}: axes[{i}]"
        if "cases" in ax:
            cases = ax["cases"]
            if not isinstance(cases, list) or not cases or not all(isinstance(c, dict) and c
                                                                   for c in cases):
                raise SweepError(f"{w}: cases must be a non-empty list of non-empty tables")
            discrete.append([dict(c) for c in cases])
            continue
        param = ax.get("param")
        if not isinstance(param, str) or not param:
            raise SweepError(f"{w}: needs param (or cases)")
        if "values" in ax:
            vals = ax["values"]
            if not isinstance(vals, list) or not vals:
                raise SweepError(f"{w} ({param}): values must be a non-empty list")
            discrete.append([{param: v} for v in vals])
        elif "min" in ax and "max" in ax:
            lo, hi = float(ax["min"]), float(ax["max"])
            if not hi >= lo:
                raise SweepError(f"{w} ({param}): max must be >= min")
            spacing = ax.get("spacing", "linear")
            if spacing not in ("linear", "log") or (spacing == "log" and lo <= 0):
                raise SweepError(f"{w} ({param}): spacing must be linear or log (log: min > 0)")
            if sampling == "grid":
                n = int(ax.get("n", 0))
                if n < 1:
                    raise SweepError(f"{w} ({param}): a grid axis needs n >= 1")
                pts = np.geomspace(lo, hi, n) if spacing == "log" else np.linspace(lo, hi, n)
                discrete.append([{param: float(v)} for v in pts])
            else:
                ranges.append((param, lo, hi, spacing))
        else:
            raise SweepError(f"{w} ({param}): needs values, or min and max")
    combos = [dict(itertools.chain.from_iterable(c.items() for c in combo))
              for combo in itertools.product(*discrete)] if discrete else [{}]
    if ranges:
        n = int(s.get("samples", 0))
        if n < 1:
            raise SweepError(f"{where}: sampling = {sampling} needs samples >= 1")
        seed = int(s.get("seed", 0))
        if sampling == "lhs":
            from scipy.stats import qmc

            u = qmc.LatinHypercube(d=len(ranges), seed=seed).random(n)
        else:
            u = np.random.default_rng(seed).random((n, len(ranges)))
        draws = []
        for row in u:
            d = {}
            for (param, lo, hi, spacing), x in zip(ranges, row):
                d[param] = float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo)))
                                 if spacing == "log" else lo + x * (hi - lo))
            draws.append(d)
        combos = [{**c, **d} for c in combos for d in draws]
    runs = [{k: _num(v) for k, v in c.items()} for c in combos]
    keys = [run_key(r) for r in runs]
    if len(set(keys)) != len(keys):
        raise SweepError(f"{where}: the axes produce duplicate runs")
    metrics = dict(raw.get("metrics", {}))
    for st in metrics.get("statistics", []):
        if st not in STATISTICS:
            raise SweepError(f"{where}: unknown statistic {st!r}; known: {STATISTICS}")
    return Sweep(name=str(s["name"]), target={kind: value}, runs=runs,
                 description=str(s.get("description", "")),
                 timeseries=bool(s.get("timeseries", False)), metrics=metrics,
                 plot=dict(raw.get("plot", {})), source=path)


# ---------------------------------------------------------------------------------------
# running one configuration


def _system_run(system_path: str, params: Mapping[str, Any], metrics: Mapping[str, Any],
                ts_out: Path | None) -> dict[str, float]:
    """One ``exo simulate`` run with ``params`` as FMU.PARAM / system.KEY overrides."""
    from orchestrator.cosim.master import simulate
    from orchestrator.cosim.system import Ref, load_system

    overrides = [f"{k}={json.dumps(v) if isinstance(v, str) else v}" for k, v in params.items()
                 if not k.startswith("label.")]
    system = load_system(system_path, overrides)
    variables = list(metrics.get("variables", []))
    record = list(system.record)
    for v in variables:
        fmu, _, var = v.partition(".")
        ref = Ref(fmu, var)
        if fmu not in system.fmus or var not in system.fmus[fmu].variables:
            raise SweepError(f"metrics variable {v!r} is not an FMU variable of the system")
        if ref not in record:
            record.append(ref)
    res = simulate(system, record)
    out: dict[str, float] = {"sim_wall_time_s": res.wall_time,
                             "real_time_factor": res.real_time_factor}
    after = float(metrics.get("after", 0.0))
    stats = metrics.get("statistics", ["final", "max_abs"])
    sel = res.time >= after
    for name in variables or [str(r) for r in system.record]:
        y = np.asarray(res.values[name])[sel]
        if not len(y):
            continue
        funcs = {"final": lambda a: a[-1], "max_abs": lambda a: np.max(np.abs(a)),
                 "rms": lambda a: np.sqrt(np.mean(a * a)), "mean": np.mean, "min": np.min,
                 "max": np.max}
        for st in stats:
            out[f"{name}.{st}"] = float(funcs[st](y))
    if ts_out is not None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        ts_out.parent.mkdir(parents=True, exist_ok=True)
        from orchestrator.common.results import temporary_name

        tmp = temporary_name(ts_out)
        pq.write_table(pa.table({"time": res.time, **res.values}), tmp)
        tmp.replace(ts_out)
    return out


def _resolve_function(ref: str) -> Callable[[dict[str, Any]], Mapping[str, float]]:
    mod, _, attr = ref.partition(":")
    if not mod or not attr:
        raise SweepError(f"function {ref!r} must be 'package.module:callable'")
    fn = getattr(importlib.import_module(mod), attr, None)
    if not callable(fn):
        raise SweepError(f"function {ref!r}: {attr} is not a callable of {mod}")
    return fn


def _scenario_run(name: str, params: Mapping[str, Any], ts_out: Path | None
                  ) -> dict[str, float]:
    """One ``exo scenario run NAME --set ...`` with ``params`` as FMU.PARAM overrides: the
    scenario's own metrics (NaN where a metric could not be computed, e.g. after a fault)."""
    import tempfile

    from orchestrator.scenarios.run import run_scenario

    overrides = [f"{k}={json.dumps(v) if isinstance(v, str) else v}" for k, v in params.items()
                 if not k.startswith("label.")]
    with tempfile.TemporaryDirectory(prefix="exo-sweep-") as tmp:
        out = ts_out if ts_out is not None else Path(tmp)
        doc = run_scenario(name, out, overrides, plots=False)
    return {k: (math.nan if v is None else float(v)) for k, v in doc["metrics"].items()}


def run_configuration(target: Mapping[str, str], params: dict[str, Any],
                      metrics: Mapping[str, Any] | None = None, ts_out: Path | None = None
                      ) -> dict[str, float]:
    """Run one configuration of a sweep target and return its metrics dict."""
    metrics = metrics or {}
    if "system" in target:
        return _system_run(target["system"], params, metrics, ts_out)
    if "scenario" in target:
        return _scenario_run(target["scenario"], params, ts_out)
    return dict(_resolve_function(target["function"])(dict(params)))


def _atomic_json(path: Path, data: Mapping[str, Any]) -> None:
    from orchestrator.common.results import temporary_name

    tmp = temporary_name(path)
    tmp.write_text(json.dumps(data, default=float))
    os.replace(tmp, path)


def execute(job: dict[str, Any]) -> dict[str, Any]:
    """Worker side: run one job, return its record; write it to ``job['record']`` when given
    (local pool: the worker persists its own result)."""
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"key": job["key"], "params": job["params"]}
    try:
        ts = Path(job["timeseries"]) if job.get("timeseries") else None
        m = run_configuration(job["target"], job["params"], job.get("metrics"), ts)
        bad = [k for k, v in m.items() if not isinstance(v, (int, float, bool, np.number))]
        if bad:
            raise SweepError(f"metrics must be numbers; not numbers: {bad}")
        rec.update(status="ok", error="", metrics={k: float(v) for k, v in m.items()})
    except Exception as exc:  # noqa: BLE001 - a failed run is data, the sweep goes on
        rec.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                   traceback=traceback.format_exc(limit=5), metrics={})
    rec["wall_time_s"] = time.perf_counter() - t0
    rec["host"] = os.uname().nodename
    if job.get("record"):
        _atomic_json(Path(job["record"]), rec)
    return rec


# ---------------------------------------------------------------------------------------
# the sweep


def read_records(runs_dir: Path) -> dict[str, dict[str, Any]]:
    out = {}
    for p in sorted(runs_dir.glob("*.json")):
        try:
            rec = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError):
            continue  # a torn file cannot exist (atomic rename); ignore foreign files
        if isinstance(rec, dict) and rec.get("key") == p.stem:
            out[p.stem] = rec
    return out


def write_table(sweep: Sweep, records: Mapping[str, dict[str, Any]], out: Path) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    keys = [run_key(r) for r in sweep.runs]
    rows = [records[k] for k in keys if k in records]
    pnames = sorted({p for r in sweep.runs for p in r})
    mnames = sorted({m for r in rows for m in r.get("metrics", {})})
    cols: dict[str, list[Any]] = {"key": [r["key"] for r in rows],
                                  "status": [r["status"] for r in rows],
                                  "error": [r.get("error", "") for r in rows],
                                  "wall_time_s": [float(r.get("wall_time_s", 0.0)) for r in rows]}
    for p in pnames:
        vals = [r["params"].get(p) for r in rows]
        if all(isinstance(v, (int, float)) or v is None for v in vals):
            cols[f"param.{p}"] = [float(v) if v is not None else None for v in vals]
        else:
            cols[f"param.{p}"] = [None if v is None else str(v) for v in vals]
    for m in mnames:
        cols[f"metric.{m}"] = [r.get("metrics", {}).get(m) for r in rows]
    table = pa.table(cols)
    meta = {"name": sweep.name, "source": str(sweep.source), "target": sweep.target,
            "runs": len(sweep.runs), "metrics": sweep.metrics}
    table = table.replace_schema_metadata({"exo.sweep": json.dumps(meta, default=str)})
    from orchestrator.common.results import temporary_name

    path = out / "results.parquet"
    tmp = temporary_name(path)
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def run_sweep(spec: str | Path, out: Path | None = None, workers: int | None = None,
              scheduler: Any = None, retry_failed: bool = False, progress: bool = True
              ) -> dict[str, Any]:
    """Run (or resume) a sweep; ``scheduler``: a Dask scheduler address or a
    ``dask.distributed`` cluster/Client, None for the local process pool."""
    from orchestrator.common.results import output_lock

    sweep = load_sweep(spec)
    out = Path(out) if out else BUILD_DIR / "sweeps" / sweep.name
    with output_lock(out):
        return _run_sweep_into(sweep, out, workers, scheduler, retry_failed, progress)


def _run_sweep_into(sweep: Sweep, out: Path, workers: int | None, scheduler: Any,
                    retry_failed: bool, progress: bool) -> dict[str, Any]:
    """:func:`run_sweep` with the output folder ``out`` held."""
    from orchestrator.common.results import clean_stale_temporaries

    runs_dir = out / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    for folder in (out, runs_dir):
        clean_stale_temporaries(folder)     # left by a sweep killed mid-write
    clean_stale_temporaries(out / "timeseries", hidden_only=False)
    done = read_records(runs_dir)
    if retry_failed:
        done = {k: r for k, r in done.items() if r.get("status") == "ok"}
    jobs = []
    for params in sweep.runs:
        key = run_key(params)
        if key in done:
            continue
        ts = str(out / "timeseries" / f"{key}.parquet") if sweep.timeseries else None
        jobs.append({"key": key, "params": params, "target": sweep.target,
                     "metrics": sweep.metrics, "timeseries": ts,
                     "record": str(runs_dir / f"{key}.json")})
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(sweep.runs), initial=len(sweep.runs) - len(jobs), desc=sweep.name,
                   unit="run", dynamic_ncols=True)
    t0 = time.perf_counter()
    try:
        if jobs:
            if scheduler is not None:
                _run_dask(jobs, scheduler, bar)
            else:
                _run_local(jobs, workers, bar)
    finally:
        if bar is not None:
            bar.close()
    wall = time.perf_counter() - t0
    records = read_records(runs_dir)
    table = write_table(sweep, records, out)
    problems = []
    for params in sweep.runs:
        key = run_key(params)
        rec = records.get(key, {"status": "failed", "error": "no record"})
        if rec.get("status") != "ok":
            problems.append({"key": key, "params": params,
                             "status": "crashed" if rec.get("status") == "crashed" else "failed",
                             "error": rec.get("error", "")})
    crashed = sum(1 for p in problems if p["status"] == "crashed")
    summary = {"name": sweep.name, "runs": len(sweep.runs), "ran": len(jobs),
               "skipped": len(sweep.runs) - len(jobs), "ok": len(sweep.runs) - len(problems),
               "failed": len(problems) - crashed, "crashed": crashed, "problems": problems,
               "wall_time_s": wall,
               "runs_per_second": len(jobs) / wall if wall > 0 and jobs else 0.0,
               "table": str(table)}
    if sweep.plot:
        summary["plot"] = str(plot_summary(sweep, table, out))
    return summary


def _worker_loop(conn: Any) -> None:
    """A local worker: run the jobs the parent sends over ``conn`` (None: stop), one at a time,
    and answer each with its status once its record is on disk."""
    while True:
        try:
            job = conn.recv()
        except (EOFError, OSError):
            return                          # the parent is gone
        if job is None:
            return
        rec = execute(job)
        conn.send(rec["status"])


def exit_description(exit_code: int | None) -> tuple[str, str | None]:
    """``(text, signal name)`` for a dead process's ``multiprocessing`` exit code (negative:
    killed by that signal)."""
    import signal as _signal

    if exit_code is not None and exit_code < 0:
        try:
            name = _signal.Signals(-exit_code).name
        except ValueError:
            name = f"signal {-exit_code}"
        return f"killed by {name} (signal {-exit_code})", name
    return f"exited with code {exit_code} without a result", None


def crashed_record(job: Mapping[str, Any], error: str, wall: float, signal_name: str | None,
                   exit_code: int | None) -> dict[str, Any]:
    return {"key": job["key"], "params": job["params"], "status": "crashed", "error": error,
            "signal": signal_name, "exit_code": exit_code, "metrics": {}, "wall_time_s": wall,
            "host": os.uname().nodename}


class _Worker:
    """One worker process with its own pipe: a death maps to exactly the job it was running."""

    def __init__(self, ctx: Any) -> None:
        self.conn, child = ctx.Pipe()
        self.proc = ctx.Process(target=_worker_loop, args=(child,), daemon=True)
        self.proc.start()
        child.close()
        self.job: dict[str, Any] | None = None
        self.t0 = 0.0

    def give(self, job: dict[str, Any]) -> None:
        self.job, self.t0 = job, time.perf_counter()
        self.conn.send(job)

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.proc.join(timeout=5)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join()
        self.conn.close()


def _run_local(jobs: list[dict[str, Any]], workers: int | None, bar: Any) -> None:
    """Run the jobs on ``workers`` local processes (spawned, reused from run to run).  A worker
    that dies (a signal, ``os._exit``, the OOM killer) takes only its own run with it: that run
    is recorded as ``crashed`` with the signal or exit code and is not run again (``--retry-failed``
    does); a fresh worker takes the next run."""
    from multiprocessing.connection import wait

    ctx = multiprocessing.get_context("spawn")
    pending = list(reversed(jobs))
    busy: list[_Worker] = []
    idle: list[_Worker] = []
    limit = max(1, workers or os.cpu_count() or 1)
    try:
        while pending or busy:
            while pending and len(busy) < limit:
                w = idle.pop() if idle else _Worker(ctx)
                w.give(pending.pop())
                busy.append(w)
            ready = wait([w.conn for w in busy] + [w.proc.sentinel for w in busy])
            for w in [w for w in busy if w.conn in ready or w.proc.sentinel in ready]:
                job = w.job
                assert job is not None
                try:
                    if w.conn.poll():
                        w.conn.recv()
                        busy.remove(w)
                        idle.append(w)
                        w.job = None
                        if bar is not None:
                            bar.update(1)
                        continue
                except (EOFError, OSError):
                    pass
                if w.proc.is_alive() and w.proc.sentinel not in ready:
                    continue                # a wake-up with nothing to read yet
                # the worker died while running ``job``
                w.proc.join()
                busy.remove(w)
                w.conn.close()
                wall = time.perf_counter() - w.t0
                if not Path(job["record"]).is_file():   # (it may have died after writing it)
                    text, sig = exit_description(w.proc.exitcode)
                    _atomic_json(Path(job["record"]), crashed_record(
                        job, f"worker process {text} while running this run (pid {w.proc.pid})",
                        wall, sig, w.proc.exitcode))
                if bar is not None:
                    bar.update(1)
    finally:
        for w in busy:
            w.proc.kill()
            w.proc.join()
        for w in idle:
            w.stop()


def _run_dask(jobs: list[dict[str, Any]], scheduler: Any, bar: Any) -> None:
    from dask.distributed import Client, KilledWorker, as_completed

    own = isinstance(scheduler, str)
    client = Client(scheduler) if own else (scheduler if isinstance(scheduler, Client)
                                           else Client(scheduler))
    try:
        # the client persists the records (workers may run on other machines)
        remote = [{**j, "record": None, "timeseries": j["timeseries"]} for j in jobs]
        futures = client.map(execute, remote, pure=False, retries=2)
        job_of = {f.key: (j, r) for f, j, r in zip(futures, jobs, remote)}
        killed = []
        for fut in as_completed(futures):
            j, r = job_of[fut.key]
            try:
                rec = fut.result()
            except KilledWorker:
                # Dask blames every run in flight on a worker that died, also the innocent
                # ones queued next to the culprit: these are run again below, one at a time
                killed.append((j, r))
                continue
            except Exception as exc:  # noqa: BLE001 - execute() catches the run's own errors
                rec = {"key": j["key"], "params": j["params"], "status": "failed",
                       "error": f"{type(exc).__name__}: {exc}", "metrics": {}, "wall_time_s": 0.0}
            _atomic_json(Path(j["record"]), rec)
            if bar is not None:
                bar.update(1)
        for j, r in killed:
            fut = client.submit(execute, r, pure=False)
            try:
                rec = fut.result()
            except KilledWorker as exc:  # its worker died again with the run alone in flight
                rec = crashed_record(j, f"KilledWorker: {exc}", 0.0, None, None)
                rec["host"] = None
            except Exception as exc:  # noqa: BLE001
                rec = {"key": j["key"], "params": j["params"], "status": "failed",
                       "error": f"{type(exc).__name__}: {exc}", "metrics": {}, "wall_time_s": 0.0}
            _atomic_json(Path(j["record"]), rec)
            if bar is not None:
                bar.update(1)
    finally:
        if own or not isinstance(scheduler, Client):
            client.close()


def plot_summary(sweep: Sweep, table: Path, out: Path) -> Path:
    """``[plot] x = "param.X", y = ["metric.A", ...], group = "param.G"``: one panel per y."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pyarrow.parquet as pq

    t = pq.read_table(table).to_pydict()
    x, ys, group = sweep.plot.get("x"), list(sweep.plot.get("y", [])), sweep.plot.get("group")
    for c in [x, *ys, *([group] if group else [])]:
        if c not in t:
            raise SweepError(f"{sweep.source}: plot column {c!r} is not in the results "
                             f"(columns: {sorted(t)})")
    fig, axs = plt.subplots(1, len(ys), figsize=(4.6 * len(ys), 3.8), squeeze=False)
    groups = sorted({g for g in t[group] if g is not None}, key=str) if group else [None]
    categorical = any(isinstance(v, str) for v in t[x])
    cats = list(dict.fromkeys(v for v in t[x] if v is not None))
    for ax, y in zip(axs[0], ys):
        for g in groups:
            idx = [i for i in range(len(t["key"]))
                   if t["status"][i] == "ok" and (g is None or t[group][i] == g)]
            if categorical:
                ax.plot([cats.index(t[x][i]) for i in idx], [t[y][i] for i in idx], "o",
                        label=f"{group.removeprefix('param.')} = {g}" if group else None)
                continue
            pts = sorted((t[x][i], t[y][i]) for i in idx if t[x][i] is not None)
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], marker="o",
                        label=f"{group.removeprefix('param.')} = {g}" if group else None)
        if categorical:
            ax.set_xticks(range(len(cats)), cats, rotation=35, ha="right", fontsize=7)
        ax.set_xlabel(x.removeprefix("param."))
        ax.set_ylabel(y.removeprefix("metric."))
        ax.grid(alpha=0.3)
        if group:
            ax.legend(fontsize=7)
    fig.suptitle(f"{sweep.name}: {sweep.description}", fontsize=9)
    fig.tight_layout()
    p = out / "summary.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p
