"""Scenarios: the seeds' experiments as declarative files (orchestrator/scenarios/library/*.toml).

A scenario file is a system description (the keys of :mod:`orchestrator.cosim.system`: ``[system]``,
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
    # absolute = true                       # |value|; only for metrics without seed/requirement
    # scale = 100.0                         # > 0 (a negative scale would flip the sign)
    unit = "rad"
    seed = 0.090                            # the seed's number, printed beside ours
    seed_text = "section 4.3: MAE_0 = 0.090 rad"
    agree = { abs = 0.0005, why = "printed resolution: 0.090 has three decimals" }
    requirement = { value = 0.05, relation = "<=", text = "Table 2.1: average error 0.05 rad" }
    # requirement = { ..., magnitude = true }   # the requirement is on |ours| (e.g. an error
    #                                           # of either sign); the signed value is shown

    [[plots]]                               # one PNG per entry, panels stacked like the figure
    file = "fig_4_10.png"
    title = "..."
    # faults = ["ctl.faults"]               # latch marking (default: every recorded *.faults)
    panels = [{ y = ["ctl.theta_ref", "plant.theta_p"], labels = ["reference", "position"],
                ylabel = "angle [rad]" }]
    # panel keys (orchestrator/scenarios/plots.py, checked with clear errors): y, labels, ylabel,
    # hlines (numbers or { y, label }), metrics (keys whose seed/requirement are drawn; default:
    # the metrics computed on one of the panel's y), mask (draw a series only where its
    # metric's mask holds, default true), split (a curve > 10x the others' range on its own
    # axis, default true), ylim, xlim; or, instead of y, chirp_gain = "METRIC" (the chirp
    # metric's per-cycle gain and maximum position with the -3 dB level)

Verdicts (the rule every ``[[metrics]]`` entry follows)
--------------------------------------------------------

A metric has up to two verdicts, both fixed in the file before anything runs:

- the requirement (``requirement``): PASS when our value meets it, FAIL otherwise (also when the
  metric has no value); for a chirp bandwidth that was not reached, UNDETERMINED unless the
  bound alone decides it;
- agreement with the seed (``agree``): the tolerance is the seed's own uncertainty, never a
  width chosen to make ours fit. It is one of, and ``why`` (required) says which and how it
  was computed:

  * the spread of the seed's repeated measurements or readings of the same quantity (e.g. two
    numbers the seed prints for one result: e_k0 = 0.23 and 27.4 % differ by 4.1 points);
  * the resolution of the printed number (half a unit of its last digit: 0.24 N m -> +-0.005);
  * the resolution at which the seed read the number off its own figure (the thesis reads
    "at 33 seconds" of a 50 s chirp to 12.57 rad/s: +-0.5 s -> +-0.126 rad/s);
  * a stated sensor or instrument accuracy, propagated to the metric.

  ``agree = { abs = a }`` or ``{ rel = r }`` (tolerance max(a, r |seed|)) needs a numeric
  ``seed``. Where the seed states only a bound or a sign ("more than 2 pi rad/s", "below
  0.063 rad/s", "slightly underestimates"), ``agree = { above = b }`` / ``{ below = b }``
  (strict) takes the place of the number and ``seed`` is left out. Where the seed gives no
  number at all (a figure, "close to zero"), ``seed`` is left out and the report says "no
  seed value"; a ``seed`` without ``agree`` is shown but "not compared" (e.g. a different
  setting). A stated zero ("zero overshoot") is a real zero and gets a ``seed = 0``.

Verdicts never hide a sign: ``absolute`` is refused on a metric that has a seed, an ``agree``
or a requirement (a requirement on the size of a signed error says ``magnitude = true``, and
the signed value is what metrics.json and the report show), ``scale`` must be positive, and a
mask's share of the window is reported beside the value (``mask_kept``). In metrics.json every
row of ``"comparison"`` carries ``requirement_verdict`` (PASS / FAIL / UNDETERMINED / null)
and ``seed_verdict`` (AGREES / DISAGREES / UNDETERMINED / "no seed value" / "not compared";
null for a metric the seed does not speak of, e.g. a fault count).

Expressions (``derived``, ``expr``, ``mask``) are arithmetic over recorded variables
(``plant.theta_p``; with several runs ``m0.plant.theta_p``), derived series, ``time`` and
numbers, with ``+ - * / **``, comparisons and ``abs sin cos sqrt minimum maximum``.
A ``chirp_bandwidth`` metric names the input its chirp drives (``signal =
"ctl.theta_ref_ext"``; bias, amplitude, frequencies and duration are read from that signal) and
the response (``expr``); the bandwidth is read as thesis section 4.3 does
(:func:`orchestrator.scenarios.metrics.chirp_bandwidth`): ``read = "-3dB"`` (default) is the -3 dB point
of the gain (half the response's peak-to-peak per cycle against 0.708 of the amplitude), NaN
with ``<key>_status`` = 0 and the lower bound ``<key>_bound_rad_s`` when the chirp ends before
it ("not reached within the chirp"), -1 and an upper bound when already the first cycle is
below; ``read = "thesis"`` is the thesis' own reading (the -3 dB point, else the frequency of
the smallest maximum, on the maximum position as the thesis reads its figures), to compare with
the thesis' numbers. The companions (``<key>_status``, ``<key>_min_peak_rad``, ...) are written
to metrics.json as well. With ``mask = "ctl.faults < 0.5"`` the reading stops where a fault
latches (a disabled loop's collapse is not a -3 dB point).

:func:`run_scenario` runs every run through the native master, writes ``<run>.parquet`` /
``.csv`` (configuration in the metadata), ``metrics.json`` (``"metrics"``: numbers;
``"comparison"``: ours beside the seed's value and the requirement, pass/fail) and the plots.
"""

from __future__ import annotations

import ast
import math
import operator
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.common.errors import ExoError, not_utf8
from orchestrator.common.paths import FILE_NAME_RULE, plain_file_name
from orchestrator.cosim.system import SystemDescriptionError, apply_overrides, build_system

SCENARIO_DIR = Path(__file__).resolve().parent / "library"
SCENARIO_KEYS = {"scenario", "runs", "derived", "metrics", "plots"}
_HEADER_KEYS = {"name", "title", "source", "description", "note", "fast"}
_METRIC_KEYS = {"key", "kind", "expr", "after", "until", "mask", "absolute", "scale", "unit",
                "seed", "seed_text", "agree", "requirement", "signal", "note", "read"}
_AGREE_KEYS = {"abs", "rel", "above", "below", "why"}
_REQUIREMENT_KEYS = {"value", "relation", "text", "magnitude"}
CHIRP_READS = ("-3dB", "thesis")
METRIC_KINDS = ("mean_abs", "mean", "rms", "max_abs", "final", "chirp_bandwidth")
RELATIONS: dict[str, Callable[[float, float], bool]] = {
    "<=": operator.le, "<": operator.lt, ">=": operator.ge, ">": operator.gt}


PLOT_KEYS = {"file", "title", "panels", "faults"}
PANEL_KEYS = {"y", "labels", "ylabel", "hlines", "metrics", "mask", "split", "ylim", "xlim",
              "chirp_gain"}


class ScenarioError(ExoError, ValueError):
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
    read: str = "-3dB"
    agree_why: str = ""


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
        except UnicodeDecodeError as exc:
            raise ScenarioError(str(path), [not_utf8(exc)]) from None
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
    except UnicodeDecodeError as exc:
        raise ScenarioError(str(path), [not_utf8(exc)]) from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(str(path), [f"not valid TOML: {exc}"]) from exc
    return build_scenario(raw, path, overrides)


def build_scenario(raw: Mapping[str, Any], path: Path | None = None,
                   overrides: Sequence[str] = ()) -> Scenario:
    """A scenario from its parsed file ``raw`` (``path``: the file, for messages and the
    system's relative paths), checked part by part; every problem found is raised together
    in one :class:`ScenarioError`."""
    problems: list[str] = []
    label = str(path) if path else "scenario"
    header = _checked_header(raw, label, problems)
    system_raw = {k: v for k, v in raw.items() if k not in SCENARIO_KEYS}
    runs = _checked_runs(raw.get("runs", []), problems)
    names = _recorded_names(system_raw, runs, path, overrides, problems)
    derived = _checked_derived(raw.get("derived", []), names, problems)
    metrics = _checked_metrics(raw.get("metrics", []), system_raw, names, problems)
    plots = _checked_plots(raw.get("plots", []), metrics, names, problems)
    if problems:
        raise ScenarioError(label, problems)
    return Scenario(
        name=header["name"], title=header["title"], source=header["source"],
        description=str(header.get("description", "")), note=str(header.get("note", "")),
        fast=bool(header.get("fast", False)), path=path, system_raw=system_raw, runs=runs,
        derived=derived, metrics=metrics, plots=plots, overrides=list(overrides))


def _checked_header(raw: Mapping[str, Any], label: str, problems: list[str]) -> dict[str, Any]:
    """The ``[scenario]`` table (raises when there is none); its problems go to ``problems``."""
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
    if "fast" in header and not isinstance(header["fast"], bool):
        problems.append("scenario: 'fast' must be a TOML boolean (true or false), got "
                        f"{header['fast']!r}")
    if isinstance(header.get("name"), str) and header["name"] \
            and not plain_file_name(header["name"]):
        problems.append("scenario: 'name' must be a plain file name (it names the results "
                        f"folder; {FILE_NAME_RULE}), got {header['name']!r}")
    return header


def _checked_runs(entries: Any, problems: list[str]) -> list[tuple[str, list[str]]]:
    """The ``[[runs]]`` as (name, --set assignments); one run "main" when there are none."""
    runs: list[tuple[str, list[str]]] = []
    for k, r in enumerate(entries):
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
    return runs


def _recorded_names(system_raw: dict[str, Any], runs: list[tuple[str, list[str]]],
                    path: Path | None, overrides: Sequence[str], problems: list[str]
                    ) -> set[str]:
    """Load every run's system; the names its expressions may use: ``time`` and the recorded
    variables (prefixed ``<run>.`` with several runs)."""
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
    return names


def _checked_derived(entries: Any, names: set[str], problems: list[str]
                     ) -> list[tuple[str, str, str]]:
    """The ``[[derived]]`` series as (name, expr, unit); each name joins ``names``."""
    derived: list[tuple[str, str, str]] = []
    for k, d in enumerate(entries):
        where = f"derived[{k}]"
        if not isinstance(d, dict) or not isinstance(d.get("name"), str) or \
                not isinstance(d.get("expr"), str):
            problems.append(f"{where}: needs 'name' and 'expr' (strings)")
            continue
        problems.extend(_check_expr(d["expr"], names, where))
        names.add(d["name"])
        derived.append((d["name"], d["expr"], str(d.get("unit", ""))))
    return derived


def _checked_metrics(entries: Any, system_raw: Mapping[str, Any], names: set[str],
                     problems: list[str]) -> list[MetricSpec]:
    """The ``[[metrics]]`` entries that could be read, and no key defined twice."""
    metrics: list[MetricSpec] = []
    for k, m in enumerate(entries):
        spec = _checked_metric(m, f"metrics[{k}]", system_raw, names, problems)
        if spec is not None:
            metrics.append(spec)
    keys = [m.key for m in metrics]
    for key in sorted({k for k in keys if keys.count(k) > 1}):
        problems.append(f"metrics: key {key!r} is defined twice")
    return metrics


def _checked_metric(m: Any, where: str, system_raw: Mapping[str, Any], names: set[str],
                    problems: list[str]) -> MetricSpec | None:
    """One ``[[metrics]]`` entry (the verdict rules of the module docstring); None when it is
    not a table, lacks key/expr or has an unknown kind."""
    if not isinstance(m, dict):
        problems.append(f"{where}: must be a table")
        return None
    for key in sorted(set(m) - _METRIC_KEYS):
        problems.append(f"{where}: unknown key {key!r} (allowed: "
                        f"{', '.join(sorted(_METRIC_KEYS))})")
    if not isinstance(m.get("key"), str) or not isinstance(m.get("expr"), str):
        problems.append(f"{where}: needs 'key' and 'expr' (strings)")
        return None
    kind = m.get("kind", "mean_abs")
    if kind not in METRIC_KINDS:
        problems.append(f"{where}: unknown kind {kind!r} (one of {', '.join(METRIC_KINDS)})")
        return None
    problems.extend(_check_expr(m["expr"], names, where))
    if m.get("mask") is not None:
        problems.extend(_check_expr(str(m["mask"]), names, f"{where}.mask"))
    req = _checked_requirement(m.get("requirement"), where, problems)
    seed = _checked_seed(m.get("seed"), where, problems)
    agree, agree_why = _checked_agreement(m.get("agree", {}), seed, where, problems)
    scale = _checked_sign_kept(m, bool(seed is not None or agree or req is not None), where,
                               problems)
    read = _checked_chirp_reading(m, kind, system_raw, where, problems)
    return MetricSpec(
        key=m["key"], kind=kind, expr=m["expr"],
        after=_number(m, "after", where, problems, -math.inf),
        until=_number(m, "until", where, problems, math.inf),
        mask=m.get("mask"), absolute=bool(m.get("absolute", False)),
        scale=scale, unit=str(m.get("unit", "")),
        seed=None if seed is None else float(seed), seed_text=str(m.get("seed_text", "")),
        agree={k2: float(v) for k2, v in agree.items()}, requirement=req,
        signal=m.get("signal"), note=str(m.get("note", "")), read=str(read),
        agree_why=str(agree_why))


def _checked_requirement(req: Any, where: str, problems: list[str]) -> dict[str, Any] | None:
    """A metric's ``requirement`` table; None when absent or unusable."""
    if req is not None and (not isinstance(req, dict) or req.get("relation") not in RELATIONS
                            or isinstance(req.get("value"), bool)
                            or not isinstance(req.get("value"), (int, float))):
        problems.append(f"{where}: requirement needs 'value' (a number) and 'relation' (one "
                        f"of {', '.join(RELATIONS)})")
        req = None
    if req is not None and set(req) - _REQUIREMENT_KEYS:
        problems.append(f"{where}: requirement: unknown key(s) "
                        f"{', '.join(sorted(set(req) - _REQUIREMENT_KEYS))} (allowed: "
                        f"{', '.join(sorted(_REQUIREMENT_KEYS))})")
    if req is not None and not isinstance(req.get("magnitude", False), bool):
        problems.append(f"{where}: requirement 'magnitude' must be true or false")
    return req


def _checked_seed(seed: Any, where: str, problems: list[str]) -> Any:
    """A metric's ``seed``: a number or None (absent or unusable)."""
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, float))):
        problems.append(f"{where}: 'seed' must be a number")
        seed = None
    return seed


def _checked_sign_kept(m: Mapping[str, Any], has_verdict: bool, where: str,
                       problems: list[str]) -> float:
    """Verdicts never hide a sign: no ``absolute`` on a metric with a verdict (``has_verdict``:
    a seed, an agreement or a requirement), and a positive ``scale`` (returned)."""
    if m.get("absolute") and has_verdict:
        problems.append(f"{where}: 'absolute = true' with a seed, 'agree' or a requirement "
                        "would hide the sign of the value the verdict is on; compare the "
                        "signed value (a requirement on the size of an error: "
                        "requirement.magnitude = true)")
    scale = _number(m, "scale", where, problems, 1.0)
    if scale <= 0.0:
        problems.append(f"{where}: 'scale' must be positive (a negative scale flips the "
                        f"sign the verdict sees), got {scale:g}")
    return scale


def _checked_agreement(agree: Any, seed: Any, where: str, problems: list[str]
                       ) -> tuple[dict[str, Any], Any]:
    """A metric's ``agree`` table split into its tolerance or bound and its ``why`` ({} when
    absent or unusable)."""
    agree_why = ""
    if not isinstance(agree, dict) or set(agree) - _AGREE_KEYS:
        problems.append(f"{where}: 'agree' takes 'abs' and/or 'rel' (with a numeric seed), "
                        "or 'above' or 'below' (a bound the seed states), and 'why'")
        agree = {}
    elif agree:
        agree_why = agree.get("why", "")
        agree = {k2: v for k2, v in agree.items() if k2 != "why"}
        problems.extend(_check_agree(agree, agree_why, seed, where))
        if any(isinstance(v, bool) or not isinstance(v, (int, float))
               for v in agree.values()):
            agree = {}
    return agree, agree_why


def _checked_chirp_reading(m: Mapping[str, Any], kind: str, system_raw: Mapping[str, Any],
                           where: str, problems: list[str]) -> Any:
    """A metric's ``read`` (chirp_bandwidth only; default -3dB), and for a chirp_bandwidth
    metric that its ``signal`` is driven by a chirp."""
    read = m.get("read", "-3dB")
    if "read" in m and kind != "chirp_bandwidth":
        problems.append(f"{where}: 'read' is for chirp_bandwidth metrics only")
    elif read not in CHIRP_READS:
        problems.append(f"{where}: 'read' must be one of {', '.join(CHIRP_READS)}, "
                        f"got {read!r}")
        read = "-3dB"
    if kind == "chirp_bandwidth":
        sig = m.get("signal")
        chirps = [s for s in system_raw.get("signals", []) if isinstance(s, dict)
                  and s.get("to") == sig and s.get("type") == "chirp"]
        if not chirps:
            problems.append(f"{where}: a chirp_bandwidth metric needs 'signal' naming an "
                            f"input driven by a chirp signal (got {sig!r})")
    return read


def _checked_plots(entries: Any, metrics: list[MetricSpec], names: set[str],
                   problems: list[str]) -> list[dict[str, Any]]:
    """The ``[[plots]]`` entries that hold together (keys, types, expressions); no file
    written twice."""
    plots: list[dict[str, Any]] = []
    for k, p in enumerate(entries):
        where = f"plots[{k}]"
        found = check_plot(p, where, {m.key: m.kind for m in metrics})
        problems.extend(found)
        if found:
            continue
        for j, panel in enumerate(p["panels"]):
            for y in panel.get("y", []):
                problems.extend(_check_expr(str(y), names, f"{where}.panels[{j}]"))
        for f in p.get("faults", []):
            problems.extend(_check_expr(str(f), names, f"{where}.faults"))
        plots.append(p)
    files = [str(p["file"]) for p in plots]
    for f in sorted({f for f in files if files.count(f) > 1}):
        problems.append(f"plots: file {f!r} is written twice")
    return plots


def _check_agree(agree: Mapping[str, Any], why: Any, seed: Any, where: str) -> list[str]:
    """The agreement rule of the module docstring: a tolerance from the seed, with its reason."""
    problems = []
    if not isinstance(why, str) or not why.strip():
        problems.append(f"{where}: 'agree' needs 'why': which uncertainty of the seed the "
                        "tolerance is (repeated readings, printed resolution, figure reading, "
                        "stated accuracy) and how it was computed")
    for k, v in agree.items():
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            problems.append(f"{where}: agree.{k} must be a finite number, got {v!r}")
    tol_keys = set(agree) & {"abs", "rel"}
    bound_keys = set(agree) & {"above", "below"}
    if tol_keys and bound_keys:
        problems.append(f"{where}: 'agree' is either a tolerance (abs/rel, around the seed) or "
                        "a bound (above/below), not both")
    elif tol_keys and seed is None:
        problems.append(f"{where}: agree.{'/'.join(sorted(tol_keys))} is a tolerance around "
                        "'seed', which is missing (a seed that states only a bound: "
                        "agree.above/below)")
    elif len(bound_keys) > 1:
        problems.append(f"{where}: 'agree' takes one of 'above' and 'below'")
    elif bound_keys and seed is not None:
        problems.append(f"{where}: agree.{next(iter(bound_keys))} is the seed's bound; leave "
                        "'seed' out (it would print a number the seed does not give)")
    elif not tol_keys and not bound_keys:
        problems.append(f"{where}: 'agree' needs 'abs'/'rel' or 'above'/'below'")
    for k in tol_keys:
        v = agree[k]
        if isinstance(v, (int, float)) and not isinstance(v, bool) and v < 0:
            problems.append(f"{where}: agree.{k} must be >= 0")
    return problems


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


# ---- plot entries (drawn by orchestrator.scenarios.plots) ------------------------------


def check_plot(spec: Any, where: str, metric_keys: Sequence[str] | Mapping[str, str]
               ) -> list[str]:
    """Problems of one ``[[plots]]`` entry's keys and types (expressions are checked by the
    scenario loader); clear messages naming the entry and panel. ``metric_keys``: the
    scenario's metric keys (a mapping key -> kind lets ``chirp_gain`` check the kind)."""
    kinds = (dict(metric_keys) if isinstance(metric_keys, Mapping)
             else dict.fromkeys(metric_keys, ""))
    if not isinstance(spec, dict):
        return [f"{where}: must be a table with 'file' and 'panels'"]
    problems = [f"{where}: unknown key {k!r} (allowed: {', '.join(sorted(PLOT_KEYS))})"
                for k in sorted(set(spec) - PLOT_KEYS)]
    if not isinstance(spec.get("file"), str) or not spec["file"].endswith(".png") \
            or not plain_file_name(spec["file"]):
        problems.append(f"{where}: 'file' must be a .png file name (no directory), "
                        f"got {spec.get('file')!r}")
    if "title" in spec and not isinstance(spec["title"], str):
        problems.append(f"{where}: 'title' must be a string")
    faults = spec.get("faults", [])
    if not isinstance(faults, list) or not all(isinstance(f, str) for f in faults):
        problems.append(f"{where}: 'faults' must be a list of expressions")
    panels = spec.get("panels")
    if not isinstance(panels, list) or not panels:
        problems.append(f"{where}: needs 'panels' (a non-empty list of tables)")
        return problems
    for j, panel in enumerate(panels):
        pw = f"{where}.panels[{j}]"
        if not isinstance(panel, dict):
            problems.append(f"{pw}: must be a table with 'y'")
            continue
        problems += [f"{pw}: unknown key {k!r} (allowed: {', '.join(sorted(PANEL_KEYS))})"
                     for k in sorted(set(panel) - PANEL_KEYS)]
        gain = panel.get("chirp_gain")
        if gain is not None:
            if "y" in panel:
                problems.append(f"{pw}: 'chirp_gain' draws its own series; leave out 'y'")
            if not isinstance(gain, str) or gain not in kinds:
                problems.append(f"{pw}: 'chirp_gain' names {gain!r}, which is not a metric of "
                                f"this scenario ({', '.join(kinds)})")
            elif kinds[gain] not in ("", "chirp_bandwidth"):
                problems.append(f"{pw}: 'chirp_gain' needs a chirp_bandwidth metric, {gain!r} "
                                f"is {kinds[gain]}")
            continue
        ys = panel.get("y")
        if not isinstance(ys, list) or not ys or not all(isinstance(y, str) for y in ys):
            problems.append(f"{pw}: needs 'y' (a non-empty list of expressions)")
            ys = []
        labels = panel.get("labels")
        if labels is not None and (not isinstance(labels, list) or len(labels) != len(ys)
                                   or not all(isinstance(lb, str) for lb in labels)):
            problems.append(f"{pw}: 'labels' must be a list of {len(ys)} strings (one per y)")
        if "ylabel" in panel and not isinstance(panel["ylabel"], str):
            problems.append(f"{pw}: 'ylabel' must be a string")
        for k in ("mask", "split"):
            if k in panel and not isinstance(panel[k], bool):
                problems.append(f"{pw}: '{k}' must be true or false")
        for k in ("ylim", "xlim"):
            v = panel.get(k)
            if v is not None and (not isinstance(v, list) or len(v) != 2
                                  or not all(_is_number(x) for x in v) or not v[0] < v[1]):
                problems.append(f"{pw}: '{k}' must be [low, high] with low < high")
        hlines = panel.get("hlines", [])
        if not isinstance(hlines, list):
            problems.append(f"{pw}: 'hlines' must be a list")
            hlines = []
        for h in hlines:
            ok = _is_number(h) or (isinstance(h, dict) and set(h) <= {"y", "label"}
                                   and _is_number(h.get("y"))
                                   and isinstance(h.get("label", ""), str))
            if not ok:
                problems.append(f"{pw}: 'hlines' entries are numbers or {{ y = NUMBER, "
                                f"label = \"...\" }}, got {h!r}")
        ms = panel.get("metrics", [])
        if not isinstance(ms, list) or not all(isinstance(m, str) for m in ms):
            problems.append(f"{pw}: 'metrics' must be a list of metric keys")
        else:
            problems += [f"{pw}: 'metrics' names {m!r}, which is not a metric of this "
                         f"scenario ({', '.join(kinds)})"
                         for m in ms if m not in kinds]
    return problems


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)
