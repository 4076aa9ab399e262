"""Running one FMU through FMPy (Model Exchange with CVode, or Co-Simulation)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import read_model_description, simulate_fmu

from orchestrator.paths import fmu_path


class SimulationError(RuntimeError):
    """An FMU run failed; the message names the FMU and the reason."""


@dataclass(frozen=True)
class Run:
    """One single-FMU simulation: which FMU, how, with which parameters and inputs."""

    model: str
    stop_time: float
    start_values: Mapping[str, float | int | bool] = field(default_factory=dict)
    outputs: Sequence[str] = ()
    fmi_version: str = "2"
    fmi_type: str = "ModelExchange"   # or "CoSimulation"
    output_interval: float = 1e-3
    relative_tolerance: float = 1e-8
    # Piecewise-constant inputs: (time, {name: value}) breakpoints, sorted by time.
    inputs: Sequence[tuple[float, Mapping[str, float]]] = ()


def input_signal(inputs: Sequence[tuple[float, Mapping[str, float]]],
                 defaults: Mapping[str, float | bool] | None = None) -> np.ndarray | None:
    """FMPy's structured input array for piecewise-constant inputs (steps).

    ``defaults`` gives the value of every other input of the FMU (its start value), so
    that the array drives all inputs and none is left without a signal."""
    if not inputs:
        return None
    defaults = dict(defaults or {})
    names = sorted({k for _, values in inputs for k in values} | set(defaults))
    rows: list[tuple[float, ...]] = []
    current = {k: float(defaults.get(k, 0.0)) for k in names}
    for t, values in inputs:
        if rows:  # hold the previous value up to the breakpoint: a step, not a ramp
            rows.append((t, *[current[k] for k in names]))
        current.update(values)
        rows.append((t, *[current[k] for k in names]))
    dtype = [("time", np.float64)] + [(k, np.float64) for k in names]
    return np.array(rows, dtype=dtype)


def simulate(run: Run, fmu: Path | None = None) -> np.ndarray:
    """Simulate and return FMPy's structured result array (``time`` plus the outputs)."""
    path = fmu or fmu_path(run.model, run.fmi_version)
    md = read_model_description(str(path))
    known = {v.name for v in md.modelVariables}
    unknown = [n for n in [*run.start_values, *run.outputs] if n not in known]
    unknown += [n for _, values in run.inputs for n in values if n not in known]
    if unknown:
        raise SimulationError(f"{path.name}: no variable named {', '.join(unknown)}")
    defaults = {}
    for v in md.modelVariables:
        if v.causality == "input":
            value = run.start_values.get(v.name, v.start)
            defaults[v.name] = (str(value).lower() in ("true", "1")
                                if v.type == "Boolean" else float(value))
    try:
        return simulate_fmu(
            str(path),
            stop_time=run.stop_time,
            fmi_type=run.fmi_type,
            start_values=dict(run.start_values),
            output=list(run.outputs) or None,
            output_interval=run.output_interval,
            step_size=run.output_interval if run.fmi_type == "CoSimulation" else None,
            relative_tolerance=run.relative_tolerance,
            input=input_signal(run.inputs, defaults),
        )
    except Exception as exc:  # FMPy raises plain Exceptions carrying the FMU's status
        raise SimulationError(f"{path.name} ({run.fmi_type}): {exc}") from exc
