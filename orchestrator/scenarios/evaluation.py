"""Metrics of a scenario run and their verdicts against the seed (the agreement rule of
:mod:`orchestrator.scenarios.definition`): the samples a metric reads, its value, and pass /
FAIL / undetermined against the seed's value and the requirement."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from orchestrator.scenarios.definition import RELATIONS, MetricSpec, evaluate


def metric_samples(spec: MetricSpec, ns: Mapping[str, np.ndarray]
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """The metric's series ``expr``, the samples it reads (its window and mask, finite) and
    their count: ``samples`` and, with a mask, ``mask_kept`` (its share of the window)."""
    from orchestrator.scenarios import metrics as mt

    y = evaluate(spec.expr, ns)
    sel = mt.window(ns["time"], spec.after, spec.until)
    info: dict[str, Any] = {}
    if spec.mask is not None:
        in_window = int(np.count_nonzero(sel))
        sel &= evaluate(spec.mask, ns) > 0.5
        info["mask_kept"] = (float(np.count_nonzero(sel)) / in_window if in_window
                             else float("nan"))
    sel &= np.isfinite(y)
    info["samples"] = int(np.count_nonzero(sel))
    return y, sel, info


def chirp_reference(spec: MetricSpec, ns: Mapping[str, np.ndarray],
                    sig: Mapping[str, Any]) -> np.ndarray:
    """The input a chirp_bandwidth metric's chirp drives: recorded, or else the chirp table
    itself evaluated on the output grid."""
    ref = ns.get(str(spec.signal))
    if ref is None:
        from orchestrator.cosim.signals import signal_table

        t = ns["time"]
        ref = signal_table(sig, float(t[0]), float(t[-1]), 1e-4, "chirp")(t)
    return np.asarray(ref)


def compute_metric(spec: MetricSpec, ns: Mapping[str, np.ndarray],
                   signals: Mapping[str, Mapping[str, Any]]) -> tuple[dict[str, float],
                                                                  dict[str, Any]]:
    """One metric (and, for a chirp, its companions ``<key>_...``) from the series of a run,
    and what the verdict needs beside the number: the samples the window and mask kept
    (``samples``, ``mask_kept``) and, for a chirp bandwidth that is not a measured point, its
    ``status`` and bound (``lower_bound`` / ``upper_bound``)."""
    from orchestrator.scenarios import metrics as mt

    t = ns["time"]
    y, sel, info = metric_samples(spec, ns)
    if spec.kind == "chirp_bandwidth":
        sig = signals[str(spec.signal)]
        chirp = mt.Chirp.of_signal(sig)
        amp = chirp.amplitude
        ref = chirp_reference(spec, ns, sig)
        res = mt.chirp_bandwidth(t[sel], y[sel], ref[sel], chirp)
        value = res["thesis_rule_rad_s"] if spec.read == "thesis" else res["bandwidth_rad_s"]
        out = {spec.key: value * spec.scale}
        out.update({f"{spec.key}_{k}": v for k, v in res.items() if k != "bandwidth_rad_s"})
        status = res["status"]
        if spec.read == "-3dB" and status == 0.0:
            info.update(status=("not reached within the chirp: no cycle below -3 dB up to "
                                f"{res['bound_rad_s']:.4g} rad/s"),
                        lower_bound=res["bound_rad_s"] * spec.scale)
        elif spec.read == "-3dB" and status == -1.0:
            info.update(status=("below the chirp start: already the first cycle "
                                f"({res['bound_rad_s']:.4g} rad/s) is below -3 dB"),
                        upper_bound=res["bound_rad_s"] * spec.scale)
        elif spec.read == "thesis" and res["thesis_below_3db"] == 0.0:
            info["status"] = ("no cycle below -3 dB: the thesis' reading, the frequency of the "
                              f"smallest maximum ({res['min_peak_rad']:.4g} of {amp:g})")
        elif math.isnan(status):
            info["status"] = f"fewer than two complete chirp cycles ({res['cycles']:g})"
        return out, info
    if not np.any(sel):
        info["status"] = "no sample in the window" + (" and mask" if spec.mask else "")
        return {spec.key: float("nan")}, info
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
    return {spec.key: abs(val) if spec.absolute else val}, info


def _interval_verdict(lo: float, hi: float, accept_lo: float, accept_hi: float,
                      closed: bool = True) -> bool | None:
    """Whether a value known only to lie in [lo, hi] lies in the accepted range (closed or
    open at its finite ends): True when the whole interval does, False when none of it does,
    None (undetermined) otherwise."""
    def inside(x: float) -> bool:
        if closed:
            return accept_lo <= x <= accept_hi
        return ((accept_lo == -math.inf or x > accept_lo)
                and (accept_hi == math.inf or x < accept_hi))

    if inside(lo) and inside(hi):
        return True
    if hi < accept_lo or lo > accept_hi:
        return False
    if not closed and (hi <= accept_lo or lo >= accept_hi):
        return False
    return None


def compare(spec: MetricSpec, ours: float | None, info: Mapping[str, Any] | None = None
            ) -> dict[str, Any]:
    """Our value beside the seed's and the requirement, with the two verdicts of the module
    docstring: ``requirement_verdict`` (PASS / FAIL / UNDETERMINED / None) and
    ``seed_verdict`` (AGREES / DISAGREES / UNDETERMINED / "no seed value" / "not compared";
    None for a metric the seed does not speak of: no seed, no bound, no seed_text);
    ``pass`` and ``agrees`` are the same as booleans (None: no verdict or undetermined).

    ``info`` (from :func:`compute_metric`) may bound a value that is not a number: a chirp
    whose -3 dB point lies beyond its end has ``lower_bound``; the verdicts then follow from
    the bound where it decides them."""
    info = dict(info or {})
    row: dict[str, Any] = {"key": spec.key, "ours": ours, "unit": spec.unit, "seed": spec.seed,
                           "seed_text": spec.seed_text, "note": spec.note,
                           "requirement": spec.requirement, "status": info.get("status"),
                           "samples": info.get("samples"), "mask": spec.mask,
                           "mask_kept": info.get("mask_kept")}
    finite = ours is not None and math.isfinite(ours)
    inf = math.inf
    lo, hi = (ours, ours) if finite else (float(info.get("lower_bound", -inf)),
                                          float(info.get("upper_bound", inf)))
    bounded = not finite and (math.isfinite(lo) or math.isfinite(hi))
    row["bounds"] = [None if not math.isfinite(lo) else lo,
                     None if not math.isfinite(hi) else hi] if bounded else None
    # the requirement
    verdict: bool | None
    if spec.requirement is not None:
        rel, value = spec.requirement["relation"], float(spec.requirement["value"])
        magnitude = bool(spec.requirement.get("magnitude", False))
        if finite:
            v = abs(float(ours)) if magnitude else float(ours)   # type: ignore[arg-type]
            verdict = bool(RELATIONS[rel](v, value))
        elif bounded and not magnitude:
            accept = (value, inf) if rel in (">=", ">") else (-inf, value)
            verdict = _interval_verdict(lo, hi, *accept, closed=rel in (">=", "<="))
        else:
            verdict = False   # no value: a requirement is not met by a metric that failed
        row["pass"] = verdict
        row["requirement_verdict"] = ("UNDETERMINED" if verdict is None
                                      else "PASS" if verdict else "FAIL")
    else:
        row["pass"] = None
        row["requirement_verdict"] = None
    # agreement with the seed
    agree = spec.agree
    row["agree_why"] = spec.agree_why or None
    if "above" in agree or "below" in agree:
        bound = agree.get("above", agree.get("below"))
        accept = (bound, inf) if "above" in agree else (-inf, bound)
        row["seed_bound"] = {"relation": ">" if "above" in agree else "<", "value": bound}
        verdict = (_interval_verdict(lo, hi, *accept, closed=False) if finite or bounded
                   else None)
    elif spec.seed is not None and agree:
        tol = max(agree.get("abs", 0.0), agree.get("rel", 0.0) * abs(spec.seed))
        row["agree_tolerance"] = tol
        verdict = (_interval_verdict(lo, hi, spec.seed - tol, spec.seed + tol)
                   if finite or bounded else None)   # no value: nothing to compare
    else:
        row["agrees"] = None
        if spec.seed is None and not spec.seed_text:
            row["seed_verdict"] = None        # not a seed quantity (e.g. a fault count)
        else:
            row["seed_verdict"] = "no seed value" if spec.seed is None else "not compared"
        return row
    row["agrees"] = verdict
    row["seed_verdict"] = ("UNDETERMINED" if verdict is None
                           else "AGREES" if verdict else "DISAGREES")
    return row
