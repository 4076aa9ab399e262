"""Declarative stability grids (orchestrator/analysis/grids/*.toml): ``exo grid list``, ``exo grid run``.

A grid file::

    [grid]
    name = "thesis.stability_exo_payload"
    scheme = "exo_payload"              # exo_payload | adaptive | human_payload (stability.SCHEMES)
    description = "..."
    source = "thesis section 5.1.1, Eqs. 5.2-5.6, Fig. 5.5, Table 5.1"
    k_L = { min = 1.0, max = 39.0 }     # searched range (Eq. 5.6); every crossing is found
    k_required = 20.0                   # "stable" = stable for every k_L <= k_required
    modes = ["continuous", "zoh", "sampled"]
    # ts = 0.005                        # controller sample period (default: the C default)

    [axes]                              # every combination is one configuration
    m_h = [0.001, 0.1]                  # a list of values, or
    G_a = { min = 0.0, max = 10.0, n = 21 }               # n points, linear (or spacing = "log")

    [[ranges]]                          # stable ranges reported in metrics.json (Tables 5.1, 5.3)
    name = "G_a_max_at_M0"
    param = "G_a"
    where = { M = 0.0 }
    thesis = 2.0                        # the thesis' value ("G_a < 2"), reported beside ours
    thesis_text = "Table 5.1, M = 0 kg: G_a < 2"

    [plot]
    x = "G_a"                           # abscissa of the stability map
    lines = "M"                         # one curve / one row of the map per value

Modes (stability.MODES): ``continuous`` (the thesis' method), ``zoh`` (the same loop with the
current held for one sample period, nothing else), ``sampled`` (the firmware as it runs: EWMA,
averaging differentiators and discrete admittance with the Appendix C constants, which the
thesis' board ran at 5 ms, plus the hold).  The k_L search (stability.stability_intervals)
returns every crossing and the stable intervals, not only the first crossing.

Beside the dense grid, ``thesis_method`` in metrics.json repeats the thesis' own procedure
(section 5.1.1: "the extremes of each parameter are used"; Fig. 5.5: critical stiffness against
the plotted parameter; Table 5.1: the cut at k_vsm < 20): every axis reduced to its two
extremes except the plotted one and the line axis, evaluated with the thesis' printed
equations (analysis.thesis_matrices) and with our model.

``largest stable value`` of ``param``: the largest grid value v such that every configuration
with ``param <= v`` (and the ``where`` values) is stable up to ``k_required``, for all the other
axes (the worst case over human arms and admittance settings, as the thesis reads its figures).
"""

from __future__ import annotations

import itertools
import json
import time
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.analysis.confirm import SCHEMES as CONFIRM_SCHEMES
from orchestrator.analysis.confirm import confirm
from orchestrator.analysis.stability import (
    MODES,
    PARAMS,
    SCHEMES,
    Engine,
    StabilityError,
    margin_stable,
)
from orchestrator.analysis.thesis_matrices import (
    PHYSICAL,
    PRINTED,
    ThesisEngine,
    low_level_margin,
    variants,
)
from orchestrator.common.errors import not_utf8
from orchestrator.common.paths import BUILD_DIR, REPO_ROOT

GRIDS_DIR = Path(__file__).resolve().parent / "grids"
CHUNK = 1500  # configurations per batch (memory: CHUNK * ~40 16x16 matrices)


@dataclass
class Grid:
    name: str
    scheme: str
    description: str
    source: str
    axes: dict[str, np.ndarray]
    k_min: float = 1.0
    k_max: float = 39.0
    tol: float = 1e-6
    k_required: float = 20.0
    modes: tuple[str, ...] = MODES
    ts: float | None = None
    fixed: dict[str, float] = field(default_factory=dict)
    ranges: list[dict[str, Any]] = field(default_factory=list)
    plot: dict[str, str] = field(default_factory=dict)
    nonlinear: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def size(self) -> int:
        return int(np.prod([len(v) for v in self.axes.values()])) if self.axes else 1


def _axis(name: str, spec: Any, where: str) -> np.ndarray:
    if isinstance(spec, list):
        if not spec or not all(isinstance(v, (int, float)) for v in spec):
            raise StabilityError(f"{where}: axis {name} must be a non-empty list of numbers")
        return np.asarray(spec, dtype=float)
    if isinstance(spec, dict):
        unknown = set(spec) - {"min", "max", "n", "spacing"}
        if unknown or not {"min", "max", "n"} <= set(spec):
            raise StabilityError(f"{where}: axis {name} needs min, max, n (and optionally "
                                 f"spacing); got {sorted(spec)}")
        lo, hi, n = float(spec["min"]), float(spec["max"]), int(spec["n"])
        if n < 1 or hi < lo:
            raise StabilityError(f"{where}: axis {name} needs n >= 1 and max >= min")
        spacing = spec.get("spacing", "linear")
        if spacing == "log":
            if lo <= 0:
                raise StabilityError(f"{where}: log axis {name} needs min > 0")
            return np.geomspace(lo, hi, n)
        if spacing != "linear":
            raise StabilityError(f"{where}: axis {name}: spacing must be 'linear' or 'log'")
        return np.linspace(lo, hi, n)
    raise StabilityError(f"{where}: axis {name} must be a list or a {{min, max, n}} table")


def load_grid(path: Path) -> Grid:
    where = str(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as exc:
        raise StabilityError(f"{where}: {not_utf8(exc)}") from None
    except tomllib.TOMLDecodeError as exc:
        raise StabilityError(f"{where}: not valid TOML: {exc}") from exc
    g = raw.get("grid")
    if not isinstance(g, dict):
        raise StabilityError(f"{where}: missing [grid] table")
    for key in ("name", "scheme"):
        if key not in g:
            raise StabilityError(f"{where}: [grid] needs {key!r}")
    if g["scheme"] not in SCHEMES:
        raise StabilityError(f"{where}: scheme {g['scheme']!r} is not one of {SCHEMES}")
    axes = {}
    for name, spec in raw.get("axes", {}).items():
        if name not in PARAMS or name == "k_L":
            raise StabilityError(f"{where}: unknown axis {name!r} (k_L is searched, not an "
                                 f"axis); known: {[p for p in PARAMS if p != 'k_L']}")
        axes[name] = _axis(name, spec, where)
    fixed = {}
    for name, v in raw.get("fixed", {}).items():
        if name not in PARAMS or name in axes:
            raise StabilityError(f"{where}: fixed {name!r} is unknown or also an axis")
        fixed[name] = float(v)
    k = g.get("k_L", {})
    unknown_k = set(k) - {"min", "max", "tol"}
    if unknown_k:
        raise StabilityError(f"{where}: k_L knows min, max, tol, not {sorted(unknown_k)} (the "
                             f"search finds every crossing; there is no scan to size)")
    modes = tuple(g.get("modes", MODES))
    if not modes or any(m not in MODES for m in modes):
        raise StabilityError(f"{where}: modes must be a subset of {MODES}")
    grid = Grid(name=g["name"], scheme=g["scheme"], description=g.get("description", ""),
                source=g.get("source", ""), axes=axes, k_min=float(k.get("min", 1.0)),
                k_max=float(k.get("max", 39.0)),
                tol=float(k.get("tol", 1e-6)), k_required=float(g.get("k_required", 20.0)),
                modes=modes, ts=float(g["ts"]) if "ts" in g else None, fixed=fixed,
                ranges=list(raw.get("ranges", [])), plot=dict(raw.get("plot", {})),
                nonlinear=dict(raw.get("nonlinear", {})), path=path)
    unknown_nl = set(grid.nonlinear) - {"samples", "seed"}
    if unknown_nl:
        raise StabilityError(f"{where}: [nonlinear] knows samples and seed, not {sorted(unknown_nl)}")
    if grid.nonlinear and int(grid.nonlinear.get("samples", 24)) < 1:
        raise StabilityError(f"{where}: [nonlinear] samples must be >= 1")
    for r in grid.ranges:
        if r.get("kind", "largest_stable") not in ("largest_stable", "smallest_stable"):
            raise StabilityError(f"{where}: range {r.get('name')!r}: kind must be "
                                 f"'largest_stable' or 'smallest_stable'")
        if r.get("param") not in axes:
            raise StabilityError(f"{where}: range {r.get('name')!r}: param must be an axis")
        for wk, wv in r.get("where", {}).items():
            if wk not in axes or not np.any(np.isclose(axes[wk], wv)):
                raise StabilityError(f"{where}: range {r.get('name')!r}: where {wk} = {wv} is "
                                     f"not a value of an axis")
    for key in ("x", "lines"):
        if key in grid.plot and grid.plot[key] not in axes:
            raise StabilityError(f"{where}: plot {key} = {grid.plot[key]!r} is not an axis")
    return grid


def grid_files() -> dict[str, Path]:
    out = {}
    for p in sorted(GRIDS_DIR.glob("*.toml")):
        try:
            name = tomllib.loads(p.read_text(encoding="utf-8"))["grid"]["name"]
        except (tomllib.TOMLDecodeError, UnicodeDecodeError, KeyError):
            continue
        out[name] = p
    return out


def find_grid(name_or_path: str) -> Grid:
    p = Path(name_or_path)
    if p.suffix == ".toml" and p.is_file():
        return load_grid(p)
    files = grid_files()
    if name_or_path not in files:
        raise StabilityError(f"unknown grid {name_or_path!r}; known: {sorted(files)}")
    return load_grid(files[name_or_path])


def configurations(grid: Grid) -> dict[str, np.ndarray]:
    names = list(grid.axes)
    combos = np.array(list(itertools.product(*grid.axes.values())), dtype=float)
    cfg = {n: combos[:, i] for i, n in enumerate(names)} if names else {}
    n = len(combos) if names else 1
    for k, v in grid.fixed.items():
        cfg[k] = np.full(n, v)
    return cfg


def evaluate(grid: Grid, engine: Engine | None = None, progress: bool = False,
             modes: tuple[str, ...] | None = None, prefix: str = "",
             cfg: Mapping[str, np.ndarray] | None = None) -> dict[str, np.ndarray]:
    """Every stability change in k_L and the margin at k_required of every configuration, per
    mode; the columns are ``<prefix><mode>.<quantity>`` beside the axis columns
    (``crossings``/``stable_intervals`` as JSON text); ``<prefix><mode>.wall_time_s`` holds
    the mode's time (one value)."""
    eng = engine or Engine(grid.scheme, ts=grid.ts)
    modes = modes or grid.modes
    cfg = dict(cfg) if cfg is not None else configurations(grid)
    n = len(next(iter(cfg.values()))) if cfg else 1
    cols: dict[str, np.ndarray] = {k: np.asarray(v).copy() for k, v in cfg.items()}
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n * len(modes), desc=f"{prefix}{grid.name}", unit="cfg")
    for mode in modes:
        t0 = time.perf_counter()
        res: dict[str, list[Any]] = {}
        for s in range(0, n, CHUNK):
            sub = {k: v[s:s + CHUNK] for k, v in cfg.items()}
            r = eng.critical_stiffness(sub, mode, grid.k_min, grid.k_max, tol=grid.tol)
            r["margin"] = eng.margin({**sub, "k_L": grid.k_required}, mode)
            r["crossings"] = [json.dumps(c) for c in r["crossings"]]
            r["stable_intervals"] = [json.dumps(c) for c in r["stable_intervals"]]
            for k, v in r.items():
                res.setdefault(k, []).append(v)
            if bar is not None:
                bar.update(len(sub[next(iter(sub))]) if sub else 1)
        for k, v in res.items():
            cols[f"{prefix}{mode}.{k}"] = np.concatenate([np.asarray(x) for x in v])
        cols[f"{prefix}{mode}.stable"] = cols[f"{prefix}{mode}.k_crit"] >= grid.k_required
        cols[f"{prefix}{mode}.wall_time_s"] = np.full(n, time.perf_counter() - t0)
    if bar is not None:
        bar.close()
    return cols


def largest_stable(cols: Mapping[str, np.ndarray], grid: Grid, r: Mapping[str, Any],
                   mode: str) -> float | None:
    """The largest value v of r['param'] with every configuration at param <= v (and the
    r['where'] values) stable; None when already the smallest value is not.  With
    r['kind'] = "smallest_stable": the smallest v with every configuration at param >= v
    stable."""
    sel = np.ones(len(cols[f"{mode}.stable"]), dtype=bool)
    for wk, wv in r.get("where", {}).items():
        sel &= np.isclose(cols[wk], wv)
    kind = r.get("kind", "largest_stable")
    values = np.sort(grid.axes[r["param"]])
    if kind == "smallest_stable":
        values = values[::-1]
    best = None
    for v in values:
        if kind == "smallest_stable":
            s = sel & (cols[r["param"]] >= v - 1e-12)
        else:
            s = sel & (cols[r["param"]] <= v + 1e-12)
        if not np.all(cols[f"{mode}.stable"][s]):
            break
        best = float(v)
    return best


def summarise(cols: Mapping[str, np.ndarray], grid: Grid,
              thesis_modes: Mapping[str, str] | None = None) -> dict[str, Any]:
    """Summary of ``cols``; ``thesis_modes`` maps a thesis-equation variant name to its column
    prefix+mode (e.g. ``thesis_eq.printed.continuous``), reported beside ours in every range."""
    thesis_modes = dict(thesis_modes or {})
    out: dict[str, Any] = {"configurations": len(cols[f"{grid.modes[0]}.k_crit"]),
                           "k_required": grid.k_required}
    for mode in grid.modes:
        k = cols[f"{mode}.k_crit"]
        out[f"{mode}.fraction_stable_to_k_required"] = float(np.mean(cols[f"{mode}.stable"]))
        out[f"{mode}.k_crit_min"] = float(k.min())
        out[f"{mode}.k_crit_median"] = float(np.median(k))
        out[f"{mode}.fraction_stable_whole_range"] = float(np.mean(cols[f"{mode}.stable_all"]))
        out[f"{mode}.nonmonotonic_configurations"] = int(np.sum(cols[f"{mode}.changes"] > 1))
        # stable at k_required itself but not on the whole of [k_min, k_required]: a window
        # of instability below the cut that a verdict at k_required alone does not show
        ok_req = margin_stable(cols[f"{mode}.margin"], mode)
        out[f"{mode}.window_below_k_required"] = int(np.sum(ok_req & ~cols[f"{mode}.stable"]))
        # stable again somewhere above the first unstable k_L (what a first-crossing search
        # reports wrongly when it brackets the later crossing)
        first_unstable = cols[f"{mode}.k_crit"] <= grid.k_min
        ch = cols[f"{mode}.changes"]
        out[f"{mode}.restabilising_configurations"] = int(np.sum(
            (ch >= 2) | (first_unstable & (ch >= 1))))
        out[f"{mode}.unresolved_configurations"] = int(np.sum(cols[f"{mode}.unresolved"]))
        out[f"{mode}.wall_time_s"] = float(cols[f"{mode}.wall_time_s"][0])
    # how each discrete-time effect moves the verdict: the hold alone (zoh vs continuous), the
    # firmware's filters on top (sampled vs zoh), both (sampled vs continuous)
    for a, b in (("continuous", "zoh"), ("zoh", "sampled"), ("continuous", "sampled")):
        if a in grid.modes and b in grid.modes:
            d = cols[f"{a}.k_crit"] - cols[f"{b}.k_crit"]
            out[f"k_crit_{a}_minus_{b}_max"] = float(d.max())
            out[f"k_crit_{a}_minus_{b}_median"] = float(np.median(d))
            out[f"verdict_disagreement_{a}_vs_{b}"] = float(
                np.mean(cols[f"{a}.stable"] != cols[f"{b}.stable"]))
            out[f"verdict_disagreement_{a}_vs_{b}_count"] = int(
                np.sum(cols[f"{a}.stable"] != cols[f"{b}.stable"]))
    ranges = []
    for r in grid.ranges:
        entry = {"name": r["name"], "param": r["param"], "where": r.get("where", {}),
                 "kind": r.get("kind", "largest_stable"),
                 "thesis": r.get("thesis"), "thesis_text": r.get("thesis_text", ""),
                 "grid_values": grid.axes[r["param"]].tolist()}
        sel = np.ones(len(cols[f"{grid.modes[0]}.k_crit"]), dtype=bool)
        for wk, wv in r.get("where", {}).items():
            sel &= np.isclose(cols[wk], wv)
        by_value = []
        for v in grid.axes[r["param"]]:
            s = sel & np.isclose(cols[r["param"]], v)
            row: dict[str, Any] = {"value": float(v)}
            for mode in [*grid.modes, *thesis_modes.values()]:
                row[f"{mode}.fraction_stable"] = float(np.mean(cols[f"{mode}.stable"][s]))
                row[f"{mode}.k_crit_worst"] = float(cols[f"{mode}.k_crit"][s].min())
            by_value.append(row)
        for mode in grid.modes:
            entry[mode] = largest_stable(cols, grid, r, mode)
        # the same range from the thesis' own matrices (orchestrator/analysis/thesis_matrices.py)
        entry["thesis_equations"] = {name: largest_stable(cols, grid, r, mode)
                                     for name, mode in thesis_modes.items()}
        entry["by_value"] = by_value
        ranges.append(entry)
    out["ranges"] = ranges
    if thesis_modes:
        out["thesis_equations"] = {
            name: {"fraction_stable_to_k_required": float(np.mean(cols[f"{mode}.stable"])),
                   "k_crit_min": float(cols[f"{mode}.k_crit"].min()),
                   "k_crit_median": float(np.median(cols[f"{mode}.k_crit"]))}
            for name, mode in thesis_modes.items()}
    return out


def _plot(cols: Mapping[str, np.ndarray], grid: Grid, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    x = grid.plot.get("x") or next(iter(grid.axes))
    lines = grid.plot.get("lines")
    xs = np.sort(grid.axes[x])
    ls_vals = np.sort(grid.axes[lines]) if lines else np.array([np.nan])
    written = []

    def worst(mode: str) -> np.ndarray:
        """min over all other axes of k_crit, shape (len(lines), len(x))."""
        w = np.full((len(ls_vals), len(xs)), np.nan)
        for i, lv in enumerate(ls_vals):
            for j, xv in enumerate(xs):
                s = np.isclose(cols[x], xv)
                if lines:
                    s &= np.isclose(cols[lines], lv)
                w[i, j] = cols[f"{mode}.k_crit"][s].min()
        return w

    fig, axs = plt.subplots(1, len(grid.modes), figsize=(5.5 * len(grid.modes), 4.2),
                            squeeze=False)
    worsts = {m: worst(m) for m in grid.modes}
    for ax, mode in zip(axs[0], grid.modes):
        for i, lv in enumerate(ls_vals):
            ax.plot(xs, worsts[mode][i], marker="o", ms=3,
                    label=f"{lines} = {lv:g}" if lines else None)
        ax.axhline(grid.k_required, color="k", ls=":", lw=1, label=f"k_L = {grid.k_required:g}")
        ax.set_ylim(0, grid.k_max * 1.05)
        ax.set_xlabel(x)
        ax.set_ylabel("critical k_L [N m/rad] (worst case over the other axes)")
        ax.set_title(f"{mode}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(f"{grid.name}: {grid.source}", fontsize=9)
    fig.tight_layout()
    p = out / "stability_map.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(p)

    if {"continuous", "sampled"} <= set(grid.modes):
        pairs = [(a, b) for a, b in (("continuous", "zoh"), ("zoh", "sampled"))
                 if a in grid.modes and b in grid.modes] or [("continuous", "sampled")]
        fig, axs = plt.subplots(1, len(pairs), figsize=(5.5 * len(pairs), 4.4), squeeze=False)
        for ax, (a, b) in zip(axs[0], pairs):
            dis = cols[f"{a}.stable"] != cols[f"{b}.stable"]
            ax.scatter(cols[f"{a}.k_crit"][~dis], cols[f"{b}.k_crit"][~dis], s=3, alpha=0.3,
                       color="tab:blue", label="same verdict at k_required")
            ax.scatter(cols[f"{a}.k_crit"][dis], cols[f"{b}.k_crit"][dis], s=6, alpha=0.8,
                       color="tab:red", label=f"verdicts differ ({int(dis.sum())})")
            ax.plot([grid.k_min, grid.k_max], [grid.k_min, grid.k_max], "k:", lw=1,
                    label="equal")
            ax.axhline(grid.k_required, color="grey", ls="--", lw=0.8)
            ax.axvline(grid.k_required, color="grey", ls="--", lw=0.8,
                       label=f"k_required = {grid.k_required:g}")
            ax.set_xlabel(f"critical k_L, {a} [N m/rad]")
            ax.set_ylabel(f"critical k_L, {b} [N m/rad]")
            ax.set_title({"zoh": "the 1-sample hold alone",
                          "sampled": "the firmware's filters on top"}[b] if a != "continuous"
                         or b == "zoh" else f"{a} vs {b}", fontsize=9)
            ax.legend(fontsize=7)
            ax.grid(alpha=0.3)
        fig.suptitle(f"{grid.name}: every configuration", fontsize=9)
        fig.tight_layout()
        p = out / "continuous_vs_sampled.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


def _plot_thesis_method(tm: Mapping[str, Any], grid: Grid, out: Path) -> Path:
    """Fig. 5.5 redone: worst-case critical k_L against the plotted parameter, per line value,
    by the thesis' method (extremes, printed equations; extremes, our model) beside the dense
    grid, with the k_vsm < 20 cut and the thesis' limits."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = tm["curves"]
    xs = np.asarray(curves["x_values"])
    lines = curves["line_values"]
    fig, axs = plt.subplots(1, max(1, len(lines)), figsize=(3.2 * max(1, len(lines)), 3.8),
                            squeeze=False, sharey=True)
    styles = {"thesis_printed_extremes": ("tab:red", "-",
                                          "thesis' method: printed Eq. 5.3, extremes"),
              "ours_extremes": ("tab:orange", "--", "thesis' method on our model (extremes)"),
              "ours_dense": ("tab:blue", "-", "dense grid, our model (continuous)")}
    split = curves.get("ours_dense_split", {})
    split_colors = plt.cm.viridis(np.linspace(0.15, 0.85, max(1, len(split))))
    for ax, (li, lv) in zip(axs[0], enumerate(lines)):
        for j, (v, c) in enumerate(split.items()):
            ax.plot(xs, np.asarray(c)[li], color=split_colors[j], lw=1.0, ls=":",
                    label=f"dense, worst case at {curves['dense_split_axis']} = {v}")
        for key, (color, ls, label) in styles.items():
            ax.plot(xs, np.asarray(curves[key])[li], color=color, ls=ls, marker="o", ms=3,
                    label=label)
        ax.axhline(grid.k_required, color="k", ls=":", lw=1,
                   label=f"cut k_vsm = {grid.k_required:g} (Table 5.1)")
        for r in grid.ranges:
            if r.get("thesis") is not None and r["param"] == curves["x"] \
                    and curves["lines"] in r.get("where", {}) \
                    and np.isclose(r["where"][curves["lines"]], lv) and len(r["where"]) == 1:
                ax.axvline(float(r["thesis"]), color="tab:green", lw=1.2,
                           label=f"thesis' limit {r['thesis']:g}")
        ax.set_title(f"{curves['lines']} = {lv:g}", fontsize=9)
        ax.set_xlabel(curves["x"])
        ax.set_ylim(0, grid.k_max * 1.05)
        ax.grid(alpha=0.3)
    axs[0][0].set_ylabel("worst-case critical k_L [N m/rad]")
    handles, labels = axs[0][0].get_legend_handles_labels()
    for ax in axs[0][1:]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=3 if len(lines) > 2 else 2, fontsize=7)
    fig.suptitle(f"{grid.name}: the thesis' method (Fig. 5.5) beside the dense grid",
                 fontsize=9)
    fig.tight_layout(rect=(0, 0.12 if len(lines) > 2 else 0.25, 1, 1))
    p = out / "thesis_method.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def extremes_grid(grid: Grid) -> Grid:
    """The thesis' reduction (section 5.1.1: "the extremes of each parameter are used"): every
    axis cut to its minimum and maximum, except the plotted one and the line axis (Fig. 5.5
    draws them) and the axes a range is read along."""
    keep = {grid.plot.get("x"), grid.plot.get("lines")} | {r["param"] for r in grid.ranges}
    axes = {k: (v if k in keep else np.unique([v.min(), v.max()]))
            for k, v in grid.axes.items()}
    return Grid(**{**grid.__dict__, "axes": axes, "name": grid.name + ".extremes"})


def _worst_curves(cols: Mapping[str, np.ndarray], grid: Grid, mode: str) -> list[list[float]]:
    x, lines = grid.plot.get("x") or next(iter(grid.axes)), grid.plot.get("lines")
    xs = np.sort(grid.axes[x])
    ls = np.sort(grid.axes[lines]) if lines else np.array([np.nan])
    out = []
    for lv in ls:
        row = []
        for xv in xs:
            sel = np.isclose(cols[x], xv) & (np.isclose(cols[lines], lv) if lines else True)
            row.append(float(cols[f"{mode}.k_crit"][sel].min()))
        out.append(row)
    return out


def thesis_method(grid: Grid, dense: Mapping[str, np.ndarray], dense_summary: Mapping[str, Any],
                  progress: bool = False) -> dict[str, Any]:
    """The thesis' own procedure beside the dense grid (module docstring): every range by the
    extremes-only grid with the thesis' printed equations, the other single-term readings and
    our model; the Fig. 5.5 curves; a sentence per range saying where the limit comes from."""
    ext = extremes_grid(grid)
    cols = evaluate(ext, Engine(grid.scheme, ts=grid.ts), progress=progress,
                    modes=("continuous",))
    readings = {}
    for v in variants():
        prefix = f"thesis_eq.{v.name}."
        cols.update(evaluate(ext, ThesisEngine(grid.scheme, v), progress=progress,
                             modes=("continuous",), prefix=prefix))
        readings[v.name] = f"{prefix}continuous"
    ranges = []
    dense_ranges = {r["name"]: r for r in dense_summary["ranges"]}
    for r in grid.ranges:
        entry: dict[str, Any] = {"name": r["name"], "thesis": r.get("thesis"),
                                 "thesis_text": r.get("thesis_text", ""),
                                 "extremes_ours": largest_stable(cols, ext, r, "continuous"),
                                 "extremes_readings": {name: largest_stable(cols, ext, r, m)
                                                       for name, m in readings.items()}}
        d = dense_ranges.get(r["name"], {})
        entry["dense"] = {m: d.get(m) for m in grid.modes}
        # which other parameter decides the limit: the same range with one more axis fixed
        # at each of its values (dense grid per mode; the thesis' extremes, printed equations)
        by_axis: dict[str, Any] = {}
        for ax in grid.axes:
            if ax == r["param"] or ax in r.get("where", {}):
                continue
            rows = []
            for v in np.sort(grid.axes[ax]):
                rr = {**r, "where": {**r.get("where", {}), ax: float(v)}}
                row = {"value": float(v),
                       **{f"dense.{m}": largest_stable(dense, grid, rr, m) for m in grid.modes}}
                if np.any(np.isclose(ext.axes[ax], v)):
                    row["extremes.printed_equations"] = largest_stable(
                        cols, ext, rr, readings[PRINTED.name])
                    row["extremes.ours"] = largest_stable(cols, ext, rr, "continuous")
                rows.append(row)
            by_axis[ax] = rows
        entry["by_axis"] = by_axis
        # the axis whose values change the dense continuous limit most
        spread = {ax: len({str(row["dense.continuous"]) for row in rows})
                  for ax, rows in by_axis.items()}
        decisive = max(spread, key=lambda a: spread[a]) if spread else None
        pr = entry["extremes_readings"].get(PRINTED.name)
        entry["explanation"] = (
            f"{r.get('thesis_text') or r['name']}: the thesis' method (extremes only, "
            f"printed Eq. 5.3/5.14, k_crit >= {grid.k_required:g}) gives {pr}; the same method "
            f"on our model gives {entry['extremes_ours']}; the dense grid gives "
            + ", ".join(f"{m} {entry['dense'][m]}" for m in grid.modes)
            + (f". Per value of {decisive} (dense, continuous): "
               + ", ".join(f"{row['value']:g} -> {row['dense.continuous']}"
                           for row in by_axis[decisive])
               if decisive and spread[decisive] > 1 else "")
            + ". None = already the smallest value of the box is unstable.")
        ranges.append(entry)
    x, lines = grid.plot.get("x") or next(iter(grid.axes)), grid.plot.get("lines")
    thesis_cols = {k[len(f"thesis_eq.{PRINTED.name}."):]: v for k, v in cols.items()
                   if k.startswith(f"thesis_eq.{PRINTED.name}.")}
    thesis_cols.update({k: v for k, v in cols.items() if k in ext.axes})
    curves = {"x": x, "lines": lines, "x_values": np.sort(grid.axes[x]).tolist(),
              "line_values": (np.sort(grid.axes[lines]).tolist() if lines else [None]),
              "thesis_printed_extremes": _worst_curves(thesis_cols, ext, "continuous"),
              "ours_extremes": _worst_curves(cols, ext, "continuous"),
              "ours_dense": _worst_curves(dense, grid, "continuous")}
    # the dense worst case split by the axis that moves it most (e.g. B_a: Fig. 5.5 draws the
    # admittance settings separately)
    others = [a for a in grid.axes if a not in (x, lines)]
    best, best_spread, split = None, -1.0, {}
    for ax in others:
        per = {}
        for v in np.sort(grid.axes[ax]):
            sel = np.isclose(dense[ax], v)
            per[float(v)] = _worst_curves({k: val[sel] for k, val in dense.items()
                                           if np.ndim(val) == 1 and len(val) == len(sel)},
                                          grid, "continuous")
        spread = float(np.ptp([np.mean(c) for c in per.values()]))
        if spread > best_spread:
            best, best_spread, split = ax, spread, per
    curves["dense_split_axis"] = best
    curves["ours_dense_split"] = {f"{v:g}": c for v, c in split.items()}
    return {"extremes_axes": {k: v.tolist() for k, v in ext.axes.items()},
            "configurations": ext.size, "k_cut": grid.k_required, "ranges": ranges,
            "curves": curves,
            "note": "curves: worst case (minimum over the other axes) of the critical k_L per "
                    "(line value, x value); 'thesis_printed_extremes' is Fig. 5.5 as the "
                    "thesis' equations give it, 'ours_dense' the same curve over the dense "
                    "grid. A limit of Table 5.1/5.3 is the largest x whose worst case stays "
                    f"above the cut k_vsm = {grid.k_required:g} for every smaller x."}


def nonlinear_confirmation_status() -> dict[str, Any]:
    """Whether the time-domain confirmation can run: it needs the plant and arm FMUs and an
    exoskeleton controller FMU (firmware/controllers/<Controller>/manifest.toml, built into
    build/fmus/fmi2)."""
    from orchestrator.common.paths import FMU_DIR

    manifests = sorted((REPO_ROOT / "firmware" / "controllers").glob("*/manifest.toml"))
    built = [m.parent.name for m in manifests
             if (FMU_DIR / "fmi2" / f"{m.parent.name}.fmu").is_file()]
    if built:
        return {"status": "available", "controllers": built}
    return {"status": "not run",
            "missing": "no exoskeleton controller FMU: firmware/controllers/ has no manifest"
                       if not manifests else
                       f"controller FMU(s) {[m.parent.name for m in manifests]} not built "
                       f"(exo build fmus)",
            "needs": "plant (ExoskeletonPlant) + arm (HumanArm, arm_model 2) + controller FMU "
                     "(exo_controller_step in engineering units, parameters M_a, B_a, G_a, "
                     "advantage, tau_pay_init, payload_gain, vsm_c1..c3)"}


def thesis_reproduction(grid: Grid) -> dict[str, Any]:
    """Why the thesis' ranges do not come out: the low-level loop alone (plant + Appendix B
    GS-LQR, no human, no admittance) at the grid's payloads and k_L = k_required, for the
    printed and the physical reading of Eq. 5.3/5.14 (orchestrator/analysis/thesis_matrices.py)."""
    Ms = np.sort(grid.axes["M"]) if "M" in grid.axes else np.array([grid.fixed.get("M", 0.0)])
    y_max = Engine(grid.scheme, ts=grid.ts).gains.y_max   # the gain set's own domain
    ks = np.unique([2.0, 5.0, 10.0, 15.0, grid.k_required, min(y_max, grid.k_max), grid.k_max])
    out: dict[str, Any] = {"k_L": ks.tolist(), "M": Ms.tolist(), "low_level_alone_max_real": {}}
    for v in (PRINTED, PHYSICAL):
        m = low_level_margin(grid.scheme, Ms[:, None], ks[None, :], v)
        out["low_level_alone_max_real"][v.name] = m.tolist()
    out["note"] = (
        "low_level_alone_max_real[variant][i][j]: max real part [1/s] of the plant + GS-LQR "
        "loop without human and admittance at M[i], k_L[j]. Where it is >= 0 at "
        "k_L = k_required, no admittance setting makes the coupled loop stable up to "
        "k_required for the weakest arm of the box (m_h, b_h, k_h at their minima hardly "
        "change the loop), so the thesis' 'stable for k_vsm < 20' cannot hold there, with "
        "either reading of the thesis' matrices. thesis_equations in each range: the same "
        "range computed from the thesis' Eq. 5.3/5.14 as printed and in single-term "
        "readings (thesis_matrices.variants()); 'physical' equals our continuous model.")
    return out


def seed_comparison(metrics: Mapping[str, Any], grid: Grid) -> list[dict[str, Any]]:
    """Each thesis value of the grid's ranges (Tables 5.1/5.3) beside ours: the dense grid per
    mode, and the thesis' method (extremes) on the printed equations and on our model."""
    tm = {r["name"]: r for r in metrics["thesis_method"]["ranges"]}
    rows = []
    for r in metrics["ranges"]:
        t = tm.get(r["name"], {})
        rows.append({"name": r["name"], "thesis_text": r["thesis_text"], "thesis": r["thesis"],
                     **{f"dense.{m}": r.get(m) for m in grid.modes},
                     "extremes.printed_equations":
                         t.get("extremes_readings", {}).get(PRINTED.name),
                     "extremes.ours": t.get("extremes_ours"),
                     "explanation": t.get("explanation", "")})
    return rows


def run_grid(name: str, out: Path | None = None, progress: bool = True,
             thesis_variants: list[Any] | None = None, nonlinear: bool = True,
             workers: int | None = None) -> dict[str, Any]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from orchestrator.common.results import tool_versions

    if thesis_variants is None:
        # on the dense grid: the literal print and the physical reading (= our continuous
        # model, a check); every reading runs on the thesis' extremes (thesis_method)
        thesis_variants = [PRINTED, PHYSICAL]
    grid = find_grid(name)
    out = out or BUILD_DIR / "grids" / grid.name
    out.mkdir(parents=True, exist_ok=True)
    eng = Engine(grid.scheme, ts=grid.ts)
    t0 = time.perf_counter()
    cols = evaluate(grid, eng, progress=progress)
    wall = time.perf_counter() - t0
    thesis_modes = {}
    for v in thesis_variants:
        prefix = f"thesis_eq.{v.name}."
        cols.update(evaluate(grid, ThesisEngine(grid.scheme, v), progress=progress,
                             modes=("continuous",), prefix=prefix))
        thesis_modes[v.name] = f"{prefix}continuous"
    config = {"grid": grid.name, "file": str(grid.path), "scheme": grid.scheme,
              "source": grid.source, "axes": {k: v.tolist() for k, v in grid.axes.items()},
              "fixed": grid.fixed, "k_L_search": {
                  "min": grid.k_min, "max": grid.k_max, "tol": grid.tol,
                  "method": "every crossing: continuous exact polynomial guardians (a_0, "
                            "Hurwitz Delta_{n-1}); zoh/sampled certified Chebyshev "
                            "interpolant of the characteristic polynomial + Schur-Cohn "
                            "(stability.stability_intervals)"},
              "controller": eng.c.__dict__, "gainset": eng.gains.name,
              # the scheduling domain as the gain-set file gives it (clamped beyond)
              "gainset_domain": {"x_min": eng.gains.x_min, "x_max": eng.gains.x_max,
                                 "y_min": eng.gains.y_min, "y_max": eng.gains.y_max},
              "plant_fmu": str(eng.plant.path), "tools": tool_versions()}
    table = pa.table({k: np.asarray(v) for k, v in cols.items()})
    table = table.replace_schema_metadata({"exo.config": json.dumps(config)})
    pq.write_table(table, out / "grid.parquet")
    metrics = summarise(cols, grid, thesis_modes)
    metrics["thesis_reproduction"] = thesis_reproduction(grid)
    metrics["thesis_method"] = thesis_method(grid, cols, metrics, progress=progress)
    metrics["seed_comparison"] = seed_comparison(metrics, grid)
    metrics["wall_time_s"] = wall
    n_cfg = metrics["configurations"]
    # configurations (each with every mode's complete k_L search) per second of our engine
    metrics["configurations_per_second"] = n_cfg / wall if wall > 0 else 0.0
    metrics["configurations_per_second_by_mode"] = {
        m: n_cfg / metrics[f"{m}.wall_time_s"] for m in grid.modes
        if metrics[f"{m}.wall_time_s"] > 0}
    status = nonlinear_confirmation_status()
    if grid.nonlinear and nonlinear and status["status"] == "available" \
            and grid.scheme in CONFIRM_SCHEMES:
        metrics["nonlinear_confirmation"] = confirm(
            grid.scheme, configurations(grid), out / "nonlinear",
            samples=int(grid.nonlinear.get("samples", 24)),
            seed=int(grid.nonlinear.get("seed", 1)), workers=workers, progress=progress,
            ts=grid.ts)
    else:
        status["status"] = "not run"
        status["reason"] = ("no [nonlinear] table in the grid file" if not grid.nonlinear else
                            "disabled" if not nonlinear else
                            f"scheme {grid.scheme} not supported (only {CONFIRM_SCHEMES})"
                            if grid.scheme not in CONFIRM_SCHEMES else
                            status.get("missing", ""))
        metrics["nonlinear_confirmation"] = status
    plots = _plot(cols, grid, out)
    plots.append(_plot_thesis_method(metrics["thesis_method"], grid, out))
    (out / "metrics.json").write_text(json.dumps({"metrics": metrics, "config": config},
                                                 indent=2, default=float))
    return {"out": out, "metrics": metrics, "plots": plots}
