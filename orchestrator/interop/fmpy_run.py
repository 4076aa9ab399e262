"""Running one FMU through FMPy (Model Exchange with CVode, or Co-Simulation)."""

from __future__ import annotations

import contextlib
import io
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import read_model_description, simulate_fmu

from orchestrator.common.errors import ExoError
from orchestrator.common.paths import fmu_path


class SimulationError(ExoError, RuntimeError):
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
                 defaults: Mapping[str, float | bool] | None = None,
                 types: Mapping[str, str] | None = None,
                 stop_time: float | None = None) -> np.ndarray | None:
    """FMPy's structured input array for piecewise-constant inputs (steps).

    ``defaults`` gives the value of every other input of the FMU (its start value), so
    that the array drives all inputs and none is left without a signal; ``types`` maps
    input names to their FMI type, so Boolean and Integer inputs get matching columns."""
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
    if stop_time is not None and stop_time > rows[-1][0]:
        # hold the last values to the end: the table always has two or more rows (FMPy
        # mishandles a one-row table)
        rows.append((stop_time, *[current[k] for k in names]))
    column = {"Boolean": np.bool_, "Integer": np.int32, "Int32": np.int32}
    dtype = [("time", np.float64)] + [(k, column.get((types or {}).get(k, ""), np.float64))
                                      for k in names]
    return np.array(rows, dtype=dtype)


def run_fmpy(run: Run, fmu: Path | None = None) -> np.ndarray:
    """Simulate and return FMPy's structured result array (``time`` plus the outputs)."""
    path = fmu or fmu_path(run.model, run.fmi_version)
    md = read_model_description(str(path))
    known = {v.name for v in md.modelVariables}
    unknown = [n for n in [*run.start_values, *run.outputs] if n not in known]
    unknown += [n for _, values in run.inputs for n in values if n not in known]
    if unknown:
        raise SimulationError(f"{path.name}: no variable named {', '.join(unknown)}")
    # Real inputs are driven by the table (their start value where no breakpoint names
    # them).  Discrete (Boolean/Integer) inputs that no breakpoint changes are set as start
    # values instead: FMPy writes table inputs in continuous-time mode too, where FMI
    # forbids setting discrete inputs.
    varied = {n for _, values in run.inputs for n in values}
    start_values = dict(run.start_values)
    defaults: dict[str, float | bool] = {}
    types: dict[str, str] = {}
    for v in md.modelVariables:
        if v.causality != "input":
            continue
        value = run.start_values.get(v.name, v.start)
        if v.type in ("Real", "Float64"):
            defaults[v.name] = float(value)
        elif v.name in varied:
            types[v.name] = v.type
            defaults[v.name] = (str(value).lower() in ("true", "1") if v.type == "Boolean"
                                else float(value))
        else:
            start_values.setdefault(v.name, value)
    fmpy_output = io.StringIO()
    try:
        with contextlib.redirect_stdout(fmpy_output):
            result = simulate_fmu(
                str(path),
                stop_time=run.stop_time,
                fmi_type=run.fmi_type,
                start_values=start_values,
                output=list(run.outputs) or None,
                output_interval=run.output_interval,
                step_size=run.output_interval if run.fmi_type == "CoSimulation" else None,
                relative_tolerance=run.relative_tolerance,
                input=input_signal(run.inputs, defaults, types, run.stop_time),
            )
        for line in fmpy_output.getvalue().splitlines():
            # the discrete inputs set as start values above are not "missing"
            if not (line.startswith("Warning: missing input") and
                    any(f'"{n}"' in line for n in start_values)):
                print(line)
        return result
    except Exception as exc:  # FMPy raises plain Exceptions carrying the FMU's status
        raise SimulationError(f"{path.name} ({run.fmi_type}): {exc}") from exc
