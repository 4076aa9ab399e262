"""System descriptions: FMUs, parameters, connections, signals, noise (TOML), checked on load.

A system file::

    [system]
    name = "plant_arm"
    description = "Exoskeleton plant and human arm through the cuff"
    start = 0.0
    stop = 5.0
    output_interval = 1e-3
    signal_step = 1e-4            # grid of sampled signals (default 1e-4 s)
    seed = 1                      # noise seed (each [[noise]] may give its own)
    rtol = 1e-6                   # integrator tolerances, largest step (0: no limit)
    atol = 1e-8
    max_step = 0.0
    solver = "auto"               # "cvode" (BDF), "ros34pw2" or "ros23" (Rosenbrock-W), or
                                  # "auto": ros23 when CS FMUs sample the ME ones, else cvode

    [fmus.plant]
    model = "ExoskeletonPlant"    # a project model (build/fmus/fmi<version>/), or
    # path = "some.fmu"           # an FMU file, relative to this file
    fmi_version = "2"             # project models: "2" (default) or "3"; a path's FMU
                                  # version is read from the file (both run natively)
    kind = "ME"                   # "ME" (integrated by the master) or "CS" (stepped)
    # period = 1e-3               # CS: sample period (s)
    # cs_outputs = "step_end"     # CS: how the outputs after DoStep(t, h) are read (below)
    parameters = { M_payload = 1.1 }

    [[connections]]
    from = "plant.theta_p"
    to = "arm.theta_p"

    [[signals]]                   # drives an input (see orchestrator/cosim/signals.py)
    to = "arm.tau_h"
    type = "sine"
    amplitude = 0.5
    frequency = 1.0

    [[noise]]                     # added to an input (after its connection or signal)
    to = "arm.theta_p"
    variance = 0.06
    cutoff = 100.0

    [record]
    variables = ["plant.theta_p", "arm.tau_act"]

    [[events]]                    # scheduled parameter change (a time event)
    time = 20.0
    set = "plant.M_payload"       # FMU.PARAMETER: a tunable parameter
    value = 2.0

A scheduled parameter change is applied at exactly ``time`` (start < time < stop): for a
Model Exchange FMU the integration stops there, the FMU enters event mode, the parameter is
set (fmi2SetReal/Integer/Boolean) and the event iteration runs before the solver restarts;
for a Co-Simulation FMU it is set before the FMU's first step at or after ``time``. Only
parameters with ``variability = "tunable"`` can change after initialisation (FMI 2.0).

Co-Simulation FMUs step from ``start`` by ``period``; the last step is shortened to end at
``stop`` when ``stop - start`` is not a multiple of the period (no step ever goes past the
stop time), except for an FMU that declares ``canHandleVariableCommunicationStepSize =
false``: then the run ends at its last communication point before ``stop`` and says so
(``Result.stop_reason``). ``cs_outputs`` says what the outputs after ``DoStep(t, h)`` are:
``"sample"`` (the default) the FMU's answer to the sample at ``t``, held and recorded from
``t`` on (a sampled controller: computed at the sample instant, output from it);
``"step_end"`` the FMU's values at ``t + h``, which is how FMI defines them and what a model
run as Co-Simulation gives: the master reads the outputs at every communication point
(after setting the inputs there, before the step) and at the end of the run.

An FMU that asks to terminate (FMI 2.0: ``fmi2NewDiscreteStates`` or
``fmi2CompletedIntegratorStep`` with ``terminateSimulation``, ``fmi2DoStep`` returning
``fmi2Discard`` with ``fmi2GetBooleanStatus(fmi2Terminated)``; FMI 3.0:
``terminateSimulation`` of ``fmi3UpdateDiscreteStates``, ``fmi3CompletedIntegratorStep`` or
``fmi3DoStep``) ends the run at that time, with the results up to it and the reason.

FMI 3.0 variables: Float64, Int32 and Boolean scalars are exchanged; a Float64 array whose
sizes are known (fixed, or from the start values of structural parameters) is exchanged by
element, named ``A[2,3]`` (1-based, row-major; ``x0[2]`` for one dimension), and may be set
whole (``parameters = { A = [[-1.0, 0.0], [0.0, -2.0]] }``, nested or flat). Structural
parameters keep their start values. Other types (Float32, the 8-, 16- and 64-bit integers,
Enumeration, String, Binary), whole arrays and clocks are refused by name where a system
connects, records or sets them; an FMU with clocks is refused when it is loaded.

:func:`load_system` reports every problem it finds at once (:class:`SystemDescriptionError`): unknown
FMU or variable (with the closest names), causality, type and variability mismatches,
inputs driven twice, unconnected inputs without a start value, algebraic loops (the
variables on the loop, from the FMUs' direct-feedthrough dependencies), incompatible sample
periods.
"""

from __future__ import annotations

import copy
import difflib
import graphlib
import itertools
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fmpy import read_model_description

from orchestrator.common import memory
from orchestrator.common.errors import ExoError, not_utf8
from orchestrator.common.paths import FILE_NAME_RULE, FMU_DIR, plain_file_name
from orchestrator.cosim.signals import (
    NoiseSpec,
    SignalError,
    Table,
    band_limited_noise,
    signal_table,
)


class SystemDescriptionError(ExoError, ValueError):
    """A system description that does not hold together; ``problems`` lists every one."""

    def __init__(self, source: str, problems: list[str]) -> None:
        super().__init__(f"{source}:\n  " + "\n  ".join(problems))
        self.problems = problems


_SYSTEM_KEYS = {"name", "description", "start", "stop", "output_interval", "signal_step",
                "seed", "rtol", "atol", "max_step", "solver"}
AUTO_SAMPLED = "ros23"
"""The integrator "auto" picks for ME states next to sampled CS FMUs (bench/bench_master.py)."""
SOLVERS = ("auto", "cvode", "ros34pw2", "ros23")
_FMU_KEYS = {"model", "path", "fmi_version", "kind", "period", "parameters", "cs_outputs"}
CS_OUTPUTS = ("sample", "step_end")
"""How a Co-Simulation FMU's outputs after DoStep(t, h) are read (module docstring)."""
_TOP_KEYS = {"system", "fmus", "connections", "signals", "noise", "record", "events"}
_EVENT_KEYS = {"time", "set", "value"}
_TYPE_NAMES = {"Real": "Real", "Float64": "Real", "Integer": "Integer", "Int32": "Integer",
               "Boolean": "Boolean"}
_EXCHANGED = frozenset(_TYPE_NAMES.values())


@dataclass
class Var:
    name: str
    vr: int
    type: str             # Real | Integer | Boolean (else not exchanged: its FMI type)
    causality: str
    variability: str
    start: Any
    array: str | None = None
    """An element of this Float64 array variable (FMI 3.0), at ``index`` (row-major)."""
    index: int = -1


@dataclass(frozen=True)
class ArrayVar:
    """An FMI 3.0 Float64 array variable of known shape (its elements: ``Var.array``)."""

    name: str
    vr: int
    shape: tuple[int, ...]
    start: tuple[float, ...] | None
    """The start values, row-major (None when the file gives none)."""
    elements: tuple[str, ...]
    sized_by: tuple[str, ...] = ()
    """The structural parameters its dimensions refer to."""

    @property
    def size(self) -> int:
        return len(self.elements)


@dataclass
class FmuInstance:
    name: str
    path: Path
    fmi_version: str
    kind: str             # ME | CS
    period: float | None
    parameters: dict[str, Any]
    identifier: str
    guid: str
    variables: dict[str, Var]
    n_states: int
    n_event_indicators: int
    depends: dict[str, set[str] | None]
    """Output name -> the inputs it depends on directly (None: not declared, all inputs)."""
    default_step: float | None = None
    variable_step: bool = True
    states: list[str] = field(default_factory=list)
    """ME: the continuous states in the order of fmi2GetContinuousStates."""
    cs_outputs: str = "sample"
    """CS: how the outputs after DoStep(t, h) are read: "sample" or "step_end"."""
    arrays: dict[str, ArrayVar] = field(default_factory=dict)
    """FMI 3.0 Float64 arrays of known shape, by name."""

    def inputs(self) -> list[str]:
        """The scalar inputs (array inputs: their elements)."""
        return [n for n, v in self.variables.items()
                if v.causality == "input" and n not in self.arrays]

    def start_values(self) -> list[tuple[Var, Any]]:
        """The ``parameters`` table as (variable, value), whole arrays as their elements."""
        out: list[tuple[Var, Any]] = []
        for name, value in self.parameters.items():
            if name in self.arrays:
                flat = _flatten(value)
                out.extend((self.variables[e], x)
                           for e, x in zip(self.arrays[name].elements, flat, strict=True))
            else:
                out.append((self.variables[name], value))
        return out


def _flatten(value: Any) -> list[Any]:
    """A nested list of values, row-major."""
    if isinstance(value, list):
        return [x for item in value for x in _flatten(item)]
    return [value]


@dataclass(frozen=True)
class Ref:
    fmu: str
    var: str

    def __str__(self) -> str:
        return f"{self.fmu}.{self.var}"


@dataclass
class System:
    name: str
    description: str
    source: Path | None
    start: float
    stop: float
    output_interval: float
    signal_step: float
    seed: int
    rtol: float
    atol: float
    max_step: float
    fmus: dict[str, FmuInstance]
    connections: list[tuple[Ref, Ref]]
    signals: list[tuple[Ref, Table, dict[str, Any]]]
    noise: list[tuple[Ref, Table, NoiseSpec]]
    record: list[Ref]
    raw: dict[str, Any] = field(repr=False, default_factory=dict)
    events: list[tuple[float, Ref, Any]] = field(default_factory=list)
    """Scheduled parameter changes (time, FMU.parameter, value), sorted by time."""
    schedule: list[tuple[str, Ref]] = field(default_factory=list)
    """Continuous-phase order: ("get", output) and ("set", input) of the ME FMUs."""
    solver: str = "auto"
    """Integrator of the ME states: "cvode", "ros34pw2", "ros23" or "auto" (see
    :attr:`integrator`)."""

    @property
    def integrator(self) -> str:
        """The integrator that runs: ``solver``, with "auto" resolved to :data:`AUTO_SAMPLED`
        (a one-step Rosenbrock-W method: nothing to restart at the sample instants) when Co-Simulation
        FMUs are sampled next to ME FMUs with states, else "cvode" (BDF: long steps on free
        motion)."""
        if self.solver != "auto":
            return self.solver
        me_states = any(f.kind == "ME" and f.n_states for f in self.fmus.values())
        sampled = any(f.kind == "CS" for f in self.fmus.values())
        return AUTO_SAMPLED if me_states and sampled else "cvode"


# ---------------------------------------------------------------------------------------


def parse_value(text: str) -> Any:
    """A --set value: TOML scalar syntax (numbers, true/false, quoted strings)."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """``--set`` assignments: ``FMU.VAR=VALUE`` (a parameter or start value) or
    ``system.KEY=VALUE`` (stop, rtol, seed, ...)."""
    data = copy.deepcopy(raw)
    for item in overrides:
        if "=" not in item:
            raise SystemDescriptionError("--set", [f"{item!r}: expected NAME=VALUE"])
        lhs, rhs = item.split("=", 1)
        value = parse_value(rhs.strip())
        parts = lhs.strip().split(".")
        if len(parts) != 2 or not all(parts):
            raise SystemDescriptionError("--set", [f"{lhs!r}: expected FMU.VARIABLE or system.KEY"])
        owner, key = parts
        if owner == "system":
            data.setdefault("system", {})[key] = value
        else:
            fmus = data.get("fmus", {})
            if owner not in fmus:
                known = ", ".join(sorted(fmus)) or "none"
                raise SystemDescriptionError("--set", [f"{lhs!r}: no FMU {owner!r} in the system ({known})"])
            _check_not_driven(data, lhs.strip())
            fmus[owner].setdefault("parameters", {})[key] = value
    return data


def _check_not_driven(raw: Mapping[str, Any], target: str) -> None:
    """``--set FMU.INPUT`` on an input that a connection or a signal drives would be
    overwritten by it from the start: an error, not a value silently ignored."""
    drivers = [f"the connection from {c.get('from')}" for c in raw.get("connections", [])
               if isinstance(c, dict) and c.get("to") == target]
    drivers += [f"a {s.get('type')} signal" for s in raw.get("signals", [])
                if isinstance(s, dict) and s.get("to") == target]
    if drivers:
        raise SystemDescriptionError("--set", [
            (f"{target!r}: this input is driven by {' and '.join(drivers)}, which sets it at "
            "every step; a value given here would be ignored (set the value at its source, or "
            "remove the connection or signal)")])


def _closest(name: str, options: Sequence[str]) -> str:
    near = difflib.get_close_matches(name, list(options), n=3)
    return f" (did you mean {', '.join(near)}?)" if near else ""


def _read_fmu(name: str, spec: Mapping[str, Any], base: Path, problems: list[str]
              ) -> FmuInstance | None:
    where = f"fmus.{name}"
    for key in sorted(set(spec) - _FMU_KEYS):
        problems.append(f"{where}: unknown key {key!r} (allowed: {', '.join(sorted(_FMU_KEYS))})")
    kind = spec.get("kind", "ME")
    if kind not in ("ME", "CS"):
        problems.append(f"{where}: kind must be 'ME' or 'CS', got {kind!r}")
        return None
    version = str(spec.get("fmi_version", "2"))
    if "model" in spec and "path" in spec:
        problems.append(f"{where}: give 'model' (a project model) or 'path' (an FMU file), "
                        "not both")
        return None
    if "model" in spec and not plain_file_name(spec["model"]):
        problems.append(f"{where}: 'model' must be a project model name without a directory "
                        f"(an FMU file goes in 'path'), got {spec['model']!r}")
        return None
    if "model" in spec:
        path = FMU_DIR / f"fmi{version}" / f"{spec['model']}.fmu"
        if version not in ("2", "3"):
            problems.append(f"{where}: fmi_version must be '2' or '3', got {version!r}")
            return None
        if not path.is_file():
            known = sorted(p.stem for p in (FMU_DIR / f"fmi{version}").glob("*.fmu"))
            problems.append(f"{where}: unknown FMU: no project model {spec['model']!r} "
                            f"({path} does not exist; build with `exo build fmus`)"
                            f"{_closest(str(spec['model']), known)}")
            return None
    elif "path" in spec:
        path = Path(str(spec["path"]))
        if not path.is_absolute():
            path = base / path
        if not path.is_file():
            problems.append(f"{where}: unknown FMU: {path} does not exist")
            return None
    else:
        problems.append(f"{where}: needs 'model' (a project model name) or 'path'")
        return None
    try:
        md = read_model_description(str(path))
    except Exception as exc:  # noqa: BLE001 - any unreadable FMU is a user error here
        problems.append(f"{where}: cannot read {path}: {exc}")
        return None
    version = "3" if md.fmiVersion.startswith("3") else "2"
    clocks = [v.name for v in md.modelVariables if v.type == "Clock"]
    if clocks:
        offered = ", ".join(name for name, i in (("Model Exchange", md.modelExchange),
                                                 ("Co-Simulation", md.coSimulation),
                                                 ("Scheduled Execution",
                                                  getattr(md, "scheduledExecution", None)))
                            if i is not None)
        problems.append(f"{where}: {path} has FMI 3.0 clocks ({', '.join(clocks)}; it offers "
                        f"{offered}): the native master does not run clocked FMUs "
                        "(Scheduled Execution, clocked Co-Simulation or Model Exchange)")
        return None
    iface = md.modelExchange if kind == "ME" else md.coSimulation
    if iface is None:
        problems.append(f"{where}: {path} has no {'Model Exchange' if kind == 'ME' else 'Co-Simulation'}"
                        " interface")
        return None
    cs_outputs = spec.get("cs_outputs", "sample")
    if cs_outputs not in CS_OUTPUTS:
        problems.append(f"{where}: 'cs_outputs' must be one of "
                        f"{', '.join(map(repr, CS_OUTPUTS))}, got {cs_outputs!r}")
        cs_outputs = "sample"
    elif "cs_outputs" in spec and kind != "CS":
        problems.append(f"{where}: 'cs_outputs' applies to Co-Simulation FMUs only "
                        "(kind = 'CS')")
    variables: dict[str, Var] = {}
    arrays: dict[str, ArrayVar] = {}
    for v in md.modelVariables:
        variables[v.name] = Var(v.name, int(v.valueReference),
                                # an FMI 3.0 array variable is not a scalar: its elements are
                                f"{v.type}[]" if getattr(v, "dimensions", None) else
                                _TYPE_NAMES.get(v.type, v.type), v.causality, v.variability,
                                v.start)
        array = _array(v)
        if array is not None:
            arrays[v.name] = array
            for k, element in enumerate(array.elements):
                variables[element] = Var(element, int(v.valueReference), "Real", v.causality,
                                         v.variability,
                                         None if array.start is None else array.start[k],
                                         array=v.name, index=k)
    inputs = {n for n, v in variables.items() if v.causality == "input"}
    depends: dict[str, set[str] | None] = {}
    for out in md.outputs:
        deps = out.dependencies
        depends[out.variable.name] = (None if deps is None
                                      else {d.name for d in deps if d.name in inputs})
    period = spec.get("period")
    if kind == "CS":
        if period is None:
            problems.append(f"{where}: a Co-Simulation FMU needs 'period' (its sample period, s)")
        elif not isinstance(period, (int, float)) or isinstance(period, bool) or not period > 0:
            problems.append(f"{where}: 'period' must be a number > 0, got {period!r}")
            period = None
    elif period is not None:
        problems.append(f"{where}: 'period' applies to Co-Simulation FMUs only (kind = 'CS')")
        period = None
    params = spec.get("parameters", {})
    if not isinstance(params, dict):
        problems.append(f"{where}: 'parameters' must be a table")
        params = {}
    de = md.defaultExperiment
    states: list[str] = []
    n_states = 0
    for d in md.derivatives if kind == "ME" else []:
        state = d.variable.derivative
        size = _size(d.variable)
        if size is None:
            problems.append(f"{where}: the continuous state {d.variable.name} is an array "
                            "whose sizes are not known (the master counts states from the "
                            "dimensions and the structural parameters' start values)")
            return None
        n_states += size
        if state is not None:
            states.extend(arrays[state.name].elements if state.name in arrays
                          else [state.name])
    return FmuInstance(
        name=name, path=path.resolve(), fmi_version=version, kind=kind,
        period=None if period is None else float(period), parameters=dict(params),
        identifier=iface.modelIdentifier, guid=md.guid, variables=variables,
        n_states=n_states,
        n_event_indicators=(md.numberOfEventIndicators or 0) if kind == "ME" else 0,
        depends=depends,
        default_step=None if de is None or de.stepSize is None else float(de.stepSize),
        variable_step=bool(getattr(md.coSimulation, "canHandleVariableCommunicationStepSize",
                                   True)) if md.coSimulation else True,
        states=states if kind == "ME" else [],
        cs_outputs=str(cs_outputs), arrays=arrays,
    )


def _size(v: Any) -> int | None:
    """Number of values of a model variable: 1 for a scalar, the product of its shape for an
    array (FMPy resolves the dimensions, structural parameters by their start values), None
    when the shape is not known."""
    dims = getattr(v, "dimensions", None)
    if not dims:
        return 1
    shape = tuple(getattr(v, "shape", ()) or ())
    if len(shape) != len(dims) or not all(isinstance(n, int) and n > 0 for n in shape):
        return None
    return math.prod(shape)


def _array(v: Any) -> ArrayVar | None:
    """A Float64 array variable of known shape with its element names, else None."""
    dims = getattr(v, "dimensions", None)
    if not dims or v.type != "Float64" or _size(v) is None:
        return None
    shape = tuple(int(n) for n in v.shape)
    elements = tuple(f"{v.name}[{','.join(str(i + 1) for i in idx)}]"
                     for idx in itertools.product(*(range(n) for n in shape)))
    start = None
    if v.start is not None:
        try:
            values = tuple(float(x) for x in str(v.start).split())
        except ValueError:
            values = ()
        start = values if len(values) == len(elements) else None
    sized_by = tuple(d.variable.name for d in dims if getattr(d, "variable", None) is not None)
    return ArrayVar(v.name, int(v.valueReference), shape, start, elements, sized_by)


def _ref(text: Any, fmus: Mapping[str, FmuInstance], where: str, problems: list[str]
         ) -> tuple[Ref, Var] | None:
    if not isinstance(text, str) or text.count(".") < 1:
        problems.append(f"{where}: {text!r} is not FMU.VARIABLE")
        return None
    fmu, var = text.split(".", 1)
    if fmu not in fmus:
        problems.append(f"{where}: unknown FMU {fmu!r}{_closest(fmu, list(fmus))}")
        return None
    v = fmus[fmu].variables.get(var)
    if v is None:
        problems.append(f"{where}: FMU {fmu!r} has no variable {var!r}"
                        f"{_closest(var, list(fmus[fmu].variables))}")
        return None
    if v.type not in _EXCHANGED:
        problems.append(f"{where}: {_not_exchanged(fmus[fmu], var)}")
        return None
    return Ref(fmu, var), v


def _not_exchanged(inst: FmuInstance, var: str) -> str:
    """Why the master cannot connect, record or set ``var``."""
    v = inst.variables[var]
    text = (f"{inst.name}.{var} is of type {v.type}; the native master exchanges scalar "
            "Real, Integer and Boolean variables (FMI 3.0: Float64, Int32, Boolean)")
    if var in inst.arrays:
        first = inst.arrays[var].elements[0]
        return text + f" and the elements of Float64 arrays: name an element ({first}, ...)"
    if v.type.endswith("[]"):
        return text + " and the elements of Float64 arrays of known size"
    if v.type in ("String", "Binary"):
        return text + f"; {v.type} values are not passed or recorded" + (
            " (left unconnected, the input keeps its start value)"
            if v.causality == "input" else "")
    return text


INT32_MIN, INT32_MAX = -2**31, 2**31 - 1
"""The range of an FMI Integer (FMI 2.0 fmi2Integer, FMI 3.0 Int32): a larger value would
wrap in the C call, so it is refused here."""


def _value_problem(v: Var, value: Any) -> str | None:
    """What is wrong with setting ``v`` to ``value``: its type, or its range."""
    if (err := _check_value(v, value)) is not None:
        return f"type mismatch: {err}"
    if v.type == "Integer" and not INT32_MIN <= value <= INT32_MAX:
        return (f"out of range: an Integer (32-bit) needs a value in [{INT32_MIN}, "
                f"{INT32_MAX}], got {value!r}")
    return None


def _check_value(v: Var, value: Any) -> str | None:
    if v.type.endswith("[]"):
        return f"{v.name} is an array of {v.type[:-2]} of unknown size; it cannot be set"
    if v.type == "Real":
        ok = isinstance(value, (int, float)) and not isinstance(value, bool) and \
            math.isfinite(float(value))
        return None if ok else f"a Real needs a finite number, got {value!r}"
    if v.type == "Integer":
        if not isinstance(value, int) or isinstance(value, bool):
            return f"an Integer needs an integer, got {value!r}"
        return None
    if v.type == "Boolean":
        return None if isinstance(value, bool) else f"a Boolean needs true/false, got {value!r}"
    return f"type {v.type} is not supported"


def load_system(path: str | Path, overrides: Sequence[str] = ()) -> System:
    """Read, override (``--set``) and check a system file."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise SystemDescriptionError(str(path), [f"cannot read: {exc}"]) from exc
    except UnicodeDecodeError as exc:
        raise SystemDescriptionError(str(path), [not_utf8(exc)]) from None
    except tomllib.TOMLDecodeError as exc:
        raise SystemDescriptionError(str(path), [f"not valid TOML: {exc}"]) from exc
    return build_system(apply_overrides(raw, overrides), source=path)



def build_system(raw: Mapping[str, Any], source: Path | None = None) -> System:
    """Check a system description (parsed TOML) and resolve it."""
    problems: list[str] = []
    label = str(source) if source else "system"
    base = source.parent if source else Path.cwd()
    _check_top_level_keys(raw, problems)
    run = _read_settings(raw, problems)
    fmus = _read_fmus(raw, base, problems)
    _check_parameters(fmus, problems)
    driven: dict[Ref, str] = {}
    connections = _read_connections(raw, fmus, driven, problems)
    signals = _read_signals(raw, fmus, run, base, driven, problems)
    noise = _read_noise(raw, fmus, run, problems)
    _check_undriven_inputs(fmus, driven, problems)
    _check_sample_periods(fmus, problems)
    record = _read_record(raw, fmus, problems)
    events = _read_events(raw, fmus, run, problems)
    _check_result_size(run, record, problems)
    sysd = dict(raw.get("system", {}))
    name = sysd.get("name", source.stem if source else "system")
    if not plain_file_name(name):
        problems.append("system: 'name' must be a plain file name (it names the result files "
                        f"in the output folder; {FILE_NAME_RULE}), got {name!r}")
    system = System(
        name=str(name),
        description=str(sysd.get("description", "")), source=source, start=run.start,
        stop=run.stop, output_interval=run.output_interval, signal_step=run.signal_step,
        seed=run.seed, rtol=run.rtol, atol=run.atol, max_step=run.max_step, fmus=fmus,
        connections=connections, signals=signals, noise=noise, record=record, raw=dict(raw),
        events=events, solver=run.solver,
    )
    if not problems:
        _set_schedule(system, problems)
    if problems:
        raise SystemDescriptionError(label, problems)
    return system


@dataclass(frozen=True)
class _Settings:
    """The checked values of the ``[system]`` table (NaN for a missing or bad number)."""

    start: float
    stop: float
    output_interval: float
    signal_step: float
    seed: int
    rtol: float
    atol: float
    max_step: float
    solver: str


def _check_result_size(run: _Settings, record: Sequence[Ref], problems: list[str]) -> None:
    """The result array (time and the recorded variables at every output instant) fits in
    memory: refused before anything is allocated, with the number of rows and the bytes."""
    span, dt = run.stop - run.start, run.output_interval
    if not (math.isfinite(span) and span > 0 and math.isfinite(dt) and dt > 0):
        return
    rows = math.floor(span / dt + 1e-9) + 1
    cols = len(record) + 1
    why = memory.too_large(rows * cols, f"system: the output grid has {memory.count(rows)} "
                           f"rows ((stop - start) / output_interval = {span:g} s / {dt:g} s) "
                           f"x {cols} columns")
    if why is not None:
        problems.append(f"{why}; raise output_interval or shorten the run")


def _check_top_level_keys(raw: Mapping[str, Any], problems: list[str]) -> None:
    for key in sorted(set(raw) - _TOP_KEYS):
        problems.append(f"unknown top-level key {key!r} (allowed: {', '.join(sorted(_TOP_KEYS))})")


def _number(sysd: Mapping[str, Any], key: str, default: float | None,
            problems: list[str]) -> float:
    """``[system] key`` as a finite float (``default`` when absent; None: required)."""
    val = sysd.get(key, default)
    if val is None:
        problems.append(f"system: '{key}' is required")
        return math.nan
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
        problems.append(f"system: '{key}' must be a finite number, got {val!r}")
        return math.nan
    return float(val)


def _read_settings(raw: Mapping[str, Any], problems: list[str]) -> _Settings:
    """The ``[system]`` table: known keys, times, steps, tolerances, seed and solver."""
    sysd = dict(raw.get("system", {}))
    for key in sorted(set(sysd) - _SYSTEM_KEYS):
        problems.append(f"system: unknown key {key!r} (allowed: {', '.join(sorted(_SYSTEM_KEYS))})")

    def num(key: str, default: float | None) -> float:
        return _number(sysd, key, default, problems)

    start, stop = num("start", 0.0), num("stop", None)
    dt_out, dt_sig = num("output_interval", 1e-3), num("signal_step", 1e-4)
    rtol, atol, max_step = num("rtol", 1e-6), num("atol", 1e-8), num("max_step", 0.0)
    seed = sysd.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        problems.append(f"system: 'seed' must be an integer >= 0, got {seed!r}")
        seed = 0
    if stop <= start:
        problems.append(f"system: stop ({stop}) must be greater than start ({start})")
    for key, val in (("output_interval", dt_out), ("signal_step", dt_sig), ("rtol", rtol),
                     ("atol", atol)):
        if not val > 0:
            problems.append(f"system: '{key}' must be > 0, got {val}")
    if max_step < 0:
        problems.append("system: 'max_step' must be >= 0 (0: no limit)")
    solver = sysd.get("solver", "auto")
    if solver not in SOLVERS:
        problems.append(f"system: 'solver' must be one of {', '.join(map(repr, SOLVERS))}, "
                        f"got {solver!r}")
        solver = "auto"
    return _Settings(start=start, stop=stop, output_interval=dt_out, signal_step=dt_sig,
                     seed=int(seed), rtol=rtol, atol=atol, max_step=max_step,
                     solver=str(solver))


def _read_fmus(raw: Mapping[str, Any], base: Path, problems: list[str]
               ) -> dict[str, FmuInstance]:
    """The ``[fmus.NAME]`` tables, each FMU read and its interface checked."""
    fmus: dict[str, FmuInstance] = {}
    fmu_specs = raw.get("fmus", {})
    if not isinstance(fmu_specs, dict) or not fmu_specs:
        problems.append("fmus: a system needs at least one FMU ([fmus.NAME])")
        fmu_specs = {}
    for name, spec in fmu_specs.items():
        if not isinstance(spec, dict):
            problems.append(f"fmus.{name}: must be a table")
            continue
        inst = _read_fmu(name, spec, base, problems)
        if inst is not None:
            fmus[name] = inst
    return fmus


def _check_parameters(fmus: Mapping[str, FmuInstance], problems: list[str]) -> None:
    """Parameters and start values: the variable exists, may be set, and the value fits its
    type (a whole array: one value per element)."""
    for inst in fmus.values():
        for pname, value in inst.parameters.items():
            v = inst.variables.get(pname)
            where = f"fmus.{inst.name}.parameters.{pname}"
            if v is None:
                problems.append(f"{where}: FMU {inst.name!r} has no variable {pname!r}"
                                f"{_closest(pname, list(inst.variables))}")
                continue
            if v.causality == "structuralParameter":
                sized = [a.name for a in inst.arrays.values() if pname in a.sized_by]
                problems.append(f"{where}: {pname!r} is a structural parameter"
                                + (f" (it sizes {', '.join(sized)})" if sized else "")
                                + "; the master keeps structural parameters at their start "
                                "values (it does not use configuration mode)")
                continue
            if pname in inst.arrays:
                err = _check_array_value(inst, inst.arrays[pname], value)
                if err is not None:
                    problems.append(f"{where}: type mismatch: {err}")
                    continue
                v = inst.variables[inst.arrays[pname].elements[0]]
                value = _flatten(value)[0]
            if v.causality not in ("parameter", "input") and v.start is None:
                problems.append(f"{where}: causality mismatch: {pname!r} is a "
                                f"{v.causality} without a start value; only parameters, "
                                "inputs and variables with an exact start can be set")
                continue
            if v.causality in ("calculatedParameter", "independent"):
                problems.append(f"{where}: causality mismatch: {pname!r} is a "
                                f"{v.causality} and cannot be set")
                continue
            if (err := _value_problem(v, value)) is not None:
                problems.append(f"{where}: {err}")


def _check_array_value(inst: FmuInstance, array: ArrayVar, value: Any) -> str | None:
    """A whole array's value: a (nested) list of finite numbers, one per element."""
    flat = _flatten(value)
    if not isinstance(value, list) or len(flat) != array.size:
        shape = "x".join(map(str, array.shape))
        return (f"{array.name} is a {shape} Float64 array: give {array.size} numbers "
                "(a nested or flat list, row-major) or set its elements "
                f"({array.elements[0]}, ...)")
    for x in flat:
        err = _check_value(inst.variables[array.elements[0]], x)
        if err is not None:
            return f"{array.name}: {err}"
    return None


def _drive(driven: dict[Ref, str], ref: Ref, by: str, where: str, problems: list[str]) -> None:
    """Record that ``by`` drives the input ``ref``; an input is driven once."""
    if ref in driven:
        problems.append(f"{where}: input {ref} is already driven by {driven[ref]}")
    else:
        driven[ref] = by


def _read_connections(raw: Mapping[str, Any], fmus: Mapping[str, FmuInstance],
                      driven: dict[Ref, str], problems: list[str]) -> list[tuple[Ref, Ref]]:
    """The ``[[connections]]``: each checked, its input marked driven."""
    connections: list[tuple[Ref, Ref]] = []
    for k, c in enumerate(raw.get("connections", [])):
        where = f"connections[{k}]"
        pair = _read_connection(c, fmus, where, problems)
        if pair is None:
            continue
        sref, dref = pair
        _drive(driven, dref, f"connection from {sref}", where, problems)
        connections.append((sref, dref))
    return connections


def _read_connection(c: Any, fmus: Mapping[str, FmuInstance], where: str,
                     problems: list[str]) -> tuple[Ref, Ref] | None:
    """One connection: an output to an input of the same type, no continuous output into a
    discrete ME input; None (and a problem) otherwise."""
    if not isinstance(c, dict) or set(c) != {"from", "to"}:
        problems.append(f"{where}: needs exactly 'from' and 'to'")
        return None
    src, dst = _ref(c["from"], fmus, where, problems), _ref(c["to"], fmus, where, problems)
    if src is None or dst is None:
        return None
    (sref, sv), (dref, dv) = src, dst
    if sv.causality != "output":
        problems.append(f"{where}: causality mismatch: {sref} is a {sv.causality}, a "
                        "connection starts at an output")
        return None
    if dv.causality != "input":
        problems.append(f"{where}: causality mismatch: {dref} is a {dv.causality}, a "
                        "connection ends at an input")
        return None
    if sv.type != dv.type:
        problems.append(f"{where}: type mismatch: {sref} is {sv.type}, {dref} is {dv.type}")
        return None
    if (dv.variability == "discrete" and sv.variability == "continuous"
            and fmus[sref.fmu].kind == "ME" and fmus[dref.fmu].kind == "ME"):
        problems.append(f"{where}: variability mismatch: continuous output {sref} cannot "
                        f"drive the discrete input {dref} (it may change only at events)")
        return None
    return sref, dref


def _read_signals(raw: Mapping[str, Any], fmus: Mapping[str, FmuInstance], run: _Settings,
                  base: Path, driven: dict[Ref, str], problems: list[str]
                  ) -> list[tuple[Ref, Table, dict[str, Any]]]:
    """The ``[[signals]]``: each checked and sampled into a table, its input marked driven."""
    signals: list[tuple[Ref, Table, dict[str, Any]]] = []
    for k, s in enumerate(raw.get("signals", [])):
        where = f"signals[{k}]"
        read = _read_signal(s, fmus, run, base, where, problems)
        if read is None:
            continue
        ref, table = read
        _drive(driven, ref, f"a {s.get('type')} signal", where, problems)
        signals.append((ref, table, dict(s)))
    return signals


def _read_signal(s: Any, fmus: Mapping[str, FmuInstance], run: _Settings, base: Path,
                 where: str, problems: list[str]) -> tuple[Ref, Table] | None:
    """One signal: it drives an input of a type it can produce, a discrete ME input only
    piecewise constant; its table over the run, or None (and a problem)."""
    if not isinstance(s, dict):
        problems.append(f"{where}: must be a table")
        return None
    r = _ref(s.get("to"), fmus, where, problems)
    if r is None:
        return None
    ref, v = r
    if v.causality != "input":
        problems.append(f"{where}: causality mismatch: {ref} is a {v.causality}; signals "
                        "drive inputs (set parameters under [fmus.NAME.parameters])")
        return None
    if v.type != "Real" and s.get("type") not in ("constant", "step", "csv"):
        problems.append(f"{where}: type mismatch: {ref} is {v.type}; only constant, step "
                        "and csv signals drive non-Real inputs")
        return None
    # the [system] problems (start, stop, signal_step) are reported already: check the
    # signal itself over a stand-in span rather than add a second message about them
    t0, t1, dt = run.start, run.stop, run.signal_step
    if not (math.isfinite(t0) and math.isfinite(t1) and t1 > t0):
        t0, t1 = 0.0, 1.0
    if not (math.isfinite(dt) and dt > 0):
        dt = 1e-3
    try:
        table = signal_table(s, t0, t1, dt, where, base)
    except SignalError as exc:
        problems.append(str(exc))
        return None
    if v.variability == "discrete" and table.mode == "linear" and \
            fmus[ref.fmu].kind == "ME":
        problems.append(f"{where}: variability mismatch: the discrete input {ref} cannot "
                        "follow a continuously interpolated signal")
        return None
    return ref, table


def _read_noise(raw: Mapping[str, Any], fmus: Mapping[str, FmuInstance], run: _Settings,
                problems: list[str]) -> list[tuple[Ref, Table, NoiseSpec]]:
    """The ``[[noise]]``: each checked and drawn into a table (at most one per input)."""
    noise: list[tuple[Ref, Table, NoiseSpec]] = []
    for k, n in enumerate(raw.get("noise", [])):
        entry = _read_noise_entry(k, n, fmus, run, noise, problems)
        if entry is not None:
            noise.append(entry)
    return noise


def _read_noise_entry(k: int, n: Any, fmus: Mapping[str, FmuInstance], run: _Settings,
                      noise: list[tuple[Ref, Table, NoiseSpec]], problems: list[str]
                      ) -> tuple[Ref, Table, NoiseSpec] | None:
    """One noise entry: added to a continuous (or CS) Real input without noise yet; its seed
    defaults to ``1000 seed + k``. None (and a problem) otherwise."""
    where = f"noise[{k}]"
    if not isinstance(n, dict):
        problems.append(f"{where}: must be a table")
        return None
    extra = set(n) - {"to", "variance", "cutoff", "seed", "oversample"}
    if extra:
        problems.append(f"{where}: unknown key(s) {', '.join(sorted(extra))}")
    r = _ref(n.get("to"), fmus, where, problems)
    if r is None:
        return None
    ref, v = r
    if v.causality != "input" or v.type != "Real":
        problems.append(f"{where}: noise is added to Real inputs; {ref} is a {v.type} "
                        f"{v.causality}")
        return None
    if v.variability == "discrete" and fmus[ref.fmu].kind == "ME":
        problems.append(f"{where}: variability mismatch: {ref} is a discrete input")
        return None
    if any(r2 == ref for r2, _, _ in noise):
        problems.append(f"{where}: {ref} already has noise")
        return None
    try:
        spec = NoiseSpec(variance=float(n.get("variance", math.nan)),
                         cutoff=float(n.get("cutoff", math.nan)),
                         seed=int(n.get("seed", run.seed * 1000 + k)),
                         oversample=float(n.get("oversample", 5.0)))
        return ref, band_limited_noise(spec, run.start, run.stop), spec
    except (SignalError, TypeError, ValueError) as exc:
        problems.append(f"{where}: {exc}")
        return None


def _check_undriven_inputs(fmus: Mapping[str, FmuInstance], driven: Mapping[Ref, str],
                           problems: list[str]) -> None:
    """Inputs neither connected, driven by a signal nor set need a start value."""
    for inst in fmus.values():
        for iname in inst.inputs():
            ref = Ref(inst.name, iname)
            if ref in driven or iname in inst.parameters:
                continue
            if inst.variables[iname].start is None:
                problems.append(f"input {ref} is not connected and has no start value "
                                f"(connect it, drive it with a signal or set it under "
                                f"[fmus.{inst.name}.parameters])")


def _check_sample_periods(fmus: Mapping[str, FmuInstance], problems: list[str]) -> None:
    """CS periods are integer multiples of the shortest one, and fixed-step FMUs run at
    their own step."""
    periods = sorted((inst.period, inst.name) for inst in fmus.values()
                     if inst.kind == "CS" and inst.period)
    if not periods:
        return
    base_p, base_name = periods[0]
    for p, name in periods[1:]:
        ratio = p / base_p
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            problems.append(f"incompatible sample periods: {name} ({p} s) is not an "
                            f"integer multiple of {base_name} ({base_p} s)")
    for p, name in periods:
        inst = fmus[name]
        if not inst.variable_step and inst.default_step and \
                abs(p - inst.default_step) > 1e-12 * p:
            problems.append(f"incompatible sample periods: {name} runs at a fixed "
                            f"step of {inst.default_step} s (its DefaultExperiment), "
                            f"the system asks for {p} s")


def _read_record(raw: Mapping[str, Any], fmus: Mapping[str, FmuInstance],
                 problems: list[str]) -> list[Ref]:
    """``[record] variables``: the variables to record, each FMU.VARIABLE."""
    record: list[Ref] = []
    rec = raw.get("record", {})
    names = rec.get("variables", []) if isinstance(rec, dict) else None
    if not isinstance(names, list):
        problems.append("record: 'variables' must be a list of FMU.VARIABLE")
        names = []
    for k, text in enumerate(names):
        r = _ref(text, fmus, f"record.variables[{k}]", problems)
        if r is not None:
            record.append(r[0])
    return record


def _read_events(raw: Mapping[str, Any], fmus: Mapping[str, FmuInstance], run: _Settings,
                 problems: list[str]) -> list[tuple[float, Ref, Any]]:
    """The ``[[events]]`` (scheduled parameter changes), checked and sorted by time."""
    events: list[tuple[float, Ref, Any]] = []
    ev_specs = raw.get("events", [])
    if not isinstance(ev_specs, list):
        problems.append("events: must be an array of tables ([[events]])")
        ev_specs = []
    for k, e in enumerate(ev_specs):
        event = _read_event(e, fmus, run, f"events[{k}]", problems)
        if event is not None:
            events.append(event)
    events.sort(key=lambda ev: ev[0])
    return events


def _read_event(e: Any, fmus: Mapping[str, FmuInstance], run: _Settings, where: str,
                problems: list[str]) -> tuple[float, Ref, Any] | None:
    """One parameter change: time, set, value; a time inside the run, a tunable parameter
    and a value of its type. None (and a problem) otherwise."""
    if not isinstance(e, dict):
        problems.append(f"{where}: must be a table with time, set, value")
        return None
    for key in sorted(set(e) - _EVENT_KEYS):
        problems.append(f"{where}: unknown key {key!r} (allowed: time, set, value)")
    missing = sorted(_EVENT_KEYS - set(e))
    if missing:
        problems.append(f"{where}: missing {', '.join(missing)} (a parameter change "
                        "needs time = T, set = \"FMU.PARAMETER\", value = V)")
        return None
    when = e["time"]
    if isinstance(when, bool) or not isinstance(when, (int, float)) or \
            not math.isfinite(when):
        problems.append(f"{where}: 'time' must be a finite number, got {when!r}")
        return None
    start, stop = run.start, run.stop
    if not start < when < stop:
        problems.append(f"{where}: time {when} is outside the run (start {start} < time "
                        f"< stop {stop}; at the start set the parameter's value "
                        "instead)")
        return None
    r = _ref(e["set"], fmus, where, problems)
    if r is None:
        return None
    ref, v = r
    if v.causality != "parameter":
        problems.append(f"{where}: causality mismatch: {ref} is a {v.causality}; "
                        "scheduled changes set parameters (drive inputs with [[signals]])")
        return None
    if v.variability != "tunable":
        problems.append(f"{where}: {ref} is not tunable (variability {v.variability!r}): "
                        "FMI 2.0 allows changing only tunable parameters after "
                        "initialisation")
        return None
    if (err := _value_problem(v, e["value"])) is not None:
        problems.append(f"{where}: {err}")
        return None
    return float(when), ref, e["value"]


def _set_schedule(system: System, problems: list[str]) -> None:
    """The continuous-phase order of the ME reads and writes, or the algebraic loop."""
    try:
        system.schedule = continuous_schedule(system)
    except AlgebraicLoopError as exc:
        problems.append(str(exc))


class AlgebraicLoopError(ExoError, ValueError):
    """Connections and direct feedthrough close a loop; ``loop`` lists its variables."""

    def __init__(self, loop: list[str]) -> None:
        super().__init__("algebraic loop: " + " -> ".join(loop) + " (an output depends "
                         "directly on an input that depends on the output; break it with a "
                         "state, e.g. a spring-damper, or a sampled FMU)")
        self.loop = loop


def continuous_schedule(system: System) -> list[tuple[str, Ref]]:
    """Order of reads ("get", ME output) and writes ("set", ME input) so that every value is
    read after everything it depends on (connections, declared direct feedthrough; an
    output without declared dependencies depends on every input of its FMU). CS FMUs hold
    their outputs, so they never close a loop. Raises :class:`AlgebraicLoopError`."""
    fm = system.fmus
    graph: dict[tuple[str, Ref], set[tuple[str, Ref]]] = {}
    me_inputs_driven = {dst for _, dst in system.connections if fm[dst.fmu].kind == "ME"}
    me_inputs_driven |= {r for r, _, _ in system.signals if fm[r.fmu].kind == "ME"}
    me_inputs_driven |= {r for r, _, _ in system.noise if fm[r.fmu].kind == "ME"}
    sources = {src for src, _ in system.connections if fm[src.fmu].kind == "ME"}
    for r in sorted(me_inputs_driven, key=str):
        graph.setdefault(("set", r), set())
    for src, dst in system.connections:
        if fm[src.fmu].kind == "ME":
            graph.setdefault(("get", src), set())
            if fm[dst.fmu].kind == "ME":
                graph[("set", dst)].add(("get", src))
    for src in sources:
        inst = fm[src.fmu]
        deps = inst.depends.get(src.var)
        inputs = inst.inputs() if deps is None else sorted(deps)
        for i in inputs:
            node = ("set", Ref(src.fmu, i))
            if node in graph:
                graph[("get", src)].add(node)
    try:
        order = list(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        cycle = exc.args[1]
        names = []
        for _, ref in reversed(cycle):
            if not names or names[-1] != str(ref):
                names.append(str(ref))
        raise AlgebraicLoopError(names) from None
    return order
