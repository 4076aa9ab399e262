"""The Modelica Association's Reference FMUs through the native master (issue 14).

Every Reference FMU in the shared fixtures (``../shared/fixtures/reference-fmus``, README
there) runs in every interface it offers (FMI 2.0 and 3.0, Model Exchange and
Co-Simulation) from a system description with one FMU, and its result is checked against
the model's closed form or invariant, not against this master's own output:

- Dahlquist x' = -k x: ME against exp(-k t); CS (the FMU's forward Euler at its own step h)
  against the Euler closed form (1 - k h)^n and, within Euler's error, exp(-k t);
- BouncingBall: the height never below 0; between bounces the energy g h + v^2 / 2 is
  constant and each bounce keeps e^2 of it (the apex heights shrink by e^2), until the ball
  rests;
- VanDerPol (mu = 1): the limit cycle's amplitude 2.0086 and period 6.6633 (Hairer, Norsett,
  Wanner, Solving ODEs I, section I.16);
- Stair: the counter is floor(t) + 1 (it starts at 1), and the FMU asks to terminate when it
  reaches 10: the run ends at t = 9 with its results and the reason;
- Feedthrough: the Float64, Int32 and Boolean outputs equal the inputs the signals drive;
  the types the master does not exchange are refused by name;
- Resource: the output is the first character of the FMU's ``resources/y.txt``;
- Roberts: the mass balance y1 + y2 + y3 = 1 and the values at t = 0.4 and 40 of the
  literature (Hairer and Wanner, Solving ODEs II, section IV.10; SUNDIALS' cvRoberts_dns);
- StateSpace: y = C x + D u with x(t) = e^(A t) x0 + A^-1 (e^(A t) - I) B u for the matrices
  set in the system (arrays by element), against scipy's matrix exponential;
- Clocks: refused when the system loads, naming its clocks.

Co-Simulation runs read the outputs the FMI way (``cs_outputs = "step_end"``: the values after
DoStep(t, h) are those at t + h); one test checks the master's default convention for
sampled controllers on Dahlquist. The fixtures are used by path (copied into the test's
temporary directory); when the folder is missing the tests fail and say where they looked.

Failures (item 3 of the issue): a test FMU built with codegen whose derivatives are NaN after
t = 0.5 fails in fmi2DoStep / fmi3DoStep (CS) or in the derivative call (ME); the run keeps
its rows before 0.5, the message names the FMU, the FMI function by its version's name and
the reason, and ``exo simulate`` writes the results with status "failed" and exits 1.
"""

from __future__ import annotations

import itertools
import json
import math
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from orchestrator.common.paths import REPO_ROOT
from orchestrator.common.results import read_config, read_run
from orchestrator.cosim.master import MasterError, Result, simulate
from orchestrator.cosim.system import SystemDescriptionError, build_system, load_system
from tests.project_data import REFERENCE_FMUS_MISSING, reference_fmus


@pytest.fixture(scope="module")
def reference_dir() -> Path:
    found = reference_fmus()
    if found is None or not found.is_dir():
        if os.environ.get("EXO_REQUIRE_REFERENCE_FMUS"):
            pytest.fail(REFERENCE_FMUS_MISSING)
        pytest.skip(REFERENCE_FMUS_MISSING)
    return found


def _fmu(reference_dir: Path, tmp_path: Path, version: str, model: str) -> Path:
    src = reference_dir / f"fmi{version}" / f"{model}.fmu"
    if not src.is_file():
        pytest.fail(f"Reference FMU {src} is missing from the fixtures")
    dst = tmp_path / f"fmi{version}_{model}.fmu"
    shutil.copyfile(src, dst)
    return dst


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return "{ " + ", ".join(f"{json.dumps(k)} = {_toml(v)}" for k, v in value.items()) + " }"


def _run(fmu: Path, kind: str, stop: float, dt: float, record: list[str],
         period: float | None = None, parameters: dict[str, Any] | None = None,
         **system: Any) -> Result:
    """A system file with the one FMU (beside it, by relative path), loaded and run."""
    lines = ["[system]", f"stop = {_toml(stop)}", f"output_interval = {_toml(dt)}",
             *(f"{k} = {_toml(v)}" for k, v in system.items()),
             "", "[fmus.m]", f"path = {_toml(fmu.name)}", f"kind = {_toml(kind)}",
             f"parameters = {_toml(dict(parameters or {}))}"]
    if kind == "CS":
        lines += [f"period = {_toml(period or dt)}", 'cs_outputs = "step_end"']
    lines += ["", "[record]", f"variables = {_toml([f'm.{r}' for r in record])}"]
    path = fmu.with_name(f"{fmu.stem}_{kind}.toml")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return simulate(load_system(path))


BOTH = [("2", "ME"), ("2", "CS"), ("3", "ME"), ("3", "CS")]
IDS = ["fmi2-ME", "fmi2-CS", "fmi3-ME", "fmi3-CS"]


def test_the_fixtures_hold_what_the_readme_lists(reference_dir: Path) -> None:
    """The 15 FMUs these tests run are there (a fixture folder missing some fails here)."""
    for version, models in (("2", ["BouncingBall", "Dahlquist", "Feedthrough", "Resource",
                                   "Stair", "VanDerPol"]),
                            ("3", ["BouncingBall", "Clocks", "Dahlquist", "Feedthrough",
                                   "Resource", "Roberts", "Stair", "StateSpace",
                                   "VanDerPol"])):
        missing = [m for m in models if not (reference_dir / f"fmi{version}" /
                                             f"{m}.fmu").is_file()]
        assert not missing, f"{reference_dir}/fmi{version} lacks {missing}"


# ---- Dahlquist ------------------------------------------------------------------------


@pytest.mark.parametrize("version, kind", BOTH, ids=IDS)
def test_dahlquist_follows_its_closed_form(reference_dir: Path, tmp_path: Path, version: str,
                                           kind: str) -> None:
    k, h = 0.7, 0.1                   # h: the CS FMU's fixed Euler step (DefaultExperiment)
    fmu = _fmu(reference_dir, tmp_path, version, "Dahlquist")
    res = _run(fmu, kind, 10.0, h, ["x"], parameters={"k": k}, rtol=1e-10, atol=1e-12)
    assert res.status == "completed" and len(res.time) == 101
    np.testing.assert_allclose(res.time[-1], 10.0)
    x = res["m.x"]
    if kind == "ME":
        np.testing.assert_allclose(x, np.exp(-k * res.time), rtol=1e-7, atol=1e-10)
    else:
        n = np.arange(len(res.time))
        np.testing.assert_allclose(x, (1.0 - k * h) ** n, rtol=1e-12)
        # forward Euler's global error on x' = -k x, e^(-k t) - (1 - k h)^n, leads with
        # (k^2 h / 2) t e^(-k t), whose largest value is k h / (2 e): within twice that
        assert np.max(np.abs(x - np.exp(-k * res.time))) < h * k / math.e


def test_dahlquist_cs_sampled_convention_holds_the_step_end_from_the_sample(
        reference_dir: Path, tmp_path: Path) -> None:
    """The master's default for CS FMUs (cs_outputs = "sample", the sampled controller's
    convention): the outputs after DoStep(t, h) are recorded from t, so row n holds the Euler
    value of step n + 1; the last row, at the stop time, where no step is taken, holds the
    value the FMU has there."""
    fmu = _fmu(reference_dir, tmp_path, "3", "Dahlquist")
    sysd = {"system": {"stop": 1.0, "output_interval": 0.1},
            "fmus": {"m": {"path": str(fmu), "kind": "CS", "period": 0.1}},
            "record": {"variables": ["m.x"]}}
    res = simulate(build_system(sysd))
    n = np.arange(len(res.time))
    expected = 0.9 ** np.minimum(n + 1, 10)
    np.testing.assert_allclose(res["m.x"], expected, rtol=1e-12)
    assert res.stats["cs_steps"] == 10           # DoStep at 0, 0.1, ..., 0.9: none at 1.0


# ---- BouncingBall ---------------------------------------------------------------------


def _bounces(v: np.ndarray) -> list[int]:
    """Row indices after a bounce: in flight v' = -g, so v grows only at a bounce."""
    return [int(i) + 1 for i in np.flatnonzero(np.diff(v) > 1e-9)]


@pytest.mark.parametrize("version, kind", BOTH, ids=IDS)
def test_bouncing_ball_stays_above_ground_and_loses_e_squared_per_bounce(
        reference_dir: Path, tmp_path: Path, version: str, kind: str) -> None:
    e, g = 0.8, 9.81
    fmu = _fmu(reference_dir, tmp_path, version, "BouncingBall")
    res = _run(fmu, kind, 5.0, 1e-3, ["h", "v"], parameters={"e": e}, rtol=1e-10,
               atol=1e-12)
    h, v = res["m.h"], res["m.v"]
    assert res.status == "completed" and h.min() >= 0.0, h.min()
    cuts = [0, *_bounces(v), len(h)]
    assert len(cuts) - 2 >= 6, cuts                     # it bounced (and came to rest)
    energy = g * h + 0.5 * v ** 2                        # g h + v^2 / 2, per segment
    apex = []
    for a, b in itertools.pairwise(cuts):
        seg = energy[a:b]
        if kind == "ME":                                 # exact between the bounces
            np.testing.assert_allclose(seg, seg[0], rtol=1e-6)
        apex.append(float(np.max(h[a:b])))
    ratios = np.array(apex[1:5]) / np.array(apex[:4])
    # ME: the apex is sampled at 1 ms (v = 0 there to within g * 0.5 ms); CS: the FMU's own
    # forward Euler at 1 ms and its bounce at the first step below ground
    np.testing.assert_allclose(ratios, e ** 2, rtol=1e-4 if kind == "ME" else 0.03)
    assert h[-1] < 1e-9 and abs(v[-1]) < 1e-9               # at rest on the ground


# ---- VanDerPol ------------------------------------------------------------------------

VDP_AMPLITUDE, VDP_PERIOD = 2.00861986, 6.66328686   # mu = 1 (Hairer, Norsett, Wanner I.16)


@pytest.mark.parametrize("version, kind", BOTH, ids=IDS)
def test_van_der_pol_reaches_its_limit_cycle(reference_dir: Path, tmp_path: Path,
                                             version: str, kind: str) -> None:
    fmu = _fmu(reference_dir, tmp_path, version, "VanDerPol")
    res = _run(fmu, kind, 40.0, 1e-2, ["x0", "x1"], rtol=1e-10, atol=1e-12)
    t, x = res.time, res["m.x0"]
    late = t > 20.0
    tol = 2e-3 if kind == "ME" else 0.02                 # CS: Euler at 10 ms
    assert abs(np.max(np.abs(x[late])) - VDP_AMPLITUDE) < tol * VDP_AMPLITUDE
    # period from the upward zero crossings (linear interpolation between rows)
    i = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0) & late[1:])
    tc = t[i] - x[i] * (t[i + 1] - t[i]) / (x[i + 1] - x[i])
    np.testing.assert_allclose(np.diff(tc), VDP_PERIOD, rtol=1e-4 if kind == "ME" else 0.02)


# ---- Stair ----------------------------------------------------------------------------


@pytest.mark.parametrize("version, kind", BOTH, ids=IDS)
def test_stair_counts_seconds_and_ends_the_run_when_it_asks_to(
        reference_dir: Path, tmp_path: Path, version: str, kind: str) -> None:
    fmu = _fmu(reference_dir, tmp_path, version, "Stair")
    res = _run(fmu, kind, 12.0, 0.2, ["counter"])        # 0.2 s: the CS FMU's fixed step
    nominal = np.round(res.time, 9)
    np.testing.assert_array_equal(res["m.counter"], np.floor(nominal) + 1)
    # the counter reaches 10 at t = 9 and the FMU asks to terminate: the run ends there
    assert res.status == "terminated" and res.end_time == pytest.approx(9.0)
    assert res.time[-1] == pytest.approx(9.0) and res["m.counter"][-1] == 10
    how = {("2", "ME"): "fmi2NewDiscreteStates: terminateSimulation = true",
           ("3", "ME"): "fmi3UpdateDiscreteStates: terminateSimulation = true",
           ("2", "CS"): "fmi2DoStep(t = 8.8, h = 0.2) returned fmi2Discard, "
                        "fmi2GetBooleanStatus(fmi2Terminated) = true",
           ("3", "CS"): "fmi3DoStep(t = 8.8, h = 0.2): terminateSimulation = true"}
    assert res.stop_reason == (f"FMU 'm' asked to terminate the simulation at t = 9 "
                               f"({how[(version, kind)]})"), res.stop_reason


@pytest.mark.parametrize("version", ["2", "3"])
def test_a_terminating_cs_fmu_ends_the_model_exchange_integration_there(
        reference_dir: Path, tmp_path: Path, version: str) -> None:
    """VanDerPol (ME) beside Stair (CS): when Stair asks to terminate at t = 9 the joint run
    ends at 9, the ME states integrated up to it (ros23: CS FMUs sample ME ones)."""
    vdp = _fmu(reference_dir, tmp_path, version, "VanDerPol")
    stair = _fmu(reference_dir, tmp_path, version, "Stair")
    sysd = {"system": {"stop": 12.0, "output_interval": 0.1, "rtol": 1e-8, "atol": 1e-10},
            "fmus": {"v": {"path": str(vdp)},
                     "s": {"path": str(stair), "kind": "CS", "period": 0.2,
                           "cs_outputs": "step_end"}},
            "record": {"variables": ["v.x0", "s.counter"]}}
    res = simulate(build_system(sysd))
    assert res.status == "terminated" and res.end_time == pytest.approx(9.0)
    assert len(res.time) == 91 and res["s.counter"][-1] == 10
    alone = _run(vdp, "ME", 9.0, 0.1, ["x0"], rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(res["v.x0"], alone["m.x0"], atol=1e-5)


def _write_system(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path


def test_exo_simulate_ends_gracefully_when_the_fmu_terminates(reference_dir: Path,
                                                              tmp_path: Path) -> None:
    """Through `exo simulate` and a system file: exit 0, all rows up to t = 9, the reason in
    the Parquet metadata and metrics.json."""
    from orchestrator.cli import main

    fmu = _fmu(reference_dir, tmp_path, "3", "Stair")
    system = _write_system(tmp_path / "stair.toml", f"""
[system]
name = "stair"
stop = 12.0
output_interval = 0.5

[fmus.stair]
path = "{fmu.name}"
kind = "CS"
period = 0.2
cs_outputs = "step_end"

[record]
variables = ["stair.counter"]
""")
    out = tmp_path / "run"
    assert main(["simulate", str(system), "--out", str(out)]) == 0
    import pyarrow.parquet as pq

    table = pq.read_table(out / "stair.parquet")
    assert table.column("time").to_pylist()[-1] == 9.0 and table.num_rows == 19
    run = read_run(out / "stair.parquet")
    assert run is not None and run["status"] == "terminated" and run["end_time"] == 9.0
    assert "FMU 'stair' asked to terminate the simulation at t = 9 (fmi3DoStep" in \
        run["stop_reason"]
    assert read_config(out / "stair.parquet")["run"] == run
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "terminated" and doc["stop_reason"] == run["stop_reason"]


# ---- Feedthrough ----------------------------------------------------------------------

FT_SIGNALS = [
    {"to": "ft.Float64_continuous_input", "type": "sine", "amplitude": 1.5, "frequency": 0.7},
    {"to": "ft.Float64_discrete_input", "type": "step", "time": 0.55, "initial": -1.0,
     "final": 2.5},
    {"to": "ft.Int32_input", "type": "step", "time": 1.05, "initial": 3, "final": -7},
    {"to": "ft.Boolean_input", "type": "step", "time": 0.35, "initial": 0, "final": 1},
]
FT_PAIRS = [("Float64_continuous_input", "Float64_continuous_output"),
            ("Float64_discrete_input", "Float64_discrete_output"),
            ("Int32_input", "Int32_output"), ("Boolean_input", "Boolean_output")]


@pytest.mark.parametrize("version, kind", BOTH, ids=IDS)
def test_feedthrough_outputs_equal_its_inputs(reference_dir: Path, tmp_path: Path,
                                              version: str, kind: str) -> None:
    fmu = _fmu(reference_dir, tmp_path, version, "Feedthrough")
    spec: dict[str, Any] = {"path": str(fmu), "kind": kind,
                            "parameters": {"Float64_fixed_parameter": 4.25}}
    if kind == "CS":
        spec.update(period=0.1, cs_outputs="step_end")
    signals = [dict(s) for s in FT_SIGNALS]   # the same names in both versions' files
    sysd = {"system": {"stop": 2.0, "output_interval": 0.1},
            "fmus": {"ft": spec}, "signals": signals,
            "record": {"variables": [f"ft.{n}" for pair in FT_PAIRS for n in pair]
                       + ["ft.Float64_fixed_parameter"]}}
    res = simulate(build_system(sysd))
    t = res.time
    expected = {
        "Float64_continuous_input": 1.5 * np.sin(2 * np.pi * 0.7 * t),
        "Float64_discrete_input": np.where(t >= 0.55, 2.5, -1.0),
        "Int32_input": np.where(t >= 1.05, -7, 3),
        "Boolean_input": np.where(t >= 0.35, 1, 0),
    }
    for i, o in FT_PAIRS:
        np.testing.assert_allclose(res[f"ft.{i}"], expected[i], atol=1e-12, err_msg=i)
        np.testing.assert_array_equal(res[f"ft.{o}"], res[f"ft.{i}"], err_msg=o)
    assert np.all(res["ft.Float64_fixed_parameter"] == 4.25)


def _load_errors(sysd: dict[str, Any]) -> str:
    with pytest.raises(SystemDescriptionError) as err:
        build_system(sysd)
    return str(err.value)


def test_types_the_master_does_not_exchange_are_refused_by_name(reference_dir: Path,
                                                                 tmp_path: Path) -> None:
    """String and Binary (and the other FMI 3.0 types) cannot be connected, recorded or set;
    left alone, the FMU runs (test above) with its own start values."""
    fmu3 = _fmu(reference_dir, tmp_path, "3", "Feedthrough")
    fmu2 = _fmu(reference_dir, tmp_path, "2", "Feedthrough")
    sysd = {"system": {"stop": 1.0},
            "fmus": {"a": {"path": str(fmu3)}, "b": {"path": str(fmu3)},
                     "c": {"path": str(fmu2)}},
            "connections": [{"from": "a.String_output", "to": "b.String_input"},
                            {"from": "a.Binary_output", "to": "b.Binary_input"}],
            "record": {"variables": ["a.Float32_continuous_output", "c.String_output",
                                     "a.UInt64_output"]}}
    msg = _load_errors(sysd)
    tail = ("the native master exchanges scalar Real, Integer and Boolean variables (FMI 3.0: "
            "Float64, Int32, Boolean)")
    for text in (
        (f"connections[0]: a.String_output is of type String; {tail}; String values are not "
         "passed or recorded\n"),
        (f"connections[0]: b.String_input is of type String; {tail}; String values are not "
         "passed or recorded (left unconnected, the input keeps its start value)"),
        (f"connections[1]: a.Binary_output is of type Binary; {tail}; Binary values are not "
         "passed or recorded\n"),
        f"record.variables[0]: a.Float32_continuous_output is of type Float32; {tail}",
        f"record.variables[1]: c.String_output is of type String; {tail}",
        f"record.variables[2]: a.UInt64_output is of type UInt64; {tail}",
    ):
        assert text in msg, msg
    msg = _load_errors({"system": {"stop": 1.0},
                        "fmus": {"a": {"path": str(fmu3),
                                       "parameters": {"String_input": "hello"}}}})
    assert "fmus.a.parameters.String_input: type mismatch: type String is not supported" \
        in msg, msg


# ---- Resource -------------------------------------------------------------------------


@pytest.mark.parametrize("version, kind", BOTH, ids=IDS)
def test_resource_output_is_the_value_in_its_resource_file(reference_dir: Path,
                                                           tmp_path: Path, version: str,
                                                           kind: str) -> None:
    fmu = _fmu(reference_dir, tmp_path, version, "Resource")
    with zipfile.ZipFile(fmu) as zf:
        first = zf.read("resources/y.txt")[0]          # the model reads its first character
    res = _run(fmu, kind, 1.0, 0.1, ["y"], period=1.0 if kind == "CS" else None)
    assert res.status == "completed" and len(res.time) == 11
    np.testing.assert_array_equal(res["m.y"], first)
    assert first == ord("a")


# ---- Roberts (FMI 3.0) ----------------------------------------------------------------

# Robertson's problem at t = 0.4 and 40 (Hairer & Wanner II, IV.10; SUNDIALS cvRoberts_dns)
ROBERTS = {0.4: (9.8517e-01, 3.3864e-05, 1.4794e-02), 40.0: (7.1583e-01, 9.1855e-06, 2.8416e-01)}


@pytest.mark.parametrize("kind", ["ME", "CS"])
def test_roberts_keeps_its_mass_balance_and_matches_the_literature(
        reference_dir: Path, tmp_path: Path, kind: str) -> None:
    fmu = _fmu(reference_dir, tmp_path, "3", "Roberts")
    # CS: the FMU's forward Euler at its fixed 1 us step, 400 000 steps to t = 0.4
    stop, dt = (40.0, 0.1) if kind == "ME" else (0.4, 0.01)
    res = _run(fmu, kind, stop, dt, ["y1", "y2", "y3"], rtol=1e-8, atol=1e-10)
    total = res["m.y1"] + res["m.y2"] + res["m.y3"]
    np.testing.assert_allclose(total, 1.0, atol=1e-12)
    assert np.all(res["m.y2"] >= 0.0)
    for t_ref, ys in ROBERTS.items():
        if t_ref > stop:
            continue
        k = int(np.argmin(np.abs(res.time - t_ref)))
        for name, y in zip(("m.y1", "m.y2", "m.y3"), ys, strict=True):
            np.testing.assert_allclose(res[name][k], y, rtol=2e-4, err_msg=f"{name}({t_ref})")


# ---- StateSpace (FMI 3.0 arrays) ------------------------------------------------------

SS_A = [[-1.0, 2.0, 0.0], [-2.0, -1.0, 0.0], [0.5, 0.0, -3.0]]
SS_B = [[1.0, 0.0, 0.5], [0.0, 2.0, 0.0], [0.0, 0.0, 1.0]]
SS_C = [[1.0, 1.0, 0.0], [0.0, -1.0, 2.0], [3.0, 0.0, 0.0]]
SS_D = [[0.0, 0.0, 0.0], [0.5, 0.0, 0.0], [0.0, 0.0, -1.0]]
# The Reference StateSpace starts its states at 0 whatever x0 says (its setStartValues copies
# x0 into x and then sets x = 0; sources/model.c in the FMU), so x0 = 0 in the closed form.


def _state_space_reference(t: np.ndarray, u: np.ndarray) -> np.ndarray:
    a, b, c, d = (np.array(m) for m in (SS_A, SS_B, SS_C, SS_D))
    x0 = np.zeros(3)
    ys = []
    for tk in t:
        eat = scipy.linalg.expm(a * tk)
        x = eat @ x0 + np.linalg.solve(a, (eat - np.eye(3)) @ (b @ u))
        ys.append(c @ x + d @ u)
    return np.array(ys)


@pytest.mark.parametrize("kind", ["ME", "CS"])
def test_state_space_matrices_set_by_element_and_whole(reference_dir: Path, tmp_path: Path,
                                                       kind: str) -> None:
    """A, B (flat), C set as whole arrays, D and u by element: y against the closed form."""
    fmu = _fmu(reference_dir, tmp_path, "3", "StateSpace")
    params: dict[str, Any] = {"A": SS_A, "B": [x for row in SS_B for x in row], "C": SS_C,
                              "u[1]": 0.5, "u[2]": -1.0, "u[3]": 2.0}
    params.update({f"D[{i + 1},{j + 1}]": SS_D[i][j] for i in range(3) for j in range(3)})
    res = _run(fmu, kind, 2.0, 1e-3 if kind == "CS" else 0.05, ["y[1]", "y[2]", "y[3]"],
               parameters=params, rtol=1e-10, atol=1e-12)
    ref = _state_space_reference(res.time, np.array([0.5, -1.0, 2.0]))
    got = np.column_stack([res[f"m.y[{i}]"] for i in (1, 2, 3)])
    # CS: the FMU's forward Euler at 1 ms
    np.testing.assert_allclose(got, ref, atol=1e-7 if kind == "ME" else 5e-3)
    assert np.ptp(got[:, 0]) > 0.5


def test_state_space_elements_connect_to_other_fmus(reference_dir: Path,
                                                    tmp_path: Path) -> None:
    """An array element output drives another FMU's input; a signal drives an element of an
    array input; a whole array, a structural parameter and a wrong-size value are refused."""
    ss = _fmu(reference_dir, tmp_path, "3", "StateSpace")
    ft = _fmu(reference_dir, tmp_path, "3", "Feedthrough")
    sysd = {"system": {"stop": 1.0, "output_interval": 0.01, "rtol": 1e-10, "atol": 1e-12},
            "fmus": {"ss": {"path": str(ss), "parameters": {"A": SS_A, "B": SS_B,
                                                            "C": SS_C, "D": SS_D}},
                     "ft": {"path": str(ft)}},
            "connections": [{"from": "ss.y[3]", "to": "ft.Float64_continuous_input"}],
            "signals": [{"to": "ss.u[1]", "type": "constant", "value": 0.5},
                        {"to": "ss.u[2]", "type": "constant", "value": -1.0},
                        {"to": "ss.u[3]", "type": "constant", "value": 2.0}],
            "record": {"variables": ["ss.y[3]", "ft.Float64_continuous_output"]}}
    res = simulate(build_system(sysd))
    ref = _state_space_reference(res.time, np.array([0.5, -1.0, 2.0]))
    np.testing.assert_allclose(res["ss.y[3]"], ref[:, 2], atol=1e-7)
    np.testing.assert_array_equal(res["ft.Float64_continuous_output"], res["ss.y[3]"])

    bad = {**sysd, "connections": [{"from": "ss.y", "to": "ft.Float64_continuous_input"}],
           "fmus": {"ss": {"path": str(ss), "parameters": {"n": 2, "A": [1.0, 2.0]}},
                    "ft": {"path": str(ft)}}}
    msg = _load_errors(bad)
    assert ("connections[0]: ss.y is of type Float64[]; the native master exchanges scalar "
            "Real, Integer and Boolean variables (FMI 3.0: Float64, Int32, Boolean) and the "
            "elements of Float64 arrays: name an element (y[1], ...)") in msg, msg
    assert ("fmus.ss.parameters.n: 'n' is a structural parameter (it sizes A, B, C, x0, x, "
            "der(x)); the master keeps structural parameters at their start values (it does "
            "not use configuration mode)") in msg, msg
    assert ("fmus.ss.parameters.A: type mismatch: A is a 3x3 Float64 array: give 9 numbers "
            "(a nested or flat list, row-major) or set its elements (A[1,1], ...)") in msg, msg


# ---- Clocks (FMI 3.0): refused ----------------------------------------------------------


@pytest.mark.parametrize("kind", ["ME", "CS"])
def test_clocked_fmus_are_refused_when_the_system_loads(reference_dir: Path, tmp_path: Path,
                                                        kind: str) -> None:
    fmu = _fmu(reference_dir, tmp_path, "3", "Clocks")
    msg = _load_errors({"system": {"stop": 1.0},
                        "fmus": {"clk": {"path": str(fmu), "kind": kind,
                                         **({"period": 1.0} if kind == "CS" else {})}}})
    assert (f"fmus.clk: {fmu.resolve()} has FMI 3.0 clocks (inClock1, inClock2, inClock3, "
            "outClock; it offers Scheduled Execution): the native master does not run "
            "clocked FMUs (Scheduled Execution, clocked Co-Simulation or Model "
            "Exchange)") in msg, msg


# ---- the stop time --------------------------------------------------------------------


@pytest.mark.parametrize("version", ["2", "3"])
def test_the_last_step_is_shortened_to_land_on_the_stop_time(reference_dir: Path,
                                                             tmp_path: Path,
                                                             version: str) -> None:
    """Stop 1.05 with period 0.1: DoStep to 1.0, then one of 0.05 (the Reference FMUs refuse
    any step past the stop time they were given)."""
    fmu = _fmu(reference_dir, tmp_path, version, "VanDerPol")
    res = _run(fmu, "CS", 1.05, 0.05, ["x0"], period=0.1)
    assert res.status == "completed" and res.end_time == pytest.approx(1.05)
    assert res.time[-1] == pytest.approx(1.05) and res.stats["cs_steps"] == 11


def test_a_fixed_step_fmu_ends_the_run_before_the_stop_time_and_says_so(
        reference_dir: Path, tmp_path: Path) -> None:
    """An FMU that cannot change its communication step (the Dahlquist FMU with
    canHandleVariableCommunicationStepSize = false in its model description)."""
    src = _fmu(reference_dir, tmp_path, "2", "Dahlquist")
    fixed = tmp_path / "DahlquistFixed.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(fixed, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item.filename)
            if item.filename == "modelDescription.xml":
                data = data.replace(b'canHandleVariableCommunicationStepSize="true"',
                                    b'canHandleVariableCommunicationStepSize="false"')
                assert b'canHandleVariableCommunicationStepSize="false"' in data
            zout.writestr(item, data)
    res = _run(fixed, "CS", 1.05, 0.05, ["x"], period=0.1)
    assert res.status == "stopped_early" and res.time[-1] == pytest.approx(1.0)
    assert res.stop_reason == (
        "FMU 'm' steps only by its fixed communication step of 0.1 s "
        "(canHandleVariableCommunicationStepSize = false) and cannot take a shorter last step "
        "to the stop time 1.05 s: the run ends at t = 1, its last communication point before "
        "it"), res.stop_reason
    np.testing.assert_allclose(res["m.x"][-1], 0.9 ** 10, rtol=1e-12)


# ---- failures keep their results (issue 14, item 3) -------------------------------------

FAIL_C = r"""
#include <math.h>
#include "model_vars.h"

void model_initialize(ModelData *m) { (void)m; }

int model_validate(const ModelData *m, char *msg, size_t len)
{
    (void)m; (void)msg; (void)len;
    return 0;
}

/* x' = -x, and derivatives that are not numbers after t_fail */
void model_evaluate(ModelData *m)
{
    m->r[R_der_x] = m->time > m->r[R_t_fail] ? (double)NAN : -m->r[R_x];
}

bool model_event_update(ModelData *m)
{
    model_evaluate(m);
    return false;
}
"""


@pytest.fixture(scope="module")
def failing_fmus(build_test_fmus) -> dict[str, Path]:
    from tests.models import manifest_text, real_var

    manifest = manifest_text(
        {"name": "FailsAt", "description": "x' = -x until t_fail (test)",
         "sources": ["model.c"]}, [
            real_var("x", "output", "state x", start=1.0, state=True),
            real_var("der_x", "local", "dx/dt (NaN after t_fail)", derivative_of="x"),
            real_var("t_fail", "parameter", "time after which the derivative is NaN",
                     variability="fixed", start=0.5),
        ])
    fmus = build_test_fmus("failing_fmu", {"FailsAt": {"model.c": FAIL_C,
                                                       "manifest.toml": manifest}})
    return fmus["FailsAt"]


# CS: the FMU's own integrator fails inside the step from 0.5; ME: the derivative call returns
# NaN (with status OK), CVODE's next state has NaN in it and the FMU refuses that state
FAILED_CALL = {("2", "CS"): "fmi2DoStep", ("3", "CS"): "fmi3DoStep",
               ("2", "ME"): "fmi2SetContinuousStates", ("3", "ME"): "fmi3SetContinuousStates"}
FMU_REASON = {"CS": "DoStep: integration failed at t = 0.5 (step size below minimum)",
              "ME": "SetContinuousStates: state x = nan is not a finite number"}


@pytest.mark.parametrize("version, kind", BOTH, ids=IDS)
def test_a_failing_fmu_keeps_the_rows_before_the_failure(failing_fmus: dict[str, Path],
                                                         version: str, kind: str) -> None:
    spec: dict[str, Any] = {"path": str(failing_fmus[version]), "kind": kind}
    if kind == "CS":
        spec.update(period=0.1, cs_outputs="step_end")
    sysd = {"system": {"name": "fails", "stop": 1.0,
                       "output_interval": 0.1 if kind == "CS" else 0.05,
                       "rtol": 1e-9, "atol": 1e-12},
            "fmus": {"p": spec}, "record": {"variables": ["p.x"]}}
    with pytest.raises(MasterError) as err:
        simulate(build_system(sysd))
    msg, exc = str(err.value), err.value
    call = FAILED_CALL[(version, kind)]
    status = f"fmi{version}Error (the call failed)"
    if kind == "CS":
        assert msg.startswith(f"system 'fails': FMU 'p': {call} failed at t = 0.5 with "
                              f"{status}; the FMU's message: p: "), msg
        assert exc.time == 0.5
    else:   # CVODE evaluates the derivatives somewhere in its step past 0.5
        assert f"FMU 'p': {call} failed at t = " in msg and status in msg, msg
        assert exc.time is not None and 0.5 <= exc.time < 0.6, exc.time
    assert FMU_REASON[kind] in msg, msg                  # the FMU's own reason
    for c_text in ("f->", "api.", "(f->c", "returned status"):
        assert c_text not in msg, msg
    other = "fmi3" if version == "2" else "fmi2"
    assert other not in msg, msg
    res = exc.result
    assert res is not None and res.status == "failed" and res.end_time == exc.time
    assert len(res.time) >= 5 and res.time[-1] < exc.time
    np.testing.assert_allclose(res["p.x"], np.exp(-res.time),
                               rtol=1e-6 if kind == "ME" else 1e-5)


def test_exo_simulate_writes_the_failed_run_and_exits_non_zero(
        failing_fmus: dict[str, Path], tmp_path: Path) -> None:
    """`exo simulate` (the installed command, a separate process) on a system whose FMU
    fails at t = 0.5: exit status 1, the message on stderr, the rows before the failure in
    the Parquet file with the error and the failure time in its metadata, metrics.json with
    status failed."""
    import pyarrow.parquet as pq

    fmu = tmp_path / "FailsAt.fmu"
    shutil.copyfile(failing_fmus["3"], fmu)
    system = _write_system(tmp_path / "fails.toml", """
[system]
name = "fails"
stop = 1.0
output_interval = 0.1

[fmus.p]
path = "FailsAt.fmu"
kind = "CS"
period = 0.1
cs_outputs = "step_end"

[record]
variables = ["p.x"]
""")
    out = tmp_path / "run"
    exo = Path(sys.executable).with_name("exo")
    cmd = [str(exo)] if exo.is_file() else [sys.executable, "-m", "orchestrator.cli"]
    proc = subprocess.run([*cmd, "simulate", str(system), "--out", str(out)],
                          capture_output=True, text=True, check=False, cwd=tmp_path)
    assert proc.returncode == 1, proc.stderr
    assert "FMU 'p': fmi3DoStep failed at t = 0.5 with fmi3Error" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    table = pq.read_table(out / "fails.parquet")
    t = np.array(table.column("time").to_pylist())
    assert len(t) == 5 and t[-1] == pytest.approx(0.4)   # DoStep(0.5, 0.1) failed
    np.testing.assert_allclose(table.column("p.x").to_pylist(), np.exp(-t), rtol=1e-5)
    run = read_run(out / "fails.parquet")
    assert run is not None and run["status"] == "failed" and run["failure_time"] == 0.5
    assert run["error"].startswith("system 'fails': FMU 'p': fmi3DoStep failed at t = 0.5")
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["status"] == "failed" and doc["failure_time"] == 0.5
    assert doc["error"] == run["error"] and doc["config"]["run"] == run
    assert (out / "fails.csv").is_file()
    assert str(REPO_ROOT) not in doc["error"]            # no C source location either
