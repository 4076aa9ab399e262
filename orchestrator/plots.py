"""Figures.  Matplotlib with the non-interactive Agg backend (works headless)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def section_3_2_3(path: Path, panels: Sequence[tuple[str, Mapping[str, np.ndarray]]]) -> Path:
    """The four verification experiments (thesis Fig. 3.8): link angle over time, Model
    Exchange (CVode) and Co-Simulation (embedded Dormand-Prince) overlaid, each solver in the
    same colour in every panel."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), constrained_layout=True)
    for ax, (title, runs) in zip(axes.flat, panels, strict=False):
        if "me" in runs:
            ax.plot(runs["me"]["time"], runs["me"]["theta_p"], color="tab:blue",
                    label="Model Exchange (CVode)")
        if "cs" in runs:
            ax.plot(runs["cs"]["time"], runs["cs"]["theta_p"], "--", color="tab:orange",
                    label="Co-Simulation (DOPRI5)")
        ax.set_title(title)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(r"$\theta_p$ [rad]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("ExoskeletonPlant FMU: model verification experiments (thesis section 3.2.3)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
