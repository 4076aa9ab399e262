"""Signal metrics used by experiments and scenarios."""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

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


def window(t: np.ndarray, after: float = -np.inf, until: float = np.inf) -> np.ndarray:
    """Boolean mask of the samples with ``after <= t <= until``."""
    tt = np.asarray(t, dtype=float)
    return (tt >= after) & (tt <= until)


@dataclass(frozen=True)
class Chirp:
    """A chirp source of orchestrator/cosim/signals.py: ``bias + amplitude sin(phi(t))``, its
    frequency going from ``f0`` to ``f1`` (Hz) over ``duration`` (s) from ``start_time``,
    ``method`` "linear" or "exponential"."""

    f0: float
    f1: float
    duration: float
    amplitude: float
    bias: float = 0.0
    start_time: float = 0.0
    method: str = "linear"

    @classmethod
    def of_signal(cls, sig: Mapping[str, Any]) -> Chirp:
        """The chirp a ``[[signals]]`` entry of type chirp describes (its defaults: bias 0,
        start_time 0, method linear)."""
        return cls(f0=float(sig["f0"]), f1=float(sig["f1"]), duration=float(sig["duration"]),
                   amplitude=float(sig["amplitude"]), bias=float(sig.get("bias", 0.0)),
                   start_time=float(sig.get("start_time", 0.0)),
                   method=str(sig.get("method", "linear")))


def chirp_frequency(t: np.ndarray, chirp: Chirp) -> np.ndarray:
    """Instantaneous frequency (Hz) of the chirp at the times ``t``."""
    c = chirp
    tau = np.clip(np.asarray(t, dtype=float) - c.start_time, 0.0, c.duration)
    if c.method == "linear":
        return c.f0 + (c.f1 - c.f0) * tau / c.duration
    return c.f0 * (c.f1 / c.f0) ** (tau / c.duration)


def chirp_cycles(t: np.ndarray, y: np.ndarray, reference: np.ndarray,
                 chirp: Chirp) -> dict[str, np.ndarray]:
    """Per complete reference cycle (between upward crossings of the chirp's bias, from its
    start_time): the time of the response's maximum (``time``), that maximum above the bias
    (``peak``) and the response's amplitude, half its peak-to-peak (``amplitude``)."""
    bias = chirp.bias
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    r = np.asarray(reference, dtype=float) - bias
    up = np.nonzero((r[:-1] < 0.0) & (r[1:] >= 0.0))[0] + 1
    up = up[t[up] >= chirp.start_time]
    peaks, amps, times = [], [], []
    for a, b in itertools.pairwise(up):
        k = a + int(np.argmax(y[a:b]))
        peaks.append(y[k] - bias)
        amps.append(0.5 * float(y[k] - np.min(y[a:b])))
        times.append(t[k])
    return {"time": np.array(times), "peak": np.array(peaks), "amplitude": np.array(amps)}


def chirp_bandwidth(t: np.ndarray, y: np.ndarray, reference: np.ndarray, chirp: Chirp,
                    level: float = 10.0 ** (-3.0 / 20.0)) -> dict[str, float]:
    """-3 dB bandwidth from a chirp tracking run: measured where it is seen, never bounded by
    the chirp.

    The reference is ``chirp``, ``bias + amplitude sin(phi(t))``; every complete cycle of the
    reference (between its upward crossings of ``bias``) gives the response's amplitude over
    the cycle, ``(max(y) - min(y)) / 2`` - the gain times ``amplitude`` for a quasi-steady
    sweep, whatever the response's offset (a steady tracking error shifts the maximum, not the
    amplitude). The -3 dB point is the instantaneous chirp frequency (rad/s) of the first cycle
    whose amplitude falls below ``level * amplitude`` (section 4.3: "the frequency at -3 dB of
    gain"). ``status``:

    - ``1`` (measured): a cycle after the first falls below -3 dB; ``bandwidth_rad_s`` is its
      frequency;
    - ``0`` (not reached within the chirp): no analysed cycle falls below -3 dB;
      ``bandwidth_rad_s`` is NaN and ``bound_rad_s`` the frequency of the last analysed cycle,
      a lower bound (the bandwidth is above it);
    - ``-1`` (below the chirp start): already the first cycle is below -3 dB (the thesis'
      LQRI at M = 5 kg, "lower than 0.063 rad/s"); ``bandwidth_rad_s`` is NaN and
      ``bound_rad_s`` the frequency of that first cycle, an upper bound.

    Beside it, the thesis' own reading of Figs. 4.8, 4.12 and 4.13, on the "maximum position"
    ``max(y) - bias`` of each cycle: ``thesis_rule_rad_s`` is the frequency of the first cycle
    whose maximum falls below ``level * amplitude`` (0.708 of 1 rad), or when none does, of the
    cycle with the smallest maximum (section 4.3: "the maximum position does not go below 0.708
    rad, therefore the bandwidth will be considered as the frequency at 33 seconds");
    ``min_peak_rad`` / ``min_peak_time_s`` / ``min_peak_frequency_rad_s`` are that smallest
    maximum; ``thesis_below_3db`` says which of the two rules applied. NaN everywhere when the record holds fewer than two complete cycles (``cycles``).
    """
    cyc = chirp_cycles(t, y, reference, chirp)
    nan = float("nan")
    if len(cyc["time"]) < 2:
        return {"bandwidth_rad_s": nan, "status": nan, "bound_rad_s": nan,
                "min_amplitude_rad": nan, "thesis_below_3db": nan, "min_peak_rad": nan,
                "min_peak_frequency_rad_s": nan, "min_peak_time_s": nan,
                "thesis_rule_rad_s": nan, "bandwidth_time_s": nan,
                "cycles": float(len(cyc["time"]))}
    peaks_a, amps_a, times_a = cyc["peak"], cyc["amplitude"], cyc["time"]

    def w(tk: float) -> float:
        return float(2.0 * np.pi * chirp_frequency(np.array([tk]), chirp)[0])

    threshold = level * chirp.amplitude
    k_min = int(np.argmin(peaks_a))
    peak_below = np.nonzero(peaks_a < threshold)[0]
    out = {"min_peak_rad": float(peaks_a[k_min]), "min_peak_time_s": float(times_a[k_min]),
           "min_peak_frequency_rad_s": w(times_a[k_min]), "cycles": float(len(peaks_a)),
           "thesis_rule_rad_s": w(times_a[peak_below[0] if len(peak_below) else k_min]),
           "thesis_below_3db": float(len(peak_below) > 0),
           "min_amplitude_rad": float(amps_a.min())}
    below = np.nonzero(amps_a < threshold)[0]
    if not len(below):
        out.update(bandwidth_rad_s=nan, status=0.0, bound_rad_s=w(times_a[-1]),
                   bandwidth_time_s=nan)
    elif below[0] == 0:
        out.update(bandwidth_rad_s=nan, status=-1.0, bound_rad_s=w(times_a[0]),
                   bandwidth_time_s=float(times_a[0]))
    else:
        k = int(below[0])
        out.update(bandwidth_rad_s=w(times_a[k]), status=1.0, bound_rad_s=nan,
                   bandwidth_time_s=float(times_a[k]))
    return out
