"""Scenarios: the seeds' experiments as declarative files (orchestrator/scenarios/*.toml).

A scenario file is a system description (the keys of :mod:`orchestrator.system`: ``[system]``,
``[fmus.*]``, ``[[connections]]``, ``[[signals]]``, ``[[noise]]``, ``[record]``) plus::

    [scenario]
    name = "thesis.gslqr_robustness_m0"     # the name `exo scenario run` takes
    title = "GS-LQR robustness, M = 0 kg"
    source = "thesis section 4.3, Table 4.2, Fig. 4.10"
    description = "..."                     # what is simulated and every assumption
    note = "..."                            # where and why the model legitimately differs
    fast = true                             # part of the CI regression set (seconds to run)

    [[runs]]                                # optional: several runs of the same system
    name = "m0"                             # (default: one run named "main")
    set = ["plant.M_payload=0.0"]           # --set assignments of this run

    [[derived]]                             # named series from an expression (see below)
    name = "error"
    expr = "ctl.theta_ref - plant.theta_p"
    unit = "rad"

    [[metrics]]
    key = "mae_rad"                         # key in metrics.json
    kind = "mean_abs"                       # mean_abs | mean | rms | max_abs | final | chirp_bandwidth
    expr = "error"
    after = 5.0                             # window [after, until] (s): after the transient
    # until = 20.0
    # mask = "abs(plant.tau_pay) > 0.5"     # only where this holds
    # absolute = true                       # |value| (after the aggregation)
    unit = "rad"
    seed = 0.090                            # the seed's value, printed beside ours
    seed_text = "section 4.3: MAE_0 = 0.090 rad"
    agree = { rel = 0.5 }                   # |ours - seed| <= rel |seed| (or abs = ...)
    requirement = { value = 0.05, relation = "<=", text = "Table 2.1: average error 0.05 rad" }

    [[plots]]                               # one PNG per entry, panels stacked like the figure
    file = "fig_4_10.png"
    title = "..."
    panels = [{ y = ["ctl.theta_ref", "plant.theta_p"], labels = ["reference", "position"],
                ylabel = "angle [rad]" }]

Expressions (``derived``, ``expr``, ``mask``) are arithmetic over recorded variables
(``plant.theta_p``; with several runs ``m0.plant.theta_p``), derived series, ``time`` and
numbers, with ``+ - * / **``, comparisons and ``abs sin cos sqrt minimum maximum``.
A ``chirp_bandwidth`` metric names the input its chirp drives (``signal =
"ctl.theta_ref_ext"``; bias, amplitude, frequencies and duration are read from that signal) and
the response (``expr``); the bandwidth is read as thesis section 4.3 does
(:func:`orchestrator.metrics.chirp_bandwidth`).

:func:`run_scenario` runs every run through the native master, writes ``<run>.parquet`` /
``.csv`` (configuration in the metadata), ``metrics.json`` (``"metrics"``: numbers;
``"comparison"``: ours beside the seed's value and the requirement, pass/fail) and the plots.
"""

from __future__ import annotations

import ast
import json
import math
import operator
import time
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.paths import BUILD_DIR, REPO_ROOT
from orchestrator.system import SystemDescriptionError, apply_overrides, build_system

SCENARIO_DIR = REPO_ROOT / "orchestrator" / "scenarios"
SCENARIO_KEYS = {"scenario", "runs", "derived", "metrics", "plots"}
_HEADER_KEYS = {"name", "title", "source", "description", "note", "fast"}
_METRIC_KEYS = {"key", "kind", "expr", "after", "until", "mask", "absolute", "scale", "unit",
                "seed", "seed_text", "agree", "requirement", "signal", "note"}
METRIC_KINDS = ("mean_abs", "mean", "rms", "max_abs", "final", "chirp_bandwidth")
_RELATIONS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt}


class ScenarioError(ValueError):
    """A scenario file that does not hold together; ``problems`` lists every problem."""

    def __init__(self, source: str, problems: list[str]) -> None:
        super().__init__(f"{source}:\n  " + "\n  ".join(problems))
        self.problems = problems


@dataclass
class MetricSpec:
    key: str
    kind: str
    expr: str
    after: float = -math.inf
    until: float = math.inf
    mask: str | None = None
    absolute: bool = False
    scale: float = 1.0
    unit: str = ""
    seed: float | None = None
    seed_text: str = ""
    agree: dict[str, float] = field(default_factory=dict)
    requirement: dict[str, Any] | None = None
    signal: str | None = None
    note: str = ""


@dataclass
class Scenario:
    name: str
    title: str
    source: str
    description: str
    note: str
    fast: bool
    path: Path | None
    system_raw: dict[str, Any]
    runs: list[tuple[str, list[str]]]
    derived: list[tuple[str, str, str]]
    metrics: list[MetricSpec]
    plots: list[dict[str, Any]]
    overrides: list[str] = field(default_factory=list)

    @property
    def stop(self) -> float:
        return float(self.system_raw.get("system", {}).get("stop", math.nan))


# ---- expressions -------------------------------------------------------------------------

_FUNCS: dict[str, Callable[..., Any]] = {
    "abs": np.abs, "sin": np.sin, "cos": np.cos, "sqrt": np.sqrt,
    "minimum": np.minimum, "maximum": np.maximum,
}
_BINOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Add: operator.add, ast.Sub: operator.sub, ast.Mult: operator.mul,
    ast.Div: operator.truediv, ast.Pow: operator.pow, ast.BitAnd: np.logical_and,
    ast.BitOr: np.logical_or}
_CMPOPS: dict[type, Callable[[Any, Any], Any]] = {
    ast.Lt: operator.lt, ast.LtE: operator.le, ast.Gt: operator.gt, ast.GtE: operator.ge}


def _dotted(node: ast.AST) -> str | None:
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.Attribute):
        base = _dotted(node.value)
        return None if base is None else f"{base}.{node.attr}"
    return None


def parse_expression(text: str) -> ast.Expression:
    """Parse and check an expression (only the allowed operations); raises ValueError."""
    try:
        tree = ast.parse(text, mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"expression {text!r} is not valid: {exc.msg}") from None
    for node in ast.walk(tree):
        ok = isinstance(node, (ast.Expression, ast.BinOp, ast.UnaryOp, ast.Constant, ast.Name,
                               ast.Attribute, ast.Call, ast.Compare, ast.Load, ast.operator,
                               ast.unaryop, ast.cmpop))
        if isinstance(node, ast.Call):
            ok = isinstance(node.func, ast.Name) and node.func.id in _FUNCS and not node.keywords
        if isinstance(node, ast.Constant):
            ok = isinstance(node.value, (int, float)) and not isinstance(node.value, bool)
        if isinstance(node, ast.BinOp):
            ok = type(node.op) in _BINOPS
        if isinstance(node, ast.Compare):
            ok = len(node.ops) == 1 and type(node.ops[0]) in _CMPOPS
        if not ok:
            raise ValueError(f"expression {text!r}: {type(node).__name__} is not allowed "
                             f"(numbers, variables, + - * / **, comparisons, "
                             f"{', '.join(sorted(_FUNCS))})")
    return tree


def expression_names(text: str) -> set[str]:
    """The variable names an expression uses (dotted names whole)."""
    tree = parse_expression(text)
    names: set[str] = set()

    def visit(node: ast.AST) -> None:
        name = _dotted(node)
        if name is not None:
            names.add(name)
            return
        if isinstance(node, ast.Call):
            for a in node.args:
                visit(a)
            return
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(tree.body)
    return names


def evaluate(text: str, namespace: Mapping[str, np.ndarray]) -> np.ndarray:
    """Evaluate an expression over the recorded (and derived) series."""
    tree = parse_expression(text)

    def ev(node: ast.AST) -> Any:
        name = _dotted(node)
        if name is not None:
            if name not in namespace:
                raise KeyError(f"expression {text!r}: unknown variable {name!r}")
            return namespace[name]
        if isinstance(node, ast.Constant):
            return float(node.value)
        if isinstance(node, ast.UnaryOp):
            v = ev(node.operand)
            return -v if isinstance(node.op, ast.USub) else v
        if isinstance(node, ast.BinOp):
            return _BINOPS[type(node.op)](ev(node.left), ev(node.right))
        if isinstance(node, ast.Compare):
            return _CMPOPS[type(node.ops[0])](ev(node.left), ev(node.comparators[0]))
        if isinstance(node, ast.Call):
            return _FUNCS[node.func.id](*[ev(a) for a in node.args])  # type: ignore[union-attr]
        raise ValueError(f"expression {text!r}: cannot evaluate {type(node).__name__}")

    with np.errstate(divide="ignore", invalid="ignore"):
        out = ev(tree.body)
    n = len(namespace["time"])
    return np.broadcast_to(np.asarray(out, dtype=float), (n,)).copy()


# ---- loading -----------------------------------------------------------------------------


def scenario_files(directory: Path = SCENARIO_DIR) -> dict[str, Path]:
    """Scenario name -> file, for every ``*.toml`` of the scenarios directory."""
    found: dict[str, Path] = {}
    for path in sorted(directory.glob("*.toml")):
        try:
            header = tomllib.loads(path.read_text(encoding="utf-8")).get("scenario", {})
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(str(path), [f"not valid TOML: {exc}"]) from exc
        name = str(header.get("name", path.stem))
        if name in found:
            raise ScenarioError(str(path), [(f"scenario name {name!r} is also used by "
                                            f"{found[name]}")])
        found[name] = path
    return found


def _number(spec: Mapping[str, Any], key: str, where: str, problems: list[str],
            default: float) -> float:
    val = spec.get(key, default)
    if isinstance(val, bool) or not isinstance(val, (int, float)) or math.isnan(val):
        problems.append(f"{where}: '{key}' must be a number, got {val!r}")
        return default
    return float(val)


def load_scenario(name: str | Path, overrides: Sequence[str] = (),
                  directory: Path = SCENARIO_DIR) -> Scenario:
    """A scenario by name (``exo scenario list``) or file path, checked: its header, runs,
    expressions, metrics and plots, and the system of every run (``--set`` applied)."""
    path = Path(name)
    if path.suffix != ".toml" or not path.is_file():
        files = scenario_files(directory)
        if str(name) not in files:
            import difflib

            near = difflib.get_close_matches(str(name), list(files), n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise ScenarioError(str(name), [(f"unknown scenario {str(name)!r}{hint}; "
                                            "`exo scenario list` lists them")])
        path = files[str(name)]
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(str(path), [f"cannot read: {exc}"]) from exc
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), [f"not valid TOML: {exc}"]) from exc
    return build_scenario(raw, path, overrides)


def build_scenario(raw: Mapping[str, Any], path: Path | None = None,
                   overrides: Sequence[str] = ()) -> Scenario:
    problems: list[str] = []
    label = str(path) if path else "scenario"
    header = raw.get("scenario")
    if not isinstance(header, dict):
        raise ScenarioError(label, [("a scenario file needs a [scenario] table (name, title, "
                                    "source, description)")])
    for key in sorted(set(header) - _HEADER_KEYS):
        problems.append(f"scenario: unknown key {key!r} (allowed: "
                        f"{', '.join(sorted(_HEADER_KEYS))})")
    for key in ("name", "title", "source"):
        if not isinstance(header.get(key), str) or not header.get(key):
            problems.append(f"scenario: '{key}' is required (a string)")
    system_raw = {k: v for k, v in raw.items() if k not in SCENARIO_KEYS}

    runs: list[tuple[str, list[str]]] = []
    for k, r in enumerate(raw.get("runs", [])):
        where = f"runs[{k}]"
        if not isinstance(r, dict) or not isinstance(r.get("name"), str):
            problems.append(f"{where}: needs 'name' (a string) and optional 'set' (a list)")
            continue
        if set(r) - {"name", "set"}:
            problems.append(f"{where}: unknown key(s) {', '.join(sorted(set(r) - {'name', 'set'}))}")
        sets = r.get("set", [])
        if not isinstance(sets, list) or not all(isinstance(s, str) for s in sets):
            problems.append(f"{where}: 'set' must be a list of 'FMU.VAR=VALUE' strings")
            sets = []
        if "." in r["name"] or not r["name"].isidentifier():
            problems.append(f"{where}: run name {r['name']!r} must be an identifier (no dots)")
        if any(r["name"] == n for n, _ in runs):
            problems.append(f"{where}: run {r['name']!r} is defined twice")
        runs.append((r["name"], list(sets)))
    if not runs:
        runs = [("main", [])]

    # every run's system must load; collect the names its expressions may use
    names: set[str] = {"time"}
    for run, sets in runs:
        try:
            system = build_system(apply_overrides(system_raw, [*sets, *overrides]), source=path)
        except SystemDescriptionError as exc:
            problems.extend(f"run {run!r}: {p}" for p in exc.problems)
            rec = system_raw.get("record", {})
            recorded = [str(v) for v in rec.get("variables", [])] if isinstance(rec, dict) else []
        else:
            recorded = [str(r) for r in system.record]
        prefix = "" if len(runs) == 1 else f"{run}."
        names |= {prefix + r for r in recorded}

    derived: list[tuple[str, str, str]] = []
    for k, d in enumerate(raw.get("derived", [])):
        where = f"derived[{k}]"
        if not isinstance(d, dict) or not isinstance(d.get("name"), str) or \
                not isinstance(d.get("expr"), str):
            problems.append(f"{where}: needs 'name' and 'expr' (strings)")
            continue
        problems.extend(_check_expr(d["expr"], names, where))
        names.add(d["name"])
        derived.append((d["name"], d["expr"], str(d.get("unit", ""))))

    metrics: list[MetricSpec] = []
    for k, m in enumerate(raw.get("metrics", [])):
        where = f"metrics[{k}]"
        if not isinstance(m, dict):
            problems.append(f"{where}: must be a table")
            continue
        for key in sorted(set(m) - _METRIC_KEYS):
            problems.append(f"{where}: unknown key {key!r} (allowed: "
                            f"{', '.join(sorted(_METRIC_KEYS))})")
        if not isinstance(m.get("key"), str) or not isinstance(m.get("expr"), str):
            problems.append(f"{where}: needs 'key' and 'expr' (strings)")
            continue
        kind = m.get("kind", "mean_abs")
        if kind not in METRIC_KINDS:
            problems.append(f"{where}: unknown kind {kind!r} (one of {', '.join(METRIC_KINDS)})")
            continue
        problems.extend(_check_expr(m["expr"], names, where))
        if m.get("mask") is not None:
            problems.extend(_check_expr(str(m["mask"]), names, f"{where}.mask"))
        req = m.get("requirement")
        if req is not None and (not isinstance(req, dict) or req.get("relation") not in _RELATIONS
                                or isinstance(req.get("value"), bool)
                                or not isinstance(req.get("value"), (int, float))):
            problems.append(f"{where}: requirement needs 'value' (a number) and 'relation' (one "
                            f"of {', '.join(_RELATIONS)})")
            req = None
        agree = m.get("agree", {})
        if not isinstance(agree, dict) or set(agree) - {"rel", "abs"}:
            problems.append(f"{where}: 'agree' takes 'rel' and/or 'abs'")
            agree = {}
        seed = m.get("seed")
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, float))):
            problems.append(f"{where}: 'seed' must be a number")
            seed = None
        if kind == "chirp_bandwidth":
            sig = m.get("signal")
            chirps = [s for s in system_raw.get("signals", []) if isinstance(s, dict)
                      and s.get("to") == sig and s.get("type") == "chirp"]
            if not chirps:
                problems.append(f"{where}: a chirp_bandwidth metric needs 'signal' naming an "
                                f"input driven by a chirp signal (got {sig!r})")
        metrics.append(MetricSpec(
            key=m["key"], kind=kind, expr=m["expr"],
            after=_number(m, "after", where, problems, -math.inf),
            until=_number(m, "until", where, problems, math.inf),
            mask=m.get("mask"), absolute=bool(m.get("absolute", False)),
            scale=_number(m, "scale", where, problems, 1.0), unit=str(m.get("unit", "")),
            seed=None if seed is None else float(seed), seed_text=str(m.get("seed_text", "")),
            agree={k2: float(v) for k2, v in agree.items()}, requirement=req,
            signal=m.get("signal"), note=str(m.get("note", ""))))
    keys = [m.key for m in metrics]
    for key in sorted({k for k in keys if keys.count(k) > 1}):
        problems.append(f"metrics: key {key!r} is defined twice")

    plots: list[dict[str, Any]] = []
    for k, p in enumerate(raw.get("plots", [])):
        where = f"plots[{k}]"
        if not isinstance(p, dict) or not isinstance(p.get("file"), str) or \
                not isinstance(p.get("panels"), list) or not p["panels"]:
            problems.append(f"{where}: needs 'file' (a .png name) and 'panels' (a list)")
            continue
        for j, panel in enumerate(p["panels"]):
            ys = panel.get("y") if isinstance(panel, dict) else None
            if not isinstance(ys, list) or not ys:
                problems.append(f"{where}.panels[{j}]: needs 'y' (a list of expressions)")
                continue
            for y in ys:
                problems.extend(_check_expr(str(y), names, f"{where}.panels[{j}]"))
        plots.append(p)

    if problems:
        raise ScenarioError(label, problems)
    return Scenario(
        name=header["name"], title=header["title"], source=header["source"],
        description=str(header.get("description", "")), note=str(header.get("note", "")),
        fast=bool(header.get("fast", False)), path=path, system_raw=system_raw, runs=runs,
        derived=derived, metrics=metrics, plots=plots, overrides=list(overrides))


def _check_expr(text: str, names: set[str], where: str) -> list[str]:
    try:
        used = expression_names(text)
    except ValueError as exc:
        return [f"{where}: {exc}"]
    import difflib

    return [f"{where}: expression {text!r} uses {n!r}, which is neither recorded nor derived"
            f"{' (did you mean ' + ', '.join(near) + '?)' if near else ''}"
            for n in sorted(used - names)
            for near in [difflib.get_close_matches(n, sorted(names), n=3)]]


# ---- running -----------------------------------------------------------------------------


def compute_metric(spec: MetricSpec, ns: Mapping[str, np.ndarray],
                   signals: Mapping[str, Mapping[str, Any]]) -> dict[str, float]:
    """One metric (and, for a chirp, its companions) from the series of a run."""
    from orchestrator import metrics as mt

    t = ns["time"]
    y = evaluate(spec.expr, ns)
    sel = mt.window(t, spec.after, spec.until)
    if spec.mask is not None:
        sel &= evaluate(spec.mask, ns) > 0.5
    sel &= np.isfinite(y)
    if spec.kind == "chirp_bandwidth":
        sig = signals[str(spec.signal)]
        bias, amp = float(sig.get("bias", 0.0)), float(sig["amplitude"])
        ref_name = str(spec.signal)
        ref = ns.get(ref_name)
        if ref is None:   # the chirp table itself, evaluated on the output grid
            from orchestrator.signals import signal_table

            ref = signal_table(sig, float(t[0]), float(t[-1]), 1e-4, "chirp")(t)
        res = mt.chirp_bandwidth(t[sel], y[sel], np.asarray(ref)[sel], bias, amp,
                                 float(sig["f0"]), float(sig["f1"]), float(sig["duration"]),
                                 float(sig.get("start_time", 0.0)),
                                 str(sig.get("method", "linear")))
        out = {spec.key: res["bandwidth_rad_s"] * spec.scale}
        for k, v in res.items():
            if k != "bandwidth_rad_s":
                out[f"chirp_{k}"] = v
        return out
    if not np.any(sel):
        return {spec.key: float("nan")}
    v = y[sel]
    if spec.kind == "mean_abs":
        val = float(np.mean(np.abs(v)))
    elif spec.kind == "mean":
        val = float(np.mean(v))
    elif spec.kind == "rms":
        val = float(np.sqrt(np.mean(v**2)))
    elif spec.kind == "max_abs":
        val = float(np.max(np.abs(v)))
    else:   # final
        val = float(v[-1])
    val *= spec.scale
    return {spec.key: abs(val) if spec.absolute else val}


def compare(spec: MetricSpec, ours: float) -> dict[str, Any]:
    """Our value beside the seed's and the requirement: pass/fail and agreement."""
    row: dict[str, Any] = {"key": spec.key, "ours": ours, "unit": spec.unit, "seed": spec.seed,
                           "seed_text": spec.seed_text, "note": spec.note,
                           "requirement": spec.requirement}
    finite = ours is not None and math.isfinite(ours)
    if spec.requirement is not None:
        rel = _RELATIONS[spec.requirement["relation"]]
        row["pass"] = bool(finite and rel(ours, float(spec.requirement["value"])))
    else:
        row["pass"] = None
    if spec.seed is not None and spec.agree:
        tol = max(spec.agree.get("abs", 0.0), spec.agree.get("rel", 0.0) * abs(spec.seed))
        row["agrees"] = bool(finite and abs(ours - spec.seed) <= tol)
        row["agree_tolerance"] = tol
    else:
        row["agrees"] = None
    return row


def run_scenario(scenario: Scenario | str, out: Path | None = None,
                 overrides: Sequence[str] = (), progress: Any = None,
                 plots: bool = True) -> dict[str, Any]:
    """Run a scenario (every run through the native master), write its results, metrics.json
    and plots into ``out`` (default ``build/scenarios/<name>``); return the metrics document."""
    import pyarrow as pa

    from orchestrator.master import run_config, simulate
    from orchestrator.results import _atomic_write, write_timeseries

    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, overrides)
    if isinstance(scenario, Scenario) and overrides:
        sc = load_scenario(sc.path or sc.name, [*sc.overrides, *overrides])
    out = Path(out) if out else BUILD_DIR / "scenarios" / sc.name
    out.mkdir(parents=True, exist_ok=True)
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
        got = compute_metric(spec, ns, signals)
        values.update(got)
        rows.append(compare(spec, got[spec.key]))
    values["wall_time_s"] = time.perf_counter() - t_start
    values["simulated_time_s"] = sim_time
    values["real_time_factor"] = sim_time / wall_sim if wall_sim > 0 else float("inf")
    if len(sc.runs) > 1:
        values.update({k: v for k, v in stats.items()})
    figures = []
    if plots:
        from orchestrator.scenario_plots import plot_scenario

        figures = [p.name for p in plot_scenario(sc, ns, out)]
    clean = {k: (float(v) if v is not None and math.isfinite(float(v)) else None)
             for k, v in values.items()}
    doc = {
        "metrics": clean,
        "comparison": {"name": sc.name, "title": sc.title, "source": sc.source,
                       "description": sc.description, "note": sc.note, "rows": rows,
                       "figures": figures, "runs": [r for r, _ in sc.runs]},
        "config": {"scenario": sc.name, "file": str(sc.path) if sc.path else None,
                   "overrides": sc.overrides, "runs": configs},
    }
    text = json.dumps(doc, indent=2, sort_keys=True, default=_json_default) + "\n"
    _atomic_write(out / "metrics.json", lambda p: p.write_text(text))
    doc["out"] = str(out)
    return doc


def _json_default(obj: Any) -> Any:
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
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
