"""``exo simulate MODEL.fmu``, ``exo info`` and ``exo validate`` (issue 14 item 4): one FMU run
through the system path (orchestrator/cosim/single_fmu.py) with fmusim's and FMPy's options,
checked against closed forms (Dahlquist: x = exp(-k t)), against the input file itself
(Feedthrough) and against FMPy (our FMUs as Co-Simulation); FMI call logging; what info and
validate report.

The Reference FMUs are the Modelica Association's (``../shared/fixtures/reference-fmus``, found
from the repository upwards, or ``$EXO_REFERENCE_FMUS``); their tests are skipped without
them. As Co-Simulation they do not run yet (the master's last step overruns the stop time,
issue 14 item 1), so Co-Simulation is tested with the project's FMUs."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from fmpy import read_model_description, simulate_fmu

from orchestrator.cli import main
from orchestrator.common.paths import FMU_DIR, REPO_ROOT
from orchestrator.common.results import read_config
from orchestrator.cosim import fmu_info, single_fmu
from orchestrator.cosim.system import SystemDescriptionError
from tests.project_data import REFERENCE_FMUS_MISSING, reference_fmus

REF = reference_fmus()
if REF is None and os.environ.get("EXO_REQUIRE_REFERENCE_FMUS"):
    raise RuntimeError(REFERENCE_FMUS_MISSING)
needs_ref = pytest.mark.skipif(REF is None, reason=REFERENCE_FMUS_MISSING)


def ref(version: str, model: str) -> Path:
    assert REF is not None
    return REF / f"fmi{version}" / f"{model}.fmu"


def exo(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.out, cap.err


def table(out: Path, name: str) -> dict[str, np.ndarray]:
    t = pq.read_table(out / f"{name}.parquet")
    return {c: t.column(c).to_numpy() for c in t.column_names}


def start_of(fmu: Path, name: str) -> float:
    md = read_model_description(str(fmu))
    return float(next(v.start for v in md.modelVariables if v.name == name))


# ---- Dahlquist: x' = -k x, x(0) = 1 ---------------------------------------------------------


@needs_ref
@pytest.mark.parametrize("version", ["2", "3"])
def test_dahlquist_me_follows_the_closed_form_with_the_fmus_k(tmp_path, capsys, version) -> None:
    fmu = ref(version, "Dahlquist")
    k = start_of(fmu, "k")
    rc, out, _ = exo(capsys, "simulate", fmu, "--interface", "me", "--out", tmp_path)
    assert rc == 0 and "Model Exchange" in out
    res = table(tmp_path, "Dahlquist")
    t, x = res["time"], res["x"]
    # DefaultExperiment: 0 .. 10 s, step 0.1 -> 101 rows
    assert len(t) == 101 and t[0] == 0.0 and t[-1] == pytest.approx(10.0)
    np.testing.assert_allclose(x, np.exp(-k * t), rtol=0, atol=2e-5)
    cfg = read_config(tmp_path / "Dahlquist.parquet")
    assert cfg["single_fmu"]["interface"] == "me"
    assert cfg["fmus"]["Dahlquist"]["path"] == str(fmu.resolve())


@needs_ref
@pytest.mark.parametrize("version", ["2", "3"])
def test_dahlquist_with_a_start_value_and_tolerance(tmp_path, capsys, version) -> None:
    fmu = ref(version, "Dahlquist")
    rc, _, _ = exo(capsys, "simulate", fmu, "--interface", "me", "--start-value", "k=3",
                   "--stop-time", "2", "--output-interval", "0.01",
                   "--relative-tolerance", "1e-9", "--absolute-tolerance", "1e-12",
                   "--out", tmp_path)
    assert rc == 0
    res = table(tmp_path, "Dahlquist")
    assert len(res["time"]) == 201
    np.testing.assert_allclose(res["x"], np.exp(-3.0 * res["time"]), rtol=1e-6, atol=1e-12)
    cfg = read_config(tmp_path / "Dahlquist.parquet")
    assert cfg["fmus"]["Dahlquist"]["parameters"] == {"k": 3}
    assert cfg["solver"]["rtol"] == 1e-9


@needs_ref
def test_dahlquist_start_value_problems_are_named(capsys) -> None:
    fmu = ref("2", "Dahlquist")
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--start-value", "kk=2",
                     "--output-variables", "y")
    assert rc == 1
    assert "--start-value kk: the FMU has no variable 'kk' (did you mean k?)" in err
    assert "--output-variables y: the FMU has no variable 'y'" in err
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--start-value", "k=abc")
    assert rc == 1 and "--start-value k: type mismatch: a Real needs a finite number, " \
        "got 'abc'" in err
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--start-value", "k")
    assert rc == 1 and "--start-value 'k': expected NAME=VALUE" in err
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--set", "system.stop=2")
    assert rc == 1 and "--stop-time" in err                  # the hint for a system key


@needs_ref
def test_an_interface_the_fmu_does_not_offer(capsys) -> None:
    rc, _, err = exo(capsys, "simulate", ref("3", "Clocks"), "--interface", "me")
    assert rc == 1 and "--interface me: the FMU has no Model Exchange interface" in err


# ---- Feedthrough: outputs = inputs (Model Exchange, an input file) -------------------------


@needs_ref
@pytest.mark.parametrize("version", ["2", "3"])
def test_feedthrough_me_follows_the_input_file(tmp_path, capsys, version) -> None:
    """The continuous Real input is interpolated linearly between the rows, the discrete,
    Integer and Boolean inputs are held; the outputs feed them through. The reference is the
    CSV itself (numpy interpolation / the row in force)."""
    csv = tmp_path / "in.csv"
    rows = np.array([[0.0, 0.0, 0.0, 0, 0], [0.4, 2.0, 3.0, 4, 1], [1.1, -1.0, -2.5, -7, 0],
                     [2.0, 5.0, 1.0, 2, 1]])
    names = ["time", "Float64_continuous_input", "Float64_discrete_input", "Int32_input",
             "Boolean_input"]
    csv.write_text(",".join(names) + "\n" + "\n".join(",".join(f"{v:g}" for v in r)
                                                      for r in rows) + "\n")
    out = tmp_path / "out"
    rc, _, err = exo(capsys, "simulate", ref(version, "Feedthrough"), "--interface", "me",
                     "--input-file", csv, "--output-interval", "0.05", "--out", out)
    assert rc == 0
    assert "note: not recorded" in err and "String_output (String)" in err
    res = table(out, "Feedthrough")
    t = res["time"]
    assert len(t) == 41                                      # 0 .. 2 s (DefaultExperiment)
    held = rows[np.searchsorted(rows[:, 0], t, side="right") - 1]
    np.testing.assert_allclose(res["Float64_continuous_output"],
                               np.interp(t, rows[:, 0], rows[:, 1]), atol=1e-12)
    np.testing.assert_array_equal(res["Float64_discrete_output"], held[:, 2])
    np.testing.assert_array_equal(res["Int32_output"], held[:, 3])
    np.testing.assert_array_equal(res["Boolean_output"], held[:, 4])


@needs_ref
def test_input_file_problems_are_named(tmp_path, capsys) -> None:
    fmu = ref("2", "Feedthrough")
    csv = tmp_path / "in.csv"
    csv.write_text("t,Float64_continuous_inputt,String_input,Float64_fixed_parameter\n0,1,2,3\n")
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--input-file", csv)
    assert rc == 1
    assert (f"--input-file {csv} column 'Float64_continuous_inputt': the FMU has no variable "
            "'Float64_continuous_inputt' (did you mean Float64_continuous_input") in err
    assert f"--input-file {csv} column 'String_input': 'String_input' is a String input" in err
    assert ("'Float64_fixed_parameter' is a parameter, not an input (set it with --start-value "
            "Float64_fixed_parameter=VALUE)") in err
    csv.write_text("time,Float64_continuous_input\n0,1\n")
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--input-file", csv,
                     "--start-value", "Float64_continuous_input=2")
    assert rc == 1 and ("--start-value Float64_continuous_input: this input is driven by "
                        "--input-file column 'Float64_continuous_input'") in err
    csv.write_text("time,Float64_continuous_input\n0,1\n1\n")
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--input-file", csv)
    assert rc == 1 and f"--input-file: {csv} row 3: 1 cell, the header has 2" in err
    csv.write_text("time,Float64_continuous_input\n0,1\n1,one\n")
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--input-file", csv)
    assert rc == 1 and f"{csv} row 3, column 'Float64_continuous_input': 'one' is not a " \
        "number" in err


# ---- Co-Simulation with the project's FMUs --------------------------------------------------


@pytest.mark.parametrize("version", ["2", "3"])
def test_cs_is_the_default_and_equals_fmpy(tmp_path, capsys, version) -> None:
    """HumanArm as Co-Simulation (the default: the FMU offers it) with a start value, against
    FMPy stepping the same FMU at the same communication points. One FMU run alone records
    a CS FMU's outputs the FMI way (``cs_outputs = "step_end"``): the row at t + h carries the
    outputs after the step from t to t + h, as FMPy (and fmusim) label them."""
    fmu = FMU_DIR / f"fmi{version}" / "HumanArm.fmu"
    rc, out, _ = exo(capsys, "simulate", fmu, "--start-value", "tau_h=0.5", "--stop-time", "1",
                     "--output-interval", "0.005", "--out", tmp_path)
    assert rc == 0 and "Co-Simulation, step 0.005 s" in out
    ours = table(tmp_path, "HumanArm")
    theirs = simulate_fmu(str(fmu), fmi_type="CoSimulation", stop_time=1.0,
                          output_interval=0.005, start_values={"tau_h": 0.5})
    assert len(ours["time"]) == len(theirs) == 201
    for name in ("theta_2", "omega_2", "tau_act"):
        np.testing.assert_allclose(ours[name], theirs[name], rtol=1e-12, atol=1e-15)


def test_cs_step_size_and_output_variables(tmp_path, capsys) -> None:
    fmu = FMU_DIR / "fmi3" / "ExoskeletonPlant.fmu"
    rc, out, _ = exo(capsys, "simulate", fmu, "--interface", "cs", "--stop-time", "0.5",
                     "--step-size", "0.001", "--output-interval", "0.01",
                     "--output-variables", "theta_p,omega_p", "--out", tmp_path)
    assert rc == 0 and "step 0.001 s" in out
    rc, _, err = exo(capsys, "simulate", fmu, "--step-size", "0", "--out", tmp_path / "x")
    assert rc == 1 and "--step-size (the Co-Simulation period) must be a number > 0" in err
    res = table(tmp_path, "ExoskeletonPlant")
    assert list(res) == ["time", "theta_p", "omega_p"] and len(res["time"]) == 51
    cfg = read_config(tmp_path / "ExoskeletonPlant.parquet")
    assert cfg["fmus"]["ExoskeletonPlant"]["period"] == 0.001
    assert cfg["fmus"]["ExoskeletonPlant"]["kind"] == "CS"


def test_system_file_takes_the_run_settings(tmp_path, capsys) -> None:
    system = REPO_ROOT / "examples" / "systems" / "plant_arm.toml"
    rc, _, _ = exo(capsys, "simulate", system, "--stop-time", "0.3", "--output-interval",
                   "0.01", "--solver", "ros23", "--out", tmp_path)
    assert rc == 0
    cfg = read_config(tmp_path / "plant_arm.parquet")
    assert cfg["stop"] == 0.3 and cfg["output_interval"] == 0.01
    assert cfg["solver"]["setting"] == "ros23"


# ---- FMI call logging -----------------------------------------------------------------------


@needs_ref
@pytest.mark.parametrize("version", ["2", "3"])
def test_log_fmi_calls(tmp_path, capsys, version) -> None:
    fmu = ref(version, "Dahlquist")
    log = tmp_path / "calls.log"
    rc, out, _ = exo(capsys, "simulate", fmu, "--interface", "me", "--start-value", "k=2",
                     "--log-fmi-calls", log, "--out", tmp_path / "logged")
    assert rc == 0 and f"FMI calls logged to {log}" in out
    rc, _, _ = exo(capsys, "simulate", fmu, "--interface", "me", "--start-value", "k=2",
                   "--out", tmp_path / "plain")
    assert rc == 0
    # the logger forwards the calls untouched: the same numbers
    np.testing.assert_array_equal(table(tmp_path / "logged", "Dahlquist")["x"],
                                  table(tmp_path / "plain", "Dahlquist")["x"])
    lines = log.read_text().splitlines()
    vr = next(v.valueReference for v in read_model_description(str(fmu)).modelVariables
              if v.name == "k")
    p = f"fmi{version}"
    if version == "2":
        assert lines[0].startswith('fmi2Instantiate(instanceName="Dahlquist", fmuType=0, ')
        assert "fmi2SetReal(c=0x" in lines[1] and f"vr={{{vr}}}, nvr=1, value={{2}}) -> OK" \
            in lines[1]
        assert any(line.startswith("fmi2GetDerivatives(") and line.endswith("-> OK")
                   for line in lines)
    else:
        assert lines[0].startswith('fmi3InstantiateModelExchange(instanceName="Dahlquist", ')
        assert f"valueReferences={{{vr}}}, nValueReferences=1, values={{2}}, nValues=1) -> OK" \
            in lines[1]
        assert any(line.startswith("fmi3GetContinuousStateDerivatives(") for line in lines)
    assert lines[-2].startswith(f"{p}Terminate(") and lines[-2].endswith("-> OK")
    assert lines[-1].startswith(f"{p}FreeInstance(")


def test_log_fmi_calls_cs_and_an_unwritable_log(tmp_path, capsys) -> None:
    fmu = FMU_DIR / "fmi2" / "ExoskeletonPlant.fmu"
    log = tmp_path / "cs.log"
    rc, _, _ = exo(capsys, "simulate", fmu, "--stop-time", "0.05", "--log-fmi-calls", log,
                   "--out", tmp_path)
    assert rc == 0
    steps = [line for line in log.read_text().splitlines() if line.startswith("fmi2DoStep(")]
    points = [float(re.search(r"currentCommunicationPoint=([^,]+),", s)[1]) for s in steps]
    # one step every 0.005 s from 0 (the last one at the stop time is issue 14 item 1's)
    np.testing.assert_allclose(points[:10], 0.005 * np.arange(10), rtol=0, atol=1e-15)
    assert all("communicationStepSize=0.00" in s and s.endswith("-> OK") for s in steps)
    blocker = tmp_path / "file"
    blocker.write_text("")
    rc, _, err = exo(capsys, "simulate", fmu, "--log-fmi-calls", blocker / "calls.log")
    assert rc == 1 and f"--log-fmi-calls {blocker / 'calls.log'}: cannot write the log file" \
        in err


# ---- exo info -------------------------------------------------------------------------------


@needs_ref
def test_info_of_a_reference_fmu(capsys) -> None:
    fmu = ref("2", "Dahlquist")
    rc, out, _ = exo(capsys, "info", fmu)
    assert rc == 0
    assert out.startswith(f"{fmu}: FMI 2.0, model Dahlquist")
    assert "Model Exchange (me): model identifier Dahlquist" in out
    assert "Co-Simulation (cs): model identifier Dahlquist" in out
    assert "platforms: linux64, c-code" in out
    assert "default experiment: start 0, stop 10, step 0.1" in out
    assert "continuous states: 1, event indicators: 0" in out
    assert any(line.split()[:5] == ["k", "parameter", "fixed", "Real", "1"]
               for line in out.splitlines())
    rc, out, _ = exo(capsys, "info", ref("3", "StateSpace"), "--json")
    doc = json.loads(out)
    assert doc["fmi_version"] == "3.0" and doc["platforms"] == ["x86_64-linux", "c-code"]
    types = {v["name"]: v["type"] for v in doc["variables"]}
    assert types["A"] == "Float64[n][n]" and types["m"] == "UInt64"


def test_info_of_our_fmu_and_of_a_file_that_is_not_one(tmp_path, capsys) -> None:
    rc, out, _ = exo(capsys, "info", FMU_DIR / "fmi3" / "ExoskeletonPlant.fmu")
    assert rc == 0 and "FMI 3.0, model ExoskeletonPlant" in out and "x86_64-linux" in out
    bogus = tmp_path / "bogus.fmu"
    bogus.write_text("not a zip")
    rc, _, err = exo(capsys, "info", bogus)
    assert rc == 1 and f"exo info: {bogus}:\n  not an FMU that can be read" in err
    rc, _, err = exo(capsys, "info", tmp_path / "missing.fmu")
    assert rc == 1 and "no such FMU file" in err


# ---- exo validate ---------------------------------------------------------------------------


def _all_fmus() -> list[Path]:
    ours = sorted(FMU_DIR.glob("fmi*/*.fmu"))
    return ours + (sorted(REF.glob("fmi*/*.fmu")) if REF is not None else [])


def test_every_fmu_we_have_validates(capsys) -> None:
    fmus = _all_fmus()
    assert len(fmus) >= 28
    for fmu in fmus:
        rc, out, err = exo(capsys, "validate", fmu)
        assert rc == 0, (fmu, err)
        assert f"{fmu}: valid (FMI " in out


@needs_ref
def test_validate_notes_what_exo_cannot_run(capsys) -> None:
    rc, out, _ = exo(capsys, "validate", ref("3", "StateSpace"))
    assert rc == 0
    assert "note: exo simulate --interface me: " in out
    assert "A (Float64[n][n])" in out


def _broken_copy(tmp_path: Path) -> Path:
    """Dahlquist with a DefaultExperiment that ends before it starts, a start value below its
    min, and a binary that exports one FMI function only."""
    src = ref("2", "Dahlquist")
    dst = tmp_path / "Broken.fmu"
    stub_c = tmp_path / "stub.c"
    stub_c.write_text('const char *fmi2GetVersion(void) { return "2.0"; }\n')
    stub = tmp_path / "stub.so"
    subprocess.run([shutil.which("cc") or "gcc", "-shared", "-fPIC", str(stub_c), "-o",
                    str(stub)], check=True)
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "modelDescription.xml":
                text = data.decode()
                text = text.replace('stopTime="10"', 'stopTime="-1"')
                data = text.replace('<Real start="1"/>', '<Real start="1" min="2"/>').encode()
            if item.filename == "binaries/linux64/Dahlquist.so":
                data = stub.read_bytes()
            zout.writestr(item, data)
    return dst


@needs_ref
def test_validate_lists_the_problems_and_exits_1(tmp_path, capsys) -> None:
    broken = _broken_copy(tmp_path)
    rc, _, err = exo(capsys, "validate", broken)
    assert rc == 1
    assert err.startswith(f"exo validate: {broken}: ") and " problems:" in err
    assert "DefaultExperiment: stopTime -1 is not after startTime 0" in err
    assert "start 1 is below its min 2" in err
    assert ("Model Exchange: binaries/linux64/Dahlquist.so does not export "
            "fmi2CompletedIntegratorStep") in err
    assert "Co-Simulation: binaries/linux64/Dahlquist.so does not export fmi2CancelStep" in err
    res = fmu_info.validate(broken)
    assert not res.ok and all("fmi2GetVersion," not in p for p in res.problems)


def test_validate_a_system_and_a_scenario_file(tmp_path, capsys) -> None:
    system = REPO_ROOT / "examples" / "systems" / "plant_arm.toml"
    rc, out, _ = exo(capsys, "validate", system)
    assert rc == 0 and out.startswith(f"{system}: valid system plant_arm (2 FMUs, 3 "
                                      "connections")
    rc, _, err = exo(capsys, "validate", system, "--set", "plant.M_payloadd=1")
    assert rc == 1 and "no variable 'M_payloadd' (did you mean M_payload?)" in err
    scenario = REPO_ROOT / "orchestrator" / "scenarios" / "library" / "thesis.assistive.toml"
    rc, out, _ = exo(capsys, "validate", scenario)
    assert rc == 0 and "valid scenario thesis.assistive" in out
    rc, _, err = exo(capsys, "validate", tmp_path / "x.txt")
    assert rc == 2 and "give an FMU (.fmu), a system or a scenario file (.toml)" in err


@needs_ref
def test_describe_is_a_system_description(tmp_path) -> None:
    """The translation alone: the dict is what a system file would hold."""
    fmu = ref("3", "Dahlquist")
    desc = single_fmu.describe(fmu, single_fmu.Options(interface="cs", start_values=["k=2"]))
    assert desc.raw["fmus"]["Dahlquist"] == {"path": str(fmu.resolve()), "kind": "CS",
                                            "period": 0.1, "parameters": {"k": 2},
                                            "cs_outputs": "step_end"}
    assert desc.raw["system"]["stop"] == 10.0 and desc.raw["system"]["output_interval"] == 0.1
    assert desc.raw["record"] == {"variables": ["Dahlquist.x"]}
    with pytest.raises(SystemDescriptionError, match="--interface cs: the FMU has no"):
        single_fmu.describe(ref("3", "Clocks"), single_fmu.Options(interface="cs"))
