"""SSP 1.0 import (orchestrator/interop/ssp_import.py; issue 14 item 4): ``exo simulate
SYSTEM.ssp`` and ``exo validate SYSTEM.ssp``.

1. Our own exports round-trip: every example system and a few scenario runs, exported with
   ``export_ssp`` (inline parameter sets and .ssv files) and imported, describe the same system
   (read here from the System the exporter was given, not through the importer) and give the
   same results bit for bit. Where the export drops something (signals, noise, events; its
   warnings), the import is compared with the system without them, run from the TOML, and the
   notes name what was dropped.
2. An SSP written by hand here, with the Modelica Association's Reference FMU Dahlquist
   (x' = -k x, FMI 2.0 and 3.0) and a parameter binding k = 2, follows exp(-k t); inline and
   referenced parameter sets, a parameter mapping with a linear transformation, a prefix and
   the binding precedence of the SSP 1.0 XSD (later bindings, then the system's, win). Run as
   Model Exchange; Co-Simulation of the Reference FMUs is issue 14 item 1 (another branch), so
   that case is an expected failure until it lands.
3. Bad inputs (a missing FMU, an unknown connector, malformed XML) and unsupported elements are
   errors that name the element, without a traceback; elements that do not change results are
   ignored.
"""

from __future__ import annotations

import copy
import os
import zipfile
from pathlib import Path
from typing import Any
from xml.etree import ElementTree as ET

import numpy as np
import pyarrow.parquet as pq
import pytest

from orchestrator.cli import main
from orchestrator.common.paths import REPO_ROOT
from orchestrator.common.results import read_config, sha256_file
from orchestrator.cosim.master import simulate
from orchestrator.cosim.system import System, build_system, load_system
from orchestrator.interop import ssp_import
from orchestrator.interop.ssp import NS, SspExport, export_ssp
from orchestrator.interop.ssp_import import SspImportError
from tests.project_data import REFERENCE_FMUS_MISSING, reference_fmus

SYSTEMS = REPO_ROOT / "examples" / "systems"
EXAMPLES = sorted(SYSTEMS.glob("*.toml"))


REF = reference_fmus()
if REF is None and os.environ.get("EXO_REQUIRE_REFERENCE_FMUS"):
    raise RuntimeError(REFERENCE_FMUS_MISSING)
needs_ref = pytest.mark.skipif(REF is None, reason=REFERENCE_FMUS_MISSING)


def dahlquist(version: str) -> Path:
    assert REF is not None
    return REF / f"fmi{version}" / "Dahlquist.fmu"


def exo(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.out, cap.err


def table(path: Path) -> dict[str, np.ndarray]:
    t = pq.read_table(path)
    return {c: t.column(c).to_numpy() for c in t.column_names}


def archive(path: Path, ssd: str | bytes, files: dict[str, Path | str | bytes]) -> Path:
    """An .ssp: ``ssd`` as SystemStructure.ssd and ``files`` (archive name -> file or text)."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("SystemStructure.ssd", ssd)
        for name, content in files.items():
            if isinstance(content, Path):
                zf.write(content, name)
            else:
                zf.writestr(name, content)
    return path


# ---- 1. our own exports round-trip ----------------------------------------------------------


def _what_the_export_keeps(res: SspExport) -> System:
    """The exported system as SSP 1.0 carries it, built from its TOML: signals, noise and events
    removed, the signals constant over the run as start values (the exporter's rules)."""
    raw = copy.deepcopy(res.system.raw)
    for key in ("signals", "noise", "events"):
        raw.pop(key, None)
    for ref, value in res.exact_signals:
        raw["fmus"][ref.fmu].setdefault("parameters", {})[ref.var] = value
    kept = build_system(raw, source=res.system.source)
    kept.name = res.system.name                 # a scenario run's name (load_exportable)
    return kept


def _same_description(ours: System, theirs: System) -> None:
    """The imported system is the exported one: FMUs (files, kinds, periods, values),
    connections, times, settings and the recorded variables."""
    assert list(theirs.fmus) == list(ours.fmus)
    for name, a in ours.fmus.items():
        b = theirs.fmus[name]
        assert sha256_file(b.path) == sha256_file(a.path), name
        assert (b.kind, b.period, b.fmi_version) == (a.kind, a.period, a.fmi_version), name
        assert b.parameters.keys() == a.parameters.keys(), name
        for key, value in a.parameters.items():
            assert b.parameters[key] == value, f"{name}.{key}"
    assert theirs.connections == ours.connections
    for key in ("name", "start", "stop", "output_interval", "rtol", "atol", "max_step",
                "solver"):
        assert getattr(theirs, key) == getattr(ours, key), key
    assert theirs.record == ours.record


def _round_trip(tmp_path: Path, source: str | Path, run: str | None = None,
                ssv: bool = False) -> tuple[SspExport, ssp_import.Imported]:
    """Export, import, compare the descriptions and the runs (bit for bit)."""
    res = export_ssp(source, out=tmp_path / "x.ssp", run=run, parameter_files=ssv)
    (tmp_path / "fmus").mkdir()
    imported, system = ssp_import.load(res.path, tmp_path / "fmus")
    reference = res.system if not res.warnings else _what_the_export_keeps(res)
    _same_description(reference, system)
    want, got = simulate(reference), simulate(system)
    assert list(got.values) == [str(r) for r in reference.record]
    np.testing.assert_array_equal(got.time, want.time)
    for key, values in want.values.items():
        np.testing.assert_array_equal(got.values[key], values, err_msg=key)
    if res.warnings:
        dropped = [str(u.ref) for u in res.unconnected] + [str(r) for r in res.dropped_noise] \
            + [str(r) for _, r, _ in res.dropped_events]
        for ref in dropped:
            assert any(ref in note and "exported without" in note for note in imported.notes), ref
    else:
        assert not [n for n in imported.notes if "exported without" in n]
    return res, imported


@pytest.mark.parametrize("ssv", [False, True], ids=["inline", "ssv"])
@pytest.mark.parametrize("toml", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_systems_round_trip(tmp_path: Path, toml: Path, ssv: bool) -> None:
    res, _ = _round_trip(tmp_path, toml, ssv=ssv)
    if toml.stem == "plant_arm":
        # the export drops the sine on arm.tau_h: the comparison above is with the system
        # without it, and the system with it is another run
        assert [str(u.ref) for u in res.unconnected] == ["arm.tau_h"]
        full = simulate(res.system)["arm.theta_2"]
        kept = simulate(_what_the_export_keeps(res))["arm.theta_2"]
        assert np.max(np.abs(full - kept)) > 1e-3
    else:
        assert res.warnings == []


@pytest.mark.parametrize("scenario, run", [
    ("vsamc.inertia_robustness", "m1"),          # exported exactly
    ("vsamc.virtual_stiffness", "k1000"),        # exported exactly
    ("thesis.robot_compensation", "m1_1"),       # a signal dropped
    ("thesis.gslqr_robustness_m0", None),        # noise dropped
    ("thesis.admittance_adaptive", None),        # a scheduled parameter change dropped
])
def test_scenario_runs_round_trip(tmp_path: Path, scenario: str, run: str | None) -> None:
    res, _ = _round_trip(tmp_path, scenario, run=run)
    assert (res.warnings == []) == scenario.startswith(("vsamc.inertia", "vsamc.virtual"))


def test_constant_signal_round_trips_as_a_start_value(tmp_path: Path) -> None:
    """A Co-Simulation plant and arm with a constant signal: exported exactly (as the input's
    start value); the import runs as the system with the signal does."""
    raw = {
        "system": {"name": "plant_arm_cs", "stop": 0.5, "output_interval": 1e-3},
        "fmus": {"plant": {"model": "ExoskeletonPlant", "kind": "CS", "period": 1e-3,
                           "parameters": {"M_payload": 1.1}},
                 "arm": {"model": "HumanArm", "kind": "CS", "period": 1e-3,
                         "parameters": {"arm_model": 2, "k_h": 5.0}}},
        "connections": [{"from": "plant.theta_p", "to": "arm.theta_p"},
                        {"from": "plant.omega_p", "to": "arm.omega_p"},
                        {"from": "arm.tau_act", "to": "plant.tau_act"}],
        "signals": [{"to": "arm.tau_h", "type": "constant", "value": 0.3}],
        "record": {"variables": ["plant.theta_p", "arm.tau_act"]},
    }
    system = build_system(raw)
    res = export_ssp(system, out=tmp_path / "c.ssp")
    assert res.warnings == [] and len(res.exact_signals) == 1
    imported, got = ssp_import.load(res.path, tmp_path)
    assert imported.raw["fmus"]["arm"]["parameters"]["tau_h"] == 0.3
    want, mine = simulate(system), simulate(got)
    for key in want.values:
        np.testing.assert_array_equal(mine.values[key], want.values[key], err_msg=key)


def test_cli_round_trip_with_overrides(tmp_path: Path, capsys) -> None:
    """`exo simulate SYSTEM.toml` and `exo simulate` of its export write the same columns;
    --set and the run options act on both alike."""
    src = SYSTEMS / "exo_gslqr_impedance_arm.toml"
    ssp = tmp_path / "s.ssp"
    assert exo(capsys, "ssp", "export", src, "--out", ssp)[0] == 0
    opts = ["--set", "ctl.B_a=4.0", "--set", "plant.theta_p=0.05", "--stop-time", "1.5"]
    rc, _, _ = exo(capsys, "simulate", src, "--out", tmp_path / "toml", *opts)
    assert rc == 0
    rc, out, err = exo(capsys, "simulate", ssp, "--out", tmp_path / "ssp", *opts)
    assert rc == 0, err
    assert "s.ssp (SSP, plant ME, arm ME, ctl CS 0.001 s)" in out
    want = table(tmp_path / "toml" / "exo_gslqr_impedance_arm.parquet")
    got = table(tmp_path / "ssp" / "exo_gslqr_impedance_arm.parquet")
    assert list(got) == list(want) and got["time"][-1] == pytest.approx(1.5)
    for key, values in want.items():
        np.testing.assert_array_equal(got[key], values, err_msg=key)
    cfg = read_config(tmp_path / "ssp" / "exo_gslqr_impedance_arm.parquet")
    assert cfg["fmus"]["ctl"]["parameters"]["B_a"] == 4.0
    assert cfg["fmus"]["plant"]["path"] == f"{ssp.resolve()}!resources/ExoskeletonPlant.fmu"
    assert cfg["source"] == str(ssp.resolve())
    # the options of one FMU do not apply; a variable to record is COMPONENT.VARIABLE
    rc, _, err = exo(capsys, "simulate", ssp, "--input-file", "x.csv")
    assert rc == 2 and "--input-file applies to one FMU" in err
    rc, _, err = exo(capsys, "simulate", ssp, "--output-variables", "plant.theta_pp",
                     "--out", tmp_path / "bad")
    assert rc == 1 and "--output-variables plant.theta_pp: FMU 'plant' has no variable " \
        "'theta_pp'" in err
    rc, _, err = exo(capsys, "simulate", ssp, "--set", "ctl.theta_p_in=1")
    assert rc == 1 and "driven by the connection from plant.theta_p" in err


def test_validate_an_export(tmp_path: Path, capsys) -> None:
    ssp = export_ssp(SYSTEMS / "plant_arm.toml", out=tmp_path / "p.ssp").path
    rc, out, err = exo(capsys, "validate", ssp)
    assert rc == 0, err
    assert f"{ssp}: valid SSP system plant_arm: 2 components (plant (FMI 2.0 ME), arm (FMI " \
        "2.0 ME)), 3 connections, 4 parameter values, 0 .. 2 s; solver cvode" in out
    assert "note: exported without its driver: arm.tau_h was driven by a sine signal" in out
    assert "warning" not in out
    rc, _, err = exo(capsys, "validate", ssp, "--set", "plant.M_payloadd=1")
    assert rc == 1 and "FMU 'plant' has no variable 'M_payloadd'" in err


# ---- 2. an SSP made by hand from the Reference FMUs -----------------------------------------

HEAD = """<?xml version="1.0" encoding="UTF-8"?>
<ssd:SystemStructureDescription version="1.0" name="{name}"
    xmlns:ssd="http://ssp-standard.org/SSP1/SystemStructureDescription"
    xmlns:ssc="http://ssp-standard.org/SSP1/SystemStructureCommon"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues"
    xmlns:ssm="http://ssp-standard.org/SSP1/SystemStructureParameterMapping">
"""

DAHLQUIST_K2 = HEAD.format(name="dahlquist") + """\
  <ssd:System name="decay_system">
    <ssd:Elements>
      <ssd:Component name="decay" type="application/x-fmu-sharedlibrary"
                     source="resources/Dahlquist.fmu" implementation="ModelExchange">
        <ssd:Connectors>
          <ssd:Connector name="x" kind="output"><ssc:Real/></ssd:Connector>
          <ssd:Connector name="k" kind="parameter"><ssc:Real/></ssd:Connector>
        </ssd:Connectors>
        <ssd:ParameterBindings>
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="fast">
                <ssv:Parameters>
                  <ssv:Parameter name="k"><ssv:Real value="2"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>
  </ssd:System>
  <ssd:DefaultExperiment startTime="0" stopTime="3"/>
</ssd:SystemStructureDescription>
"""


@needs_ref
@pytest.mark.parametrize("version", ["2", "3"])
def test_hand_made_ssp_runs_dahlquist_with_k2(tmp_path: Path, capsys, version: str) -> None:
    fmu = dahlquist(version)
    ssp = archive(tmp_path / "d.ssp", DAHLQUIST_K2, {"resources/Dahlquist.fmu": fmu})
    rc, out, err = exo(capsys, "simulate", ssp, "--out", tmp_path / "out")
    assert rc == 0, err
    assert "d.ssp (SSP, decay ME): 0 .. 3 s, 501 rows of 1 variables" in out
    res = table(tmp_path / "out" / "dahlquist.parquet")
    t, x = res["time"], res["decay.x"]
    # no output interval in the SSD: (stop - start) / 500, as for one FMU
    assert len(t) == 501 and t[0] == 0.0 and t[-1] == pytest.approx(3.0)
    np.testing.assert_allclose(x, np.exp(-2.0 * t), rtol=0, atol=2e-5)
    assert np.max(np.abs(x - np.exp(-1.0 * t))) > 0.2          # not the FMU's own k = 1
    cfg = read_config(tmp_path / "out" / "dahlquist.parquet")
    assert cfg["fmus"]["decay"]["parameters"] == {"k": 2.0}
    assert cfg["fmus"]["decay"]["kind"] == "ME"
    assert cfg["fmus"]["decay"]["sha256"] == sha256_file(fmu)
    assert cfg["fmus"]["decay"]["path"].endswith("d.ssp!resources/Dahlquist.fmu")
    rc, out, _ = exo(capsys, "validate", ssp)
    assert rc == 0 and f"valid SSP system dahlquist: 1 component (decay (FMI {version}.0 ME))" \
        in out and "warning" not in out
    # --set overrides the binding; the default output interval follows --stop-time
    rc, _, err = exo(capsys, "simulate", ssp, "--set", "decay.k=3", "--stop-time", "1",
                     "--out", tmp_path / "k3")
    assert rc == 0, err
    res = table(tmp_path / "k3" / "dahlquist.parquet")
    assert len(res["time"]) == 501 and res["time"][-1] == pytest.approx(1.0)
    np.testing.assert_allclose(res["decay.x"], np.exp(-3.0 * res["time"]), rtol=0, atol=2e-5)


@needs_ref
def test_hand_made_ssp_as_co_simulation(tmp_path: Path, capsys) -> None:
    ssd = DAHLQUIST_K2.replace('implementation="ModelExchange"', 'implementation="CoSimulation"')
    ssp = archive(tmp_path / "d.ssp", ssd, {"resources/Dahlquist.fmu": dahlquist("2")})
    rc, _, err = exo(capsys, "simulate", ssp, "--out", tmp_path / "out")
    assert rc == 0, err
    res = table(tmp_path / "out" / "dahlquist.parquet")
    # The Reference FMU integrates with forward Euler at its own fixed step h = 0.1 s
    # whatever the communication step (0.006 s here): x = (1 - k h)^n after n whole steps,
    # and a row at t holds the value after the step ending at t (FMI), so n = floor(t / h)
    # away from the instants of the FMU's own steps.
    x, t, k, h = np.asarray(res["decay.x"]), np.asarray(res["time"]), 2.0, 0.1
    n = np.round(np.log(x) / np.log(1.0 - k * h))
    np.testing.assert_allclose(x, (1.0 - k * h) ** n, rtol=1e-12)
    far = np.abs(t / h - np.round(t / h)) > 0.07
    assert far.sum() > 300 and np.array_equal(n[far], np.floor(t[far] / h))
    assert n[-1] == 30                                          # t = 3 s


def _bindings_ssd(component: bool, ssv: bool, system: bool) -> str:
    """Dahlquist with up to three bindings of k: inline k = 7 and a referenced .ssv whose
    `rate` = 2.5 a mapping turns into k = 2 x 2.5 = 5 on the component, and k = 2 on the system
    (prefix "decay.", beside a name no variable has)."""
    inline = """
          <ssd:ParameterBinding>
            <ssd:ParameterValues>
              <ssv:ParameterSet version="1.0" name="slow">
                <ssv:Parameters>
                  <ssv:Parameter name="k"><ssv:Real value="7"/></ssv:Parameter>
                </ssv:Parameters>
              </ssv:ParameterSet>
            </ssd:ParameterValues>
          </ssd:ParameterBinding>"""
    referenced = """
          <ssd:ParameterBinding source="parameters/decay.ssv">
            <ssd:ParameterMapping>
              <ssm:ParameterMapping version="1.0">
                <ssm:MappingEntry source="rate" target="k">
                  <ssc:LinearTransformation factor="2" offset="0"/>
                </ssm:MappingEntry>
              </ssm:ParameterMapping>
            </ssd:ParameterMapping>
          </ssd:ParameterBinding>"""
    on_system = """
    <ssd:ParameterBindings>
      <ssd:ParameterBinding prefix="decay.">
        <ssd:ParameterValues>
          <ssv:ParameterSet version="1.0" name="system">
            <ssv:Parameters>
              <ssv:Parameter name="k"><ssv:Real value="2"/></ssv:Parameter>
              <ssv:Parameter name="lambda"><ssv:Real value="9"/></ssv:Parameter>
            </ssv:Parameters>
          </ssv:ParameterSet>
        </ssd:ParameterValues>
      </ssd:ParameterBinding>
    </ssd:ParameterBindings>"""
    comp = (inline if component else "") + (referenced if ssv else "")
    return HEAD.format(name="bindings") + f"""\
  <ssd:System name="decay_system">
    <ssd:Elements>
      <ssd:Component name="decay" source="resources/Dahlquist.fmu">
        <ssd:Connectors>
          <ssd:Connector name="x" kind="output"/>
        </ssd:Connectors>
        <ssd:ParameterBindings>{comp}
        </ssd:ParameterBindings>
      </ssd:Component>
    </ssd:Elements>{on_system if system else ""}
  </ssd:System>
  <ssd:DefaultExperiment stopTime="2"/>
</ssd:SystemStructureDescription>
"""


DECAY_SSV = """<?xml version="1.0" encoding="UTF-8"?>
<ssv:ParameterSet version="1.0" name="decay"
    xmlns:ssv="http://ssp-standard.org/SSP1/SystemStructureParameterValues">
  <ssv:Parameters>
    <ssv:Parameter name="rate"><ssv:Real value="2.5"/></ssv:Parameter>
  </ssv:Parameters>
</ssv:ParameterSet>
"""


@needs_ref
def test_hand_made_bindings_mapping_and_precedence(tmp_path: Path, capsys) -> None:
    fmu = dahlquist("3")

    def k_of(component: bool, ssv: bool, system: bool) -> Any:
        ssp = archive(tmp_path / "b.ssp", _bindings_ssd(component, ssv, system),
                      {"resources/Dahlquist.fmu": fmu, "parameters/decay.ssv": DECAY_SSV})
        work = tmp_path / f"w{component:d}{ssv:d}{system:d}"
        work.mkdir()
        imported = ssp_import.describe(ssp, work, ssp_import.Options(interface="me"))
        return imported.raw["fmus"]["decay"].get("parameters", {}).get("k"), imported.notes

    assert k_of(True, False, False)[0] == 7.0
    assert k_of(False, True, False)[0] == 5.0             # mapped: 2 x 2.5
    assert k_of(True, True, False)[0] == 5.0              # the later binding wins
    k, notes = k_of(True, True, True)
    assert k == 2.0                                       # the system's binding wins
    assert ("System, ParameterBinding (inline ParameterSet 'system'), parameter "
            "'decay.lambda' (variable 'lambda' of component 'decay'): the FMU has no such "
            "variable; ignored") in "\n".join(notes), notes

    # implementation left to the importer: --interface me
    rc, out, err = exo(capsys, "simulate", tmp_path / "b.ssp", "--interface", "me",
                       "--output-interval", "0.01", "--out", tmp_path / "out")
    assert rc == 0, err
    assert "decay ME" in out and "lambda" in err          # the ignored name is noted
    res = table(tmp_path / "out" / "bindings.parquet")
    assert len(res["time"]) == 201
    np.testing.assert_allclose(res["decay.x"], np.exp(-2.0 * res["time"]), rtol=0, atol=2e-5)


@needs_ref
def test_fmu_beside_a_bare_ssd_and_outside_the_archive(tmp_path: Path, capsys) -> None:
    """An unpacked SSP (a bare .ssd beside resources/) and an archive whose FMU is not in it
    but beside it on disk both run."""
    (tmp_path / "resources").mkdir()
    (tmp_path / "resources" / "Dahlquist.fmu").write_bytes(dahlquist("2").read_bytes())
    ssd = tmp_path / "SystemStructure.ssd"
    ssd.write_text(DAHLQUIST_K2)
    rc, _, err = exo(capsys, "simulate", ssd, "--out", tmp_path / "a")
    assert rc == 0, err
    ssp = archive(tmp_path / "lean.ssp", DAHLQUIST_K2, {})
    rc, _, err = exo(capsys, "simulate", ssp, "--out", tmp_path / "b")
    assert rc == 0, err
    assert "resources/Dahlquist.fmu is not in the archive; using " in err
    a = table(tmp_path / "a" / "dahlquist.parquet")
    b = table(tmp_path / "b" / "dahlquist.parquet")
    np.testing.assert_array_equal(a["decay.x"], b["decay.x"])


# ---- 3. bad inputs, unsupported and ignored elements ----------------------------------------


@needs_ref
def test_bad_inputs_are_named_without_a_traceback(tmp_path: Path, capsys) -> None:
    fmu = {"resources/Dahlquist.fmu": dahlquist("2")}
    cases = {
        "missing": (archive(tmp_path / "missing.ssp", DAHLQUIST_K2, {}),
                    ("Component decay: source 'resources/Dahlquist.fmu' is not in the archive "
                     "(it holds SystemStructure.ssd) nor a file at")),
        "connector": (archive(tmp_path / "connector.ssp", DAHLQUIST_K2.replace(
            "    </ssd:Elements>\n", """    </ssd:Elements>
    <ssd:Connections>
      <ssd:Connection startElement="decay" startConnector="x" endElement="decay"
                      endConnector="xx"/>
    </ssd:Connections>\n"""), fmu),
            ("Connection decay.x -> decay.xx: unknown connector 'xx': component 'decay' has no "
             "connector of that name (did you mean x?)")),
        "xml": (archive(tmp_path / "xml.ssp", DAHLQUIST_K2.replace("</ssd:Elements>",
                                                                   "</ssd:Element>"), fmu),
                "SystemStructure.ssd is not well-formed XML (mismatched tag: line 27"),
        "not a zip": (tmp_path / "text.ssp", "not an SSP archive (an SSP is a zip file)"),
    }
    (tmp_path / "text.ssp").write_text("hello")
    with zipfile.ZipFile(tmp_path / "empty.ssp", "w") as zf:
        zf.writestr("Other.ssd", "<x/>")
    cases["no ssd"] = (tmp_path / "empty.ssp",
                       ("the archive has no SystemStructure.ssd (the SSD every SSP holds at "
                        "its root); it holds Other.ssd"))
    for what, (ssp, message) in cases.items():
        for command in ("simulate", "validate"):
            rc, _, err = exo(capsys, command, ssp)
            assert rc == 1, (what, command, err)
            assert err.startswith(f"exo {command}: {ssp}:"), (what, err)
            assert message in err, (what, command, err)


def _edit_export(tmp_path: Path, toml: str, edit: Any) -> Path:
    """An export of ``toml`` whose SystemStructure.ssd ``edit(root)`` changes."""
    res = export_ssp(SYSTEMS / toml, out=tmp_path / "orig.ssp")
    with zipfile.ZipFile(res.path) as zf:
        files = {n: zf.read(n) for n in zf.namelist()}
    root = ET.fromstring(files.pop("SystemStructure.ssd"))
    edit(root)
    return archive(tmp_path / "edited.ssp", ET.tostring(root, xml_declaration=True,
                                                        encoding="utf-8"), files)


def q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def test_unsupported_elements_are_refused_by_name(tmp_path: Path) -> None:
    def edit(root: ET.Element) -> None:
        system = root.find("ssd:System", NS)
        elements = system.find("ssd:Elements", NS)
        ET.SubElement(elements, q("ssd", "System"), {"name": "inner"})
        ET.SubElement(elements, q("ssd", "Component"), {
            "name": "sub", "type": "application/x-ssp-definition", "source": "sub.ssd"})
        dicts = ET.SubElement(system, q("ssd", "SignalDictionaries"))
        ET.SubElement(dicts, q("ssd", "SignalDictionary"), {"name": "bus"})
        conns = system.find("ssd:Connections", NS)
        first, second = list(conns)[:2]
        ET.SubElement(first, q("ssc", "LinearTransformation"), {"factor": "2"})
        second.set("startConnector", "tau_vsm")                      # N.m into a rad input
        ET.SubElement(conns, q("ssd", "Connection"), {
            "startConnector": "u", "endElement": "arm", "endConnector": "tau_h"})
        arm = system.find("ssd:Elements/ssd:Component[@name='arm']", NS)
        c = arm.find("ssd:Connectors/ssd:Connector[@name='theta_2']/ssc:Real", NS)
        c.set("unit", "deg")
        units = root.find("ssd:Units", NS)
        deg = ET.SubElement(units, q("ssc", "Unit"), {"name": "deg"})
        ET.SubElement(deg, q("ssc", "BaseUnit"), {"rad": "1", "factor": "0.017453292519943295"})
        pset = arm.find(".//ssv:ParameterSet/ssv:Parameters", NS)
        p = ET.SubElement(pset, q("ssv", "Parameter"), {"name": "k_h"})
        ET.SubElement(p, q("ssv", "String"), {"value": "stiff"})

    ssp = _edit_export(tmp_path, "plant_arm.toml", edit)
    with pytest.raises(SspImportError) as info:
        ssp_import.describe(ssp, tmp_path)
    problems = info.value.problems
    expected = [
        "System 'inner': nested systems (an ssd:System inside ssd:Elements) are not supported",
        "SignalDictionary 'bus': signal dictionaries are not supported",
        "Component sub: type 'application/x-ssp-definition' is not supported",
        "Connection plant.theta_p -> arm.theta_p: ssc:LinearTransformation is not supported",
        ("Connection plant.tau_vsm -> arm.omega_p: the units 'N.m' and 'rad/s' are of different "
         "quantities (suppressUnitConversion=\"true\" passes the value unchanged)"),
        ("Connection (system).u -> arm.tau_h: connections to the system's own connectors (no "
         "startElement) are not supported"),
        ("Component arm, Connector 'theta_2': unit 'deg', the FMU's variable is in 'rad': a "
         "value in 'deg' needs a conversion to 'rad'"),
        ("Component arm, ParameterBinding (inline ParameterSet 'arm'), parameter 'k_h': "
         "ssv:String values are not supported"),
    ]
    for text in expected:
        assert any(text in p for p in problems), (text, problems)
    assert len(problems) == len(expected), problems
    assert str(info.value).startswith(f"{ssp}:\n  ")


def test_what_does_not_change_results_is_ignored(tmp_path: Path) -> None:
    """Geometry, graphical notes, enumerations, other tools' annotations and an unconnected
    system connector: the run is the export's run."""
    def edit(root: ET.Element) -> None:
        system = root.find("ssd:System", NS)
        conns = ET.Element(q("ssd", "Connectors"))
        c = ET.SubElement(conns, q("ssd", "Connector"), {"name": "spare", "kind": "input"})
        ET.SubElement(c, q("ssc", "Real"))
        system.insert(0, conns)
        for comp in system.iterfind("ssd:Elements/ssd:Component", NS):
            comp.insert(1, ET.Element(q("ssd", "ElementGeometry"),
                                      {"x1": "0", "y1": "0", "x2": "1", "y2": "1"}))
            for conn in comp.iterfind("ssd:Connectors/ssd:Connector", NS):
                ET.SubElement(conn, q("ssd", "ConnectorGeometry"), {"x": "0", "y": "0.5"})
        for conn in system.iterfind("ssd:Connections/ssd:Connection", NS):
            ET.SubElement(conn, q("ssd", "ConnectionGeometry"), {"pointsX": "0.5",
                                                                  "pointsY": "0.5"})
        notes = ET.SubElement(system, q("ssd", "GraphicalElements"))
        ET.SubElement(notes, q("ssd", "Note"), {"x1": "0", "y1": "0", "x2": "1", "y2": "1",
                                                "text": "the cuff"})
        anns = ET.SubElement(system, q("ssd", "Annotations"))
        ann = ET.SubElement(anns, q("ssc", "Annotation"), {"type": "com.example.tool"})
        ET.SubElement(ann, "{urn:example}Layout", {"zoom": "2"})
        enums = ET.Element(q("ssd", "Enumerations"))
        e = ET.SubElement(enums, q("ssc", "Enumeration"), {"name": "Mode"})
        ET.SubElement(e, q("ssc", "Item"), {"name": "off", "value": "0"})
        root.insert(1, enums)

    ssp = _edit_export(tmp_path, "exo_gslqr_impedance_arm.toml", edit)
    imported, system = ssp_import.load(ssp, tmp_path)
    assert imported.notes == ["the system's own connectors (spare) connect to nothing: ignored"]
    want = simulate(load_system(SYSTEMS / "exo_gslqr_impedance_arm.toml"))
    got = simulate(system)
    for key, values in want.values.items():
        np.testing.assert_array_equal(got.values[key], values, err_msg=key)


@needs_ref
def test_validate_reports_schema_violations_as_warnings(tmp_path: Path, capsys) -> None:
    """The import does not need the XSD's element order; exo validate says where the SSD
    departs from it (FMPy's SSP 1.0 schema) and still finds it valid for exo."""
    ssd = DAHLQUIST_K2.replace('<ssd:DefaultExperiment startTime="0" stopTime="3"/>\n', "")
    ssd = ssd.replace("  <ssd:System ", '  <ssd:DefaultExperiment startTime="0" '
                      'stopTime="3"/>\n  <ssd:System ')
    ssp = archive(tmp_path / "order.ssp", ssd, {"resources/Dahlquist.fmu": dahlquist("2")})
    rc, out, err = exo(capsys, "validate", ssp)
    assert rc == 0, err
    assert "warning: not valid against the SSP 1.0 schema (FMPy's XSD)" in out
    assert "valid SSP system dahlquist" in out
