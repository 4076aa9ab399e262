"""Scenario figures: one PNG per ``[[plots]]`` entry, panels stacked over a shared time axis
as in the seeds' figures (e.g. thesis Fig. 4.10: reference and position above, error below).

A plot::

    [[plots]]
    file = "fig_4_10.png"                       # PNG name (required)
    title = "..."                               # default: the scenario title
    faults = ["ctl.faults"]                     # series whose first non-zero sample marks a
                                                # latched fault (default: every recorded
                                                # "*.faults"; [] for none)
    panels = [ ... ]                            # one table per panel (required)

A panel::

    { y = ["ctl.theta_ref", "plant.theta_p"],   # expressions (orchestrator.scenarios.definition.evaluate)
      labels = ["reference", "position"],       # legend entries (default: the expressions)
      ylabel = "angle [rad]",
      hlines = [0.708, { y = 1.283, label = "-3 dB" }],  # guides, each with a legend entry
      metrics = ["mae_rad"],                    # metrics whose seed and requirement are drawn
                                                # (default: every metric computed on one of
                                                # this panel's y expressions; [] for none)
      mask = true,                              # draw a series only where the mask of the
                                                # metric computed on it holds (default true)
      split = true,                             # a curve whose range is > 10x the others' is
                                                # drawn on its own (right) axis (default true)
      ylim = [0, 2], xlim = [0, 50] }

    { chirp_gain = "bandwidth_rad_s" }          # instead of y: the chirp metric's reading per
                                                # cycle - the gain (half peak-to-peak / A) and
                                                # the maximum position / A (the thesis'),
                                                # with the -3 dB level and the metric's marks

What a reviewer reads at a glance:

- one colour per signal: the same expression has the same colour in every panel and every
  figure of a scenario (guides are black/grey, requirements red, faults red shading);
- a metric drawn on its panel: the seed's value as a dotted black line over the metric's window
  with its tolerance as a grey band (or the seed's bound as a dotted line), the requirement as a
  red dash-dot line, ours as a thin line in the signal's colour; for ``mean_abs``, ``rms`` and
  ``max_abs`` metrics (sizes of a signed signal) the levels are drawn at +-value; for a chirp
  bandwidth, vertical lines at the instants where the chirp passes the frequencies;
- a latched fault: a red span from the first non-zero sample of the fault series to the end,
  with the fault code and time in the legend;
- a diverging run does not flatten the stable ones: it moves to a right-hand axis.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.scenarios.definition import MetricSpec, Scenario, evaluate
from orchestrator.scenarios.evaluation import chirp_reference, metric_samples

SPLIT_RATIO = 10.0
_SIZE_KINDS = ("mean_abs", "rms", "max_abs")


@functools.cache
def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, imported at the first figure: loading a scenario
    (check_plot) does not pull in matplotlib."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


@functools.cache
def _palette() -> list[Any]:
    """Signal colours: tab10 without its red (red is kept for requirements and faults), then
    tab20b."""
    import matplotlib

    return [matplotlib.colormaps["tab10"](k) for k in range(10) if k != 3] + \
        [matplotlib.colormaps["tab20b"](k) for k in range(0, 20, 2)]


def colour_map(sc: Scenario) -> dict[str, Any]:
    """One colour per plotted expression, the same in every panel and figure of a scenario:
    assigned in order of first appearance over all figures."""
    colours: dict[str, Any] = {}
    palette = _palette()
    by_key = {m.key: m for m in sc.metrics}
    for spec in sc.plots:
        for panel in spec["panels"]:
            ys = panel.get("y", [])
            if "chirp_gain" in panel and panel["chirp_gain"] in by_key:
                ys = [by_key[panel["chirp_gain"]].expr]
            for y in ys:
                if str(y) not in colours:
                    colours[str(y)] = palette[len(colours) % len(palette)]
    return colours


def _fault_series(spec: Mapping[str, Any], ns: Mapping[str, np.ndarray]) -> list[str]:
    if "faults" in spec:
        return [str(f) for f in spec["faults"]]
    return sorted(k for k in ns if k.endswith(".faults"))


def fault_latch(t: np.ndarray, faults: np.ndarray) -> tuple[float, int] | None:
    """(time, code) of the first non-zero sample of a fault series, or None."""
    nz = np.nonzero(np.nan_to_num(np.asarray(faults, dtype=float)) != 0.0)[0]
    if not len(nz):
        return None
    return float(t[nz[0]]), round(float(faults[nz[0]]))


def split_curves(curves: Sequence[np.ndarray], ratio: float = SPLIT_RATIO) -> int | None:
    """The index of the one curve whose finite range is more than ``ratio`` times the largest
    range of all the others (a diverging run beside stable ones), or None."""
    ranges = []
    for c in curves:
        f = c[np.isfinite(c)]
        ranges.append(float(f.max() - f.min()) if f.size else 0.0)
    if len(ranges) < 2:
        return None
    k = int(np.argmax(ranges))
    rest = max(r for j, r in enumerate(ranges) if j != k)
    if ranges[k] > ratio * max(rest, 1e-12) and ranges[k] > 0.0:
        return k
    return None


def _robust_ylim(ax: Any, curves: list[np.ndarray]) -> None:
    """Keep a few extreme samples (e.g. a ratio near a zero denominator at the start) from
    squashing a panel: when the full range is much wider than the 0.5-99.5 % range, limit
    the axis to the latter (with a margin); the data are plotted unchanged."""
    finite = [c[np.isfinite(c)] for c in curves]
    data = np.concatenate(finite) if finite else np.array([])
    if data.size < 10:
        return
    lo, hi = np.percentile(data, [0.5, 99.5])
    full = float(data.max() - data.min())
    core = float(hi - lo)
    if core > 0.0 and full > 20.0 * core:
        pad = 0.1 * core
        ax.set_ylim(lo - pad, hi + pad)


def _metric_window(spec: MetricSpec, t: np.ndarray) -> tuple[float, float]:
    return max(float(t[0]), spec.after), min(float(t[-1]), spec.until)


def _chirp_time(sig: Mapping[str, Any], w: float) -> float | None:
    """The instant at which a chirp of orchestrator/cosim/signals.py passes ``w`` rad/s."""
    f, f0, f1 = w / (2.0 * math.pi), float(sig["f0"]), float(sig["f1"])
    dur, t0 = float(sig["duration"]), float(sig.get("start_time", 0.0))
    if not min(f0, f1) <= f <= max(f0, f1) or f0 == f1:
        return None
    if str(sig.get("method", "linear")) == "linear":
        return t0 + dur * (f - f0) / (f1 - f0)
    return t0 + dur * math.log(f / f0) / math.log(f1 / f0)


def _draw_metric(ax: Any, spec: MetricSpec, t: np.ndarray, colour: Any,
                 chirp: Mapping[str, Any] | None, values: Mapping[str, float | None]) -> None:
    """The seed's value (or bound) with its tolerance, the requirement and ours (``values``:
    our metrics by key)."""
    ours = values.get(spec.key)
    if spec.kind == "chirp_bandwidth":
        if chirp is None:
            return
        marks = []
        bound = values.get(f"{spec.key}_bound_rad_s")
        status = values.get(f"{spec.key}_status")
        if ours is not None and math.isfinite(ours):
            marks.append((ours, colour, "-", f"ours {spec.key} = {ours:.3g} rad/s"))
        elif bound is not None and math.isfinite(bound) and spec.read == "-3dB":
            rel = ">" if status == 0.0 else "<"
            what = "not reached" if status == 0.0 else "below the chirp start"
            label = f"ours {spec.key}: {what}, {rel} {bound:.3g} rad/s"
            marks.append((bound, colour, "--", label))
        if spec.seed is not None:
            marks.append((spec.seed, "k", ":", f"seed {spec.key} = {spec.seed:g} rad/s"))
        for side in ("above", "below"):
            if side in spec.agree:
                rel = ">" if side == "above" else "<"
                marks.append((spec.agree[side], "k", ":",
                              f"seed: {spec.key} {rel} {spec.agree[side]:g} rad/s"))
        if spec.requirement is not None:
            r = spec.requirement
            marks.append((float(r["value"]), "tab:red", "-.",
                          f"requirement {spec.key} {r['relation']} {r['value']:g} rad/s"))
        for w, c, ls, label in marks:
            tw = _chirp_time(chirp, w)
            if tw is not None and t[0] <= tw <= t[-1]:
                ax.axvline(tw, color=c, linestyle=ls, linewidth=1.1,
                           label=f"{label} (chirp at {tw:.1f} s)")
        return
    a, b = _metric_window(spec, t)
    if not a < b:
        return
    if spec.kind == "final":      # a value at the window's end: drawn over its last tenth
        a = b - 0.1 * (b - a)
    signs = (1.0, -1.0) if spec.kind in _SIZE_KINDS else (1.0,)
    what = {"mean_abs": "mean |.|", "rms": "rms", "max_abs": "max |.|", "mean": "mean",
            "final": "final"}[spec.kind]
    scale = spec.scale
    for n, sgn in enumerate(signs):
        first = n == 0
        pm = "+-" if len(signs) == 2 else ""
        if spec.seed is not None:
            s = sgn * spec.seed / scale
            ax.hlines(s, a, b, colors="k", linestyles=":", linewidth=1.2,
                      label=f"seed {spec.key}: {what} {pm}{spec.seed:g} {spec.unit}".rstrip()
                      if first else None)
            tol = max(spec.agree.get("abs", 0.0), spec.agree.get("rel", 0.0) * abs(spec.seed))
            if "abs" in spec.agree or "rel" in spec.agree:
                ax.fill_between([a, b], s - tol / scale, s + tol / scale, color="0.5",
                                alpha=0.2, linewidth=0,
                                label=f"seed {spec.key}: tolerance +-{tol:g}" if first
                                else None)
        for side in ("above", "below"):
            if side in spec.agree:
                ax.hlines(sgn * spec.agree[side] / scale, a, b, colors="k", linestyles=":",
                          linewidth=1.2, label=(f"seed {spec.key}: {what} "
                                                f"{'>' if side == 'above' else '<'} "
                                                f"{spec.agree[side]:g}") if first else None)
        if spec.requirement is not None:
            r = spec.requirement
            mag = bool(r.get("magnitude"))
            rsigns = (1.0, -1.0) if mag and spec.kind not in _SIZE_KINDS else (sgn,)
            for m, rs in enumerate(rsigns):
                ax.hlines(rs * float(r["value"]) / scale, a, b, colors="tab:red",
                          linestyles="-.", linewidth=1.1,
                          label=(f"requirement {spec.key}: {'|.| ' if mag else ''}"
                                 f"{r['relation']} {r['value']:g} {spec.unit}".rstrip())
                          if first and m == 0 else None)
        if ours is not None and math.isfinite(ours):
            ax.hlines(sgn * ours / scale, a, b, colors=[colour], linestyles="-", linewidth=0.8,
                      alpha=0.8, label=f"ours {spec.key}: {what} {pm}{ours:.3g} {spec.unit}"
                      .rstrip() if first else None)


def _draw_latches(ax: Any, t: np.ndarray, latches: Sequence[tuple[str, float, int]]) -> None:
    for f, tl, code in latches:
        ax.axvspan(tl, float(t[-1]), color="tab:red", alpha=0.10, linewidth=0,
                   label=f"fault latched: {f} = {code} (0x{code:X}) at {tl:.3g} s")
        ax.axvline(tl, color="tab:red", linewidth=0.9, alpha=0.6)


def _legend(ax: Any, extra: Any = None) -> None:
    handles, lbls = ax.get_legend_handles_labels()
    if extra is not None:
        h2, l2 = extra.get_legend_handles_labels()
        handles, lbls = handles + h2, lbls + l2
    # outside the axes, so that guides and fault marks never hide the data
    ax.legend(handles, lbls, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7,
              borderaxespad=0.0)


def _chirp_gain_panel(ax: Any, spec: MetricSpec, ns: Mapping[str, np.ndarray],
                      colours: Mapping[str, Any], values: Mapping[str, float],
                      signals: Mapping[str, Mapping[str, Any]],
                      latches: Sequence[tuple[str, float, int]]) -> None:
    """The chirp reading per cycle, on the samples the metric reads (its window and mask)."""
    from orchestrator.scenarios import metrics as mt

    t = ns["time"]
    sig = signals.get(str(spec.signal))
    if sig is None:
        ax.text(0.5, 0.5, f"chirp signal {spec.signal} not known", transform=ax.transAxes)
        return
    y, sel, _ = metric_samples(spec, ns)
    ref = chirp_reference(spec, ns, sig)
    chirp = mt.Chirp.of_signal(sig)
    amp = chirp.amplitude
    cyc = mt.chirp_cycles(t[sel], y[sel], ref[sel], chirp)
    colour = colours.get(spec.expr, "k")
    ax.plot(cyc["time"], cyc["amplitude"] / amp, color=colour, linewidth=1.2,
            label="gain per cycle: half peak-to-peak / A")
    ax.plot(cyc["time"], cyc["peak"] / amp, color=colour, linewidth=0.8, linestyle="--",
            alpha=0.7, label="maximum position above the bias / A (the thesis' reading)")
    ax.axhline(10.0 ** (-3.0 / 20.0), color="0.3", linestyle="--", linewidth=0.8,
               label="-3 dB (0.708)")
    ax.axhline(1.0, color="0.6", linestyle=":", linewidth=0.8, label="gain 1")
    _draw_metric(ax, spec, t, colour, sig, values)
    _draw_latches(ax, t, latches)
    ax.set_ylabel(f"{spec.key}: response / A")
    ax.grid(True, alpha=0.3)
    _legend(ax)


def plot_scenario(sc: Scenario, ns: Mapping[str, np.ndarray], out: Path,
                  values: Mapping[str, float] | None = None,
                  signals: Mapping[str, Mapping[str, Any]] | None = None) -> list[Path]:
    """Write the scenario's figures into ``out``; ``values`` (our metrics) and ``signals``
    (the signal specs, for chirp instants) add ours and the chirp marks to the guides."""
    from orchestrator.common.results import output_file

    paths = []
    for name, fig in scenario_figures(sc, ns, values, signals):
        try:
            path = output_file(out, name)
        except BaseException:
            _pyplot().close(fig)
            raise
        fig.savefig(path, dpi=100)
        _pyplot().close(fig)
        paths.append(path)
    return paths


def scenario_figures(sc: Scenario, ns: Mapping[str, np.ndarray],
                     values: Mapping[str, float] | None = None,
                     signals: Mapping[str, Mapping[str, Any]] | None = None
                     ) -> list[tuple[str, Any]]:
    """The (file name, matplotlib figure) of every ``[[plots]]`` entry, not yet saved."""

    values = values or {}
    signals = signals or {}
    colours = colour_map(sc)
    by_expr: dict[str, list[MetricSpec]] = {}
    for m in sc.metrics:
        by_expr.setdefault(m.expr, []).append(m)
    by_key = {m.key: m for m in sc.metrics}
    figures = []
    t = ns["time"]
    for spec in sc.plots:
        panels = spec["panels"]
        latches = []
        for f in _fault_series(spec, ns):
            latch = fault_latch(t, evaluate(f, ns))
            if latch is not None:
                latches.append((f, *latch))
        fig, axes = _pyplot().subplots(len(panels), 1, figsize=(13, 2.6 * len(panels) + 0.8),
                                       sharex=True, constrained_layout=True, squeeze=False)
        for ax, panel in zip(axes[:, 0], panels, strict=True):
            if "chirp_gain" in panel:
                _chirp_gain_panel(ax, by_key[str(panel["chirp_gain"])], ns, colours, values,
                                  signals, latches)
                continue
            labels = [str(x) for x in panel.get("labels", panel["y"])]
            exprs = [str(y) for y in panel["y"]]
            curves, names = [], []
            for expr, label in zip(exprs, labels, strict=True):
                y = np.asarray(evaluate(expr, ns), dtype=float)
                masked = [m for m in by_expr.get(expr, []) if m.mask]
                if panel.get("mask", True) and masked:
                    keep = evaluate(masked[0].mask, ns) > 0.5   # type: ignore[arg-type]
                    y = np.where(keep, y, np.nan)
                    label = f"{label} (where {masked[0].mask})"
                curves.append(y)
                names.append(label)
            k_split = split_curves(curves) if panel.get("split", True) else None
            right = None
            for j, (expr, y, label) in enumerate(zip(exprs, curves, names, strict=True)):
                target = ax
                if j == k_split:
                    right = ax.twinx()
                    target = right
                    label = f"{label} (right axis: range > {SPLIT_RATIO:g}x the others')"
                target.plot(t, y, label=label, linewidth=1.0, color=colours[expr])
            stable = [c for j, c in enumerate(curves) if j != k_split]
            if "ylim" in panel:
                ax.set_ylim(*panel["ylim"])
            else:
                _robust_ylim(ax, stable)
            for h in panel.get("hlines", []):
                hy = float(h["y"]) if isinstance(h, dict) else float(h)
                hl = (h.get("label") if isinstance(h, dict) else None) or f"guide y = {hy:g}"
                ax.axhline(hy, color="0.3", linestyle="--", linewidth=0.8, label=hl)
            drawn = panel.get("metrics")
            mspecs = ([by_key[str(k)] for k in drawn] if drawn is not None
                      else [m for e in exprs for m in by_expr.get(e, [])])
            for m in mspecs:
                colour = colours.get(m.expr, "k")
                ax_m = right if (k_split is not None and m.expr == exprs[k_split]) else ax
                chirp = signals.get(str(m.signal)) if m.signal else None
                _draw_metric(ax_m, m, t, colour, chirp, values)
            _draw_latches(ax, t, latches)
            if "xlim" in panel:
                ax.set_xlim(*panel["xlim"])
            ax.set_ylabel(str(panel.get("ylabel", "")))
            ax.grid(True, alpha=0.3)
            _legend(ax, right)
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(str(spec.get("title", sc.title)), fontsize=10)
        figures.append((str(spec["file"]), fig))
    return figures
