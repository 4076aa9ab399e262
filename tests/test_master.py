"""The co-simulation master against independent references.

- two coupled linear ME FMUs (built here with codegen) against the matrix exponential;
- a step signal (time event) on a first-order FMU against its closed form;
- a sampled proportional controller (a CS FMU) on a linear ME plant against the
  discrete-time closed form x_{k+1} = Ad x_k + Bd u_k, u_k = -K x_k;
- the plant + arm system (ExoskeletonPlant, HumanArm through the cuff) integrated jointly as
  ME against a fine-step Co-Simulation of their CS versions in a Python loop over FMPy;
- the loader's errors; signal shapes; noise reproducible from its seed with the requested
  variance and band limit.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from orchestrator.cosim.master import MasterError, simulate
from orchestrator.cosim.signals import NoiseSpec, band_limited_noise, signal_table
from orchestrator.cosim.system import SystemDescriptionError, build_system
from tests.fmi_helpers import instance
from tests.models import GAIN_C, LIN_C, BuildTestFmus, manifest_text, real_var


@pytest.fixture(scope="module")
def test_fmus(build_test_fmus: BuildTestFmus) -> dict[str, Path]:
    """MsLin: x' = -a x + b u, y = x + d u (y depends on x and u); MsGain: u = -K (meas - ref)."""
    lin = manifest_text({"name": "MsLin", "description": "x' = -a x + b u (test)",
                         "sources": ["model.c"]}, [
        real_var("x", "output", "state x", start=1.0, state=True),
        real_var("der_x", "local", "dx/dt", derivative_of="x"),
        real_var("a", "parameter", "decay rate", variability="fixed", start=1.0),
        real_var("b", "parameter", "input gain", variability="fixed", start=1.0),
        real_var("d", "parameter", "feedthrough gain", variability="fixed", start=0.0),
        real_var("u", "input", "input u", start=0.0),
        real_var("y", "output", "x + d u", dependencies=["x", "u"]),
    ])
    gain = manifest_text({"name": "MsGain", "description": "proportional controller (test)",
                          "sources": ["model.c"]}, [
        real_var("K", "parameter", "gain", variability="fixed", start=1.0),
        real_var("ref", "parameter", "reference", variability="tunable", start=0.0),
        real_var("meas", "input", "measurement", start=0.0),
        real_var("u", "output", "-K (meas - ref)", dependencies=["meas"]),
    ])
    fmus = build_test_fmus("master_fmus", {"MsLin": {"model.c": LIN_C, "manifest.toml": lin},
                                           "MsGain": {"model.c": GAIN_C, "manifest.toml": gain}})
    return {"MsLin": fmus["MsLin"]["2"],
            "MsGain": fmus["MsGain"]["2"],
            "MsLin3": fmus["MsLin"]["3"],
            "MsGain3": fmus["MsGain"]["3"]}


SOLVERS = ["cvode", "ros34pw2", "ros23"]
# global error at rtol 1e-9 over the 4 s closed-form runs: the order-2 ode23s pair controls
# the local error of the solution it carries on (no local extrapolation), so its global
# error is a few hundred tolerances (measured 2.1e-7); the others stay below 1e-7
GLOBAL_TOL = {"cvode": 1e-7, "ros34pw2": 1e-7, "ros23": 5e-7}


# FMI versions of the two FMUs: both 2.0, both 3.0 (through orchestrator/cosim/native/fmi3_adapter.c)
# and one of each in the same system
VERSIONS = [("", ""), ("3", "3"), ("", "3")]


@pytest.mark.parametrize("versions", VERSIONS, ids=["fmi2", "fmi3", "fmi2+fmi3"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_two_coupled_linear_me_fmus_match_the_matrix_exponential(test_fmus: dict, solver: str,
                                                                 versions: tuple[str, str]
                                                                 ) -> None:
    a1, b1, a2, b2 = 0.5, 2.0, 1.5, -3.0
    sysd = {
        "system": {"stop": 4.0, "output_interval": 0.01, "rtol": 1e-9, "atol": 1e-12},
        "fmus": {"A": {"path": str(test_fmus["MsLin" + versions[0]]),
                       "parameters": {"a": a1, "b": b1, "x": 1.0}},
                 "B": {"path": str(test_fmus["MsLin" + versions[1]]),
                       "parameters": {"a": a2, "b": b2, "x": -0.5}}},
        "connections": [{"from": "A.x", "to": "B.u"}, {"from": "B.x", "to": "A.u"}],
        "record": {"variables": ["A.x", "B.x", "A.u"]},
    }
    res = simulate(build_system(sysd), solver=solver)
    mat = np.array([[-a1, b1], [b2, -a2]])
    ref = np.array([scipy.linalg.expm(mat * t) @ np.array([1.0, -0.5]) for t in res.time])
    assert len(res.time) == 401 and res.time[-1] == pytest.approx(4.0)
    np.testing.assert_allclose(res["A.x"], ref[:, 0], atol=GLOBAL_TOL[solver])
    np.testing.assert_allclose(res["B.x"], ref[:, 1], atol=GLOBAL_TOL[solver])
    np.testing.assert_allclose(res["A.u"], res["B.x"], atol=1e-12)   # connection


@pytest.mark.parametrize("solver", SOLVERS)
def test_step_signal_is_a_time_event(test_fmus: dict, solver: str) -> None:
    a, b, ts, u1 = 2.0, 3.0, 0.37, 1.5
    sysd = {
        "system": {"stop": 1.5, "output_interval": 0.01, "rtol": 1e-9, "atol": 1e-12},
        "fmus": {"P": {"path": str(test_fmus["MsLin"]),
                       "parameters": {"a": a, "b": b, "x": 0.0}}},
        "signals": [{"to": "P.u", "type": "step", "time": ts, "final": u1}],
        "record": {"variables": ["P.x", "P.u"]},
    }
    res = simulate(build_system(sysd), solver=solver)
    t = res.time
    ref = np.where(t < ts, 0.0, b * u1 / a * (1.0 - np.exp(-a * (t - ts))))
    np.testing.assert_allclose(res["P.x"], ref, atol=GLOBAL_TOL[solver])
    np.testing.assert_array_equal(res["P.u"], np.where(t < ts - 1e-12, 0.0, u1))
    assert res.stats["time_events"] >= 1


@pytest.mark.parametrize("versions", VERSIONS, ids=["fmi2", "fmi3", "fmi2+fmi3"])
@pytest.mark.parametrize("solver", SOLVERS)
def test_sampled_controller_matches_discrete_closed_form(test_fmus: dict, solver: str,
                                                         versions: tuple[str, str]) -> None:
    a, b, k_gain, h, ref_value, x0 = 0.8, 2.0, 1.2, 0.05, 0.3, 1.0
    sysd = {
        "system": {"stop": 2.0, "output_interval": h, "rtol": 1e-10, "atol": 1e-12},
        "fmus": {"plant": {"path": str(test_fmus["MsLin" + versions[0]]),
                           "parameters": {"a": a, "b": b, "x": x0}},
                 "ctrl": {"path": str(test_fmus["MsGain" + versions[1]]), "kind": "CS",
                          "period": h,
                          "parameters": {"K": k_gain, "ref": ref_value}}},
        "connections": [{"from": "plant.x", "to": "ctrl.meas"},
                        {"from": "ctrl.u", "to": "plant.u"}],
        "record": {"variables": ["plant.x", "ctrl.u"]},
    }
    res = simulate(build_system(sysd), solver=solver)
    ad = math.exp(-a * h)
    bd = b * (1.0 - ad) / a
    n = len(res.time)
    x = np.empty(n)
    u = np.empty(n)
    x[0] = x0
    for k in range(n):
        u[k] = -k_gain * (x[k] - ref_value)        # sampled at t_k, held on [t_k, t_k+1)
        if k + 1 < n:
            x[k + 1] = ad * x[k] + bd * u[k]
    np.testing.assert_allclose(res["plant.x"], x, atol=1e-8)
    np.testing.assert_allclose(res["ctrl.u"], u, atol=1e-8)
    # DoStep at t = 0, h, ..., stop - h: none at the stop time (it would step past it; issue
    # 14), the last row's u is the controller's output for the inputs at the stop time
    assert res.stats["cs_steps"] == round(2.0 / h)


@pytest.mark.parametrize("solver", ["ros23", "ros34pw2"])
def test_output_instants_between_samples(test_fmus: dict, solver: str) -> None:
    """A P controller sampled every 50 ms, outputs every 5 ms: between samples the plant
    x' = -a x + b u_k has the exact solution x_k e^{-a tau} + b u_k (1 - e^{-a tau}) / a.
    ros23 reads the outputs inside a step from its continuous extension (fewer steps than
    output intervals); ros34pw2, which has none here, ends a step at each of them."""
    a, b, k_gain, h, ref, x0 = 0.8, 2.0, 1.2, 0.05, 0.3, 1.0
    sysd = {
        "system": {"stop": 2.0, "output_interval": 0.005, "rtol": 1e-8, "atol": 1e-10},
        "fmus": {"plant": {"path": str(test_fmus["MsLin"]),
                           "parameters": {"a": a, "b": b, "x": x0}},
                 "ctrl": {"path": str(test_fmus["MsGain"]), "kind": "CS", "period": h,
                          "parameters": {"K": k_gain, "ref": ref}}},
        "connections": [{"from": "plant.x", "to": "ctrl.meas"},
                        {"from": "ctrl.u", "to": "plant.u"}],
        "record": {"variables": ["plant.x", "ctrl.u"]},
    }
    res = simulate(build_system(sysd), solver=solver)
    t = res.time
    k = np.minimum(np.floor(t / h + 1e-9).astype(int), round(2.0 / h))
    xk, uk = np.empty(k.max() + 1), np.empty(k.max() + 1)
    xk[0] = x0
    for j in range(len(xk)):
        uk[j] = -k_gain * (xk[j] - ref)
        if j + 1 < len(xk):
            xk[j + 1] = math.exp(-a * h) * xk[j] + b * uk[j] * (1 - math.exp(-a * h)) / a
    tau = t - k * h
    x_ref = xk[k] * np.exp(-a * tau) + b * uk[k] * (1 - np.exp(-a * tau)) / a
    assert len(t) == 401
    np.testing.assert_allclose(res["plant.x"], x_ref, atol=2e-7)
    np.testing.assert_allclose(res["ctrl.u"], uk[k], atol=1e-6)   # held between samples
    if solver == "ros23":
        assert res.stats["steps"] < 400               # steps span several output instants
    else:
        assert res.stats["steps"] >= 400              # one per output interval at least


# ---------------------------------------------------------------------------------------
# plant + arm: joint ME integration against a fine-step Co-Simulation


PLANT = {"M_payload": 0.5, "init_mode": 0, "theta_p": 0.2}
ARM = {"theta_2": 0.5}


def _plant_arm(stop: float) -> dict[str, Any]:
    return {
        "system": {"stop": stop, "output_interval": 1e-3, "rtol": 1e-8, "atol": 1e-10},
        "fmus": {"plant": {"model": "ExoskeletonPlant", "parameters": dict(PLANT)},
                 "arm": {"model": "HumanArm", "parameters": dict(ARM)}},
        "connections": [{"from": "plant.theta_p", "to": "arm.theta_p"},
                        {"from": "plant.omega_p", "to": "arm.omega_p"},
                        {"from": "arm.tau_act", "to": "plant.tau_act"}],
        "signals": [{"to": "arm.tau_h", "type": "sine", "amplitude": 0.5, "frequency": 2.0}],
        "record": {"variables": ["plant.theta_p", "plant.theta_m", "arm.theta_2",
                                 "arm.tau_act"]},
    }


@pytest.mark.parametrize("solver", SOLVERS)
def test_joint_me_integration_matches_fine_step_cosimulation(solver: str) -> None:
    stop, h = 0.4, 1e-5
    res = simulate(build_system(_plant_arm(stop)), solver=solver)
    # reference: the CS FMUs (embedded Dormand-Prince) coupled every h in a Python loop
    n = round(stop / h)
    every = round(1e-3 / h)
    ref = {"theta_p": [], "theta_2": []}
    with instance("ExoskeletonPlant", "2", "CS", params=PLANT) as plant, \
            instance("HumanArm", "2", "CS", params=ARM) as arm:
        for k in range(n + 1):
            t = k * h
            th, om = plant.get("theta_p"), plant.get("omega_p")
            arm.set({"theta_p": th, "omega_p": om,
                     "tau_h": 0.5 * math.sin(2 * math.pi * 2.0 * t)})
            plant.set({"tau_act": arm.get("tau_act")})
            if k % every == 0:
                ref["theta_p"].append(th)
                ref["theta_2"].append(arm.get("theta_2"))
            if k < n:
                plant.fmu.doStep(t, h)
                arm.fmu.doStep(t, h)
    assert len(ref["theta_p"]) == len(res.time)
    np.testing.assert_allclose(res["plant.theta_p"], ref["theta_p"], atol=2e-4)
    np.testing.assert_allclose(res["arm.theta_2"], ref["theta_2"], atol=2e-4)
    assert np.ptp(res["plant.theta_p"]) > 0.1      # the system moved


def test_recorded_variables_are_read_in_batches_into_their_columns() -> None:
    """The master reads recorded variables with one get call per FMU and type (at most 32
    per call): 45 variables of two FMUs and three types, interleaved, land in their own
    columns, equal to the same run recorded a few at a time."""
    base = _plant_arm(0.05)
    fmus = build_system(base).fmus
    names = {f: [n for n, v in fmus[f].variables.items()
                 if v.causality != "independent"] for f in ("plant", "arm")}
    refs = [f"plant.{n}" for n in names["plant"][:38]] + [f"arm.{n}" for n in names["arm"][:7]]
    refs = refs[::2] + refs[1::2]                 # interleave the two FMUs' variables
    assert len(refs) == 45 and len({fmus[r.split(".")[0]].variables[r.split(".")[1]].type
                                    for r in refs}) == 3
    full = simulate(build_system({**base, "record": {"variables": refs}}))
    for k in range(0, len(refs), 5):
        part = simulate(build_system({**base, "record": {"variables": refs[k:k + 5]}}))
        for r in refs[k:k + 5]:
            np.testing.assert_array_equal(full[r], part[r], err_msg=r)


def test_a_value_the_fmu_rejects_stops_the_run_with_its_reason() -> None:
    """plant.duty has the range 0..1: a ramp above it is refused by the FMU at the write
    (batched with the other inputs of that FMU) and the error names the FMU, the value
    reference and the FMU's own message."""
    base = _plant_arm(0.3)
    sysd = {**base, "fmus": {**base["fmus"],
                             "plant": {"model": "ExoskeletonPlant",
                                       "parameters": {**PLANT, "input_mode": 2}}},
            "signals": base["signals"] + [{"to": "plant.duty", "type": "ramp", "offset": 0.5,
                                           "slope": 10.0}]}
    with pytest.raises(MasterError) as err:
        simulate(build_system(sysd))
    msg = str(err.value)
    assert "FMU 'plant': setting" in msg and "above its maximum 1" in msg, msg


def test_fmi3_scenario_equals_fmi2_bit_for_bit() -> None:
    """thesis.admittance_constant (plant and arm ME, controller CS at 1 ms; Real, Integer and
    Boolean connections) from the FMI 3.0 builds of the same C runs exactly as from the FMI
    2.0 builds: the adapter passes values, events and steps through unchanged."""
    import copy

    from orchestrator.cosim.system import apply_overrides
    from orchestrator.scenarios.definition import load_scenario

    sc = load_scenario("thesis.admittance_constant")
    runs = {}
    for version in ("2", "3"):
        raw = apply_overrides(copy.deepcopy(sc.system_raw), ["system.stop=1.5"])
        for spec in raw["fmus"].values():
            spec["fmi_version"] = version
        system = build_system(raw)
        assert {f.fmi_version for f in system.fmus.values()} == {version}
        runs[version] = simulate(system)
    assert runs["2"].stats == runs["3"].stats
    for name, values in runs["2"].values.items():
        np.testing.assert_array_equal(values, runs["3"][name], err_msg=name)
    assert np.ptp(runs["3"]["plant.theta_p"]) > 0.1 and runs["3"]["ctl.faults"].max() == 0


def test_variables_the_master_cannot_exchange_are_named(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    """An FMI 3.0 variable of another type (here the arm's tau_act read as Float32) or an
    array variable is refused at loading, naming the variable and what is supported."""
    import orchestrator.cosim.system as system_mod

    real_read = system_mod.read_model_description

    def patched(path: str, *args: Any, **kw: Any) -> Any:
        md = real_read(path, *args, **kw)
        for v in md.modelVariables:
            if v.name == "tau_act" and "HumanArm" in str(path):
                v.type = "Float32"
            if v.name == "tau_h" and "HumanArm" in str(path):
                v.dimensions = [object()]
        return md

    monkeypatch.setattr(system_mod, "read_model_description", patched)
    sysd = _plant_arm(0.1)
    for spec in sysd["fmus"].values():
        spec["fmi_version"] = "3"
    msg = _errors(sysd)
    assert "arm.tau_act is of type Float32" in msg and "Float64, Int32, Boolean" in msg, msg
    assert "arm.tau_h is of type Float64[]" in msg, msg


@pytest.mark.parametrize("version, first", [("2", "fmi2FreeInstance"),
                                            ("3", "fmi3FreeInstance")])
def test_a_binary_without_an_fmi_function_is_named(test_fmus: dict, tmp_path: Path,
                                                   version: str, first: str) -> None:
    """The FMU's shared library replaced by one that exports only the instantiate function:
    the run stops before instantiating, naming the library and the first missing function."""
    import subprocess
    import zipfile

    entry = "fmi2Instantiate" if version == "2" else "fmi3InstantiateModelExchange"
    (tmp_path / "stub.c").write_text(f"void {entry}(void) {{}}\n")
    so = tmp_path / "MsLin.so"
    subprocess.run(["cc", "-shared", "-fPIC", "-o", str(so), str(tmp_path / "stub.c")],
                   check=True)
    src = test_fmus["MsLin" if version == "2" else "MsLin3"]
    platform = "linux64" if version == "2" else "x86_64-linux"
    broken = tmp_path / "MsLin.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == f"binaries/{platform}/MsLin.so":
                data = so.read_bytes()
            zout.writestr(item, data)
    sysd = {"system": {"stop": 0.1}, "fmus": {"P": {"path": str(broken)}},
            "record": {"variables": ["P.x"]}}
    with pytest.raises(MasterError) as err:
        simulate(build_system(sysd))
    assert "FMU 'P':" in str(err.value) and f"has no function {first}" in str(err.value), \
        str(err.value)


# ---------------------------------------------------------------------------------------
# the loader's errors


def _errors(sysd: dict[str, Any]) -> str:
    with pytest.raises(SystemDescriptionError) as err:
        build_system(sysd)
    return str(err.value)


def test_loader_errors_name_the_problem(test_fmus: dict) -> None:
    base = _plant_arm(0.1)
    bad = {**base, "fmus": {**base["fmus"], "x": {"model": "ExoskeletonPlnt"}}}
    assert "unknown FMU" in _errors(bad) and "ExoskeletonPlant" in _errors(bad)

    bad = {**base, "connections": [{"from": "plant.theta_pp", "to": "arm.theta_p"}]}
    assert "has no variable 'theta_pp'" in _errors(bad) and "theta_p" in _errors(bad)

    bad = {**base, "connections": [{"from": "arm.theta_p", "to": "plant.tau_act"}]}
    assert "causality mismatch: arm.theta_p is a input" in _errors(bad)

    bad = {**base, "connections": [{"from": "plant.pole_index", "to": "arm.tau_h"}]}
    assert "type mismatch: plant.pole_index is Integer, arm.tau_h is Real" in _errors(bad)

    bad = {**base, "connections": base["connections"] + [
        {"from": "plant.theta_m", "to": "arm.theta_p"}]}
    assert "arm.theta_p is already driven by connection from plant.theta_p" in _errors(bad)

    bad = {**base, "fmus": {**base["fmus"], "c": {"path": str(test_fmus["MsGain"]),
                                                  "kind": "CS"}}}
    assert "needs 'period'" in _errors(bad)

    bad = {**base, "fmus": {**base["fmus"],
                            "c1": {"path": str(test_fmus["MsGain"]), "kind": "CS",
                                   "period": 1e-3},
                            "c2": {"path": str(test_fmus["MsGain"]), "kind": "CS",
                                   "period": 2.5e-3}}}
    assert "incompatible sample periods: c2" in _errors(bad)

    bad = {**base, "fmus": {**base["fmus"],
                            "plant": {"model": "ExoskeletonPlant",
                                      "parameters": {"M_payload": True, "J_link": 1.0}}}}
    msg = _errors(bad)
    assert "M_payload: type mismatch" in msg and "J_link" in msg and "calculatedParameter" in msg


def test_algebraic_loop_lists_its_variables(test_fmus: dict) -> None:
    lin = str(test_fmus["MsLin"])
    sysd = {"system": {"stop": 1.0},
            "fmus": {"A": {"path": lin}, "B": {"path": lin}},
            "connections": [{"from": "A.y", "to": "B.u"}, {"from": "B.y", "to": "A.u"}]}
    msg = _errors(sysd)
    assert "algebraic loop" in msg
    for v in ("A.y", "B.u", "B.y", "A.u"):
        assert v in msg
    # through the states (x does not feed through from u) there is no loop
    sysd["connections"] = [{"from": "A.x", "to": "B.u"}, {"from": "B.y", "to": "A.u"}]
    build_system(sysd)
    # a sampled (CS) FMU in the loop holds its output: no loop either
    sysd["fmus"]["B"] = {"path": lin.replace("MsLin", "MsGain"), "kind": "CS", "period": 0.01}
    sysd["connections"] = [{"from": "A.y", "to": "B.meas"}, {"from": "B.u", "to": "A.u"}]
    build_system(sysd)


def test_cli_simulate_writes_results(tmp_path: Path) -> None:
    from orchestrator.cli import main
    from orchestrator.common.results import read_config

    system = Path(__file__).resolve().parents[1] / "examples" / "systems" / "plant_arm.toml"
    out = tmp_path / "run"
    assert main(["simulate", str(system), "--out", str(out), "--set", "system.stop=0.2",
                 "--set", "plant.M_payload=1.1"]) == 0
    import json

    doc = json.loads((out / "metrics.json").read_text())
    assert all(isinstance(v, (int, float)) for v in doc["metrics"].values())
    cfg = read_config(out / "plant_arm.parquet")
    assert cfg["fmus"]["plant"]["parameters"]["M_payload"] == 1.1
    assert len(cfg["fmus"]["plant"]["sha256"]) == 64 and cfg["stop"] == 0.2
    assert main(["simulate", str(system), "--set", "plant.nope=1"]) == 1


# ---------------------------------------------------------------------------------------
# signals and noise


def test_signal_shapes() -> None:
    p5 = signal_table({"type": "poly5", "delta": math.pi / 18, "start_time": 0.05,
                       "duration": 1.0}, 0.0, 2.0, 1e-4, "s")
    assert p5(0.05) == pytest.approx(0.0) and p5(1.05) == pytest.approx(math.pi / 18)
    assert p5(0.55) == pytest.approx(math.pi / 36, rel=1e-6)        # symmetric midpoint
    v = np.gradient(p5.v, p5.t)
    assert abs(v[np.searchsorted(p5.t, 0.05)]) < 1e-3                  # rest to rest
    # peak velocity of the quintic: 15/8 delta / T
    assert v.max() == pytest.approx(15 / 8 * math.pi / 18, rel=1e-4)

    ch = signal_table({"type": "chirp", "amplitude": 1.0, "f0": 0.1, "f1": 10.0,
                       "duration": 10.0, "method": "exponential"}, 0.0, 10.0, 1e-4, "c")
    # instantaneous frequency from the zero crossings near t = 5 s: f0 (f1/f0)^0.5 = 1 Hz
    t, x = ch.t, ch.v
    zc = t[1:][(np.sign(x[1:]) != np.sign(x[:-1]))]
    i = int(np.searchsorted(zc, 5.0))
    f_mid = 0.5 / (zc[i] - zc[i - 1])
    assert f_mid == pytest.approx(1.0, rel=0.15)   # (a linear sweep would give 5 Hz)
    lin = signal_table({"type": "chirp", "amplitude": 1.0, "f0": 1.0, "f1": 3.0,
                        "duration": 4.0}, 0.0, 4.0, 1e-4, "c")
    zc = lin.t[1:][(np.sign(lin.v[1:]) != np.sign(lin.v[:-1]))]
    assert len(zc) == pytest.approx(2 * (1.0 * 4 + 0.5 * 2.0 * 4), abs=2)   # 2 x cycles

    sine = signal_table({"type": "sine", "amplitude": 2.0, "omega": math.pi, "bias": 1.0},
                        0.0, 2.0, 1e-4, "s")
    assert sine(0.5) == pytest.approx(3.0, abs=1e-6)
    with pytest.raises(ValueError, match="unknown key 'frequncy'"):
        signal_table({"type": "sine", "amplitude": 1.0, "frequncy": 1.0}, 0, 1, 1e-3, "s")


def test_csv_signal(tmp_path: Path) -> None:
    (tmp_path / "rec.csv").write_text("time,tau\n0,0\n1,2\n2,2\n")
    tb = signal_table({"type": "csv", "file": "rec.csv", "column": "tau"}, 0.0, 2.0, 1e-3,
                      "s", tmp_path)
    assert tb(0.5) == pytest.approx(1.0) and tb(1.5) == pytest.approx(2.0)
    with pytest.raises(ValueError, match="no column 'torque'"):
        signal_table({"type": "csv", "file": "rec.csv", "column": "torque"}, 0, 2, 1e-3, "s",
                     tmp_path)


def test_noise_reproducible_with_variance_and_band_limit() -> None:
    spec = NoiseSpec(variance=0.06, cutoff=100.0, seed=7)          # Table 5.2, theta_p
    a = band_limited_noise(spec, 0.0, 20.0)
    b = band_limited_noise(spec, 0.0, 20.0)
    c = band_limited_noise(NoiseSpec(0.06, 100.0, seed=8), 0.0, 20.0)
    np.testing.assert_array_equal(a.v, b.v)
    assert not np.allclose(a.v, c.v)
    # variance: N = 20 s * 1000 Hz samples, ~4000 independent (2 fc T): 3 sigma ~ 7 %
    assert np.var(a.v) == pytest.approx(0.06, rel=0.07)
    assert abs(np.mean(a.v)) < 0.02
    # band limit: no power above the cut-off, white (flat) below it
    fs = 1.0 / (a.t[1] - a.t[0])
    spectrum = np.abs(np.fft.rfft(a.v)) ** 2
    f = np.fft.rfftfreq(len(a.v), 1.0 / fs)
    assert spectrum[f > 101.0].sum() < 1e-12 * spectrum.sum()
    low, high = spectrum[(f > 5) & (f < 45)].mean(), spectrum[(f > 55) & (f < 95)].mean()
    assert low == pytest.approx(high, rel=0.15)


def test_noise_reaches_the_fmu_input(test_fmus: dict) -> None:
    sysd = {
        "system": {"stop": 1.0, "output_interval": 1e-3, "seed": 3},
        "fmus": {"P": {"path": str(test_fmus["MsLin"]), "parameters": {"a": 5.0, "b": 1.0}}},
        "signals": [{"to": "P.u", "type": "constant", "value": 0.5}],
        "noise": [{"to": "P.u", "variance": 0.2, "cutoff": 100.0}],
        "record": {"variables": ["P.u"]},
    }
    system = build_system(sysd)
    res = simulate(system)
    table = system.noise[0][1]
    np.testing.assert_allclose(res["P.u"], 0.5 + table(res.time), atol=1e-12)
    again = simulate(build_system(sysd))
    np.testing.assert_array_equal(res["P.u"], again["P.u"])
