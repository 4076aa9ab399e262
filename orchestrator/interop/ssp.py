"""Export of a system description to SSP 1.0 (System Structure and Parameterization).

:func:`export_ssp` writes a ``.ssp`` archive (a zip) from a system file
(:mod:`orchestrator.cosim.system`) or a scenario (:mod:`orchestrator.scenarios.definition`, one of its runs),
so that other tools (FMPy's SSP support, libcosim, commercial SSP importers) load the same
system::

    SystemStructure.ssd          the system (SSP 1.0, SystemStructureDescription.xsd)
    resources/<Model>.fmu        every FMU of the system, once per distinct file
    resources/<instance>.ssv     with ``parameter_files=True``: one parameter set per FMU
                                 (SystemStructureParameterValues.xsd); by default the
                                 parameter sets are inline in the .ssd

What the .ssd carries:

- one ``Component`` per FMU instance (``source="resources/<Model>.fmu"``,
  ``implementation="ModelExchange"`` or ``"CoSimulation"`` after the system's ``kind``), with
  a ``Connector`` for every input, output, parameter and calculated parameter of the FMU
  (kind, ``ssc:Real``/``Integer``/``Boolean`` type, unit) and ``ssd:Units`` for the units
  they use (the FMUs' own unit definitions);
- one ``Connection`` per ``[[connections]]`` entry;
- a ``ParameterBinding`` per FMU with the system's values (``[fmus.NAME.parameters]``:
  parameters and the start values of inputs; SSP 1.0 binds both, see the XSD's
  ParameterBinding documentation: inputs or variables with initial exact/approx);
- ``DefaultExperiment`` (start, stop) with two annotations: ``com.opensimulationplatform``
  (``osp:FixedStepAlgorithm baseStepSize`` = the smallest Co-Simulation period, or the output
  interval when there is none, and ``osp:StepSizeHint`` per CS component with its period;
  libcosim reads these) and ``org.exo-toolchain.system`` (``exo:Master``: output interval,
  tolerances, largest step, solver, and an ``exo:Record`` per ``[record]`` variable: what our
  master needs and SSP 1.0 has no element for; :mod:`orchestrator.interop.ssp_import` reads
  them back).

What SSP 1.0 cannot carry, and what becomes of it (each listed in :attr:`SspExport.warnings`
and in an ``org.exo-toolchain.unexported`` annotation of the System):

- ``[[signals]]`` (sine, chirp, ramp, poly5, csv, steps inside the run) have no SSP
  equivalent: the input they drive is left **unconnected at its start value** (the system's
  start value if it sets one, else the FMU's). A signal that is constant over the whole run
  (``constant``, a ``step`` at or before the start) is exported exactly, as the input's start
  value, and reported as such;
- ``[[noise]]`` is dropped (the connection or start value of its input stays);
- ``[[events]]`` (scheduled changes of tunable parameters) are dropped: the parameter keeps
  its value from the start;
- ``signal_step`` and ``seed`` have no meaning without signals and noise (``[record]`` is kept
  in our annotation).
"""

from __future__ import annotations

import datetime as _dt
import tomllib
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

from fmpy import read_model_description

from orchestrator.common.errors import ExoError, not_utf8
from orchestrator.common.paths import BUILD_DIR
from orchestrator.cosim.system import (
    FmuInstance,
    Ref,
    System,
    SystemDescriptionError,
    Var,
    apply_overrides,
    build_system,
)

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "ssm": "http://ssp-standard.org/SSP1/SystemStructureParameterMapping",
    "ssb": "http://ssp-standard.org/SSP1/SystemStructureSignalDictionary",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
    "exo": "urn:exo-toolchain:ssp",
}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)

SSD_NAME = "SystemStructure.ssd"
FMU_MIME = "application/x-fmu-sharedlibrary"
CONNECTOR_KINDS = ("input", "output", "parameter", "calculatedParameter")
OSP_ANNOTATION = "com.opensimulationplatform"
EXO_SYSTEM_ANNOTATION = "org.exo-toolchain.system"
EXO_UNEXPORTED_ANNOTATION = "org.exo-toolchain.unexported"


class SspExportError(ExoError, ValueError):
    """The system cannot be exported (the message names the problem)."""


@dataclass
class Unexported:
    """An input whose driver has no SSP equivalent."""

    ref: Ref
    driver: str          # "sine signal", "noise", ...
    start: Any           # the value it is left at in the SSP (None: the FMU has none)


@dataclass
class SspExport:
    path: Path
    system: System
    unconnected: list[Unexported] = field(default_factory=list)
    """Inputs driven by signals in our system, left unconnected at their start values."""
    exact_signals: list[tuple[Ref, Any]] = field(default_factory=list)
    """Signals constant over the run, exported as the input's start value."""
    dropped_noise: list[Ref] = field(default_factory=list)
    dropped_events: list[tuple[float, Ref, Any]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _fmt_value(var: Var, value: Any) -> str:
    if var.type == "Real":
        return repr(float(value))
    if var.type == "Integer":
        return str(int(value))
    if var.type == "Boolean":
        if isinstance(value, str):
            return "true" if value.strip().lower() in ("true", "1") else "false"
        return "true" if bool(value) else "false"
    raise SspExportError(f"{var.name}: type {var.type} has no SSP 1.0 export here")


def _start_of(inst: FmuInstance, name: str) -> Any:
    """The value an input starts at: the system's, else the FMU's start (typed)."""
    if name in inst.parameters:
        return inst.parameters[name]
    var = inst.variables[name]
    if var.start is None:
        return None
    text = str(var.start)
    if var.type == "Real":
        return float(text)
    if var.type == "Integer":
        return int(text)
    return text.strip().lower() in ("true", "1")


# ---- loading -----------------------------------------------------------------------------


def load_exportable(source: str | Path, overrides: Sequence[str] = (), run: str | None = None
                    ) -> System:
    """A system file, or a scenario (name or file; ``run`` picks one of its ``[[runs]]``,
    default the first), with ``--set`` overrides applied and checked."""
    path = Path(source)
    if path.suffix == ".toml" and not path.is_file():
        raise SspExportError(f"{path}: no such system or scenario file")
    if path.suffix == ".toml":
        try:
            raw = tomllib.loads(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError as exc:
            raise SystemDescriptionError(str(path), [not_utf8(exc)]) from None
        except tomllib.TOMLDecodeError as exc:
            raise SystemDescriptionError(str(path), [f"not valid TOML: {exc}"]) from exc
        if "scenario" not in raw:
            if run is not None:
                raise SspExportError(f"{path}: --run applies to scenarios; this is a system file")
            return build_system(apply_overrides(raw, overrides), source=path)
    from orchestrator.scenarios.definition import load_scenario

    scen = load_scenario(source)
    names = [n for n, _ in scen.runs]
    if run is None:
        run = names[0]
    if run not in names:
        raise SspExportError(f"scenario {scen.name}: no run {run!r} (runs: {', '.join(names)})")
    sets = dict(scen.runs)[run]
    system = build_system(apply_overrides(scen.system_raw, [*sets, *overrides]), source=scen.path)
    if len(names) > 1 or run != "main":
        system.name = f"{system.name}.{run}"
    return system


# ---- the .ssd ----------------------------------------------------------------------------


def _units(fmus: dict[str, FmuInstance]) -> dict[str, Any]:
    units: dict[str, Any] = {}
    for inst in fmus.values():
        md = read_model_description(str(inst.path))
        for u in md.unitDefinitions:
            units.setdefault(u.name, u.baseUnit)
    return units


def _var_units(inst: FmuInstance) -> dict[str, str]:
    md = read_model_description(str(inst.path))
    out: dict[str, str] = {}
    for v in md.modelVariables:
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        if unit:
            out[v.name] = unit
    return out


def _parameter_set(inst: FmuInstance, values: dict[str, Any], units: dict[str, str]
                   ) -> ET.Element:
    pset = ET.Element(_q("ssv", "ParameterSet"), {"version": "1.0", "name": inst.name})
    params = ET.SubElement(pset, _q("ssv", "Parameters"))
    for name in sorted(values):
        var = inst.variables[name]
        p = ET.SubElement(params, _q("ssv", "Parameter"), {"name": name})
        attrs = {"value": _fmt_value(var, values[name])}
        if var.type == "Real" and name in units:
            attrs["unit"] = units[name]
        ET.SubElement(p, _q("ssv", var.type), attrs)
    return pset


def _annotation(parent: ET.Element, kind: str) -> ET.Element:
    anns = parent.find(_q("ssd", "Annotations"))
    if anns is None:
        anns = ET.SubElement(parent, _q("ssd", "Annotations"))
    return ET.SubElement(anns, _q("ssc", "Annotation"), {"type": kind})


def _resource_names(fmus: dict[str, FmuInstance]) -> dict[str, str]:
    """FMU instance -> resources/<file>.fmu; instances of one file share it."""
    by_path: dict[Path, str] = {}
    used: set[str] = set()
    out: dict[str, str] = {}
    for name, inst in fmus.items():
        if inst.path not in by_path:
            base = inst.path.name
            if base in used:
                base = f"{name}_{base}"
            used.add(base)
            by_path[inst.path] = f"resources/{base}"
        out[name] = by_path[inst.path]
    return out


def base_step(system: System) -> float:
    """libcosim's fixed master step: the smallest CS period, else the output interval."""
    periods = [i.period for i in system.fmus.values() if i.kind == "CS" and i.period]
    return min(periods) if periods else system.output_interval


def export_ssp(source: str | Path | System, out: str | Path | None = None,
               overrides: Sequence[str] = (), run: str | None = None,
               parameter_files: bool = False) -> SspExport:
    """Write ``source`` (a system or scenario file, a scenario name, or a loaded
    :class:`~orchestrator.cosim.system.System`) as an SSP 1.0 archive; default
    ``build/ssp/<system>.ssp``. Returns what was exported and what could not be."""
    if out is not None and Path(out).suffix != ".ssp":
        raise SspExportError(f"{out}: an SSP archive's name ends in .ssp")
    system = _system_of(source, overrides, run)
    path = Path(out) if out is not None else BUILD_DIR / "ssp" / f"{system.name}.ssp"
    result = SspExport(path=path, system=system)
    values = _sort_out_unexportable(system, result)
    _warn_unexported(result)
    root, sys_el = _document(system)
    resources = _resource_names(system.fmus)
    used_units, ssv_files = _components(sys_el, system, values, resources, parameter_files)
    _connections(sys_el, system)
    _unexported_annotation(sys_el, result)
    _unit_definitions(root, system, used_units)
    _default_experiment(root, system)
    _write_archive(path, root, system, resources, ssv_files)
    return result


def _system_of(source: str | Path | System, overrides: Sequence[str], run: str | None
               ) -> System:
    """The system to export: ``source`` itself when loaded, else loaded from its file."""
    if isinstance(source, System):
        if overrides or run is not None:
            raise SspExportError("overrides and run apply to files; the System is already loaded")
        return source
    return load_exportable(source, overrides, run)


def _sort_out_unexportable(system: System, result: SspExport) -> dict[str, dict[str, Any]]:
    """Each FMU's values to bind: its parameters, plus the start values that signals constant
    over the run become; records in ``result`` the inputs, noise and events SSP cannot carry."""
    values = {name: dict(inst.parameters) for name, inst in system.fmus.items()}
    for ref, table, spec in system.signals:
        inst = system.fmus[ref.fmu]
        var = inst.variables[ref.var]
        kind = str(spec.get("type"))
        if len(table.v) and all(float(x) == float(table.v[0]) for x in table.v):
            value: Any = float(table.v[0])
            if var.type == "Integer":
                value = round(value)
            elif var.type == "Boolean":
                value = value != 0.0
            values[ref.fmu][ref.var] = value
            result.exact_signals.append((ref, value))
        else:
            result.unconnected.append(Unexported(ref, f"{kind} signal", _start_of(inst, ref.var)))
    result.dropped_noise = [ref for ref, _, _ in system.noise]
    result.dropped_events = list(system.events)
    return values


def _warn_unexported(result: SspExport) -> None:
    """One warning per unconnected input, dropped noise and dropped event of ``result``."""
    for u in result.unconnected:
        result.warnings.append(
            f"{u.ref}: driven by a {u.driver} in the system; SSP 1.0 has no signal "
            f"sources, left unconnected at its start value {u.start!r}")
    for ref in result.dropped_noise:
        result.warnings.append(f"{ref}: its [[noise]] has no SSP equivalent and is dropped")
    for when, ref, value in result.dropped_events:
        result.warnings.append(f"{ref}: the scheduled change to {value!r} at t = {when} s "
                               "([[events]]) has no SSP equivalent and is dropped")


def _document(system: System) -> tuple[ET.Element, ET.Element]:
    """The SystemStructureDescription root and its (still empty) System element."""
    root = ET.Element(_q("ssd", "SystemStructureDescription"), {
        "version": "1.0", "name": system.name,
        "generationTool": "exo-toolchain (orchestrator/interop/ssp.py)",
        "generationDateAndTime": _dt.datetime.now(_dt.UTC).replace(microsecond=0)
        .isoformat().replace("+00:00", "Z"),
    })
    sys_attrs = {"name": system.name}
    if system.description:
        sys_attrs["description"] = system.description
    return root, ET.SubElement(root, _q("ssd", "System"), sys_attrs)


def _components(sys_el: ET.Element, system: System, values: dict[str, dict[str, Any]],
                resources: dict[str, str], parameter_files: bool
                ) -> tuple[set[str], dict[str, bytes]]:
    """The System's Elements: one Component per FMU instance with its connectors, parameter
    binding and step-size hint. Returns the units used and the .ssv files (with
    ``parameter_files``; archive name -> content)."""
    elements = ET.SubElement(sys_el, _q("ssd", "Elements"))
    used_units: set[str] = set()
    ssv_files: dict[str, bytes] = {}
    for name, inst in system.fmus.items():
        comp = ET.SubElement(elements, _q("ssd", "Component"), {
            "name": name, "type": FMU_MIME, "source": resources[name],
            "implementation": "ModelExchange" if inst.kind == "ME" else "CoSimulation"})
        units = _var_units(inst)
        used_units |= _connectors(comp, inst, units)
        if values[name]:
            pset = _parameter_set(inst, values[name], units)
            used_units |= {units[n] for n in values[name]
                           if inst.variables[n].type == "Real" and n in units}
            ssv_source = f"resources/{name}.ssv" if parameter_files else None
            ssv = _parameter_binding(comp, pset, ssv_source)
            if ssv_source is not None and ssv is not None:
                ssv_files[ssv_source] = ssv
        if inst.kind == "CS" and inst.period:
            ann = _annotation(comp, OSP_ANNOTATION)
            ET.SubElement(ann, _q("osp", "StepSizeHint"), {"value": repr(inst.period)})
    return used_units, ssv_files


def _connectors(comp: ET.Element, inst: FmuInstance, units: dict[str, str]) -> set[str]:
    """A Connector per input, output, parameter and calculated parameter of the FMU (kind,
    type, unit); the units they use."""
    used_units: set[str] = set()
    conns = ET.SubElement(comp, _q("ssd", "Connectors"))
    for vname, var in inst.variables.items():
        if var.causality not in CONNECTOR_KINDS:
            continue
        c = ET.SubElement(conns, _q("ssd", "Connector"), {"name": vname,
                                                         "kind": var.causality})
        attrs = {}
        if var.type == "Real" and vname in units:
            attrs["unit"] = units[vname]
            used_units.add(units[vname])
        ET.SubElement(c, _q("ssc", var.type), attrs)
    return used_units


def _parameter_binding(comp: ET.Element, pset: ET.Element, ssv_source: str | None
                       ) -> bytes | None:
    """Bind ``pset`` to the component: inline, or referring to ``ssv_source`` (then the
    .ssv file's content is returned)."""
    bindings = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
    if ssv_source is not None:
        ET.SubElement(bindings, _q("ssd", "ParameterBinding"), {"source": ssv_source})
        return ET.tostring(pset, encoding="utf-8", xml_declaration=True)
    binding = ET.SubElement(bindings, _q("ssd", "ParameterBinding"))
    ET.SubElement(binding, _q("ssd", "ParameterValues")).append(pset)
    return None


def _connections(sys_el: ET.Element, system: System) -> None:
    """One Connection per ``[[connections]]`` entry (none: no Connections element)."""
    if not system.connections:
        return
    cons = ET.SubElement(sys_el, _q("ssd", "Connections"))
    for src, dst in system.connections:
        ET.SubElement(cons, _q("ssd", "Connection"), {
            "startElement": src.fmu, "startConnector": src.var,
            "endElement": dst.fmu, "endConnector": dst.var})


def _unexported_annotation(sys_el: ET.Element, result: SspExport) -> None:
    """The System's org.exo-toolchain.unexported annotation: what SSP 1.0 could not carry."""
    if not (result.unconnected or result.dropped_noise or result.dropped_events):
        return
    # an ssc:Annotation holds one element: everything under exo:Unexported
    ann = ET.SubElement(_annotation(sys_el, EXO_UNEXPORTED_ANNOTATION), _q("exo", "Unexported"))
    for u in result.unconnected:
        attrs = {"name": str(u.ref), "drivenBy": u.driver}
        if u.start is not None:
            attrs["startValue"] = str(u.start)
        ET.SubElement(ann, _q("exo", "UnconnectedInput"), attrs)
    for ref in result.dropped_noise:
        ET.SubElement(ann, _q("exo", "DroppedNoise"), {"name": str(ref)})
    for when, ref, value in result.dropped_events:
        ET.SubElement(ann, _q("exo", "DroppedParameterChange"),
                      {"name": str(ref), "time": repr(when), "value": str(value)})


def _unit_definitions(root: ET.Element, system: System, used_units: set[str]) -> None:
    """ssd:Units: each used unit with its base unit from the FMUs' own unit definitions."""
    all_units = _units(system.fmus)
    if not used_units:
        return
    units_el = ET.SubElement(root, _q("ssd", "Units"))
    for uname in sorted(used_units):
        u = ET.SubElement(units_el, _q("ssc", "Unit"), {"name": uname})
        bu = all_units.get(uname)
        attrs: dict[str, str] = {}
        if bu is not None:
            for key in ("kg", "m", "s", "A", "K", "mol", "cd", "rad"):
                if getattr(bu, key):
                    attrs[key] = str(int(getattr(bu, key)))
            if bu.factor != 1.0:
                attrs["factor"] = repr(float(bu.factor))
            if bu.offset != 0.0:
                attrs["offset"] = repr(float(bu.offset))
        ET.SubElement(u, _q("ssc", "BaseUnit"), attrs)


def _default_experiment(root: ET.Element, system: System) -> None:
    """DefaultExperiment (start, stop) with the libcosim step annotation and our master's
    settings."""
    exp = ET.SubElement(root, _q("ssd", "DefaultExperiment"),
                        {"startTime": repr(system.start), "stopTime": repr(system.stop)})
    ann = _annotation(exp, OSP_ANNOTATION)
    alg = ET.SubElement(ann, _q("osp", "Algorithm"))
    ET.SubElement(alg, _q("osp", "FixedStepAlgorithm"), {"baseStepSize": repr(base_step(system))})
    ann = _annotation(exp, EXO_SYSTEM_ANNOTATION)
    settings = {"outputInterval": system.output_interval, "relativeTolerance": system.rtol,
                "absoluteTolerance": system.atol, "maximumStepSize": system.max_step}
    master = ET.SubElement(ann, _q("exo", "Master"),
                           {**{k: repr(float(v)) for k, v in settings.items()},
                            "solver": system.solver})
    for ref in system.record:
        ET.SubElement(master, _q("exo", "Record"), {"name": str(ref)})


def _write_archive(path: Path, root: ET.Element, system: System, resources: dict[str, str],
                   ssv_files: dict[str, bytes]) -> None:
    """The .ssp zip: the .ssd, every FMU file once and the .ssv files; written to a temporary
    file and moved into place."""
    ET.indent(root)
    ssd = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(SSD_NAME, ssd)
        for res_name in sorted(set(resources.values())):
            inst = next(i for n, i in system.fmus.items() if resources[n] == res_name)
            zf.write(inst.path, res_name)
        for res_name, data in ssv_files.items():
            zf.writestr(res_name, data)
    tmp.replace(path)
