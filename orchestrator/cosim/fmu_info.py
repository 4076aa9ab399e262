"""What an FMU is and whether it holds: ``exo info X.fmu`` and ``exo validate X.fmu``.

:func:`info` reads the model description (FMPy's ``read_model_description``) and the archive:
FMI version, model, interfaces with their capability flags, the platforms it has binaries
for, the default experiment and every variable. :func:`validate` collects the problems of an
FMU: FMPy's validation (the XML schema, variable names, the model structure, required start
values, causality/variability/initial combinations, units) and the checks of this project:

- the default experiment (start < stop, step and tolerance > 0);
- start values of numbers within their ``min`` and ``max``;
- a binary for this platform for every interface (``binaries/linux64`` for FMI 2.0,
  ``binaries/x86_64-linux`` for FMI 3.0), and that it exports the FMI functions the standard
  requires of that interface (read from its dynamic symbol table, nothing is loaded);

and, as notes that do not make the FMU invalid, what ``exo simulate MODEL.fmu`` cannot do with
it (each interface checked by building its one-FMU system description, and the variables the
native master does not exchange).
"""

from __future__ import annotations

import math
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchestrator.cosim.system import SystemDescriptionError

PLATFORM = {"2": "linux64", "3": "x86_64-linux"}
"""The binary directory this machine runs, per FMI version."""

_FMI2_ME = {"EnterEventMode", "NewDiscreteStates", "EnterContinuousTimeMode",
            "CompletedIntegratorStep", "SetTime", "SetContinuousStates", "GetDerivatives",
            "GetEventIndicators", "GetContinuousStates", "GetNominalsOfContinuousStates"}
_FMI2_CS = {"SetRealInputDerivatives", "GetRealOutputDerivatives", "DoStep", "CancelStep",
            "GetStatus", "GetRealStatus", "GetIntegerStatus", "GetBooleanStatus",
            "GetStringStatus"}
_FMI3_ME = {"InstantiateModelExchange", "EnterContinuousTimeMode", "CompletedIntegratorStep",
            "SetTime", "SetContinuousStates", "GetContinuousStateDerivatives",
            "GetEventIndicators", "GetContinuousStates", "GetNominalsOfContinuousStates",
            "GetNumberOfEventIndicators", "GetNumberOfContinuousStates"}
_FMI3_CS = {"InstantiateCoSimulation", "EnterStepMode", "GetOutputDerivatives", "DoStep"}
_FMI3_SE = {"InstantiateScheduledExecution", "ActivateModelPartition"}
_FLAGS = ("needsExecutionTool", "canBeInstantiatedOnlyOncePerProcess", "canGetAndSetFMUstate",
          "canSerializeFMUstate", "providesDirectionalDerivative",
          "providesDirectionalDerivatives", "providesAdjointDerivatives",
          "canHandleVariableCommunicationStepSize", "canInterpolateInputs",
          "canRunAsynchronuously", "hasEventMode", "providesIntermediateUpdate",
          "mightReturnEarlyFromDoStep", "canReturnEarlyAfterIntermediateUpdate",
          "providesEvaluateDiscreteStates", "needsCompletedIntegratorStep")


def required_functions(version: str, interface: str) -> set[str]:
    """The FMI functions the standard requires of an FMU's binary for one interface ("me",
    "cs", "se"), from FMPy's FMI headers (every ``fmi*TYPE``) minus the other interfaces'."""
    from orchestrator.cosim.call_log import functions

    names = {f.name.removeprefix(f"fmi{version}") for f in functions(version)}
    if version == "2":
        own = {"me": _FMI2_ME, "cs": _FMI2_CS}.get(interface, set())
        others = (_FMI2_ME | _FMI2_CS) - own
    else:
        own = {"me": _FMI3_ME, "cs": _FMI3_CS, "se": _FMI3_SE}[interface]
        others = (_FMI3_ME | _FMI3_CS | _FMI3_SE) - own
    return {f"fmi{version}{n}" for n in names - others}


@dataclass
class Interface:
    kind: str                 # "me", "cs", "se"
    name: str                 # "Model Exchange", ...
    identifier: str
    flags: list[str] = field(default_factory=list)


def _read(fmu: Path) -> Any:
    from fmpy import read_model_description

    if not fmu.is_file():
        raise SystemDescriptionError(str(fmu), ["no such FMU file" if not fmu.exists()
                                                else "not a file (an FMU is a .fmu archive)"])
    try:
        return read_model_description(str(fmu))
    except Exception as exc:  # noqa: BLE001 - any unreadable FMU is a user error here
        raise SystemDescriptionError(str(fmu), [f"not an FMU that can be read: {exc}"]) from None


def interfaces(md: Any) -> list[Interface]:
    """The interfaces the model description declares, with their capability flags that are
    set."""
    found = []
    for kind, name, iface in (("me", "Model Exchange", md.modelExchange),
                              ("cs", "Co-Simulation", md.coSimulation),
                              ("se", "Scheduled Execution",
                               getattr(md, "scheduledExecution", None))):
        if iface is None:
            continue
        flags = [f for f in _FLAGS if getattr(iface, f, None) is True]
        step = getattr(iface, "fixedInternalStepSize", None)
        if step is not None:
            flags.append(f"fixedInternalStepSize={step}")
        found.append(Interface(kind, name, iface.modelIdentifier, flags))
    return found


def platforms(fmu: Path) -> list[str]:
    """The ``binaries/<platform>/`` directories of the archive, and ``c-code`` when it carries
    its C sources."""
    with zipfile.ZipFile(fmu) as zf:
        names = zf.namelist()
    found = sorted({n.split("/")[1] for n in names
                    if n.startswith("binaries/") and n.count("/") >= 2 and n.split("/")[1]})
    if any(n.startswith("sources/") and n.endswith(".c") for n in names):
        found.append("c-code")
    return found


def _dims(v: Any) -> str:
    dims = getattr(v, "dimensions", None) or []
    return "".join(f"[{d.variable.name if d.variable is not None else d.start}]" for d in dims)


def info(fmu: str | Path) -> dict[str, Any]:
    """What the FMU is, as a JSON-ready document."""
    fmu = Path(fmu)
    md = _read(fmu)
    de = md.defaultExperiment
    return {
        "file": str(fmu),
        "fmi_version": md.fmiVersion,
        "model_name": md.modelName,
        "description": md.description,
        "generation_tool": md.generationTool,
        "generation_date": md.generationDateAndTime,
        "token": md.instantiationToken if md.fmiVersion.startswith("3") else md.guid,
        "interfaces": [{"kind": i.kind, "name": i.name, "model_identifier": i.identifier,
                        "flags": i.flags} for i in interfaces(md)],
        "platforms": platforms(fmu),
        "continuous_states": len(md.derivatives),
        "event_indicators": md.numberOfEventIndicators or 0,
        "default_experiment": None if de is None else {
            "start": de.startTime, "stop": de.stopTime, "step": de.stepSize,
            "tolerance": de.tolerance},
        "variables": [{"name": v.name, "value_reference": v.valueReference,
                       "type": f"{v.type}{_dims(v)}", "causality": v.causality,
                       "variability": v.variability, "initial": v.initial, "start": v.start,
                       "unit": v.unit or (v.declaredType.unit if v.declaredType is not None
                                          and hasattr(v.declaredType, "unit") else None),
                       "description": v.description} for v in md.modelVariables],
    }


def format_info(doc: dict[str, Any]) -> str:
    """:func:`info` as text: a header, the interfaces, the default experiment, and a table of
    the variables."""
    lines = [f"{doc['file']}: FMI {doc['fmi_version']}, model {doc['model_name']}"]
    if doc["description"]:
        lines.append(f"  {doc['description']}")
    lines.append(f"  generated by {doc['generation_tool'] or '-'}"
                 f"{' on ' + doc['generation_date'] if doc['generation_date'] else ''}; "
                 f"token {doc['token']}")
    lines.append("interfaces:")
    for i in doc["interfaces"]:
        flags = f" ({', '.join(i['flags'])})" if i["flags"] else ""
        lines.append(f"  {i['name']} ({i['kind']}): model identifier {i['model_identifier']}"
                     f"{flags}")
    if not doc["interfaces"]:
        lines.append("  none")
    lines.append(f"platforms: {', '.join(doc['platforms']) or 'none'}")
    lines.append(f"continuous states: {doc['continuous_states']}, event indicators: "
                 f"{doc['event_indicators']}")
    de = doc["default_experiment"]
    if de is None:
        lines.append("default experiment: none")
    else:
        lines.append("default experiment: " + ", ".join(
            f"{k} {v}" for k, v in de.items() if v is not None) or "empty")
    rows = [("name", "causality", "variability", "type", "start", "unit", "description")]
    for v in doc["variables"]:
        start = "" if v["start"] is None else str(v["start"])
        rows.append((v["name"], v["causality"] or "", v["variability"] or "", v["type"],
                     start if len(start) <= 24 else start[:21] + "...", v["unit"] or "",
                     (v["description"] or "").replace("\n", " ")))
    widths = [max(len(r[k]) for r in rows) for k in range(len(rows[0]) - 1)]
    lines.append(f"variables ({len(doc['variables'])}):")
    for r in rows:
        lines.append("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=False))
                     + "  " + r[-1])
    return "\n".join(line.rstrip() for line in lines)


# ---- validation ---------------------------------------------------------------------------


@dataclass
class Validation:
    """The problems that make the FMU invalid (or unusable) and notes on what ``exo``
    cannot do with it."""

    file: Path
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems


def validate(fmu: str | Path) -> Validation:
    """FMPy's validation and this project's checks of ``fmu`` (see the module docstring)."""
    from fmpy.validation import validate_fmu

    fmu = Path(fmu)
    res = Validation(fmu)
    md = _read(fmu)
    res.problems += [f"FMPy: {p}" for p in validate_fmu(str(fmu))]
    _check_experiment(md, res.problems)
    _check_start_ranges(md, res.problems)
    _check_binaries(fmu, md, res)
    _check_runs(fmu, md, res)
    return res


def _float(text: Any) -> float | None:
    try:
        return None if text is None else float(text)
    except (TypeError, ValueError):
        return None


def _check_experiment(md: Any, problems: list[str]) -> None:
    de = md.defaultExperiment
    if de is None:
        return
    start, stop = _float(de.startTime), _float(de.stopTime)
    for key, text in (("startTime", de.startTime), ("stopTime", de.stopTime),
                      ("stepSize", de.stepSize), ("tolerance", de.tolerance)):
        if text is not None and (_float(text) is None or not math.isfinite(_float(text) or 0)):
            problems.append(f"DefaultExperiment {key}={text!r} is not a finite number")
    if start is not None and stop is not None and not stop > start:
        problems.append(f"DefaultExperiment: stopTime {stop:g} is not after startTime {start:g}")
    for key, text in (("stepSize", de.stepSize), ("tolerance", de.tolerance)):
        val = _float(text)
        if val is not None and not val > 0:
            problems.append(f"DefaultExperiment {key}={text} must be > 0")


def _check_start_ranges(md: Any, problems: list[str]) -> None:
    for v in md.modelVariables:
        if v.start is None or getattr(v, "dimensions", None):
            continue
        start = _float(v.start)
        if start is None:
            continue
        lo, hi = _float(getattr(v, "min", None)), _float(getattr(v, "max", None))
        if lo is not None and start < lo:
            problems.append(f"variable {v.name!r}: start {v.start} is below its min {lo:g}")
        if hi is not None and start > hi:
            problems.append(f"variable {v.name!r}: start {v.start} is above its max {hi:g}")


def _check_binaries(fmu: Path, md: Any, res: Validation) -> None:
    from orchestrator.cosim.call_log import CallLogError, exported_functions

    version = "3" if md.fmiVersion.startswith("3") else "2"
    plat = PLATFORM[version]
    with zipfile.ZipFile(fmu) as zf, tempfile.TemporaryDirectory(prefix="exo-validate-") as tmp:
        names = set(zf.namelist())
        for iface in interfaces(md):
            member = f"binaries/{plat}/{iface.identifier}.so"
            if member not in names:
                res.notes.append(f"{iface.name}: no {member} (no binary for this platform; "
                                 "exo cannot run this interface here)")
                continue
            lib = Path(tmp) / f"{iface.kind}_{iface.identifier}.so"
            lib.write_bytes(zf.read(member))
            try:
                exported = exported_functions(lib)
            except CallLogError as exc:
                res.problems.append(f"{iface.name}: {member}: {exc}")
                continue
            missing = sorted(required_functions(version, iface.kind) - exported)
            if missing:
                res.problems.append(f"{iface.name}: {member} does not export "
                                    f"{', '.join(missing)} (the standard requires every "
                                    "function of the interface)")


def _check_runs(fmu: Path, md: Any, res: Validation) -> None:
    """Each interface the master runs, checked as ``exo simulate MODEL.fmu --interface``
    would set it up (the system description is built, nothing runs)."""
    from orchestrator.cosim import single_fmu
    from orchestrator.cosim.system import build_system

    for iface in interfaces(md):
        if iface.kind == "se":
            res.notes.append("Scheduled Execution: not run by the exo master (Model Exchange "
                             "and Co-Simulation are)")
            continue
        desc = None
        try:
            desc = single_fmu.describe(fmu, single_fmu.Options(interface=iface.kind))
            build_system(desc.raw)
        except SystemDescriptionError as exc:
            problems = [desc.translate(p) if desc else p for p in exc.problems]
            res.notes.append(f"exo simulate --interface {iface.kind}: " + "; ".join(problems))
            continue
        for note in desc.notes:
            note_text = f"exo simulate --interface {iface.kind}: {note}"
            if note_text not in res.notes:
                res.notes.append(note_text)
    others = sorted({f"{v.name} ({v.type}{_dims(v)})" for v in md.modelVariables
                     if v.causality in ("input", "parameter", "structuralParameter")
                     and (v.type not in single_fmu.RECORDABLE or getattr(v, "dimensions", None))})
    if others:
        res.notes.append("the native master cannot set these inputs/parameters (scalar Real, "
                         "Integer and Boolean only; FMI 3.0 Float64, Int32, Boolean): "
                         + ", ".join(others))
