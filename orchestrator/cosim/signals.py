"""Signal sources and band-limited noise, precomputed as tables for the native master.

Every source becomes a :class:`Table` (strictly increasing times, values, and how the master
interpolates between points: ``"zoh"`` or ``"linear"``). Smooth sources are sampled on a grid
of ``dt`` (the system's ``signal_step``) and interpolated linearly; a step is a two-point
zero-order-hold table (its breakpoint becomes a time event of the master). Noise is generated
from a seed (numpy's PCG64), so the same seed gives the same noise on every machine.

Sources (``type`` in a system description's ``[[signals]]``):

- ``constant``: ``value``;
- ``step``: ``initial`` (0) before ``time``, ``final`` from ``time`` on;
- ``ramp``: ``offset`` (0) until ``start_time`` (0), then slope ``slope``; held from
  ``end_time`` on (optional);
- ``sine``: ``bias + amplitude sin(2 pi frequency (t - start_time) + phase)`` (frequency in Hz;
  ``omega`` in rad/s may be given instead: Table 4.2 quotes f = pi rad/s);
- ``chirp``: ``bias + amplitude sin(phi(t))`` from ``f0`` to ``f1`` (Hz) over ``duration``
  starting at ``start_time``; ``method = "linear"`` (f(t) = f0 + (f1 - f0) t / T) or
  ``"exponential"`` (f(t) = f0 (f1/f0)^(t/T)), as the chirp experiments of thesis section 4.3;
- ``poly5``: the 5th-order polynomial trajectory of the VSA-MC paper (section "Simulation",
  Figs. 16, 17, 19: pi/18 rad in 1 s starting at 0.05 s): ``initial + delta (10 s^3 - 15 s^4 +
  6 s^5)``, ``s = (t - start_time) / duration`` clipped to [0, 1]. The paper names the order
  only; rest-to-rest boundary conditions (zero velocity and acceleration at both ends), which
  fix these coefficients, are an assumption;
- ``csv``: a recorded signal, ``file`` (relative to the system file), ``column`` (name),
  ``time_column`` ("time"), ``interpolation`` ("linear" or "zoh").

Noise (``[[noise]]``): band-limited white noise of variance ``variance`` with cut-off
``cutoff`` (Hz), thesis Tables 5.2 and 5.4. White Gaussian samples at ``fs = oversample *
2 cutoff`` are filtered by an ideal low-pass (FFT, every component above the cut-off removed),
whose output variance is the input variance times ``2 cutoff / fs``; the white samples are drawn
with the variance that makes the band-limited result have ``variance``. The table is
interpolated linearly (continuous, so the ME integration does not see jumps).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.common import memory
from orchestrator.common.errors import ExoError


class SignalError(ExoError, ValueError):
    """A signal or noise description that cannot be built (names the field and why)."""


@dataclass(frozen=True)
class Table:
    t: np.ndarray
    v: np.ndarray
    mode: str   # "zoh" or "linear"

    @property
    def breakpoints(self) -> np.ndarray:
        """Times where a zero-order-hold table jumps (time events for the master)."""
        if self.mode != "zoh" or len(self.t) < 2:
            return np.zeros(0)
        return self.t[1:][np.diff(self.v) != 0.0]

    def __call__(self, t: np.ndarray | float) -> np.ndarray:
        """The table's value at ``t`` (right limits), as the master interpolates it."""
        tt = np.asarray(t, dtype=float)
        if self.mode == "linear":
            return np.interp(tt, self.t, self.v)
        idx = np.clip(np.searchsorted(self.t, tt, side="right") - 1, 0, len(self.t) - 1)
        return self.v[idx]


SIGNAL_KEYS: dict[str, set[str]] = {
    "constant": {"value"},
    "step": {"time", "initial", "final"},
    "ramp": {"slope", "offset", "start_time", "end_time"},
    "sine": {"amplitude", "frequency", "omega", "phase", "bias", "start_time"},
    "chirp": {"amplitude", "f0", "f1", "duration", "method", "bias", "start_time"},
    "poly5": {"initial", "delta", "start_time", "duration"},
    "csv": {"file", "column", "time_column", "interpolation"},
}
REQUIRED: dict[str, set[str]] = {
    "constant": {"value"},
    "step": {"time", "final"},
    "ramp": {"slope"},
    "sine": {"amplitude"},
    "chirp": {"amplitude", "f0", "f1", "duration"},
    "poly5": {"delta", "duration"},
    "csv": {"file", "column"},
}


_SAMPLED = frozenset({"sine", "chirp", "poly5"})
"""Sources sampled on the ``signal_step`` grid (the others are exact tables)."""


def _num(spec: Mapping[str, Any], key: str, where: str, default: float | None = None) -> float:
    if key not in spec:
        if default is None:
            raise SignalError(f"{where}: '{key}' is required")
        return default
    val = spec[key]
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
        raise SignalError(f"{where}: '{key}' must be a finite number, got {val!r}")
    return float(val)


def _rate(spec: Mapping[str, Any], key: str, where: str, unit: str,
          default: float | None = None) -> float:
    """A frequency (``unit``: Hz or rad/s): a finite number >= 0."""
    val = _num(spec, key, where, default)
    if val < 0:
        raise SignalError(f"{where}: '{key}' must be >= 0 {unit}, got {val!r}")
    return val


def _grid(t0: float, t1: float, dt: float, where: str = "signal") -> np.ndarray:
    n = max(2, math.ceil((t1 - t0) / dt - 1e-9) + 1)
    if (why := memory.too_large(2 * n, f"{where}: its table over {t0:g} .. {t1:g} s every "
                                f"{dt:g} s has {memory.count(n)} points")) is not None:
        raise SignalError(f"{why}; raise signal_step or shorten the run")
    return np.linspace(t0, t0 + (n - 1) * dt, n)


def _check_span(t0: float, t1: float, dt: float | None, where: str) -> None:
    """A table needs a finite run (and a finite positive grid step): refuse it otherwise,
    instead of sampling NaN (the run's own settings carry the problem)."""
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        raise SignalError(f"{where}: not sampled, the run has no valid start and stop time "
                          f"(start {t0!r}, stop {t1!r})")
    if dt is not None and not (math.isfinite(dt) and dt > 0):
        raise SignalError(f"{where}: not sampled, the signal step must be a number > 0, got "
                          f"{dt!r}")


def signal_table(spec: Mapping[str, Any], t0: float, t1: float, dt: float, where: str,
                 base_dir: Path | None = None) -> Table:
    """The table of one signal source over [t0, t1] (``where`` names it in errors)."""
    kind = spec.get("type")
    if kind not in SIGNAL_KEYS:
        raise SignalError(f"{where}: unknown signal type {kind!r} (one of "
                          f"{', '.join(sorted(SIGNAL_KEYS))})")
    allowed = SIGNAL_KEYS[kind] | {"type", "to"}
    for key in sorted(set(spec) - allowed):
        raise SignalError(f"{where}: unknown key {key!r} for a {kind} signal (allowed: "
                          f"{', '.join(sorted(allowed - {'type', 'to'}))})")
    for key in sorted(REQUIRED[kind] - set(spec)):
        raise SignalError(f"{where}: a {kind} signal needs '{key}'")
    _check_span(t0, t1, dt if kind in _SAMPLED else None, where)

    if kind == "constant":
        return Table(np.array([t0]), np.array([_num(spec, "value", where)]), "zoh")
    if kind == "step":
        ts = _num(spec, "time", where)
        v0, v1 = _num(spec, "initial", where, 0.0), _num(spec, "final", where)
        if ts <= t0:
            return Table(np.array([t0]), np.array([v1]), "zoh")
        return Table(np.array([t0, ts]), np.array([v0, v1]), "zoh")
    if kind == "ramp":
        slope, off = _num(spec, "slope", where), _num(spec, "offset", where, 0.0)
        ts = _num(spec, "start_time", where, t0)
        te = _num(spec, "end_time", where, max(t1, ts) + 1.0)
        if te <= ts:
            raise SignalError(f"{where}: end_time must be after start_time")
        pts = sorted({t0, max(t0, ts), max(t0, te), max(t1, te) + 1.0})
        tt = np.array(pts)
        return Table(tt, off + slope * (np.clip(tt, ts, te) - ts), "linear")
    if kind == "csv":
        return _csv_table(spec, where, base_dir)

    t = _grid(t0, t1, dt, where)
    if kind == "sine":
        if "frequency" in spec and "omega" in spec:
            raise SignalError(f"{where}: give 'frequency' (Hz) or 'omega' (rad/s), not both")
        w = (_rate(spec, "omega", where, "rad/s") if "omega" in spec
             else 2.0 * math.pi * _rate(spec, "frequency", where, "Hz", 0.0))
        ts = _num(spec, "start_time", where, t0)
        v = (_num(spec, "bias", where, 0.0) + _num(spec, "amplitude", where)
             * np.sin(w * (t - ts) + _num(spec, "phase", where, 0.0)))
        return Table(t, v, "linear")
    if kind == "chirp":
        f0, f1 = _rate(spec, "f0", where, "Hz"), _rate(spec, "f1", where, "Hz")
        dur = _num(spec, "duration", where)
        if dur <= 0:
            raise SignalError(f"{where}: 'duration' must be > 0")
        ts = _num(spec, "start_time", where, t0)
        tau = np.clip(t - ts, 0.0, dur)
        method = spec.get("method", "linear")
        if method == "linear":
            phase = 2.0 * math.pi * (f0 * tau + 0.5 * (f1 - f0) / dur * tau**2)
        elif method == "exponential":
            if f0 <= 0 or f1 <= 0 or f0 == f1:
                raise SignalError(f"{where}: an exponential chirp needs 0 < f0 != f1")
            k = (f1 / f0) ** (1.0 / dur)
            phase = 2.0 * math.pi * f0 * (k**tau - 1.0) / math.log(k)
        else:
            raise SignalError(f"{where}: chirp method must be 'linear' or 'exponential', "
                              f"got {method!r}")
        # beyond the sweep the phase keeps advancing at f1
        phase = phase + 2.0 * math.pi * f1 * np.clip(t - ts - dur, 0.0, None)
        active = t >= ts
        v = _num(spec, "bias", where, 0.0) + np.where(
            active, _num(spec, "amplitude", where) * np.sin(phase), 0.0)
        return Table(t, v, "linear")
    # poly5
    dur = _num(spec, "duration", where)
    if dur <= 0:
        raise SignalError(f"{where}: 'duration' must be > 0")
    s = np.clip((t - _num(spec, "start_time", where, t0)) / dur, 0.0, 1.0)
    v = _num(spec, "initial", where, 0.0) + _num(spec, "delta", where) * (
        10.0 * s**3 - 15.0 * s**4 + 6.0 * s**5)
    return Table(t, v, "linear")


def _csv_table(spec: Mapping[str, Any], where: str, base_dir: Path | None) -> Table:
    path = Path(str(spec["file"]))
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    tcol, col = str(spec.get("time_column", "time")), str(spec["column"])
    mode = spec.get("interpolation", "linear")
    if mode not in ("linear", "zoh"):
        raise SignalError(f"{where}: interpolation must be 'linear' or 'zoh', got {mode!r}")
    data = read_csv(path, where, (tcol, col))
    data.check_times(tcol, where)
    return Table(data.column(tcol), data.column(col), mode)


@dataclass(frozen=True)
class CsvData:
    """The numbers of a CSV file (:func:`read_csv`): column names, rows x columns, and the
    line of the file each row came from."""

    path: Path
    names: list[str]
    values: np.ndarray
    lines: list[int]

    def column(self, name: str) -> np.ndarray:
        return self.values[:, self.names.index(name)].copy()

    def check_times(self, tcol: str, where: str) -> None:
        """The time column increases strictly (names the first row that does not)."""
        t = self.values[:, self.names.index(tcol)]
        bad = np.flatnonzero(np.diff(t) <= 0)
        if len(bad):
            k = int(bad[0])
            raise SignalError(f"{where}: {self.path}: column {tcol!r} must increase strictly; "
                              f"row {self.lines[k + 1]} ({float(t[k + 1])!r}) does not come after row "
                              f"{self.lines[k]} ({float(t[k])!r})")


def read_csv(path: Path, where: str, columns: Sequence[str] | None = None) -> CsvData:
    """A CSV file with a header row: the numbers of its rows (:class:`CsvData`). Names the
    file and the row (counted from 1, the header being row 1) of every problem: a missing
    file, text that is not UTF-8, a row with fewer or more cells than the header, a cell that
    is not a number. ``columns``: the columns that must exist and hold numbers (default:
    all; the others are NaN)."""
    if not path.is_file():
        raise SignalError(f"{where}: CSV file {path} does not exist")
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            reader = csv.reader(fh)
            # (line number, cells) of every row that is not blank
            rows = [(reader.line_num, r) for r in reader if any(c.strip() for c in r)]
    except UnicodeDecodeError as exc:
        raise SignalError(f"{where}: {path} is not UTF-8 text (byte {exc.object[exc.start]:#04x}"
                          f" at offset {exc.start})") from None
    except (OSError, csv.Error) as exc:
        raise SignalError(f"{where}: cannot read {path}: {exc}") from None
    if not rows:
        raise SignalError(f"{where}: {path} is empty (expected a header row of column names)")
    names = [c.strip() for c in rows[0][1]]
    wanted = list(names) if columns is None else list(columns)
    for c in wanted:
        if c not in names:
            raise SignalError(f"{where}: {path} has no column {c!r} (columns: "
                              f"{', '.join(names)})")
    idx = [names.index(c) for c in wanted]
    values = np.full((len(rows) - 1, len(names)), np.nan)
    for k, (line, row) in enumerate(rows[1:]):
        if len(row) != len(names):
            raise SignalError(f"{where}: {path} row {line}: {len(row)} "
                              f"cell{'' if len(row) == 1 else 's'}, the header has "
                              f"{len(names)} ({', '.join(names)})")
        for j in idx:
            cell = row[j]
            try:
                values[k, j] = float(cell)
            except ValueError:
                raise SignalError(f"{where}: {path} row {line}, column {names[j]!r}: {cell!r} "
                                  "is not a number") from None
            if not math.isfinite(values[k, j]):
                raise SignalError(f"{where}: {path} row {line}, column {names[j]!r}: {cell!r} "
                                  "is not a finite number")
    if not len(values):
        raise SignalError(f"{where}: {path} has no data rows")
    return CsvData(path, names, values, [line for line, _ in rows[1:]])


@dataclass(frozen=True)
class NoiseSpec:
    variance: float
    cutoff: float
    seed: int
    oversample: float = 5.0


def band_limited_noise(spec: NoiseSpec, t0: float, t1: float) -> Table:
    """Seeded white Gaussian noise low-passed at ``spec.cutoff`` with variance
    ``spec.variance`` (expected value), sampled at ``oversample * 2 cutoff``."""
    if not (spec.variance >= 0 and math.isfinite(spec.variance)):
        raise SignalError(f"noise variance must be >= 0, got {spec.variance}")
    if not (spec.cutoff > 0 and math.isfinite(spec.cutoff)):
        raise SignalError(f"noise cut-off must be > 0 Hz, got {spec.cutoff}")
    if not spec.oversample >= 1.0:
        raise SignalError("noise oversample must be >= 1")
    _check_span(t0, t1, None, "noise")
    fs = spec.oversample * 2.0 * spec.cutoff
    n = max(4, math.ceil((t1 - t0) * fs) + 2)
    # white samples, their spectrum (complex, n/2) and the filtered copy: ~4 values a point
    if (why := memory.too_large(4 * n, f"noise: {memory.count(n)} samples at {fs:g} Hz over "
                                f"{t1 - t0:g} s")) is not None:
        raise SignalError(f"{why}; lower the cut-off or oversample, or shorten the run")
    rng = np.random.Generator(np.random.PCG64(spec.seed))
    # variance of white samples so that the band-limited output has spec.variance
    white_var = spec.variance * fs / (2.0 * spec.cutoff)
    w = rng.standard_normal(n) * math.sqrt(white_var)
    spectrum = np.fft.rfft(w)
    freqs = np.fft.rfftfreq(n, d=1.0 / fs)
    spectrum[freqs > spec.cutoff] = 0.0
    v = np.fft.irfft(spectrum, n)
    t = t0 + np.arange(n) / fs
    return Table(t, v, "linear")
