"""Signal metrics used by experiments and scenarios."""

from __future__ import annotations

import itertools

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


def window(t: np.ndarray, after: float = -np.inf, until: float = np.inf) -> np.ndarray:
    """Boolean mask of the samples with ``after <= t <= until``."""
    tt = np.asarray(t, dtype=float)
    return (tt >= after) & (tt <= until)


def chirp_frequency(t: np.ndarray, f0: float, f1: float, duration: float,
                    start_time: float = 0.0, method: str = "linear") -> np.ndarray:
    """Instantaneous frequency (Hz) of the chirp sources of orchestrator/signals.py."""
    tau = np.clip(np.asarray(t, dtype=float) - start_time, 0.0, duration)
    if method == "linear":
        return f0 + (f1 - f0) * tau / duration
    return f0 * (f1 / f0) ** (tau / duration)


def chirp_bandwidth(t: np.ndarray, y: np.ndarray, reference: np.ndarray, bias: float,
                    amplitude: float, f0: float, f1: float, duration: float,
                    start_time: float = 0.0, method: str = "linear",
                    level: float = 10.0 ** (-3.0 / 20.0)) -> dict[str, float]:
    """-3 dB bandwidth from a chirp tracking run, as thesis section 4.3 reads it off its
    Figs. 4.8, 4.12 and 4.13.

    The reference is ``bias + amplitude sin(phi(t))``; every cycle of the reference (between
    its upward crossings of ``bias``) gives one "maximum position", ``max(y) - bias`` over the
    cycle. The bandwidth is the instantaneous chirp frequency (rad/s) of the first cycle whose
    maximum falls below ``level * amplitude`` (-3 dB: 0.708 of 1 rad). When no cycle falls below
    it, the thesis takes the frequency of the cycle with the smallest maximum ("the maximum
    position does not go below 0.708 rad, therefore the bandwidth will be considered as the
    frequency at 33 seconds"); ``below_3db`` says which rule applied. When even the smallest
    maximum reaches the full ``amplitude`` (to 0.1 %) (no attenuation anywhere) that rule would pick noise;
    the loop then followed to the end of the chirp and the bandwidth is reported as the chirp's
    end frequency, a lower bound (``at_least`` = 1; the thesis' "more than 2 pi rad/s" of
    section 4.2). Cycles are taken at their peak time; the last, incomplete cycle is ignored.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    r = np.asarray(reference, dtype=float) - bias
    up = np.nonzero((r[:-1] < 0.0) & (r[1:] >= 0.0))[0] + 1
    up = up[t[up] >= start_time]
    if len(up) < 2:
        return {"bandwidth_rad_s": float("nan"), "below_3db": float("nan"),
                "min_peak_rad": float("nan"), "cycles": float(max(0, len(up) - 1))}
    peaks, times = [], []
    for a, b in itertools.pairwise(up):
        k = a + int(np.argmax(y[a:b]))
        peaks.append(y[k] - bias)
        times.append(t[k])
    peaks_a, times_a = np.array(peaks), np.array(times)
    threshold = level * amplitude
    below = np.nonzero(peaks_a < threshold)[0]
    k = int(below[0]) if len(below) else int(np.argmin(peaks_a))
    # to 0.1 %: the sampled peak of a followed sine lies a little below the true one
    at_least = not len(below) and bool(peaks_a.min() >= amplitude * (1.0 - 1e-3))
    if at_least:
        f = chirp_frequency(np.array([start_time + duration]), f0, f1, duration, start_time,
                            method)[0]
    else:
        f = chirp_frequency(np.array([times_a[k]]), f0, f1, duration, start_time, method)[0]
    return {"bandwidth_rad_s": float(2.0 * np.pi * f), "below_3db": float(len(below) > 0),
            "min_peak_rad": float(peaks_a.min()), "bandwidth_time_s": float(times_a[k]),
            "cycles": float(len(peaks_a)), "at_least": float(at_least)}
