"""Scenario figures: one PNG per ``[[plots]]`` entry, panels stacked over a shared time axis
as in the seeds' figures (e.g. thesis Fig. 4.10: reference and position above, error below).

A panel::

    { y = ["ctl.theta_ref", "plant.theta_p"],   # expressions (orchestrator.scenario.evaluate)
      labels = ["reference", "position"],       # legend entries (default: the expressions)
      ylabel = "angle [rad]",
      hlines = [0.708],                         # dashed horizontal guides (e.g. -3 dB level)
      xlim = [0, 50] }
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

if TYPE_CHECKING:
    from orchestrator.scenario import Scenario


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


def plot_scenario(sc: Scenario, ns: Mapping[str, np.ndarray], out: Path) -> list[Path]:
    from orchestrator.scenario import evaluate

    paths = []
    t = ns["time"]
    for spec in sc.plots:
        panels = spec["panels"]
        fig, axes = plt.subplots(len(panels), 1, figsize=(9, 2.4 * len(panels) + 0.8),
                                 sharex=True, constrained_layout=True, squeeze=False)
        for ax, panel in zip(axes[:, 0], panels, strict=True):
            labels = panel.get("labels", panel["y"])
            curves = []
            for expr, label in zip(panel["y"], labels, strict=False):
                y = np.asarray(evaluate(str(expr), ns), dtype=float)
                curves.append(y)
                ax.plot(t, y, label=str(label), linewidth=1.0)
            if "ylim" in panel:
                ax.set_ylim(*panel["ylim"])
            else:
                _robust_ylim(ax, curves)
            for h in panel.get("hlines", []):
                ax.axhline(float(h), color="k", linestyle="--", linewidth=0.8)
            if "xlim" in panel:
                ax.set_xlim(*panel["xlim"])
            ax.set_ylabel(str(panel.get("ylabel", "")))
            ax.grid(True, alpha=0.3)
            ax.legend(loc="best", fontsize=8)
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(str(spec.get("title", sc.title)), fontsize=10)
        path = out / str(spec["file"])
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths
