"""Import of SSP 1.0 (System Structure and Parameterization): ``exo simulate SYSTEM.ssp`` and
``exo validate SYSTEM.ssp``.

:func:`describe` reads an ``.ssp`` archive (or a bare ``.ssd`` file, an unpacked SSP) and
translates it into a system description (the dict format of :mod:`orchestrator.cosim.system`);
:func:`load` checks it with ``build_system``, :func:`run` runs it through the native master
(``simulate``) and writes the results as ``exo simulate SYSTEM.toml`` does, :func:`validate`
does everything but the run. Every problem found is reported at once
(:class:`SspImportError`), each naming the SSD element it comes from. The namespaces, the
annotation types and the file names are the exporter's (:mod:`orchestrator.interop.ssp`), so
an archive ``exo ssp export`` writes comes back as the system it was written from.

What is read:

- ``ssd:Component`` (type ``application/x-fmu-sharedlibrary``): the FMU its ``source`` names,
  a relative URI resolved against the SSD inside the archive (``resources/<Model>.fmu``); a
  source that is not in the archive is looked up on disk relative to the archive's folder (as
  if it were unpacked there; a bare .ssd: relative to its folder), ``file:`` URIs as paths.
  ``implementation`` ``ModelExchange``/``CoSimulation`` is the interface the master runs;
  ``any`` (or none) takes :attr:`Options.interface` if given, else Co-Simulation when the FMU
  offers it, else Model Exchange (as fmusim and ``exo simulate MODEL.fmu`` choose). The
  Co-Simulation period: the component's ``osp:StepSizeHint``, else the
  ``osp:FixedStepAlgorithm baseStepSize``, else the FMU's DefaultExperiment ``stepSize`` when it
  cannot vary its step, else the output interval;
- ``ssd:Connector``: checked against the FMU (the variable exists; kind = its causality; the
  type, if given, is the variable's); a connection may only use declared connectors;
- ``ssd:Connection``: output to input (start and end in either order, as SSP allows), between
  connectors of the same unit or of units with the same definition (``ssd:Units`` and the FMUs'
  unit definitions), or any units with ``suppressUnitConversion="true"``; an identity
  ``ssc:LinearTransformation`` (factor 1, offset 0) is accepted;
- ``ssd:ParameterBinding`` of a component or of the system (type
  ``application/x-ssp-parameter-set``): an inline ``ssv:ParameterSet`` or a referenced ``.ssv``
  file, ``prefix``, and an ``ssd:ParameterMapping`` (inline ``ssm:ParameterMapping`` or a
  ``.ssm`` file) whose entries rename parameters, optionally with an
  ``ssc:LinearTransformation`` (Real values), ``ssc:BooleanMappingTransformation`` or
  ``ssc:IntegerMappingTransformation``. Later bindings override earlier ones, system-level
  bindings (hierarchical names ``component.variable``) override the components' (the XSD's
  ParameterBinding rules). Real, Integer and Boolean values, their units checked against the
  variable's like connections. A name that matches no variable is ignored, as SSP 1.0 says
  (and listed in the notes);
- ``ssd:DefaultExperiment`` ``startTime`` (default 0) and ``stopTime`` (default start + 1 s,
  noted), its ``org.exo-toolchain.system`` annotation (``exo:Master``: output interval,
  tolerances, largest step, solver, recorded variables; written by the exporter) and the
  ``com.opensimulationplatform`` base step. Without our annotation the output interval is the
  base step, else (stop - start) / 500, and every output the master can record is recorded;
- the ``org.exo-toolchain.unexported`` annotation: what the export could not carry (signals,
  noise, events), listed in the notes.

Ignored, because it does not change results: element, connector, connection and system
geometry, ``ssd:GraphicalElements``, ``ssd:Enumerations`` (enumeration values are refused
where used), metadata attributes, annotations of other types, connectors nothing connects
(including the system's own), ``ssd:Units`` beyond the unit checks.

Refused, with the element named: nested ``ssd:System`` elements, components of another type
(``application/x-ssp-definition``, ``application/x-ssp-package``), signal dictionaries
(``ssd:SignalDictionaries``, ``ssd:SignalDictionaryReference``), connections to the system's
own connectors, parameter connections (calculatedParameter to parameter), connections with a
transformation that is not the identity, connections and parameter values that need a unit
conversion, String/Enumeration/Binary values bound to a variable, parameter sources or
mappings of another MIME type, resolved against the component (``sourceBase="component"``)
or on the network (http, https), URIs with a fragment, SSD versions other than 1.x.
"""

from __future__ import annotations

import difflib
import functools
import math
import posixpath
import re
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit
from urllib.request import url2pathname
from xml.etree import ElementTree as ET

from fmpy import read_model_description

from orchestrator.common.errors import ExoError
from orchestrator.cosim.system import (
    System,
    SystemDescriptionError,
    apply_overrides,
    build_system,
    parse_value,
)
from orchestrator.interop.ssp import (
    CONNECTOR_KINDS,
    EXO_SYSTEM_ANNOTATION,
    EXO_UNEXPORTED_ANNOTATION,
    FMU_MIME,
    NS,
    OSP_ANNOTATION,
    SSD_NAME,
)

PARAMETER_SET_MIME = "application/x-ssp-parameter-set"
PARAMETER_MAPPING_MIME = "application/x-ssp-parameter-mapping"
SUFFIXES = (".ssp", ".ssd")
"""What ``exo simulate`` and ``exo validate`` read as SSP: an archive or a bare SSD."""

_SSC_TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
_FMI_TYPES = {"Real": {"Real", "Float64", "Float32"},
              "Integer": {"Integer", "Int8", "UInt8", "Int16", "UInt16", "Int32", "UInt32",
                          "Int64", "UInt64"},
              "Boolean": {"Boolean"}, "String": {"String"}, "Enumeration": {"Enumeration"},
              "Binary": {"Binary"}}
_RECORDABLE = frozenset({"Real", "Float64", "Integer", "Int32", "Boolean"})
_TRANSFORMATIONS = ("LinearTransformation", "BooleanMappingTransformation",
                    "IntegerMappingTransformation", "EnumerationMappingTransformation")
_BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")


class SspImportError(ExoError, ValueError):
    """An SSP that cannot be imported; ``problems`` lists every problem, each naming the
    element."""

    def __init__(self, source: str | Path, problems: list[str]) -> None:
        sep = " " if len(problems) == 1 else "\n  "
        super().__init__(f"{source}:{sep}" + "\n  ".join(problems))
        self.problems = problems


@dataclass
class Options:
    """How to import and run: the interface of components that leave it to the importer,
    ``--set`` overrides (``FMU.VAR=VALUE``, ``system.KEY=VALUE``) and the recorded variables
    (``FMU.VAR``; default: the exporter's list, else every output)."""

    interface: str | None = None              # "me" or "cs"
    overrides: Sequence[str] = ()
    output_variables: Sequence[str] | None = None


@dataclass
class Imported:
    """An SSP as a system description (:attr:`raw`), with the notes on what was ignored, the
    origin of every FMU (archive member or file) and how build_system's problems map back to
    the SSD's elements."""

    source: Path
    raw: dict[str, Any]
    notes: list[str] = field(default_factory=list)
    fmu_sources: dict[str, str] = field(default_factory=dict)
    where: dict[str, str] = field(default_factory=dict)

    def translate(self, problem: str) -> str:
        """A problem of build_system in the words of the SSD."""
        problem = re.sub(r"\(connect it, drive it with a signal or set it under "
                         r"\[fmus\.[^\]]*\]\)",
                         "(connect it in the SSD, or give it a value with a ParameterBinding "
                         "or --set)", problem)
        for prefix, label in sorted(self.where.items(), key=lambda kv: -len(kv[0])):
            if problem.startswith(prefix):
                return label + problem[len(prefix):]
        return problem


class _Fatal(Exception):
    """A problem after which the SSD cannot be read further (raised inside this module)."""


def _local(tag: str) -> tuple[str, str]:
    """(namespace URI, local name) of an ElementTree tag."""
    if tag.startswith("{"):
        uri, _, name = tag[1:].partition("}")
        return uri, name
    return "", tag


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _closest(name: str, options: Sequence[str]) -> str:
    near = difflib.get_close_matches(name, list(options), n=3)
    return f" (did you mean {', '.join(near)}?)" if near else ""


def _typed_child(el: ET.Element, prefix: str) -> ET.Element | None:
    """The type element of a connector (ssc:Real, ...) or a parameter (ssv:Real, ...)."""
    for child in el:
        uri, name = _local(child.tag)
        if uri == NS[prefix] and name in _SSC_TYPES:
            return child
    return None


# ---- the archive -------------------------------------------------------------------------


class _Package:
    """Where the SSD and the files it references are: an .ssp archive or a folder (a bare
    .ssd file)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.zip: zipfile.ZipFile | None = None
        path = path.resolve()
        if not path.is_file():
            raise _Fatal("no such file" if not path.exists() else "not a file")
        if path.suffix.lower() == ".ssd":
            self.ssd_member, self.root = path.name, path.parent
            return
        self.ssd_member, self.root = SSD_NAME, path.parent
        try:
            self.zip = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise _Fatal(f"not an SSP archive (an SSP is a zip file): {exc}") from None
        self.names = set(self.zip.namelist())
        if SSD_NAME not in self.names:
            ssds = sorted(n for n in self.names if n.endswith(".ssd"))
            raise _Fatal(f"the archive has no {SSD_NAME} (the SSD every SSP holds at its root)"
                         + (f"; it holds {', '.join(ssds)}" if ssds else ""))

    def close(self) -> None:
        if self.zip is not None:
            self.zip.close()

    def ssd(self) -> bytes:
        if self.zip is None:
            return self.path.read_bytes()
        return self.zip.read(SSD_NAME)

    def locate(self, uri: str) -> tuple[str | None, Path | None]:
        """(archive member, None) or (None, file on disk) of a URI in the SSD; raises
        ValueError with the reason when it names nothing there is."""
        parts = urlsplit(uri)
        if parts.fragment:
            raise ValueError(f"{uri!r}: URIs with a fragment (#...: a system inside another "
                             "SSD or SSP) are not supported")
        if parts.scheme == "file":
            disk = Path(url2pathname(parts.path))
            if disk.is_file():
                return None, disk
            raise ValueError(f"{uri!r}: {disk} does not exist")
        if parts.scheme or parts.netloc:
            raise ValueError(f"{uri!r}: only relative references and file: URIs are "
                             f"supported, not {parts.scheme or 'network'} locations")
        rel = unquote(parts.path)
        if not rel:
            raise ValueError("the reference is empty")
        if rel.startswith("/"):
            disk = Path(rel)
        else:
            member = posixpath.normpath(posixpath.join(posixpath.dirname(self.ssd_member), rel))
            if self.zip is not None and member in self.names:
                return member, None
            disk = self.root / member
        if disk.is_file():
            return None, disk
        if self.zip is not None:
            held = sorted(self.names)
            shown = ", ".join(held[:8]) + (", ..." if len(held) > 8 else "")
            raise ValueError(f"{uri!r} is not in the archive (it holds {shown}) nor a file "
                             f"at {disk}")
        raise ValueError(f"{uri!r}: {disk} does not exist")

    def read(self, uri: str) -> tuple[bytes, str]:
        """The bytes a URI names and a label for messages."""
        member, disk = self.locate(uri)
        if member is not None:
            assert self.zip is not None
            return self.zip.read(member), member
        assert disk is not None
        return disk.read_bytes(), str(disk)

    def materialise(self, uri: str, workdir: Path, cache: dict[str, tuple[Path, str]]
                    ) -> tuple[Path, str]:
        """A file on disk for the URI (an archive member is extracted into ``workdir``, once)
        and its origin (``archive!member`` or the path)."""
        member, disk = self.locate(uri)
        if disk is not None:
            return disk.resolve(), str(disk.resolve())
        assert member is not None and self.zip is not None
        if member not in cache:
            dest = workdir / f"{len(cache)}-{posixpath.basename(member)}"
            with self.zip.open(member) as src, open(dest, "wb") as dst:
                while chunk := src.read(1 << 20):
                    dst.write(chunk)
            cache[member] = (dest, f"{self.path.resolve()}!{member}")
        return cache[member]


def _parse_xml(data: bytes, label: str) -> ET.Element:
    try:
        return ET.fromstring(data)
    except ET.ParseError as exc:
        raise ValueError(f"{label} is not well-formed XML ({exc})") from None


# ---- units -------------------------------------------------------------------------------


class _Units:
    """Unit definitions by name (base-unit exponents, factor, offset) from ssd:Units,
    ssv:Units and the FMUs' unit definitions; first definition wins."""

    def __init__(self) -> None:
        self.defs: dict[str, tuple[tuple[int, ...], float, float]] = {}

    def add_ssc(self, units_el: ET.Element | None) -> None:
        if units_el is None:
            return
        for u in units_el.iterfind("ssc:Unit", NS):
            bu = u.find("ssc:BaseUnit", NS)
            name = u.get("name")
            if name is None or bu is None:
                continue
            try:
                exps = tuple(int(bu.get(k, "0")) for k in _BASE_UNITS)
                self.defs.setdefault(name, (exps, float(bu.get("factor", "1")),
                                            float(bu.get("offset", "0"))))
            except ValueError:
                continue

    def add_fmu(self, md: Any) -> None:
        for u in md.unitDefinitions:
            bu = u.baseUnit
            if bu is None:
                continue
            exps = tuple(int(getattr(bu, k) or 0) for k in _BASE_UNITS)
            self.defs.setdefault(u.name, (exps, float(bu.factor), float(bu.offset)))

    def conversion(self, a: str, b: str) -> str | None:
        """None when a value in unit ``a`` is the same value in unit ``b``; else why not."""
        if a == b:
            return None
        da, db = self.defs.get(a), self.defs.get(b)
        if da is None or db is None:
            missing = " and ".join(repr(u) for u, d in ((a, da), (b, db)) if d is None)
            return (f"the units {a!r} and {b!r} differ and {missing} has no unit definition "
                    "to tell whether they are the same")
        if da[0] != db[0]:
            return f"the units {a!r} and {b!r} are of different quantities"
        if da[1:] != db[1:]:
            return (f"a value in {a!r} needs a conversion to {b!r} (factor or offset differ), "
                    "which the importer does not do")
        return None


# ---- the reader --------------------------------------------------------------------------


@dataclass
class _Connector:
    name: str
    kind: str
    unit: str | None


@dataclass
class _Component:
    name: str
    el: ET.Element
    path: Path
    md: Any
    variables: dict[str, Any]
    units: dict[str, str]
    connectors: dict[str, _Connector]
    kind: str
    spec: dict[str, Any]
    values: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Value:
    """One parameter of a parameter set, after prefix and mapping."""

    target: str
    value: Any
    kind: str              # Real | Integer | Boolean | String | Enumeration | Binary
    unit: str | None
    convert_units: bool
    origin: str


def _number(text: str | None, what: str, problems: list[str]) -> float | None:
    if text is None:
        return None
    try:
        value = float(text)
    except ValueError:
        problems.append(f"{what}: {text!r} is not a number")
        return None
    if not math.isfinite(value):
        problems.append(f"{what}: {text!r} is not a finite number")
        return None
    return value


def _bool(text: str) -> bool:
    t = text.strip()
    if t in ("true", "1"):
        return True
    if t in ("false", "0"):
        return False
    raise ValueError(f"{text!r} is not a Boolean (true, false, 1, 0)")


def _overridden(opts: Options, key: str, value: float) -> float:
    """``value``, or the last ``--set system.KEY=...`` of ``opts`` when it is a number."""
    for item in opts.overrides:
        lhs, _, rhs = item.partition("=")
        if lhs.strip() == f"system.{key}":
            parsed = parse_value(rhs.strip())
            if isinstance(parsed, (int, float)) and not isinstance(parsed, bool):
                value = float(parsed)
    return value


def _linear(factor: float, offset: float, kind: str, value: Any) -> Any:
    """ssc:LinearTransformation of a parameter value (Real values only)."""
    if kind != "Real":
        raise ValueError(f"ssc:LinearTransformation applies to Real values, this one is "
                         f"ssv:{kind}")
    return factor * value + offset


def _lookup(table: dict[Any, Any], kind: str, value: Any) -> Any:
    """ssc:BooleanMappingTransformation / IntegerMappingTransformation: a value the table
    lists becomes its target, any other stays."""
    return table.get(value, value)


def _fmi_unit(v: Any) -> str | None:
    return v.unit or (v.declaredType.unit if getattr(v, "declaredType", None) is not None
                      else None)


class _Reader:
    """Reads one SSD into a system description; problems and notes accumulate."""

    def __init__(self, pkg: _Package, workdir: Path, opts: Options) -> None:
        self.pkg = pkg
        self.workdir = workdir
        self.opts = opts
        self.problems: list[str] = []
        self.notes: list[str] = []
        self.where: dict[str, str] = {}
        self.units = _Units()
        self.extracted: dict[str, tuple[Path, str]] = {}
        self.fmu_sources: dict[str, str] = {}
        self.components: dict[str, _Component] = {}
        self.failed: set[str] = set()
        self.base_step: float | None = None          # osp:FixedStepAlgorithm baseStepSize
        self.master: ET.Element | None = None        # our exo:Master annotation

    # -- document --

    def document(self) -> dict[str, Any]:
        try:
            root = _parse_xml(self.pkg.ssd(), self.pkg.ssd_member)
        except ValueError as exc:
            raise _Fatal(str(exc)) from None
        if root.tag != _q("ssd", "SystemStructureDescription"):
            uri, name = _local(root.tag)
            raise _Fatal(f"{self.pkg.ssd_member}: the root element is {name!r}"
                         f"{f' in {uri}' if uri else ' without a namespace'}, not "
                         f"ssd:SystemStructureDescription ({NS['ssd']})")
        version = root.get("version", "")
        if not version.startswith("1."):
            raise _Fatal(f"{self.pkg.ssd_member}: SSD version {version!r}; the importer reads "
                         "SSP 1.0 (version=\"1.0\")")
        system = root.find("ssd:System", NS)
        if system is None:
            raise _Fatal(f"{self.pkg.ssd_member}: no ssd:System element")
        self.units.add_ssc(root.find("ssd:Units", NS))
        sysd = self.experiment(root, system)
        self.refuse_unsupported(system)
        fmus = self.read_components(system, sysd)
        connections = self.read_connections(system)
        self.system_bindings(system)
        self.unexported(system)
        for comp in self.components.values():
            if comp.values:
                comp.spec["parameters"] = dict(comp.values)
        raw: dict[str, Any] = {"system": sysd, "fmus": fmus}
        if connections:
            raw["connections"] = connections
        raw["record"] = {"variables": self.record(root)}
        return raw

    def experiment(self, root: ET.Element, system: ET.Element) -> dict[str, Any]:
        """The [system] table: name, description, times and the master's settings."""
        p = self.problems
        name = root.get("name") or system.get("name") or self.pkg.path.stem
        sysd: dict[str, Any] = {"name": re.sub(r"[^\w.-]", "_", name) or "ssp"}
        if system.get("description"):
            sysd["description"] = system.get("description")
        de = root.find("ssd:DefaultExperiment", NS)
        start = stop = None
        if de is not None:
            start = _number(de.get("startTime"), "DefaultExperiment startTime", p)
            stop = _number(de.get("stopTime"), "DefaultExperiment stopTime", p)
        start = 0.0 if start is None else start
        if stop is None:
            stop = start + 1.0
            self.notes.append(f"no DefaultExperiment stopTime: the run stops at {stop:g} s "
                              "(start + 1 s; --stop-time sets it)")
        sysd["start"], sysd["stop"] = start, stop
        if de is not None:
            alg = de.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']"
                          "/osp:Algorithm/osp:FixedStepAlgorithm", NS)
            if alg is not None:
                self.base_step = _number(alg.get("baseStepSize"),
                                         "DefaultExperiment osp:FixedStepAlgorithm baseStepSize",
                                         p)
            self.master = de.find(f"ssd:Annotations/ssc:Annotation[@type='{EXO_SYSTEM_ANNOTATION}']"
                                  "/exo:Master", NS)
        settings = {"outputInterval": "output_interval", "relativeTolerance": "rtol",
                    "absoluteTolerance": "atol", "maximumStepSize": "max_step"}
        if self.master is not None:
            for attr, key in settings.items():
                value = _number(self.master.get(attr), f"{EXO_SYSTEM_ANNOTATION} annotation "
                                f"exo:Master {attr}", p)
                if value is not None:
                    sysd[key] = value
            if self.master.get("solver"):
                sysd["solver"] = self.master.get("solver")
        if "output_interval" not in sysd:
            # over the run as the options set it (--stop-time is --set system.stop=...)
            span = _overridden(self.opts, "stop", stop) - _overridden(self.opts, "start", start)
            sysd["output_interval"] = self.base_step or (span / 500 if span > 0 else 1e-3)
        return sysd

    def refuse_unsupported(self, system: ET.Element) -> None:
        """Nested systems, signal dictionaries and their references."""
        p = self.problems
        for el in system.iterfind("ssd:Elements/ssd:System", NS):
            p.append(f"System {el.get('name')!r}: nested systems (an ssd:System inside "
                     "ssd:Elements) are not supported; flatten it into the top-level system")
        for el in system.iterfind("ssd:Elements/ssd:SignalDictionaryReference", NS):
            p.append(f"SignalDictionaryReference {el.get('name')!r}: signal dictionaries are "
                     "not supported; connect the components directly")
        for el in system.iterfind("ssd:SignalDictionaries/ssd:SignalDictionary", NS):
            p.append(f"SignalDictionary {el.get('name')!r}: signal dictionaries are not "
                     "supported; connect the components directly")
        own = [c.get("name") for c in system.iterfind("ssd:Connectors/ssd:Connector", NS)]
        used = {c.get(end) for c in system.iterfind("ssd:Connections/ssd:Connection", NS)
                for end, elem in (("startConnector", "startElement"),
                                  ("endConnector", "endElement")) if c.get(elem) is None}
        unused = [n for n in own if n not in used]
        if unused:
            self.notes.append(f"the system's own connectors ({', '.join(map(str, unused))}) "
                              "connect to nothing: ignored")

    # -- components --

    def read_components(self, system: ET.Element, sysd: dict[str, Any]
                        ) -> dict[str, dict[str, Any]]:
        fmus: dict[str, dict[str, Any]] = {}
        for el in system.iterfind("ssd:Elements/ssd:Component", NS):
            comp = self.component(el, sysd)
            if comp is not None:
                self.components[comp.name] = comp
                fmus[comp.name] = comp.spec
            elif el.get("name"):
                self.failed.add(str(el.get("name")))
        if not system.findall("ssd:Elements/ssd:Component", NS):
            self.problems.append("System: no ssd:Component in ssd:Elements (nothing to run)")
        for comp in self.components.values():
            self.bindings(comp.el, f"Component {comp.name}", comp)
        return fmus

    def component(self, el: ET.Element, sysd: dict[str, Any]) -> _Component | None:
        p = self.problems
        name = el.get("name")
        if not name:
            p.append("Component without a name attribute")
            return None
        label = f"Component {name}"
        if name in self.components:
            p.append(f"{label}: a second element of that name (names are unique in a system)")
            return None
        if "." in name:
            p.append(f"{label}: component names with a dot are not supported (variables are "
                     "named COMPONENT.VARIABLE); rename it")
            return None
        mime = el.get("type", FMU_MIME)
        if mime != FMU_MIME:
            p.append(f"{label}: type {mime!r} is not supported (only FMUs, {FMU_MIME}; "
                     "flatten referenced SSDs and SSPs into this system)")
            return None
        source = el.get("source")
        if not source:
            p.append(f"{label}: no source attribute (the FMU it instantiates)")
            return None
        try:
            path, origin = self.pkg.materialise(source, self.workdir, self.extracted)
        except ValueError as exc:
            p.append(f"{label}: source {exc}")
            return None
        if origin == str(path) and self.pkg.zip is not None and not urlsplit(source).scheme:
            self.notes.append(f"{label}: {source} is not in the archive; using {path}")
        try:
            md = read_model_description(str(path))
        except Exception as exc:  # noqa: BLE001 - any unreadable FMU is a user error here
            p.append(f"{label}: {source} is not an FMU that can be read ({exc})")
            return None
        self.units.add_fmu(md)
        kind = self.interface(el, md, label, source)
        if kind is None:
            return None
        self.fmu_sources[name] = origin
        spec: dict[str, Any] = {"path": str(path), "kind": kind}
        if kind == "CS":
            spec["period"] = self.period(el, md, sysd, label)
            if self.master is None:
                # an SSP from elsewhere: outputs after DoStep(t, h) are the values at t + h
                # (FMI), not this project's sampled-controller rule (what our exports mean)
                spec["cs_outputs"] = "step_end"
        self.where[f"fmus.{name}"] = label
        self.where[f"fmus.{name}: 'period'"] = (f"{label}: the Co-Simulation step "
                                                "(osp:StepSizeHint, else the base step or the "
                                                "output interval)")
        variables = {v.name: v for v in md.modelVariables}
        units = {n: u for n, v in variables.items() if (u := _fmi_unit(v))}
        comp = _Component(name=name, el=el, path=path, md=md, variables=variables, units=units,
                          connectors={}, kind=kind, spec=spec)
        self.connectors(comp, label)
        return comp

    def interface(self, el: ET.Element, md: Any, label: str, source: str) -> str | None:
        """"ME" or "CS": the implementation the SSD names, else the option, else CS when the
        FMU offers it."""
        names = {"ME": "Model Exchange", "CS": "Co-Simulation"}
        offered = [k for k, i in (("CS", md.coSimulation), ("ME", md.modelExchange)) if i]
        impl = el.get("implementation", "any")
        wanted = {"ModelExchange": "ME", "CoSimulation": "CS"}.get(impl)
        how = f'implementation="{impl}"'
        if impl == "any":
            if self.opts.interface:
                wanted, how = self.opts.interface.upper(), f"--interface {self.opts.interface}"
            elif offered:
                if len(offered) > 1:
                    self.notes.append(f"{label}: implementation \"any\": runs as "
                                      f"{names[offered[0]]} (--interface me or cs chooses)")
                return offered[0]
            else:
                self.problems.append(f"{label}: {source} offers neither Model Exchange nor "
                                     "Co-Simulation")
                return None
        if wanted is None:
            self.problems.append(f"{label}: implementation {impl!r} is not one of any, "
                                 "ModelExchange, CoSimulation")
            return None
        if wanted not in offered:
            has = " and ".join(names[k] for k in offered) or "neither Model Exchange nor " \
                "Co-Simulation"
            self.problems.append(f"{label}: {how}, but {source} has no {names[wanted]} "
                                 f"interface (it offers {has})")
            return None
        return wanted

    def period(self, el: ET.Element, md: Any, sysd: dict[str, Any], label: str) -> float:
        """A Co-Simulation component's communication step (module docstring)."""
        hint = el.find(f"ssd:Annotations/ssc:Annotation[@type='{OSP_ANNOTATION}']"
                       "/osp:StepSizeHint", NS)
        if hint is not None:
            value = _number(hint.get("value"), f"{label}: osp:StepSizeHint value",
                            self.problems)
            if value is not None:
                return value
        if self.base_step:
            return self.base_step
        de = md.defaultExperiment
        fixed = not getattr(md.coSimulation, "canHandleVariableCommunicationStepSize", True)
        if fixed and de is not None and de.stepSize:
            return float(de.stepSize)
        return float(sysd["output_interval"])

    def connectors(self, comp: _Component, label: str) -> None:
        """The component's connectors, each checked against the FMU's variable."""
        for c in comp.el.iterfind("ssd:Connectors/ssd:Connector", NS):
            name, kind = c.get("name"), c.get("kind")
            where = f"{label}, Connector {name!r}"
            if not name:
                self.problems.append(f"{label}: a Connector without a name")
                continue
            var = comp.variables.get(name)
            if var is None:
                self.problems.append(f"{where}: the FMU has no variable {name!r}"
                                     f"{_closest(name, list(comp.variables))} (a component's "
                                     "connectors are variables of its FMU)")
                continue
            causality = "parameter" if var.causality == "structuralParameter" else var.causality
            if kind not in CONNECTOR_KINDS:
                self.problems.append(f"{where}: kind {kind!r} is not supported for a "
                                     f"component (one of {', '.join(CONNECTOR_KINDS)})")
                continue
            if kind != causality:
                self.problems.append(f"{where}: kind {kind!r}, but the FMU's variable is "
                                     f"{'an' if causality[0] in 'aeiou' else 'a'} {causality}")
                continue
            typed = _typed_child(c, "ssc")
            unit = _fmi_unit(var)
            if typed is not None:
                tname = _local(typed.tag)[1]
                if var.type not in _FMI_TYPES[tname]:
                    self.problems.append(f"{where}: type ssc:{tname}, but the FMU's variable is "
                                         f"a {var.type}")
                    continue
                unit = typed.get("unit") or unit
                fmu_unit = _fmi_unit(var)
                if typed.get("unit") and fmu_unit and (
                        why := self.units.conversion(typed.get("unit", ""), fmu_unit)):
                    self.problems.append(f"{where}: unit {typed.get('unit')!r}, the FMU's "
                                         f"variable is in {fmu_unit!r}: {why}")
                    continue
            comp.connectors[name] = _Connector(name, kind, unit)

    # -- connections --

    def read_connections(self, system: ET.Element) -> list[dict[str, str]]:
        out: list[dict[str, str]] = []
        for c in system.iterfind("ssd:Connections/ssd:Connection", NS):
            pair = self.connection(c)
            if pair is not None:
                label, conn = pair
                self.where[f"connections[{len(out)}]"] = label
                out.append(conn)
        return out

    def connection(self, c: ET.Element) -> tuple[str, dict[str, str]] | None:
        p = self.problems
        se, sc = c.get("startElement"), c.get("startConnector")
        ee, ec = c.get("endElement"), c.get("endConnector")
        label = f"Connection {se or '(system)'}.{sc} -> {ee or '(system)'}.{ec}"
        if not sc or not ec:
            p.append(f"{label}: needs startConnector and endConnector")
            return None
        if se is None or ee is None:
            p.append(f"{label}: connections to the system's own connectors (no "
                     f"{'startElement' if se is None else 'endElement'}) are not supported; "
                     "connect the components directly")
            return None
        start, end = self.connector(se, sc, label), self.connector(ee, ec, label)
        if start is None or end is None:
            return None
        if not self.transformation_ok(c, label):
            return None
        (sref, s), (eref, e) = start, end
        if s.kind == "input" and e.kind == "output":      # start/end are not a direction
            (sref, s), (eref, e) = (eref, e), (sref, s)
        if {s.kind, e.kind} == {"calculatedParameter", "parameter"}:
            p.append(f"{label}: parameter connections (calculatedParameter -> parameter) are "
                     "not supported; bind the value with a ParameterBinding")
            return None
        if (s.kind, e.kind) != ("output", "input"):
            p.append(f"{label}: connects a {s.kind} to a {e.kind}; a connection joins an "
                     "output and an input")
            return None
        if s.unit and e.unit and c.get("suppressUnitConversion", "false") not in ("true", "1"):
            why = self.units.conversion(s.unit, e.unit)
            if why is not None:
                p.append(f"{label}: {why} (suppressUnitConversion=\"true\" passes the value "
                         "unchanged)")
                return None
        return label, {"from": sref, "to": eref}

    def connector(self, element: str, name: str, label: str
                  ) -> tuple[str, _Connector] | None:
        comp = self.components.get(element)
        if comp is None:
            if element not in self.failed:     # a component that failed is reported already
                self.problems.append(f"{label}: no component {element!r} in the system"
                                     f"{_closest(element, list(self.components))}")
            return None
        conn = comp.connectors.get(name)
        if conn is None:
            if name in comp.variables:
                self.problems.append(f"{label}: component {element!r} declares no connector "
                                     f"{name!r} (its FMU has that variable: add a Connector "
                                     "for it to the component)")
            else:
                self.problems.append(f"{label}: unknown connector {name!r}: component "
                                     f"{element!r} has no connector of that name"
                                     f"{_closest(name, list(comp.connectors))}")
            return None
        return f"{element}.{name}", conn

    def transformation_ok(self, c: ET.Element, label: str) -> bool:
        for child in c:
            uri, name = _local(child.tag)
            if uri != NS["ssc"] or name not in _TRANSFORMATIONS:
                continue
            if name == "LinearTransformation":
                factor = _number(child.get("factor", "1"), f"{label}: factor", self.problems)
                offset = _number(child.get("offset", "0"), f"{label}: offset", self.problems)
                if factor is None or offset is None:
                    return False
                if factor == 1.0 and offset == 0.0:
                    continue
            self.problems.append(f"{label}: ssc:{name} is not supported (the master passes "
                                 "values unchanged from output to input)")
            return False
        return True

    # -- parameter bindings --

    def bindings(self, el: ET.Element, owner: str, comp: _Component | None) -> None:
        """Apply the ParameterBindings of ``el`` (a component, or the system: ``comp`` None)
        in document order."""
        for b in el.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
            for v in self.binding(b, owner):
                if comp is not None:
                    self.assign(comp, v.target, v)
                    continue
                cname, _, var = v.target.partition(".")
                target = self.components.get(cname)
                if target is None or not var:
                    self.notes.append(f"{v.origin}: parameter {v.target!r} names no "
                                      "variable of a component (COMPONENT.VARIABLE): ignored")
                    continue
                self.assign(target, var, v)

    def binding(self, b: ET.Element, owner: str) -> list[_Value]:
        """The values of one ParameterBinding, after its prefix and mapping."""
        p = self.problems
        mime = b.get("type", PARAMETER_SET_MIME)
        where = f"{owner}, ParameterBinding"
        if mime != PARAMETER_SET_MIME:
            p.append(f"{where}: type {mime!r} is not supported (only {PARAMETER_SET_MIME})")
            return []
        if b.get("sourceBase", "SSD") != "SSD":
            p.append(f"{where}: sourceBase={b.get('sourceBase')!r} is not supported (sources "
                     "relative to the SSD only)")
            return []
        source = b.get("source")
        if source:
            origin = source
            pset = self.load_xml(source, f"{where} source")
            if pset is None:
                return []
        else:
            pset = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
            if pset is None:
                p.append(f"{where}: neither a source nor an inline ssd:ParameterValues with an "
                         "ssv:ParameterSet")
                return []
            origin = f"inline ParameterSet {pset.get('name', '')!r}"
        if pset.tag != _q("ssv", "ParameterSet"):
            p.append(f"{where} ({origin}): the root element is {_local(pset.tag)[1]!r}, not "
                     "ssv:ParameterSet")
            return []
        self.units.add_ssc(pset.find("ssv:Units", NS))
        mapping = self.mapping(b.find("ssd:ParameterMapping", NS), where)
        prefix = b.get("prefix", "")
        values: list[_Value] = []
        for par in pset.iterfind("ssv:Parameters/ssv:Parameter", NS):
            v = self.parameter(par, prefix, mapping, f"{where} ({origin})")
            if v is not None:
                values.append(v)
        return values

    def parameter(self, par: ET.Element, prefix: str,
                  mapping: dict[str, tuple[str, Any, bool]], origin: str) -> _Value | None:
        name = prefix + (par.get("name") or "")
        typed = _typed_child(par, "ssv")
        if typed is None:
            self.problems.append(f"{origin}: parameter {name!r} has no value element "
                                 "(ssv:Real, ssv:Integer, ssv:Boolean, ...)")
            return None
        kind = _local(typed.tag)[1]
        text = typed.get("value")
        if text is None:
            self.problems.append(f"{origin}: parameter {name!r} has no value attribute")
            return None
        value: Any = text
        try:
            if kind == "Real":
                value = float(text)
            elif kind == "Integer":
                value = int(text.strip())
            elif kind == "Boolean":
                value = _bool(text)
        except ValueError:
            self.problems.append(f"{origin}: parameter {name!r}: {text!r} is not an "
                                 f"ssv:{kind} value")
            return None
        target, transform, convert = mapping.get(name, (name, None, True))
        if transform is not None:
            try:
                value = transform(kind, value)
            except ValueError as exc:
                self.problems.append(f"{origin}: parameter {name!r}: {exc}")
                return None
        return _Value(target, value, kind, typed.get("unit"), convert, origin)

    def mapping(self, el: ET.Element | None, where: str
                ) -> dict[str, tuple[str, Any, bool]]:
        """source name -> (target name, value transformation or None, convert units)."""
        if el is None:
            return {}
        p = self.problems
        where = f"{where}, ParameterMapping"
        mime = el.get("type", PARAMETER_MAPPING_MIME)
        if mime != PARAMETER_MAPPING_MIME:
            p.append(f"{where}: type {mime!r} is not supported (only {PARAMETER_MAPPING_MIME})")
            return {}
        if el.get("sourceBase", "SSD") != "SSD":
            p.append(f"{where}: sourceBase={el.get('sourceBase')!r} is not supported")
            return {}
        source = el.get("source")
        root = self.load_xml(source, f"{where} source") if source else \
            el.find("ssm:ParameterMapping", NS)
        if root is None:
            if not source:
                p.append(f"{where}: neither a source nor an inline ssm:ParameterMapping")
            return {}
        if root.tag != _q("ssm", "ParameterMapping"):
            p.append(f"{where}: the root element is {_local(root.tag)[1]!r}, not "
                     "ssm:ParameterMapping")
            return {}
        out: dict[str, tuple[str, Any, bool]] = {}
        for e in root.iterfind("ssm:MappingEntry", NS):
            src, dst = e.get("source"), e.get("target")
            if not src or not dst:
                p.append(f"{where}: a MappingEntry needs source and target")
                continue
            transform = self.value_transformation(e, f"{where}, MappingEntry {src!r}")
            if transform is False:
                continue
            out[src] = (dst, transform, e.get("suppressUnitConversion", "false")
                        not in ("true", "1"))
        return out

    def value_transformation(self, e: ET.Element, where: str) -> Any:
        """The transformation of a mapping entry (a function of (kind, value)), None for
        none, False when refused (reported)."""
        for child in e:
            uri, name = _local(child.tag)
            if uri != NS["ssc"] or name not in _TRANSFORMATIONS:
                continue
            if name == "LinearTransformation":
                fac = _number(child.get("factor", "1"), f"{where}: factor", self.problems)
                off = _number(child.get("offset", "0"), f"{where}: offset", self.problems)
                if fac is None or off is None:
                    return False
                return functools.partial(_linear, fac, off)
            if name in ("BooleanMappingTransformation", "IntegerMappingTransformation"):
                parse = _bool if name.startswith("Boolean") else (lambda s: int(s.strip()))
                try:
                    table = {parse(m.get("source", "")): parse(m.get("target", ""))
                             for m in child.iterfind("ssc:MapEntry", NS)}
                except ValueError as exc:
                    self.problems.append(f"{where}: ssc:{name}: {exc}")
                    return False
                return functools.partial(_lookup, table)
            self.problems.append(f"{where}: ssc:{name} is not supported")
            return False
        return None

    def assign(self, comp: _Component, name: str, v: _Value) -> None:
        """Bind ``v`` to the variable ``name`` of ``comp`` (later bindings override)."""
        var = comp.variables.get(name)
        where = f"{v.origin}, parameter {v.target!r}"
        if v.target != name:      # a system-level binding: COMPONENT.VARIABLE
            where += f" (variable {name!r} of component {comp.name!r})"
        if var is None:
            self.notes.append(f"{where}: the FMU has no such variable; ignored (SSP 1.0 "
                              "ignores parameter values that match no variable)"
                              f"{_closest(name, list(comp.variables))}")
            return
        if v.kind not in ("Real", "Integer", "Boolean"):
            self.problems.append(f"{where}: ssv:{v.kind} values are not supported (the native "
                                 "master sets Real, Integer and Boolean values)")
            return
        if var.variability == "constant" or getattr(var, "initial", None) == "calculated":
            self.problems.append(f"{where}: the variable cannot be set (variability "
                                 f"{var.variability!r}, initial {getattr(var, 'initial', None)!r};"
                                 " SSP binds variables with initial exact or approx)")
            return
        fmu_unit = comp.units.get(name)
        if v.unit and fmu_unit and v.convert_units and \
                (why := self.units.conversion(v.unit, fmu_unit)):
            self.problems.append(f"{where}: the value is in {v.unit!r}, the variable in "
                                 f"{fmu_unit!r}: {why}")
            return
        comp.values[name] = v.value
        self.where[f"fmus.{comp.name}.parameters.{name}"] = f"{where}"

    def system_bindings(self, system: ET.Element) -> None:
        self.bindings(system, "System", None)

    def load_xml(self, uri: str, where: str) -> ET.Element | None:
        try:
            data, label = self.pkg.read(uri)
            return _parse_xml(data, label)
        except (ValueError, OSError) as exc:
            self.problems.append(f"{where} {exc}")
            return None

    # -- the rest --

    def unexported(self, system: ET.Element) -> None:
        """Notes on what the exporter could not carry (its unexported annotation)."""
        ann = system.find(f"ssd:Annotations/ssc:Annotation[@type='{EXO_UNEXPORTED_ANNOTATION}']"
                          "/exo:Unexported", NS)
        if ann is None:
            return
        for e in ann:
            kind, name = _local(e.tag)[1], e.get("name")
            if kind == "UnconnectedInput":
                start = e.get("startValue")
                self.notes.append(f"exported without its driver: {name} was driven by a "
                                  f"{e.get('drivenBy')} in the system, here it stays at "
                                  f"{'its start value ' + start if start else 'its start value'}")
            elif kind == "DroppedNoise":
                self.notes.append(f"exported without its noise: {name}")
            elif kind == "DroppedParameterChange":
                self.notes.append(f"exported without its scheduled change: {name} to "
                                  f"{e.get('value')} at t = {e.get('time')} s")

    def record(self, root: ET.Element) -> list[str]:
        """The recorded variables: the option's, else the exporter's list, else every output
        of every component the master can record."""
        if self.opts.output_variables:
            names = [n.strip() for item in self.opts.output_variables
                     for n in item.split(",") if n.strip()]
            for k, n in enumerate(names):
                self.where[f"record.variables[{k}]"] = f"--output-variables {n}"
            return names
        if self.master is not None and self.master.findall("exo:Record", NS):
            names = [str(e.get("name")) for e in self.master.iterfind("exo:Record", NS)]
            for k, n in enumerate(names):
                self.where[f"record.variables[{k}]"] = \
                    f"{EXO_SYSTEM_ANNOTATION} annotation, exo:Record {n!r}"
            return names
        names, skipped = [], []
        for comp in self.components.values():
            for v in comp.md.modelVariables:
                if v.causality != "output":
                    continue
                if v.type in _RECORDABLE and not getattr(v, "dimensions", None):
                    names.append(f"{comp.name}.{v.name}")
                else:
                    skipped.append(f"{comp.name}.{v.name} ({v.type})")
        if skipped:
            self.notes.append("not recorded (the native master records scalar Real, Integer "
                              "and Boolean variables): " + ", ".join(skipped))
        return names


# ---- entry points ------------------------------------------------------------------------


def describe(path: str | Path, workdir: Path, opts: Options | None = None) -> Imported:
    """The system description of the SSP at ``path``; its FMUs extracted into ``workdir``
    (which must outlive the use of the description). Raises :class:`SspImportError` with
    every problem."""
    path, opts = Path(path), opts or Options()
    if opts.interface is not None and opts.interface.lower() not in ("me", "cs"):
        raise SspImportError(path, [f"--interface must be 'me' or 'cs', got {opts.interface!r}"])
    try:
        pkg = _Package(path)
    except _Fatal as exc:
        raise SspImportError(path, [str(exc)]) from None
    try:
        reader = _Reader(pkg, workdir, opts)
        try:
            raw = reader.document()
        except _Fatal as exc:
            raise SspImportError(path, [str(exc)]) from None
        if reader.problems:
            raise SspImportError(path, reader.problems)
        if opts.interface is not None and all(
                c.el.get("implementation", "any") != "any" for c in reader.components.values()):
            reader.notes.append(f"--interface {opts.interface} changes nothing: every "
                                "component names its implementation")
        return Imported(source=path, raw=raw, notes=reader.notes,
                        fmu_sources=reader.fmu_sources, where=reader.where)
    finally:
        pkg.close()


def load(path: str | Path, workdir: Path, opts: Options | None = None
         ) -> tuple[Imported, System]:
    """:func:`describe`, the ``--set`` overrides applied, checked by ``build_system``."""
    opts = opts or Options()
    imported = describe(path, workdir, opts)
    raw = apply_overrides(imported.raw, opts.overrides)
    for item in opts.overrides:
        lhs = item.split("=", 1)[0].strip()
        if not lhs.startswith("system."):
            imported.where[f"fmus.{lhs.replace('.', '.parameters.', 1)}"] = f"--set {lhs}"
    imported.raw = raw
    try:
        system = build_system(raw, source=None)
    except SystemDescriptionError as exc:
        raise SspImportError(imported.source, [imported.translate(p) for p in exc.problems]
                             ) from None
    return imported, system


@dataclass
class Run:
    """What :func:`run` did: the result, the files, the import and the system."""

    result: Any
    metrics: Path
    timeseries: Path
    imported: Imported
    system: System


def run(path: str | Path, out: Path, opts: Options | None = None) -> Run:
    """Import and simulate the SSP at ``path``; write ``<system>.parquet``/``.csv``
    (configuration in the Parquet metadata, the FMUs named by their place in the archive) and
    ``metrics.json`` into ``out``."""
    from orchestrator.common.results import output_lock
    from orchestrator.cosim.master import MasterError, failed_result, simulate, write_run

    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="exo-ssp-") as tmp:
        imported, system = load(path, Path(tmp), opts)

        def configure(cfg: dict[str, Any]) -> None:
            for name, origin in imported.fmu_sources.items():
                cfg["fmus"][name]["path"] = origin      # the checksum is the archived file's
            cfg["source"] = str(path.resolve())
            cfg["ssp"] = {"source": str(path.resolve()), "notes": imported.notes,
                          "overrides": list((opts or Options()).overrides)}

        with output_lock(out):
            try:
                result = simulate(system)
            except MasterError as exc:
                exc.written = write_run(system, failed_result(system, exc), out,
                                        config=configure)[1]
                raise
            parquet, metrics = write_run(system, result, out, config=configure)
    return Run(result, metrics, parquet, imported, system)


@dataclass
class Validation:
    """What :func:`validate` found: the system as it would run, the import's notes and what
    the SSP 1.0 schema says (FMPy's XSD; warnings: the import does not need them)."""

    system: System
    imported: Imported
    schema: list[str]


def validate(path: str | Path, opts: Options | None = None) -> Validation:
    """Everything :func:`run` does but the run: the XML, the referenced files, the names, the
    types and units, ``build_system``'s checks; plus the SSP 1.0 schema."""
    path = Path(path)
    with tempfile.TemporaryDirectory(prefix="exo-ssp-") as tmp:
        imported, system = load(path, Path(tmp), opts)
        schema = _schema_problems(path, Path(tmp))
    return Validation(system, imported, schema)


def _schema_problems(path: Path, tmp: Path) -> list[str]:
    """The SSD's violations of the SSP 1.0 schema, by FMPy's reader (``read_ssd`` validates
    against the XSDs it ships); [] when it is valid."""
    from fmpy.ssp.ssd import read_ssd

    archive = path
    if path.suffix.lower() == ".ssd":
        archive = tmp / "schema-check.ssp"
        with zipfile.ZipFile(archive, "w") as zf:
            zf.writestr(SSD_NAME, path.read_bytes())
    try:
        read_ssd(str(archive), validate=True)
    except Exception as exc:  # noqa: BLE001 - FMPy raises a plain Exception
        lines = str(exc).splitlines()
        if lines and lines[0].startswith("Failed to validate"):
            return [ln.strip() for ln in lines[1:] if ln.strip()]
    return []

