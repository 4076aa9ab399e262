"""Model manifests (``fmus/models/<Model>/manifest.toml``): loading and the rules of MANIFEST.md.

:func:`load_manifest` reads a manifest into a :class:`Manifest`, checks every rule of
``codegen/MANIFEST.md`` and raises :class:`ManifestError` (naming the manifest file, the
variable and the rule) for each violation found. A manifest may include shared variable files
(``[model] include``); their variables come first, in include order. The runtime's Co-Simulation solver
parameters (:data:`RUNTIME_PARAMETERS`) are appended after the manifest's variables.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, cast

from codegen import units

VarType = Literal["Real", "Integer", "Boolean"]
Causality = Literal["parameter", "calculatedParameter", "input", "output", "local"]
Variability = Literal["constant", "fixed", "tunable", "discrete", "continuous"]
Value = float | int | bool

VAR_TYPES: tuple[VarType, ...] = ("Real", "Integer", "Boolean")
CAUSALITIES: tuple[Causality, ...] = ("parameter", "calculatedParameter", "input", "output",
                                      "local")
VARIABILITIES: tuple[Variability, ...] = ("constant", "fixed", "tunable", "discrete",
                                          "continuous")

#: The causality/variability combinations FMI 2.0 and 3.0 allow (for manifest variables).
LEGAL_VARIABILITY: dict[Causality, tuple[Variability, ...]] = {
    "parameter": ("fixed", "tunable"),
    "calculatedParameter": ("fixed", "tunable"),
    "input": ("discrete", "continuous"),
    "output": ("constant", "discrete", "continuous"),
    "local": ("constant", "fixed", "tunable", "discrete", "continuous"),
}

#: Bumped whenever the generated XML or C changes meaning; part of the instantiation token.
CODEGEN_FORMAT = "exo-codegen-1"

_KEYWORDS_TEXT = (
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary _Alignas _Alignof "
    "_Atomic _Generic _Noreturn _Static_assert _Thread_local bool true false NULL"
)
C_KEYWORDS: frozenset[str] = frozenset(_KEYWORDS_TEXT.split())
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_INT32 = (-(2**31), 2**31 - 1)

_MODEL_KEYS = frozenset(
    {"name", "description", "sources", "include", "default_experiment", "author", "version",
     "license", "copyright", "source_lists", "memory", "sample_period"}
)
_MEMORY_KEYS = frozenset({"header", "type", "validate"})
_EXPERIMENT_KEYS = frozenset({"start", "stop", "step", "tolerance"})
_VARIABLE_KEYS = frozenset(
    {"name", "type", "causality", "variability", "unit", "start", "min", "max", "description",
     "state", "derivative_of", "event_indicator", "dependencies", "nominal"}
)


class ManifestError(Exception):
    """A manifest that breaks a rule of MANIFEST.md; ``problems`` lists every violation."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("\n".join(problems))
        self.problems = problems


@dataclass(frozen=True)
class DefaultExperiment:
    start: float | None = None
    stop: float | None = None
    step: float | None = None
    tolerance: float | None = None


@dataclass(frozen=True)
class Variable:
    """One model variable (a manifest variable or a runtime solver parameter)."""

    name: str
    type: VarType
    causality: Causality
    variability: Variability
    description: str
    vr: int
    """Value reference (0 is time; manifest variables 1, 2, ... in order)."""
    index: int
    """Index into the r, i or b array of ModelData (per type, in value-reference order)."""
    unit: str | None = None
    start: Value | None = None
    min: float | int | None = None
    max: float | int | None = None
    state: bool = False
    derivative_of: str | None = None
    event_indicator: bool = False
    dependencies: tuple[str, ...] | None = None
    """Outputs: the inputs and states this output depends on directly (direct feedthrough;
    FMI ModelStructure ``dependencies``); None: not declared (depends on all). A state output
    depends on its state only."""
    runtime: bool = False
    """Declared by codegen for the runtime (cs_rtol, ...), not by the manifest."""
    nominal: float | None = None
    """Real: the variable's typical magnitude (FMI ``nominal``); for a state the scale of
    its absolute tolerance in integrators (fmi2GetNominalsOfContinuousStates)."""

    @property
    def c_enum(self) -> str:
        """The C index name, e.g. ``R_theta_p``."""
        return f"{self.type[0]}_{self.name}"


@dataclass(frozen=True)
class RuntimeParameter:
    name: str
    unit: str
    start: float
    min: float
    description: str


#: The runtime's Co-Simulation solver parameters, declared here once (MANIFEST.md).
RUNTIME_PARAMETERS: tuple[RuntimeParameter, ...] = (
    RuntimeParameter("cs_rtol", "1", 1e-6, 1e-12,
                     "Relative tolerance of the Co-Simulation Dormand-Prince 5(4) integrator"),
    RuntimeParameter("cs_atol", "1", 1e-8, 1e-15,
                     "Absolute tolerance of the Co-Simulation Dormand-Prince 5(4) integrator, "
                     "per unit of each state's nominal"),
    RuntimeParameter("cs_max_step", "s", 1e-3, 1e-9,
                     "Largest internal Co-Simulation integrator step (also bounds event "
                     "detection)"),
)
RUNTIME_NAMES = frozenset(p.name for p in RUNTIME_PARAMETERS)


@dataclass(frozen=True)
class Memory:
    """``[model] memory = { header = "...", type = "..." }``: the C type (declared in the
    header, a file beside the manifest or one of its sources) of the per-instance model
    memory ``ModelData.opaque``."""

    header: Path
    type: str
    validate: str | None = None
    """optional: the model's C function that checks the memory of a restored FMU state
    (``int f(const ModelData *m, char *msg, size_t len)``, ModelInfo.validate_memory)"""


@dataclass(frozen=True)
class Manifest:
    """A validated manifest, runtime parameters appended."""

    path: Path
    name: str
    description: str
    sources: tuple[Path, ...]
    """Absolute paths of the model's C sources."""
    variables: tuple[Variable, ...]
    """Sorted by value reference (1, 2, ...); time (vr 0) is not listed."""
    digest: str
    """sha256 of the manifest file's bytes and, when it includes files, of theirs."""
    default_experiment: DefaultExperiment | None = None
    author: str | None = None
    version: str | None = None
    license: str | None = None
    copyright: str | None = None
    includes: tuple[Path, ...] = ()
    """Absolute paths of the included variable files, in include order."""
    source_lists: tuple[Path, ...] = ()
    """Absolute paths of the source-list files (``[model] source_lists``) whose C files are
    part of :attr:`sources` (after the manifest's own ``sources``)."""
    memory: Memory | None = None
    """The model memory (``[model] memory``): a C type whose size the runtime allocates."""
    sample_period: str | None = None
    """Name of the fixed Real parameter holding the sample period Ts of a sampled model."""
    _by_name: dict[str, Variable] = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self) -> None:
        self._by_name.update({v.name: v for v in self.variables})

    def variable(self, name: str) -> Variable:
        return self._by_name[name]

    def of_type(self, var_type: VarType) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.type == var_type)

    @property
    def reals(self) -> tuple[Variable, ...]:
        return self.of_type("Real")

    @property
    def integers(self) -> tuple[Variable, ...]:
        return self.of_type("Integer")

    @property
    def booleans(self) -> tuple[Variable, ...]:
        return self.of_type("Boolean")

    @property
    def states(self) -> tuple[Variable, ...]:
        """The continuous states, in manifest order (the FMI state vector order)."""
        return tuple(v for v in self.variables if v.state)

    @property
    def derivatives(self) -> tuple[Variable, ...]:
        """The derivative of each state, in the order of :attr:`states`."""
        by_state = {v.derivative_of: v for v in self.variables if v.derivative_of}
        return tuple(by_state[s.name] for s in self.states)

    @property
    def event_indicators(self) -> tuple[Variable, ...]:
        return tuple(v for v in self.variables if v.event_indicator)

    @property
    def units(self) -> tuple[str, ...]:
        """The units used, sorted by name."""
        return tuple(sorted({v.unit for v in self.variables if v.unit is not None}))

    @property
    def instantiation_token(self) -> str:
        """FMI 2.0 GUID / FMI 3.0 instantiationToken, derived from the manifest content."""
        h = hashlib.sha256(f"{CODEGEN_FORMAT}\n{self.digest}".encode()).hexdigest()
        return f"{{{h[0:8]}-{h[8:12]}-{h[12:16]}-{h[16:20]}-{h[20:32]}}}"


class _Checker:
    """Collects rule violations of one manifest (and of the files it includes)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.file = path
        """The file whose variables are being checked (the manifest or an included file)."""
        self.problems: list[str] = []

    def where(self, file: Path) -> str:
        """``<manifest>`` or ``<manifest>: included file <file>``."""
        return str(self.path) if file == self.path else f"{self.path}: included file {file}"

    def model(self, rule: str) -> None:
        self.problems.append(f"{self.path}: [model]: {rule}")

    def included(self, file: Path, rule: str) -> None:
        self.problems.append(f"{self.where(file)}: {rule}")

    def var(self, where: str, rule: str, file: Path | None = None) -> None:
        self.problems.append(f"{self.where(file or self.file)}: variable '{where}': {rule}")


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _identifier_problem(name: str) -> str | None:
    if not _IDENTIFIER.match(name):
        return f"name {name!r} is not a C identifier"
    if name in C_KEYWORDS:
        return f"name {name!r} is a C keyword"
    return None


def _value(chk: _Checker, where: str, key: str, raw: object, vtype: str) -> Value | None:
    """Check a start/min/max value against the variable's type."""
    if vtype == "Real":
        if not _is_number(raw):
            chk.var(where, f"'{key}' of a Real must be a number, got {raw!r}")
            return None
        value = float(cast(float, raw))
        if not math.isfinite(value):
            chk.var(where, f"'{key}' must be finite, got {raw!r}")
            return None
        return value
    if vtype == "Integer":
        if not isinstance(raw, int) or isinstance(raw, bool):
            chk.var(where, f"'{key}' of an Integer must be an integer, got {raw!r}")
            return None
        if not _INT32[0] <= raw <= _INT32[1]:
            chk.var(where, f"'{key}' = {raw} does not fit a 32-bit Integer")
            return None
        return raw
    if not isinstance(raw, bool):
        chk.var(where, f"'{key}' of a Boolean must be true or false, got {raw!r}")
        return None
    return raw


def _string(chk: _Checker, where: str, table: dict[str, object], key: str) -> str | None:
    raw = table.get(key)
    if raw is None:
        chk.var(where, f"'{key}' is required")
        return None
    if not isinstance(raw, str):
        chk.var(where, f"'{key}' must be a string, got {raw!r}")
        return None
    return raw


def _flag(chk: _Checker, where: str, table: dict[str, object], key: str) -> bool:
    raw = table.get(key, False)
    if not isinstance(raw, bool):
        chk.var(where, f"'{key}' must be true or false, got {raw!r}")
        return False
    return raw


@dataclass
class _Draft:
    """A manifest variable being checked (before indices are assigned)."""

    name: str
    type: VarType
    causality: Causality
    variability: Variability
    description: str
    unit: str | None
    start: Value | None
    min: float | int | None
    max: float | int | None
    state: bool
    derivative_of: str | None
    event_indicator: bool
    dependencies: tuple[str, ...] | None
    origin: Path
    """The file that declares the variable (the manifest or an included file)."""
    nominal: float | None = None


def _check_variable(chk: _Checker, pos: int, raw: object) -> _Draft | None:
    if not isinstance(raw, dict):
        chk.var(f"#{pos + 1}", "each [[variables]] entry must be a table")
        return None
    table = cast(dict[str, object], raw)
    name = table.get("name")
    where = name if isinstance(name, str) else f"#{pos + 1}"
    draft = _draft_of(chk, where, table)
    if draft is None:
        return None
    _check_variability(chk, where, draft)
    _check_unit(chk, where, table, draft)
    _check_values(chk, where, table, draft)
    _check_start_given(chk, where, table, draft)
    _check_roles(chk, where, draft)
    _check_dependencies_on_outputs(chk, where, draft)
    _check_nominal(chk, where, table, draft)
    return draft


def _draft_of(chk: _Checker, where: str, table: dict[str, object]) -> _Draft | None:
    """The keys each variable declares on its own (known keys, name, type, causality,
    variability, description, flags, derivative_of, dependencies); None when any of them is
    wrong (the rules that combine them would only repeat the problem)."""
    n_before = len(chk.problems)
    for key in sorted(set(table) - _VARIABLE_KEYS):
        chk.var(where, f"unknown key {key!r} (allowed: {', '.join(sorted(_VARIABLE_KEYS))})")

    # names are unique C identifiers, not C keywords, not `time`
    name = table.get("name")
    if not isinstance(name, str):
        chk.var(where, "'name' is required and must be a string")
    elif (problem := _identifier_problem(name)) is not None:
        chk.var(where, problem)
    elif name == "time":
        chk.var(where, "name 'time' is reserved for the independent variable (value reference 0)")
    elif name in RUNTIME_NAMES:
        chk.var(where, f"name {name!r} is reserved for the runtime's solver parameters")

    vtype = _string(chk, where, table, "type")
    if vtype is not None and vtype not in VAR_TYPES:
        chk.var(where, f"type {vtype!r} is not one of {', '.join(VAR_TYPES)}")
    causality = _string(chk, where, table, "causality")
    if causality is not None and causality not in CAUSALITIES:
        chk.var(where, f"causality {causality!r} is not one of {', '.join(CAUSALITIES)}")
    variability = _string(chk, where, table, "variability")
    if variability is not None and variability not in VARIABILITIES:
        chk.var(where, f"variability {variability!r} is not one of {', '.join(VARIABILITIES)}")
    description = _string(chk, where, table, "description")
    if description is not None and (not description.strip() or "\n" in description):
        chk.var(where, "'description' must be one non-empty line")
    state = _flag(chk, where, table, "state")
    event_indicator = _flag(chk, where, table, "event_indicator")
    derivative_of = table.get("derivative_of")
    if derivative_of is not None and not isinstance(derivative_of, str):
        chk.var(where, f"'derivative_of' must be the name of a state, got {derivative_of!r}")
        derivative_of = None
    dependencies = _dependencies(chk, where, table.get("dependencies"))
    if len(chk.problems) > n_before:
        return None
    assert isinstance(name, str) and description is not None
    return _Draft(name, cast(VarType, vtype), cast(Causality, causality),
                  cast(Variability, variability), description, None, None, None, None, state,
                  cast(str | None, derivative_of), event_indicator, dependencies, chk.file)


def _check_variability(chk: _Checker, where: str, d: _Draft) -> None:
    """The causality allows the variability (FMI)."""
    if d.variability not in LEGAL_VARIABILITY[d.causality]:
        chk.var(where, f"causality '{d.causality}' cannot have variability '{d.variability}' "
                       f"(allowed: {', '.join(LEGAL_VARIABILITY[d.causality])})")


def _check_unit(chk: _Checker, where: str, table: dict[str, object], d: _Draft) -> None:
    """A Real has a known unit; Integer and Boolean variables have no unit and are not
    continuous. Sets ``d.unit``."""
    unit = table.get("unit")
    t = d.type
    if t != "Real":
        if unit is not None:
            chk.var(where, f"an {t} variable has no unit")
        if d.variability == "continuous":
            chk.var(where, f"an {t} variable cannot be continuous")
        unit = None
    elif unit is None:
        chk.var(where, "a Real needs a 'unit' (use \"1\" for a dimensionless quantity)")
    elif not isinstance(unit, str):
        chk.var(where, f"'unit' must be a string, got {unit!r}")
        unit = None
    elif not units.is_known(unit):
        chk.var(where, f"unknown unit {unit!r}; add it to codegen/units.py if it is right")
    d.unit = cast(str | None, unit)


def _check_values(chk: _Checker, where: str, table: dict[str, object], d: _Draft) -> None:
    """start, min and max fit the type, min <= max, min <= start <= max. Sets ``d.start``,
    ``d.min``, ``d.max``."""
    t = d.type
    start = None if "start" not in table else _value(chk, where, "start", table["start"], t)
    vmin: float | int | None = None
    vmax: float | int | None = None
    for key in ("min", "max"):
        if key not in table:
            continue
        if t == "Boolean":
            chk.var(where, f"a Boolean has no '{key}'")
            continue
        val = _value(chk, where, key, table[key], t)
        if key == "min":
            vmin = cast(float | int | None, val)
        else:
            vmax = cast(float | int | None, val)
    if vmin is not None and vmax is not None and vmin > vmax:
        chk.var(where, f"min = {vmin} is greater than max = {vmax}")
    if start is not None and not isinstance(start, bool):
        if vmin is not None and start < vmin:
            chk.var(where, f"start = {start} lies below min = {vmin}")
        if vmax is not None and start > vmax:
            chk.var(where, f"start = {start} lies above max = {vmax}")
    d.start, d.min, d.max = start, vmin, vmax


def _check_start_given(chk: _Checker, where: str, table: dict[str, object], d: _Draft) -> None:
    """Parameters, inputs, states (and constants) have a start; calculatedParameters do not."""
    c = d.causality
    if "start" not in table:
        if c in ("parameter", "input"):
            chk.var(where, f"a{'n' if c == 'input' else ''} {c} needs a 'start'")
        elif d.state:
            chk.var(where, "a state needs a 'start'")
        elif d.variability == "constant":
            chk.var(where, "a constant needs a 'start'")
    elif c == "calculatedParameter":
        chk.var(where, "a calculatedParameter has no 'start' (it is computed in "
                       "model_initialize)")


def _check_roles(chk: _Checker, where: str, d: _Draft) -> None:
    """States, derivatives and event indicators are continuous Reals of the right
    causality."""
    continuous_real = d.type == "Real" and d.variability == "continuous"
    # a state is a continuous Real, local or output
    if d.state:
        if not continuous_real or d.causality not in ("local", "output"):
            chk.var(where, "a state must be a continuous Real with causality 'local' or "
                           "'output'")
        if d.derivative_of is not None:
            chk.var(where, "a state cannot also be 'derivative_of' another state (declare a "
                           "separate local derivative variable)")
    # a derivative_of variable is a continuous Real local
    if d.derivative_of is not None and (not continuous_real or d.causality != "local"):
        chk.var(where, "a 'derivative_of' variable must be a continuous Real with causality "
                       "'local'")
    # an event indicator is a continuous local Real
    if d.event_indicator and (not continuous_real or d.causality != "local"):
        chk.var(where, "an event_indicator must be a continuous Real with causality 'local'")


def _check_dependencies_on_outputs(chk: _Checker, where: str, d: _Draft) -> None:
    """Only outputs declare ``dependencies`` (dropped elsewhere)."""
    if d.dependencies is not None and d.causality != "output":
        chk.var(where, "'dependencies' is declared on outputs only (the inputs and states an "
                       "output depends on directly)")
        d.dependencies = None


def _check_nominal(chk: _Checker, where: str, table: dict[str, object], d: _Draft) -> None:
    """A ``nominal`` belongs to a Real and is a finite number > 0. Sets ``d.nominal``."""
    if "nominal" not in table:
        return
    raw_nom = table["nominal"]
    if d.type != "Real":
        chk.var(where, "only a Real has a 'nominal'")
    elif isinstance(raw_nom, bool) or not isinstance(raw_nom, (int, float)) or \
            not (math.isfinite(raw_nom) and raw_nom > 0):
        chk.var(where, f"'nominal' must be a finite number > 0, got {raw_nom!r}")
    else:
        d.nominal = float(raw_nom)


def _dependencies(chk: _Checker, where: str, raw: object) -> tuple[str, ...] | None:
    """The ``dependencies`` list of a variable (names); None when absent or malformed."""
    if raw is None:
        return None
    if not isinstance(raw, list) or not all(isinstance(x, str) for x in raw):
        chk.var(where, f"'dependencies' must be a list of names of inputs and states, got {raw!r}")
        return None
    names = cast(list[str], raw)
    dupes = sorted({x for x in names if names.count(x) > 1})
    if dupes:
        chk.var(where, f"'dependencies' lists {', '.join(dupes)} more than once")
        return None
    return tuple(names)


def _check_model(chk: _Checker, data: dict[str, object], base: Path) -> dict[str, object]:
    model = data.get("model")
    out: dict[str, object] = {}
    if not isinstance(model, dict):
        chk.model("a [model] table is required")
        return out
    table = cast(dict[str, object], model)
    for key in sorted(set(table) - _MODEL_KEYS):
        chk.model(f"unknown key {key!r} (allowed: {', '.join(sorted(_MODEL_KEYS))})")
    name = table.get("name")
    if not isinstance(name, str):
        chk.model("'name' is required and must be a string")
    elif (problem := _identifier_problem(name)) is not None:
        chk.model(f"model {problem} (it is the FMI modelIdentifier)")
    else:
        out["name"] = name
    description = table.get("description")
    if not isinstance(description, str) or not description.strip() or "\n" in description:
        chk.model("'description' is required and must be one non-empty line")
    else:
        out["description"] = description
    for key in ("author", "version", "license", "copyright"):
        if key in table:
            if isinstance(table[key], str):
                out[key] = table[key]
            else:
                chk.model(f"'{key}' must be a string")
    sources = table.get("sources")
    paths: list[Path] = []
    if not isinstance(sources, list) or not sources:
        chk.model("'sources' is required: a non-empty list of C files relative to the manifest")
    else:
        for src in cast(list[object], sources):
            if not isinstance(src, str) or not src.endswith(".c"):
                chk.model(f"source {src!r} is not the name of a C file (*.c)")
                continue
            path = (base / src).resolve()
            if not path.is_file():
                chk.model(f"source {src!r} does not exist ({path})")
            elif path in paths:
                chk.model(f"source {src!r} is listed twice")
            else:
                paths.append(path)
    lists = _check_source_lists(chk, table.get("source_lists", []), base, paths)
    out["sources"] = tuple(paths)
    out["source_lists"] = lists
    if "memory" in table:
        out["memory"] = _check_memory(chk, table["memory"], base)
    if "sample_period" in table:
        if isinstance(table["sample_period"], str):
            out["sample_period"] = table["sample_period"]
        else:
            chk.model("'sample_period' must be the name of a fixed Real parameter (seconds)")
    out["include"] = _check_include(chk, table.get("include", []), base)
    experiment = table.get("default_experiment")
    if experiment is not None:
        out["default_experiment"] = _check_experiment(chk, experiment)
    return out


def _check_source_lists(chk: _Checker, raw: object, base: Path,
                        paths: list[Path]) -> tuple[Path, ...]:
    """Read the source-list files; append their C files to ``paths``. A list holds one C file
    per line, relative to the list file; blank lines and lines starting with '#' are skipped."""
    if not isinstance(raw, list):
        chk.model("'source_lists' must be a list of source-list files relative to the manifest")
        return ()
    lists: list[Path] = []
    for item in cast(list[object], raw):
        if not isinstance(item, str):
            chk.model(f"source list {item!r} is not a file name")
            continue
        path = (base / item).resolve()
        try:
            lines = path.read_text(encoding="utf-8").splitlines()
        except OSError as exc:
            chk.model(f"source list {item!r} cannot be read ({exc})")
            continue
        if path in lists:
            chk.model(f"source list {item!r} is listed twice")
            continue
        lists.append(path)
        for number, line in enumerate(lines, start=1):
            entry = line.strip()
            if not entry or entry.startswith("#"):
                continue
            src = (path.parent / entry).resolve()
            where = f"source list {item!r} line {number}"
            if not entry.endswith(".c"):
                chk.model(f"{where}: {entry!r} is not the name of a C file (*.c)")
            elif not src.is_file():
                chk.model(f"{where}: {entry!r} does not exist ({src})")
            elif src in paths:
                chk.model(f"{where}: {entry!r} is already a source of the model")
            else:
                paths.append(src)
    return tuple(lists)


def _check_memory(chk: _Checker, raw: object, base: Path) -> Memory | None:
    if not isinstance(raw, dict):
        chk.model("'memory' must be a table { header = \"file.h\", type = \"CType\" }")
        return None
    table = cast(dict[str, object], raw)
    for key in sorted(set(table) - _MEMORY_KEYS):
        chk.model(f"memory: unknown key {key!r} (allowed: header, type, validate)")
    header, ctype = table.get("header"), table.get("type")
    if not isinstance(ctype, str) or not re.match(r"^[A-Za-z_][A-Za-z0-9_ ]*$", ctype):
        chk.model(f"memory: 'type' must be a C type name, got {ctype!r}")
        return None
    if not isinstance(header, str) or not header.endswith(".h"):
        chk.model(f"memory: 'header' must be a C header file (*.h), got {header!r}")
        return None
    validate = table.get("validate")
    if validate is not None and (not isinstance(validate, str)
                                 or not re.match(r"^[A-Za-z_][A-Za-z0-9_]*$", validate)):
        chk.model(f"memory: 'validate' must be a C function name, got {validate!r}")
        return None
    path = (base / header).resolve()
    if not path.is_file():
        chk.model(f"memory: header {header!r} does not exist ({path})")
        return None
    return Memory(path, ctype, validate)


def _check_sample_period(chk: _Checker, name: str, drafts: list[_Draft]) -> None:
    """The sample period names a fixed Real parameter in seconds with a positive minimum."""
    d = next((x for x in drafts if x.name == name), None)
    if d is None:
        chk.model(f"sample_period {name!r}: no such variable")
    elif (d.type != "Real" or d.causality != "parameter" or d.variability != "fixed"
          or d.unit != "s"):
        chk.model(f"sample_period {name!r} must be a fixed Real parameter with unit 's'")
    elif d.min is None or not float(d.min) > 0.0:
        chk.model(f"sample_period {name!r} needs a positive 'min' (a sample period > 0)")


def _check_include(chk: _Checker, raw: object, base: Path) -> tuple[Path, ...]:
    if not isinstance(raw, list):
        chk.model("'include' must be a list of variable files relative to the manifest")
        return ()
    paths: list[Path] = []
    for inc in cast(list[object], raw):
        if not isinstance(inc, str) or not inc.endswith(".toml"):
            chk.model(f"include {inc!r} is not the name of a TOML file (*.toml)")
            continue
        path = (base / inc).resolve()
        if not path.is_file():
            chk.model(f"include {inc!r} does not exist ({path})")
        elif path == chk.path:
            chk.model(f"include {inc!r} is the manifest itself")
        elif path in paths:
            chk.model(f"include {inc!r} is listed twice")
        else:
            paths.append(path)
    return tuple(paths)


def _read_included(chk: _Checker, path: Path) -> tuple[bytes, list[object]]:
    """The bytes and the ``[[variables]]`` entries of an included file."""
    try:
        text = path.read_bytes()
    except OSError as exc:
        chk.included(path, f"cannot read included file: {exc}")
        return b"", []
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        chk.included(path, f"not valid TOML: {exc}")
        return text, []
    for key in sorted(set(data) - {"variables"}):
        chk.included(path, f"unknown top-level key {key!r} (an included file holds only "
                           "[[variables]])")
    raw_vars = data.get("variables", [])
    if not isinstance(raw_vars, list):
        chk.included(path, "'variables' must be an array of tables ([[variables]])")
        return text, []
    return text, cast(list[object], raw_vars)


def _digest(text: bytes, included: list[tuple[Path, bytes]], base: Path) -> str:
    """sha256 of the manifest bytes; with includes, also of each include's path and bytes."""
    h = hashlib.sha256(text)
    for path, data in included:
        rel = Path(os.path.relpath(path, base)).as_posix()
        h.update(f"\0include\0{rel}\0{len(data)}\0".encode())
        h.update(data)
    return h.hexdigest()


def _check_experiment(chk: _Checker, raw: object) -> DefaultExperiment | None:
    if not isinstance(raw, dict):
        chk.model("'default_experiment' must be a table {start, stop, step, tolerance}")
        return None
    table = cast(dict[str, object], raw)
    for key in sorted(set(table) - _EXPERIMENT_KEYS):
        chk.model(f"default_experiment: unknown key {key!r}")
    values: dict[str, float] = {}
    for key in sorted(_EXPERIMENT_KEYS & set(table)):
        val = table[key]
        if not _is_number(val) or not math.isfinite(float(cast(float, val))):
            chk.model(f"default_experiment: '{key}' must be a finite number")
        else:
            values[key] = float(cast(float, val))
    for key in ("step", "tolerance"):
        if key in values and values[key] <= 0.0:
            chk.model(f"default_experiment: '{key}' must be positive")
    if "start" in values and "stop" in values and values["stop"] <= values["start"]:
        chk.model("default_experiment: 'stop' must be greater than 'start'")
    return DefaultExperiment(values.get("start"), values.get("stop"), values.get("step"),
                             values.get("tolerance"))


def _check_relations(chk: _Checker, drafts: list[_Draft]) -> None:
    seen: dict[str, _Draft] = {}
    for d in drafts:
        first = seen.get(d.name)
        if first is None:
            seen[d.name] = d
        elif first.origin == d.origin:
            chk.var(d.name, "name is not unique in the model", d.origin)
        else:
            chk.var(d.name, f"name is not unique in the model: declared in {first.origin} and "
                            f"again in {d.origin}", d.origin)
    by_name = {d.name: d for d in drafts}
    derivatives: dict[str, list[str]] = {}
    for d in drafts:
        if d.derivative_of is None:
            continue
        target = by_name.get(d.derivative_of)
        if target is None:
            chk.var(d.name, f"derivative_of {d.derivative_of!r}: no such variable")
        elif not target.state:
            chk.var(d.name, f"derivative_of {d.derivative_of!r}: that variable is not a state "
                            "(add state = true to it)")
        else:
            derivatives.setdefault(target.name, []).append(d.name)
    for d in drafts:
        if not d.state:
            continue
        ders = derivatives.get(d.name, [])
        if not ders:
            chk.var(d.name, "a state needs exactly one variable with derivative_of = "
                            f"{d.name!r}; there is none")
        elif len(ders) > 1:
            chk.var(d.name, "a state needs exactly one variable with derivative_of = "
                            f"{d.name!r}; there are {len(ders)}: {', '.join(ders)}")


def _check_dependencies(chk: _Checker, drafts: list[_Draft]) -> None:
    """Dependencies name inputs or states of the model; a state output depends on itself only."""
    by_name = {d.name: d for d in drafts}
    for d in drafts:
        if d.dependencies is None:
            continue
        for dep in d.dependencies:
            target = by_name.get(dep)
            if target is None:
                chk.var(d.name, f"dependencies: {dep!r}: no such variable", d.origin)
            elif target.causality != "input" and not target.state:
                chk.var(d.name, f"dependencies: {dep!r} is neither an input nor a state (an "
                                "output depends directly on inputs and states only)", d.origin)
        if d.state and d.dependencies != (d.name,):
            chk.var(d.name, f"dependencies: a state output depends on its state only; write "
                            f"[{d.name!r}] or leave 'dependencies' out", d.origin)


def _assemble(drafts: list[_Draft]) -> tuple[Variable, ...]:
    counters = {"Real": 0, "Integer": 0, "Boolean": 0}
    out: list[Variable] = []
    for vr, d in enumerate(drafts, start=1):
        out.append(Variable(
            name=d.name, type=d.type, causality=d.causality, variability=d.variability,
            description=d.description, vr=vr, index=counters[d.type], unit=d.unit,
            start=d.start, min=d.min, max=d.max, state=d.state, derivative_of=d.derivative_of,
            event_indicator=d.event_indicator,
            dependencies=(d.name,) if d.state and d.causality == "output" else d.dependencies,
            nominal=d.nominal,
        ))
        counters[d.type] += 1
    for vr, p in enumerate(RUNTIME_PARAMETERS, start=len(drafts) + 1):
        out.append(Variable(
            name=p.name, type="Real", causality="parameter", variability="fixed",
            description=p.description, vr=vr, index=counters["Real"], unit=p.unit,
            start=p.start, min=p.min, runtime=True,
        ))
        counters["Real"] += 1
    return tuple(out)


def parse_manifest(text: bytes, path: Path) -> Manifest:
    """Validate manifest content (``path`` names it in messages and anchors its sources)."""
    chk = _Checker(path)
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ManifestError([f"{path}: not valid TOML: {exc}"]) from exc
    for key in sorted(set(data) - {"model", "variables"}):
        chk.model(f"unknown top-level key {key!r} (only [model] and [[variables]])")
    model = _check_model(chk, data, path.parent)
    includes = cast(tuple[Path, ...], model.get("include", ()))
    # included variables first, in include order, then the manifest's own (MANIFEST.md)
    sections: list[tuple[Path, list[object]]] = []
    included: list[tuple[Path, bytes]] = []
    for inc in includes:
        inc_text, inc_vars = _read_included(chk, inc)
        included.append((inc, inc_text))
        sections.append((inc, inc_vars))
    raw_vars = data.get("variables", [])
    if not isinstance(raw_vars, list):
        chk.model("'variables' must be an array of tables ([[variables]])")
    else:
        sections.append((path, cast(list[object], raw_vars)))
    drafts: list[_Draft] = []
    for origin, entries in sections:
        chk.file = origin
        for pos, raw in enumerate(entries):
            draft = _check_variable(chk, pos, raw)
            if draft is not None:
                drafts.append(draft)
    chk.file = path
    _check_relations(chk, drafts)
    _check_dependencies(chk, drafts)
    if isinstance(model.get("sample_period"), str):
        _check_sample_period(chk, cast(str, model["sample_period"]), drafts)
    if chk.problems:
        raise ManifestError(chk.problems)
    return Manifest(
        path=path,
        name=cast(str, model["name"]),
        description=cast(str, model["description"]),
        sources=cast(tuple[Path, ...], model["sources"]),
        variables=_assemble(drafts),
        digest=_digest(text, included, path.parent),
        default_experiment=cast(DefaultExperiment | None, model.get("default_experiment")),
        author=cast(str | None, model.get("author")),
        version=cast(str | None, model.get("version")),
        license=cast(str | None, model.get("license")),
        copyright=cast(str | None, model.get("copyright")),
        includes=includes,
        source_lists=cast(tuple[Path, ...], model.get("source_lists", ())),
        memory=cast(Memory | None, model.get("memory")),
        sample_period=cast(str | None, model.get("sample_period")),
    )


def load_manifest(path: str | Path) -> Manifest:
    """Read and validate ``path``; raise :class:`ManifestError` listing every violation."""
    path = Path(path).resolve()
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ManifestError([f"{path}: cannot read manifest: {exc}"]) from exc
    return parse_manifest(text, path)
