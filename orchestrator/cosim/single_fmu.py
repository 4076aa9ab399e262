"""One FMU alone: ``exo simulate MODEL.fmu`` as a system description of one FMU.

The options are the ones users know from the FMI project's ``fmusim`` and from FMPy, and
default as they do, from the FMU's ``DefaultExperiment``:

- interface (``me`` or ``cs``): Co-Simulation when the FMU offers it, else Model Exchange
  (what fmusim and FMPy choose);
- start time: ``startTime``, else 0; stop time: ``stopTime``, else start + 1 s;
- output interval: ``stepSize``, else (stop - start) / 500;
- Co-Simulation communication step (the FMU's sample period): ``step_size``, else ``stepSize``
  when the FMU cannot handle a variable communication step, else the output interval; for
  Model Exchange ``step_size`` is the solver's largest step;
- relative tolerance: ``tolerance``, else the master's default (1e-6, orchestrator/cosim/system.py);
- start values ``NAME=VALUE`` (TOML scalars: ``2``, ``1.5e-3``, ``true``; Boolean also ``1``/``0``);
- an input file: CSV with a header row, the first column the time, every other column named
  after an input of the FMU (continuous Real inputs are interpolated linearly, the others
  held from row to row; before the first and after the last row the end values hold);
- output variables: by default the outputs the master can record (scalar Real, Integer,
  Boolean; FMI 3.0 Float64, Int32, Boolean), as fmusim records the outputs; the others are
  named in the notes;
- FMI call logging to a file (orchestrator/cosim/call_log.py).

:func:`describe` turns the FMU and the options into a system description (the dict format of
orchestrator/cosim/system.py), :func:`run` checks it with ``build_system``, runs it through the
native master (``simulate``) and writes the results as ``exo simulate SYSTEM.toml`` does
(Parquet and CSV with the configuration, ``metrics.json``); the columns are the variable names
without the instance prefix, as fmusim writes them.
"""

from __future__ import annotations

import difflib
import math
import re
import tempfile
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import read_model_description

from orchestrator.cosim.signals import SignalError, read_csv
from orchestrator.cosim.system import SystemDescriptionError, build_system

RECORDABLE = frozenset({"Real", "Float64", "Integer", "Int32", "Boolean"})
"""Variable types the native master exchanges and records (scalars; orchestrator/cosim/system.py)."""


@dataclass
class Options:
    """The options of ``exo simulate MODEL.fmu`` (None: the FMU's default, see the module
    docstring)."""

    interface: str | None = None            # "me" or "cs"
    start_time: float | None = None
    stop_time: float | None = None
    output_interval: float | None = None
    step_size: float | None = None
    start_values: Sequence[str] = ()        # NAME=VALUE
    input_file: Path | None = None
    output_variables: Sequence[str] | None = None
    relative_tolerance: float | None = None
    absolute_tolerance: float | None = None
    solver: str | None = None
    log_fmi_calls: Path | None = None


@dataclass
class Description:
    """A one-FMU system description (:attr:`raw`, the format of system.py), the instance name,
    notes on what was left out, and how the problems build_system names map back to options."""

    raw: dict[str, Any]
    instance: str
    interface: str
    notes: list[str] = field(default_factory=list)
    where: dict[str, str] = field(default_factory=dict)

    def translate(self, problem: str) -> str:
        """A problem of build_system in the words of the command line."""
        for prefix, option in sorted(self.where.items(), key=lambda kv: -len(kv[0])):
            if problem.startswith(prefix):
                return option + problem[len(prefix):]
        return problem


def _number(text: str | None) -> float | None:
    try:
        return None if text is None else float(text)
    except ValueError:
        return None


def _identifier(name: str) -> str:
    """An instance name the system format accepts (no dots: FMU.VARIABLE splits at the first)."""
    ident = re.sub(r"[^A-Za-z0-9_]", "_", name).strip("_")
    return ident or "fmu"


def _closest(name: str, options: Sequence[str]) -> str:
    near = difflib.get_close_matches(name, list(options), n=3)
    return f" (did you mean {', '.join(near)}?)" if near else ""


def _start_value(text: str, var: Any) -> Any:
    """VALUE of NAME=VALUE for a variable: a TOML scalar, Boolean also 1/0, numbers as numbers
    (build_system checks the type)."""
    value: Any
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text
    if var.type == "Boolean" and value in (0, 1) and not isinstance(value, bool):
        value = bool(value)
    if var.type in ("Real", "Float64") and isinstance(value, str):
        try:   # nan and inf in any spelling end up refused as not finite
            value = float(value)
        except ValueError:
            pass
    return value


def _read(fmu: Path) -> Any:
    if not fmu.is_file():
        raise SystemDescriptionError(str(fmu), ["no such FMU file" if not fmu.exists()
                                                else "not a file (an FMU is a .fmu archive)"])
    try:
        return read_model_description(str(fmu))
    except Exception as exc:  # noqa: BLE001 - any unreadable FMU is a user error here
        raise SystemDescriptionError(str(fmu), [f"not an FMU that can be read: {exc}"]) from None


def describe(fmu: str | Path, opts: Options | None = None) -> Description:
    """The system description that runs ``fmu`` alone with ``opts``. Raises
    :class:`SystemDescriptionError` (every problem at once) for options that do not fit the
    FMU."""
    fmu, opts = Path(fmu), opts or Options()
    md = _read(fmu)
    problems: list[str] = []
    interface = _interface(md, opts.interface, problems)
    iface = md.coSimulation if interface == "cs" else md.modelExchange
    inst = _identifier(iface.modelIdentifier if iface is not None else md.modelName)
    variables = {v.name: v for v in md.modelVariables}
    spec: dict[str, Any] = {"path": str(fmu.resolve()), "kind": interface.upper()}
    sysd = _settings(md, opts, interface, spec, problems)
    desc = Description(raw={"system": sysd, "fmus": {inst: spec}}, instance=inst,
                       interface=interface)
    desc.where[f"fmus.{inst}: 'period'"] = "--step-size (the Co-Simulation period)"
    params: dict[str, Any] = {}
    for item in opts.start_values:
        _add_start_value(item, variables, params, desc, problems)
    if params:
        spec["parameters"] = params
    if opts.input_file is not None:
        desc.raw["signals"] = _input_signals(Path(opts.input_file), variables, inst, desc,
                                             problems)
        for sig in desc.raw["signals"]:
            if sig["column"] in params:
                problems.append(f"--start-value {sig['column']}: this input is driven by "
                                f"--input-file column {sig['column']!r}, which sets it at "
                                "every step; a value given here would be ignored")
    desc.raw["record"] = {"variables": _record(md, variables, opts.output_variables, inst,
                                               desc, problems)}
    if problems:
        raise SystemDescriptionError(str(fmu), problems)
    return desc


def _interface(md: Any, asked: str | None, problems: list[str]) -> str:
    """"me" or "cs": the one asked for, else Co-Simulation when offered (fmusim, FMPy)."""
    offered = [k for k, i in (("cs", md.coSimulation), ("me", md.modelExchange)) if i]
    names = {"me": "Model Exchange", "cs": "Co-Simulation"}
    if asked is None:
        if not offered:
            problems.append("the FMU offers neither Model Exchange nor Co-Simulation (FMI 3.0 "
                            "Scheduled Execution alone is not run by the master)")
            return "me"
        return offered[0]
    asked = asked.lower()
    if asked not in names:
        problems.append(f"--interface must be 'me' or 'cs', got {asked!r}")
        return offered[0] if offered else "me"
    if asked not in offered:
        alt = f" (it offers {names[offered[0]]}: --interface {offered[0]})" if offered else ""
        problems.append(f"--interface {asked}: the FMU has no {names[asked]} interface{alt}")
    return asked


def _settings(md: Any, opts: Options, interface: str, spec: dict[str, Any],
              problems: list[str]) -> dict[str, Any]:
    """The [system] table (times, output interval, tolerances, solver) and the CS period, from
    the options and the FMU's DefaultExperiment."""
    de = md.defaultExperiment
    de_start = _number(de.startTime) if de else None
    de_stop = _number(de.stopTime) if de else None
    de_step = _number(de.stepSize) if de else None
    de_tol = _number(de.tolerance) if de else None
    start = opts.start_time if opts.start_time is not None else (de_start or 0.0)
    stop = opts.stop_time if opts.stop_time is not None else (
        de_stop if de_stop is not None else start + 1.0)
    sysd: dict[str, Any] = {"name": re.sub(r"[^\w.-]", "_", md.modelName) or "fmu",
                            "start": start, "stop": stop,
                            "description": f"{md.modelName} alone "
                            f"({'Co-Simulation' if interface == 'cs' else 'Model Exchange'})"}
    span = stop - start
    dt = opts.output_interval
    if dt is None:
        dt = de_step if de_step and de_step > 0 else (span / 500 if span > 0 else 1e-3)
    sysd["output_interval"] = dt
    rtol = opts.relative_tolerance if opts.relative_tolerance is not None else de_tol
    if rtol is not None:
        sysd["rtol"] = rtol
    if opts.absolute_tolerance is not None:
        sysd["atol"] = opts.absolute_tolerance
    if opts.solver is not None:
        sysd["solver"] = opts.solver
    if interface == "cs":
        # outputs after DoStep(t, h) are the FMU's values at t + h (FMI; fmusim and FMPy
        # record them there), not the sampled-controller rule "held from t" of system files
        spec["cs_outputs"] = "step_end"
        fixed = md.coSimulation is not None and not getattr(
            md.coSimulation, "canHandleVariableCommunicationStepSize", True)
        spec["period"] = (opts.step_size if opts.step_size is not None
                          else de_step if fixed and de_step else dt)
    elif opts.step_size is not None:
        sysd["max_step"] = opts.step_size
    for key, option in (("start", "--start-time"), ("stop", "--stop-time"),
                        ("output_interval", "--output-interval"), ("rtol", "--relative-tolerance"),
                        ("atol", "--absolute-tolerance"), ("max_step", "--step-size")):
        val = sysd.get(key)
        if val is not None and not math.isfinite(val):
            problems.append(f"{option} must be a finite number, got {val!r}")
    return sysd


def _add_start_value(item: str, variables: dict[str, Any], params: dict[str, Any],
                     desc: Description, problems: list[str]) -> None:
    if "=" not in item:
        problems.append(f"--start-value {item!r}: expected NAME=VALUE (e.g. k=2)")
        return
    name, text = (part.strip() for part in item.split("=", 1))
    var = variables.get(name)
    if var is None:
        hint = ""
        if name.startswith("system."):
            hint = (" (for an FMU, the run's settings are options: --start-time, --stop-time, "
                    "--output-interval, --relative-tolerance)")
        problems.append(f"--start-value {name}: the FMU has no variable {name!r}"
                        f"{_closest(name, list(variables))}{hint}")
        return
    if var.type not in RECORDABLE or getattr(var, "dimensions", None):
        problems.append(f"--start-value {name}: {name!r} is a {var.type}"
                        f"{' array' if getattr(var, 'dimensions', None) else ''}; the native "
                        "master sets scalar Real, Integer and Boolean values (FMI 3.0: Float64, "
                        "Int32, Boolean)")
        return
    params[name] = _start_value(text, var)
    desc.where[f"fmus.{desc.instance}.parameters.{name}"] = f"--start-value {name}"


def _input_signals(path: Path, variables: dict[str, Any], inst: str, desc: Description,
                   problems: list[str]) -> list[dict[str, Any]]:
    """One csv signal per column of the input file after the first (the time)."""
    where = "--input-file"
    try:
        data = read_csv(path, where)
        tname = data.names[0]
        data.check_times(tname, where)
    except SignalError as exc:
        problems.append(str(exc))
        return []
    inputs = [n for n, v in variables.items() if v.causality == "input"]
    signals = []
    for name in data.names[1:]:
        var = variables.get(name)
        col = f"{where} {path} column {name!r}"
        if var is None or var.causality != "input":
            what = (f"the FMU has no variable {name!r}{_closest(name, inputs)}" if var is None
                    else f"{name!r} is a {var.causality}, not an input"
                    + (f" (set it with --start-value {name}=VALUE)"
                       if var.causality == "parameter" else ""))
            problems.append(f"{col}: {what}; the columns after the time are inputs "
                            f"({', '.join(inputs) or 'the FMU has none'})")
            continue
        if var.type not in RECORDABLE or getattr(var, "dimensions", None):
            problems.append(f"{col}: {name!r} is a {var.type} input; the native master drives "
                            "scalar Real, Integer and Boolean inputs")
            continue
        smooth = var.type in ("Real", "Float64") and var.variability == "continuous"
        desc.where[f"signals[{len(signals)}]"] = col
        signals.append({"to": f"{inst}.{name}", "type": "csv", "file": str(path.resolve()),
                        "column": name, "time_column": tname,
                        "interpolation": "linear" if smooth else "zoh"})
    return signals


def _record(md: Any, variables: dict[str, Any], asked: Sequence[str] | None, inst: str,
            desc: Description, problems: list[str]) -> list[str]:
    """FMU.VARIABLE of every recorded variable: the ones asked for, else the outputs the
    master can record (else the continuous states)."""
    if asked:
        names = [n.strip() for item in asked for n in item.split(",") if n.strip()]
        for k, name in enumerate(names):
            desc.where[f"record.variables[{k}]"] = f"--output-variables {name}"
            if name not in variables:
                problems.append(f"--output-variables {name}: the FMU has no variable {name!r}"
                                f"{_closest(name, list(variables))}")
        return [f"{inst}.{n}" for n in names if n in variables]
    outputs = [v for v in md.modelVariables if v.causality == "output"]
    chosen = [v for v in outputs if v.type in RECORDABLE and not getattr(v, "dimensions", None)]
    skipped = [v for v in outputs if v not in chosen]
    if skipped:
        desc.notes.append("not recorded (the native master records scalar Real, Integer and "
                          "Boolean variables): " + ", ".join(
                              f"{v.name} ({v.type}{'[]' if getattr(v, 'dimensions', None) else ''})"
                              for v in skipped))
    if not chosen:
        states = [d.variable.derivative for d in md.derivatives
                  if d.variable.derivative is not None]
        chosen = [v for v in states if v.type in RECORDABLE
                  and not getattr(v, "dimensions", None)]
        if chosen:
            desc.notes.append("the FMU has no outputs to record: recording its continuous "
                              "states " + ", ".join(v.name for v in chosen))
    if not chosen:
        problems.append("nothing to record: the FMU has no outputs the master can record; "
                        "name variables with --output-variables")
    return [f"{inst}.{v.name}" for v in chosen]


@dataclass
class Run:
    """What :func:`run` did: the result, the files, the description and its notes."""

    result: Any
    metrics: Path
    timeseries: Path
    description: Description
    system: Any


def run(fmu: str | Path, out: Path, opts: Options | None = None) -> Run:
    """Simulate ``fmu`` alone with ``opts`` through ``build_system`` and the native master;
    write ``<model>.parquet``/``.csv`` (configuration in the Parquet metadata) and
    ``metrics.json`` into ``out``."""
    from orchestrator.common.results import output_lock, sha256_file
    from orchestrator.cosim.master import MasterError, failed_result, simulate, write_run

    fmu, opts = Path(fmu), opts or Options()
    desc = describe(fmu, opts)

    def configure(cfg: dict[str, Any]) -> None:
        inst_cfg = cfg["fmus"][desc.instance]
        inst_cfg["path"] = str(fmu.resolve())
        inst_cfg["sha256"] = sha256_file(fmu)
        cfg["source"] = str(fmu.resolve())
        cfg["single_fmu"] = {
            "interface": desc.interface, "instance": desc.instance,
            "start_values": list(opts.start_values),
            "input_file": None if opts.input_file is None
            else str(Path(opts.input_file).resolve()),
            "output_variables": None if opts.output_variables is None
            else list(opts.output_variables),
            "fmi_call_log": None if opts.log_fmi_calls is None
            else str(Path(opts.log_fmi_calls).resolve()),
            "notes": desc.notes,
        }

    strip = f"{desc.instance}."
    with tempfile.TemporaryDirectory(prefix="exo-single-") as tmp:
        if opts.log_fmi_calls is not None:
            from orchestrator.cosim.call_log import logged_copy

            logged = logged_copy(fmu, Path(opts.log_fmi_calls), Path(tmp))
            desc.raw["fmus"][desc.instance]["path"] = str(logged)
        try:
            system = build_system(desc.raw, source=None)
        except SystemDescriptionError as exc:
            raise SystemDescriptionError(str(fmu), [desc.translate(p) for p in exc.problems]
                                         ) from None
        with output_lock(out):
            try:
                result = simulate(system)
            except MasterError as exc:
                exc.written = write_run(system, failed_result(system, exc), out, strip,
                                        configure)[1]
                raise
            parquet, metrics = write_run(system, result, out, strip, configure)
    return Run(result, metrics, parquet, desc, system)
