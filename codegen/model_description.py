"""modelDescription.xml for FMI 2.0 and FMI 3.0, generated from a :class:`Manifest`.

Both versions declare Model Exchange and Co-Simulation with the same modelIdentifier (the
model name). The ``initial`` attribute and the start values follow the FMI rules as
implemented by :func:`initial_of`.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from typing import Literal

from codegen import units
from codegen.manifest import Manifest, Value, Variable

FmiVersion = Literal["2.0", "3.0"]
GENERATION_TOOL = "exo codegen"

LOG_CATEGORIES: tuple[tuple[str, str], ...] = (
    ("logEvents", "Events: state events, time events, re-initialisation of states"),
    ("logStatusWarning", "Calls that return fmiWarning"),
    ("logStatusError", "Calls that return fmiError (wrong state, invalid value, ...)"),
    ("logAll", "Every call and message"),
)

TIME_DESCRIPTION = "Simulation time"

Initial = Literal["exact", "calculated"] | None


def initial_of(v: Variable) -> tuple[Initial, bool]:
    """The FMI ``initial`` of a variable (None: attribute omitted) and whether its start
    value is written to the XML.

    - parameters: exact, with start; calculatedParameters: calculated, no start;
    - inputs: no ``initial`` attribute (not allowed in FMI 2.0; exact by default), start;
    - constants and continuous states: exact, with start;
    - discrete outputs/locals with a start (values kept between events): exact, with start;
    - everything else (computed outputs and locals, derivatives, event indicators, locals
      computed in model_initialize): calculated, no start (a manifest start of such a
      variable only initialises the C table).
    """
    if v.causality == "parameter":
        return "exact", True
    if v.causality == "calculatedParameter":
        return "calculated", False
    if v.causality == "input":
        return None, True
    if v.variability == "constant" or v.state:
        return "exact", True
    if v.variability == "discrete" and v.start is not None:
        return "exact", True
    return "calculated", False


def _num(x: Value) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, int):
        return str(x)
    return repr(float(x))


def _sub(parent: ET.Element, tag: str, **attrs: str | None) -> ET.Element:
    return ET.SubElement(parent, tag, {k: v for k, v in attrs.items() if v is not None})


def _root_attrs(m: Manifest, token_name: str, fmi_version: str) -> dict[str, str]:
    attrs = {
        "fmiVersion": fmi_version,
        "modelName": m.name,
        token_name: m.instantiation_token,
        "description": m.description,
    }
    for key in ("author", "version", "copyright", "license"):
        value = getattr(m, key)
        if value is not None:
            attrs[key] = value
    attrs["generationTool"] = GENERATION_TOOL
    attrs["variableNamingConvention"] = "flat"
    return attrs


def _unit_definitions(parent: ET.Element, m: Manifest) -> None:
    names = sorted(set(m.units) | {"s"})
    defs = _sub(parent, "UnitDefinitions")
    for name in names:
        ud = units.unit_definition(name)
        unit = _sub(defs, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(e) for k, e in ud.exponents.items()})
        for du in ud.display_units:
            _sub(unit, "DisplayUnit", name=du.name, factor=repr(du.factor),
                 offset=repr(du.offset) if du.offset else None)


def _log_categories(parent: ET.Element) -> None:
    cats = _sub(parent, "LogCategories")
    for name, description in LOG_CATEGORIES:
        _sub(cats, "Category", name=name, description=description)


def _default_experiment(parent: ET.Element, m: Manifest) -> None:
    de = m.default_experiment
    if de is None:
        return
    _sub(parent, "DefaultExperiment",
         startTime=None if de.start is None else repr(de.start),
         stopTime=None if de.stop is None else repr(de.stop),
         tolerance=None if de.tolerance is None else repr(de.tolerance),
         stepSize=None if de.step is None else repr(de.step))


def _source_files(parent: ET.Element, sources: Sequence[str]) -> None:
    if not sources:
        return
    files = _sub(parent, "SourceFiles")
    for name in sources:
        _sub(files, "File", name=name)


def _to_bytes(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    text = ET.tostring(root, encoding="unicode")
    return ('<?xml version="1.0" encoding="UTF-8"?>\n' + text + "\n").encode("utf-8")


def fmi2_model_description(m: Manifest, sources: Sequence[str] = ()) -> bytes:
    """FMI 2.0 modelDescription.xml; ``sources`` are the C files to list in <SourceFiles>
    (names relative to the FMU's sources/ folder)."""
    attrs = _root_attrs(m, "guid", "2.0")
    attrs["numberOfEventIndicators"] = str(len(m.event_indicators))
    root = ET.Element("fmiModelDescription", attrs)
    me = _sub(root, "ModelExchange", modelIdentifier=m.name,
              canGetAndSetFMUstate="true", canSerializeFMUstate="true",
              providesDirectionalDerivative="true")
    _source_files(me, sources)
    cs = _sub(root, "CoSimulation", modelIdentifier=m.name,
              canHandleVariableCommunicationStepSize="true", canInterpolateInputs="false",
              canGetAndSetFMUstate="true", canSerializeFMUstate="true",
              providesDirectionalDerivative="true")
    _source_files(cs, sources)
    _unit_definitions(root, m)
    _log_categories(root)
    _default_experiment(root, m)

    mv = _sub(root, "ModelVariables")
    sv = _sub(mv, "ScalarVariable", name="time", valueReference="0",
              description=TIME_DESCRIPTION, causality="independent", variability="continuous")
    _sub(sv, "Real", unit="s")
    # 1-based index in ModelVariables: time is 1, the variable with vr k is k + 1
    index = {v.name: v.vr + 1 for v in m.variables}
    for v in m.variables:
        initial, with_start = initial_of(v)
        sv = _sub(mv, "ScalarVariable", name=v.name, valueReference=str(v.vr),
                  description=v.description, causality=v.causality,
                  variability=v.variability, initial=initial)
        start = _num(v.start) if with_start and v.start is not None else None
        if v.type == "Real":
            _sub(sv, "Real", unit=v.unit,
                 min=None if v.min is None else _num(v.min),
                 max=None if v.max is None else _num(v.max),
                 nominal=None if v.nominal is None else _num(v.nominal),
                 start=start,
                 derivative=None if v.derivative_of is None else str(index[v.derivative_of]))
        elif v.type == "Integer":
            _sub(sv, "Integer",
                 min=None if v.min is None else _num(v.min),
                 max=None if v.max is None else _num(v.max),
                 start=start)
        else:
            _sub(sv, "Boolean", start=start)

    ms = _sub(root, "ModelStructure")
    outputs = [v for v in m.variables if v.causality == "output"]
    if outputs:
        el = _sub(ms, "Outputs")
        for v in outputs:
            deps = (None if v.dependencies is None
                    else " ".join(str(i) for i in sorted(index[d] for d in v.dependencies)))
            _sub(el, "Unknown", index=str(index[v.name]), dependencies=deps)
    if m.states:
        el = _sub(ms, "Derivatives")
        for v in m.derivatives:
            _sub(el, "Unknown", index=str(index[v.name]))
    unknowns = initial_unknowns(m)
    if unknowns:
        el = _sub(ms, "InitialUnknowns")
        for v in unknowns:
            _sub(el, "Unknown", index=str(index[v.name]))
    return _to_bytes(root)


def initial_unknowns(m: Manifest) -> list[Variable]:
    """Outputs with initial calculated, calculatedParameters, and states/derivatives with
    initial calculated, in value-reference order (FMI 2.0 3.9 / FMI 3.0 2.4.8)."""
    chosen: set[str] = set()
    derivative_names = {v.name for v in m.derivatives}
    state_names = {v.name for v in m.states}
    for v in m.variables:
        initial, _ = initial_of(v)
        is_continuous_state = v.name in derivative_names or v.name in state_names
        if v.causality == "calculatedParameter" or (
            initial == "calculated" and (v.causality == "output" or is_continuous_state)
        ):
            chosen.add(v.name)
    return [v for v in m.variables if v.name in chosen]


_FMI3_TAG = {"Real": "Float64", "Integer": "Int32", "Boolean": "Boolean"}


def fmi3_model_description(m: Manifest) -> bytes:
    """FMI 3.0 modelDescription.xml."""
    root = ET.Element("fmiModelDescription", _root_attrs(m, "instantiationToken", "3.0"))
    _sub(root, "ModelExchange", modelIdentifier=m.name,
         canGetAndSetFMUState="true", canSerializeFMUState="true",
         providesDirectionalDerivatives="true", needsCompletedIntegratorStep="true")
    _sub(root, "CoSimulation", modelIdentifier=m.name,
         canGetAndSetFMUState="true", canSerializeFMUState="true",
         providesDirectionalDerivatives="true",
         canHandleVariableCommunicationStepSize="true", hasEventMode="false")
    _unit_definitions(root, m)
    _log_categories(root)
    _default_experiment(root, m)

    mv = _sub(root, "ModelVariables")
    _sub(mv, "Float64", name="time", valueReference="0", description=TIME_DESCRIPTION,
         causality="independent", variability="continuous", unit="s")
    vr_of = {v.name: v.vr for v in m.variables}
    for v in m.variables:
        initial, with_start = initial_of(v)
        _sub(mv, _FMI3_TAG[v.type], name=v.name, valueReference=str(v.vr),
             description=v.description, causality=v.causality, variability=v.variability,
             initial=initial,
             unit=v.unit if v.type == "Real" else None,
             min=None if v.min is None else _num(v.min),
             max=None if v.max is None else _num(v.max),
             nominal=None if v.nominal is None else _num(v.nominal),
             start=_num(v.start) if with_start and v.start is not None else None,
             derivative=None if v.derivative_of is None else str(vr_of[v.derivative_of]))

    ms = _sub(root, "ModelStructure")
    for v in m.variables:
        if v.causality == "output":
            deps = (None if v.dependencies is None
                    else " ".join(str(r) for r in sorted(vr_of[d] for d in v.dependencies)))
            _sub(ms, "Output", valueReference=str(v.vr), dependencies=deps)
    for v in m.derivatives:
        _sub(ms, "ContinuousStateDerivative", valueReference=str(v.vr))
    for v in initial_unknowns(m):
        _sub(ms, "InitialUnknown", valueReference=str(v.vr))
    for v in m.event_indicators:
        _sub(ms, "EventIndicator", valueReference=str(v.vr))
    return _to_bytes(root)


def fmi3_build_description(m: Manifest, sources: Sequence[str]) -> bytes:
    """FMI 3.0 sources/buildDescription.xml: one C99 source file set, headers beside it."""
    root = ET.Element("fmiBuildDescription", {"fmiVersion": "3.0"})
    bc = _sub(root, "BuildConfiguration", modelIdentifier=m.name)
    sfs = _sub(bc, "SourceFileSet", language="C99")
    for name in sources:
        _sub(sfs, "SourceFile", name=name)
    _sub(bc, "Library", name="m", external="true", description="C math library (-lm)")
    return _to_bytes(root)


def model_description(m: Manifest, fmi_version: FmiVersion,
                      sources: Sequence[str] = ()) -> bytes:
    """modelDescription.xml of ``m`` for ``fmi_version`` ("2.0" or "3.0")."""
    if fmi_version == "2.0":
        return fmi2_model_description(m, sources)
    return fmi3_model_description(m)
