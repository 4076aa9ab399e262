"""Signal metrics used by experiments and scenarios."""

from __future__ import annotations

import numpy as np


def oscillation_frequency(t: np.ndarray, y: np.ndarray, settle_fraction: float = 0.5) -> float:
    """Mean frequency (Hz) of an oscillation from its zero crossings about the final value.

    The final value is the mean of the last ``settle_fraction`` of the record; crossings
    are interpolated linearly.  NaN when fewer than two upward crossings exist.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    tail = y[int(len(y) * (1.0 - settle_fraction)):]
    d = y - (tail.mean() if len(tail) else 0.0)
    idx = np.nonzero((d[:-1] < 0.0) & (d[1:] >= 0.0))[0]   # upward crossings
    if len(idx) < 2:
        return float("nan")
    tc = t[idx] - d[idx] * (t[idx + 1] - t[idx]) / (d[idx + 1] - d[idx])
    return float((len(tc) - 1) / (tc[-1] - tc[0]))


def mean_abs_error(t: np.ndarray, y: np.ndarray, ref: np.ndarray, after: float = 0.0) -> float:
    """Mean absolute error of ``y`` against ``ref`` for ``t >= after``."""
    mask = np.asarray(t) >= after
    return float(np.mean(np.abs(np.asarray(y)[mask] - np.asarray(ref)[mask])))
