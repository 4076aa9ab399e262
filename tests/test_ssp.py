"""SSP 1.0 export (orchestrator/interop/ssp.py) checked by other tools:

1. the SystemStructure.ssd validates against the SSP 1.0 XML schemas that ship with FMPy
   (fmpy/ssp/schema: SystemStructureDescription.xsd; the inline parameter sets and the .ssv
   files against SystemStructureParameterValues.xsd, which the 1.0 .ssd schema only takes
   laxly), read with lxml (the `modelica` package's SSP 2.0 part is a master protocol
   only: no reader, no schema);
2. FMPy's SSP reader (fmpy.ssp.ssd.read_ssd) reads back the same components, connectors,
   connections and parameter values as the system file says (read here with tomllib and the
   FMUs' own modelDescription.xml, not through the exporter);
3. libcosim (libcosimpy, CosimExecution.from_ssp_file) loads and runs the exported archive of
   a Co-Simulation system and agrees with our master's run of the same system.
"""

from __future__ import annotations

import tomllib
import zipfile
from pathlib import Path
from typing import Any

import fmpy
import numpy as np
import pytest
from fmpy import read_model_description
from lxml import etree

from orchestrator.cli import main
from orchestrator.common.paths import FMU_DIR, REPO_ROOT
from orchestrator.cosim.master import simulate
from orchestrator.cosim.system import SystemDescriptionError, build_system
from orchestrator.interop.ssp import SspExportError, export_ssp
from orchestrator.scenarios.definition import scenario_files
from tests.project_data import scenario_toml

SCHEMA_DIR = Path(fmpy.__file__).parent / "ssp" / "schema"
SSD_XSD = SCHEMA_DIR / "SystemStructureDescription.xsd"
SSV_XSD = SCHEMA_DIR / "SystemStructureParameterValues.xsd"
NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
      "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations"}
SYSTEMS = REPO_ROOT / "examples" / "systems"



def test_fmpy_ships_the_ssp10_schemas() -> None:
    """The pinned FMPy (pyproject.toml) carries the SSP 1.0 XSDs the checks below use."""
    assert SSD_XSD.is_file() and SSV_XSD.is_file()


def _schema(path: Path) -> etree.XMLSchema:
    return etree.XMLSchema(etree.parse(str(path)))


def _assert_valid(schema: etree.XMLSchema, doc: etree._Element, what: str) -> None:
    if not schema.validate(doc):
        errors = "\n".join(f"line {e.line}: {e.message}" for e in schema.error_log)
        raise AssertionError(f"{what} is not valid SSP 1.0:\n{errors}")


def _validate_archive(path: Path) -> etree._Element:
    """Validate the .ssd, its inline parameter sets and its .ssv files; the .ssd root."""
    ssd_schema, ssv_schema = _schema(SSD_XSD), _schema(SSV_XSD)
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
        _assert_valid(ssd_schema, root, f"{path}: SystemStructure.ssd")
        for k, pset in enumerate(root.iterfind(".//ssd:ParameterValues/ssv:ParameterSet", NS)):
            _assert_valid(ssv_schema, etree.fromstring(etree.tostring(pset)),
                          f"{path}: inline parameter set {k}")
        for binding in root.iterfind(".//ssd:ParameterBinding[@source]", NS):
            src = binding.get("source")
            assert src in names, f"{path}: {src} is referenced but not in the archive"
            _assert_valid(ssv_schema, etree.fromstring(zf.read(src)), f"{path}: {src}")
        for comp in root.iterfind(".//ssd:Component", NS):
            assert comp.get("source") in names, comp.get("source")
    return root


# ---- 1. schema -----------------------------------------------------------------------------


@pytest.mark.parametrize("parameter_files", [False, True], ids=["inline", "ssv"])
def test_example_systems_validate_against_ssp10_schema(tmp_path: Path,
                                                       parameter_files: bool) -> None:
    for toml in sorted(SYSTEMS.glob("*.toml")):
        res = export_ssp(toml, out=tmp_path / f"{toml.stem}.ssp", parameter_files=parameter_files)
        _validate_archive(res.path)


@pytest.mark.slow   # every scenario of the library exported
def test_every_scenario_exports_and_validates(tmp_path: Path) -> None:
    files = scenario_files()
    assert len(files) >= 20
    for name in files:
        res = export_ssp(name, out=tmp_path / f"{name}.ssp")
        _validate_archive(res.path)


def test_schema_rejects_a_broken_document(tmp_path: Path) -> None:
    """The validation can fail: a connector kind SSP 1.0 does not know is rejected."""
    res = export_ssp(SYSTEMS / "plant_arm.toml", out=tmp_path / "a.ssp")
    with zipfile.ZipFile(res.path) as zf:
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
    root.find(".//ssd:Connector", NS).set("kind", "state")
    assert not _schema(SSD_XSD).validate(root)


# ---- 2. FMPy's reader ----------------------------------------------------------------------


def _typed(text: str, kind: str) -> Any:
    if kind == "Real":
        return float(text)
    if kind == "Integer":
        return int(text)
    assert text in ("true", "false"), text
    return text == "true"


@pytest.mark.parametrize("toml", ["plant_arm.toml", "exo_gslqr_impedance_arm.toml"])
def test_fmpy_reads_back_components_connections_parameters(tmp_path: Path, toml: str) -> None:
    from fmpy.ssp.ssd import read_ssd

    src = SYSTEMS / toml
    raw = tomllib.loads(src.read_text(encoding="utf-8"))
    res = export_ssp(src, out=tmp_path / "s.ssp")
    ssd = read_ssd(str(res.path), validate=True)        # FMPy validates with its XSD too
    assert ssd.version == "1.0"
    comps = {c.name: c for c in ssd.system.elements}
    assert set(comps) == set(raw["fmus"])

    with zipfile.ZipFile(res.path) as zf:
        root = etree.fromstring(zf.read("SystemStructure.ssd"))
        for name, spec in raw["fmus"].items():
            comp = comps[name]
            fmu_file = FMU_DIR / f"fmi{spec.get('fmi_version', '2')}" / f"{spec['model']}.fmu"
            # the embedded FMU is the project's file, byte for byte
            assert zf.read(comp.source) == fmu_file.read_bytes()
            el = root.find(f".//ssd:Component[@name='{name}']", NS)
            want = "ModelExchange" if spec.get("kind", "ME") == "ME" else "CoSimulation"
            assert el.get("implementation") == want
            # connectors: every input, output and parameter of the FMU, kind and type
            md = read_model_description(str(fmu_file))
            fmu_vars = {v.name: v for v in md.modelVariables
                        if v.causality in ("input", "output", "parameter", "calculatedParameter")}
            assert {c.name: c.kind for c in comp.connectors} == \
                {n: v.causality for n, v in fmu_vars.items()}
            for c in el.iterfind("ssd:Connectors/ssd:Connector", NS):
                kind = {"Float64": "Real", "Int32": "Integer"}.get(fmu_vars[c.get("name")].type,
                                                                   fmu_vars[c.get("name")].type)
                assert c[0].tag == f"{{{NS['ssc']}}}{kind}", c.get("name")
            # parameter values: the system file's, typed after the FMU's declaration
            got = {}
            for binding in comp.parameterBindings:
                for pset in binding.parameterValues:
                    for p in pset.parameters:
                        got[p.name] = _typed(p.value, p.type)
                        assert p.type == {"Float64": "Real"}.get(fmu_vars[p.name].type,
                                                                 fmu_vars[p.name].type)
            want_params = spec.get("parameters", {})
            assert set(got) == set(want_params)
            for key, value in want_params.items():
                assert got[key] == value and type(got[key]) is type(value) or \
                    (isinstance(got[key], float) and got[key] == float(value)), key

    conns = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
             for c in ssd.system.connections}
    want_conns = {tuple(c["from"].split(".", 1) + c["to"].split(".", 1))
                  for c in raw.get("connections", [])}
    assert conns == want_conns
    exp = root.find("ssd:DefaultExperiment", NS)
    assert float(exp.get("startTime")) == raw["system"].get("start", 0.0)
    assert float(exp.get("stopTime")) == raw["system"]["stop"]


def test_signals_noise_and_events_are_reported(tmp_path: Path) -> None:
    # plant_arm: a sine drives arm.tau_h -> left unconnected at the FMU's start (0.0)
    res = export_ssp(SYSTEMS / "plant_arm.toml", out=tmp_path / "pa.ssp")
    assert [str(u.ref) for u in res.unconnected] == ["arm.tau_h"]
    assert res.unconnected[0].start == 0.0 and res.unconnected[0].driver == "sine signal"
    assert any("arm.tau_h" in w and "sine" in w for w in res.warnings)
    root = _validate_archive(res.path)
    assert not [c for c in root.iterfind(".//ssd:Connection", NS)
                if c.get("endConnector") == "tau_h"]
    listed = root.findall(".//ssc:Annotation[@type='org.exo-toolchain.unexported']/*/*", NS)
    assert [e.get("name") for e in listed] == ["arm.tau_h"]

    # a scenario with noise and one with a scheduled parameter change
    scen = scenario_toml("thesis.gslqr_robustness_m0")
    res = export_ssp("thesis.gslqr_robustness_m0", out=tmp_path / "g.ssp")
    assert {str(r) for r in res.dropped_noise} == {n["to"] for n in scen["noise"]}
    assert all(any(n["to"] in w and "noise" in w for w in res.warnings) for n in scen["noise"])
    res = export_ssp("thesis.admittance_adaptive", out=tmp_path / "a.ssp")
    assert [(t, str(r), v) for t, r, v in res.dropped_events] == [(20.0, "plant.M_payload", 2.0)]
    assert any("plant.M_payload" in w and "20.0" in w for w in res.warnings)


def test_constant_signal_becomes_the_start_value(tmp_path: Path) -> None:
    raw = _cs_plant_arm(0.1)
    res = export_ssp(build_system(raw), out=tmp_path / "c.ssp")
    assert res.unconnected == [] and res.warnings == []
    assert [(str(r), v) for r, v in res.exact_signals] == [("arm.tau_h", TAU_H)]
    root = _validate_archive(res.path)
    p = root.find(".//ssd:Component[@name='arm']//ssv:Parameter[@name='tau_h']/ssv:Real", NS)
    assert float(p.get("value")) == TAU_H


def test_scenario_run_sets_its_values(tmp_path: Path) -> None:
    """A scenario's [[runs]] entry: its `set` assignments land in the parameter set."""
    from fmpy.ssp.ssd import read_ssd

    raw = scenario_toml("thesis.robot_compensation")
    for run in raw["runs"]:
        res = export_ssp("thesis.robot_compensation", out=tmp_path / f"{run['name']}.ssp",
                         run=run["name"])
        ssd = read_ssd(str(res.path))
        assert ssd.name.endswith(f".{run['name']}")
        values = {f"{c.name}.{p.name}": p.value for c in ssd.system.elements
                  for b in c.parameterBindings for ps in b.parameterValues for p in ps.parameters}
        for assignment in run["set"]:
            lhs, rhs = assignment.split("=")
            assert float(values[lhs]) == float(rhs), assignment


def test_errors_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(SspExportError, match="ends in .ssp"):
        export_ssp(SYSTEMS / "plant_arm.toml", out=tmp_path / "x.zip")
    with pytest.raises(SspExportError, match="no such system"):
        export_ssp(tmp_path / "missing.toml")
    with pytest.raises(SspExportError, match="no run 'nope'"):
        export_ssp("thesis.robot_compensation", out=tmp_path / "r.ssp", run="nope")
    with pytest.raises(SspExportError, match="--run applies to scenarios"):
        export_ssp(SYSTEMS / "plant_arm.toml", out=tmp_path / "r.ssp", run="main")
    with pytest.raises(SystemDescriptionError, match="no variable 'M_payloadd'"):
        export_ssp(SYSTEMS / "plant_arm.toml", out=tmp_path / "r.ssp",
                   overrides=["plant.M_payloadd=1"])


def test_cli_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli.ssp"
    assert main(["ssp", "export", str(SYSTEMS / "plant_arm.toml"), "--out", str(out),
                 "--set", "plant.M_payload=1.1", "--ssv"]) == 0
    cap = capsys.readouterr()
    assert "arm.tau_h" in cap.err and "warning" in cap.err and str(out) in cap.out
    from fmpy.ssp.ssd import read_ssd

    plant = next(c for c in read_ssd(str(out)).system.elements if c.name == "plant")
    values = {p.name: p.value for b in plant.parameterBindings for s in b.parameterValues
              for p in s.parameters}
    assert float(values["M_payload"]) == 1.1
    assert main(["ssp", "export", str(tmp_path / "nope.toml")]) == 1
    assert "no such system" in capsys.readouterr().err


# ---- 3. libcosim ---------------------------------------------------------------------------

H = 1e-3
TAU_H = 0.3
CS_PLANT = {"M_payload": 1.1}
CS_ARM = {"arm_model": 2, "k_h": 5.0, "b_h": 1.0}


def _cs_plant_arm(stop: float, kind: str = "CS") -> dict[str, Any]:
    """Plant + arm through the cuff, both as Co-Simulation FMUs sampled every H, with a
    constant voluntary torque on the arm (exportable exactly, as the input's start)."""
    cs = {"kind": "CS", "period": H} if kind == "CS" else {"kind": "ME"}
    return {
        "system": {"name": "plant_arm_cs", "stop": stop, "output_interval": H},
        "fmus": {"plant": {"model": "ExoskeletonPlant", **cs, "parameters": dict(CS_PLANT)},
                 "arm": {"model": "HumanArm", **cs, "parameters": dict(CS_ARM)}},
        "connections": [{"from": "plant.theta_p", "to": "arm.theta_p"},
                        {"from": "plant.omega_p", "to": "arm.omega_p"},
                        {"from": "arm.tau_act", "to": "plant.tau_act"}],
        "signals": [{"to": "arm.tau_h", "type": "constant", "value": TAU_H}],
        "record": {"variables": ["plant.theta_p", "plant.theta_m", "arm.theta_2",
                                 "arm.tau_act"]},
    }


def test_libcosim_runs_the_exported_ssp_like_our_master(tmp_path: Path) -> None:
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    stop, n = 1.0, 1000
    system = build_system(_cs_plant_arm(stop))
    res = export_ssp(system, out=tmp_path / "cs.ssp")
    ours = simulate(system)

    ex = CosimExecution.from_ssp_file(str(res.path))   # step from the osp annotation
    assert ex.num_slaves() == 2
    idx = {s.name.decode(): s.index for s in ex.slave_infos()}
    vrs = {name: {v.name.decode(): v.reference for v in ex.slave_variables(i)}
           for name, i in idx.items()}
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    names = [r.split(".") for r in ("plant.theta_p", "plant.theta_m", "arm.theta_2",
                                    "arm.tau_act")]
    rows = []
    for _ in range(n):
        assert ex.step(1)
        rows.append([obs.last_real_values(idx[f], [vrs[f][v]])[0] for f, v in names])
    theirs = np.array(rows)

    # Time alignment: our master steps a CS FMU at t_k over [t_k, t_k + H] and holds the
    # result from t_k on (the sampled controller's convention: computed at the sample,
    # output from the sample), libcosim's observer reports it after the step, at t_k + H.
    # So our row k is libcosim's row after k + 1 steps. Both couple by Jacobi (every FMU
    # steps on the others' outputs of the previous communication point), so the runs are
    # the same computation: tolerance 1e-9 (measured: ~1e-16).
    for j, (f, v) in enumerate(names):
        mine = ours[f"{f}.{v}"][:n]
        scale = max(1.0, float(np.max(np.abs(mine))))
        np.testing.assert_allclose(theirs[:, j], mine, rtol=0, atol=1e-9 * scale,
                                   err_msg=f"{f}.{v}")
    assert np.ptp(theirs[:, 0]) > 0.02                  # the link moved
    # the parameter values reached libcosim: with the FMUs' defaults the run differs
    default = build_system({**_cs_plant_arm(stop), "fmus": {
        "plant": {"model": "ExoskeletonPlant", "kind": "CS", "period": H},
        "arm": {"model": "HumanArm", "kind": "CS", "period": H}}})
    other = simulate(default)["plant.theta_p"][:n]
    assert np.max(np.abs(other - theirs[:, 0])) > 1e3 * 1e-9

    # the same physics as the joint Model Exchange integration (CVODE): the gap is the
    # Jacobi coupling error, first order in the communication step (measured 1.5e-3 rad at
    # 1 ms, 1.5e-4 rad at 0.1 ms, on 0.034 rad of motion)
    me = simulate(build_system(_cs_plant_arm(stop, kind="ME")))
    err = float(np.max(np.abs(me["plant.theta_p"][1:n + 1] - theirs[:, 0])))
    assert err < 2e-3, err
    fine = _cs_plant_arm(stop)
    for spec in fine["fmus"].values():
        spec["period"] = H / 10
    fine_run = simulate(build_system(fine))
    t_after = fine_run.time + H / 10                     # the same alignment as above
    keep = t_after <= stop
    ref = np.interp(t_after[keep], me.time, me["plant.theta_p"])
    err_fine = float(np.max(np.abs(fine_run["plant.theta_p"][keep] - ref)))
    assert 0.05 < err_fine / err < 0.15, (err, err_fine)
