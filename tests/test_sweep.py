"""Sweeps (orchestrator/sweeps/sweep.py): axes and sampling, local pool vs Dask LocalCluster, failed runs
recorded, a sweep killed mid-way and rerun completes with no duplicate and no missing row, and
a real system sweep through the co-simulation master."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from orchestrator.common.paths import REPO_ROOT
from orchestrator.sweeps import sweep as sw

EXO = Path(sys.executable).parent / "exo"


# ---- targets (module-level so that worker processes can import them) --------------------

def quadratic(params: dict) -> dict:
    """A closed-form 'simulation': metrics the test recomputes itself."""
    x, y = float(params["x"]), float(params.get("y", 0.0))
    if params.get("fail_at") is not None and x == params["fail_at"]:
        raise RuntimeError(f"diverged at x = {x}")
    delay = float(os.environ.get("EXO_TEST_SWEEP_DELAY", "0"))
    log = os.environ.get("EXO_TEST_SWEEP_LOG")
    if log:
        with open(log, "a") as f:
            f.write(sw.run_key(params) + "\n")
    time.sleep(delay)
    return {"f": x * x + 3 * y, "g": math.sin(x) * y}


def crashing(params: dict) -> dict:
    """quadratic, except that the run with x == crash_at kills its own process (os.abort)."""
    if params.get("crash_at") is not None and float(params["x"]) == params["crash_at"]:
        log = os.environ.get("EXO_TEST_SWEEP_LOG")
        if log:
            with open(log, "a") as f:
                f.write(sw.run_key(params) + "\n")
        import resource

        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))    # no core file
        os.abort()
    return quadratic(params)


def _spec(tmp: Path, body: str) -> Path:
    p = tmp / "spec.toml"
    p.write_text(body)
    return p


GRID = """
[sweep]
name = "quad"
function = "tests.test_sweep:quadratic"
[[axes]]
param = "x"
values = [0.0, 1.0, 2.0, 3.0]
[[axes]]
param = "y"
min = 0.0
max = 1.0
n = 3
[[axes]]
cases = [{ fail_at = 99.0 }, { fail_at = 2.0 }]
"""


def _rows(table: Path) -> dict:
    t = pq.read_table(table).to_pydict()
    return {k: {c: t[c][i] for c in t} for i, k in enumerate(t["key"])}


def test_axes_product_failed_runs_and_metrics(tmp_path: Path) -> None:
    spec = _spec(tmp_path, GRID)
    s = sw.load_sweep(spec)
    assert len(s.runs) == 4 * 3 * 2
    res = sw.run_sweep(spec, tmp_path / "out", workers=2, progress=False)
    assert res["runs"] == 24 and res["ran"] == 24 and res["failed"] == 3
    rows = _rows(Path(res["table"]))
    assert len(rows) == 24
    for r in rows.values():
        x, y = r["param.x"], r["param.y"]
        if r["param.fail_at"] == 2.0 and x == 2.0:
            assert r["status"] == "failed" and "diverged at x = 2.0" in r["error"]
            assert r["metric.f"] is None
        else:
            assert r["status"] == "ok" and r["error"] == ""
            assert r["metric.f"] == pytest.approx(x * x + 3 * y)
            assert r["metric.g"] == pytest.approx(math.sin(x) * y)
    # a rerun skips everything (failed runs are recorded results); --retry-failed reruns them
    again = sw.run_sweep(spec, tmp_path / "out", workers=2, progress=False)
    assert again["ran"] == 0 and again["skipped"] == 24
    retry = sw.run_sweep(spec, tmp_path / "out", workers=1, progress=False, retry_failed=True)
    assert retry["ran"] == 3 and retry["failed"] == 3


def test_latin_hypercube_and_random_sampling(tmp_path: Path) -> None:
    body = """
[sweep]
name = "lhs"
function = "tests.test_sweep:quadratic"
sampling = "lhs"
samples = 10
seed = 4
[[axes]]
param = "x"
min = 1.0
max = 3.0
[[axes]]
param = "y"
min = 0.01
max = 100.0
spacing = "log"
"""
    s = sw.load_sweep(_spec(tmp_path, body))
    x = np.array([r["x"] for r in s.runs])
    y = np.array([r["y"] for r in s.runs])
    # Latin hypercube: exactly one sample in each of the 10 strata of every axis
    assert sorted(np.floor((x - 1.0) / 0.2).astype(int)) == list(range(10))
    assert sorted(np.floor((np.log10(y) + 2) / 0.4).astype(int)) == list(range(10))
    assert [r["x"] for r in sw.load_sweep(_spec(tmp_path, body)).runs] == list(x)  # seeded
    s2 = sw.load_sweep(_spec(tmp_path, body.replace('"lhs"', '"random"')))
    assert len(s2.runs) == 10 and all(1.0 <= r["x"] <= 3.0 for r in s2.runs)


def test_dask_local_cluster_equals_local_pool(tmp_path: Path) -> None:
    from dask.distributed import Client, LocalCluster

    spec = _spec(tmp_path, GRID)
    local = sw.run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        dist = sw.run_sweep(spec, tmp_path / "dask", scheduler=client, progress=False)
    a, b = _rows(Path(local["table"])), _rows(Path(dist["table"]))
    assert a.keys() == b.keys() and len(a) == 24
    for k in a:
        for col in a[k]:
            if col != "wall_time_s":
                assert a[k][col] == b[k][col], (k, col)


def test_killed_sweep_resumes_without_duplicates_or_gaps(tmp_path: Path) -> None:
    body = """
[sweep]
name = "slow"
function = "tests.test_sweep:quadratic"
[[axes]]
param = "x"
min = 0.0
max = 1.0
n = 24
"""
    spec = _spec(tmp_path, body)
    out = tmp_path / "out"
    log = tmp_path / "executions.log"
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT), "EXO_TEST_SWEEP_DELAY": "0.15",
           "EXO_TEST_SWEEP_LOG": str(log)}
    cmd = [str(EXO), "sweep", "run", str(spec), "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    runs = out / "runs"
    deadline = time.time() + 60
    while time.time() < deadline and len(list(runs.glob("*.json"))) < 5:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, mid-way
    proc.wait()
    first = {p.stem: p.stat().st_mtime_ns for p in runs.glob("*.json")}
    assert 5 <= len(first) < 24
    assert not (out / "results.parquet").exists()
    env["EXO_TEST_SWEEP_DELAY"] = "0"
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    rows = pq.read_table(out / "results.parquet").to_pydict()
    assert len(rows["key"]) == 24 and len(set(rows["key"])) == 24
    assert sorted(rows["param.x"]) == pytest.approx(list(np.linspace(0.0, 1.0, 24)))
    assert all(s == "ok" for s in rows["status"])
    # completed runs were not run again, and their records are untouched
    for k, mtime in first.items():
        assert (runs / f"{k}.json").stat().st_mtime_ns == mtime
    executed = log.read_text().split()
    second = executed[len(executed) - (24 - len(first)):]
    assert not set(second) & set(first)


def test_system_sweep_through_the_master(tmp_path: Path) -> None:
    """A real co-simulation sweep: the arm's final angle differs between payloads, the metric
    columns are the statistics of the recorded variable."""
    system = REPO_ROOT / "examples" / "systems" / "plant_arm.toml"
    body = f"""
[sweep]
name = "plant"
system = "{system}"
timeseries = true
[[axes]]
param = "plant.M_payload"
values = [0.0, 1.1]
[[axes]]
param = "plant.nope"
values = [1.0]
[metrics]
variables = ["plant.theta_p"]
statistics = ["final", "max_abs"]
"""
    res = sw.run_sweep(_spec(tmp_path, body), tmp_path / "out", workers=1, progress=False)
    rows = pq.read_table(Path(res["table"])).to_pydict()
    assert set(rows["status"]) == {"failed"} and "nope" in rows["error"][0]  # named problem
    res = sw.run_sweep(_spec(tmp_path, body.replace('[[axes]]\nparam = "plant.nope"\n'
                                                    'values = [1.0]\n', "")),
                       tmp_path / "out2", workers=1, progress=False)
    rows = pq.read_table(Path(res["table"])).to_pydict()
    assert rows["status"] == ["ok", "ok"]
    for i, key in enumerate(rows["key"]):
        ts = pq.read_table(tmp_path / "out2" / "timeseries" / f"{key}.parquet").to_pydict()
        y = np.array(ts["plant.theta_p"])
        assert rows["metric.plant.theta_p.final"][i] == pytest.approx(y[-1])
        assert rows["metric.plant.theta_p.max_abs"][i] == pytest.approx(np.abs(y).max())
    assert rows["metric.plant.theta_p.final"][0] != pytest.approx(rows["metric.plant.theta_p.final"][1])


@pytest.mark.parametrize("body, match", [
    ("[sweep]\nname = 'a'\n", "exactly one of system, scenario, function"),
    ("[sweep]\nname = 'a'\nfunction = 'm:f'\nsampling = 'sobol'\n", "sampling must be"),
    ("[sweep]\nname = 'a'\nfunction = 'm:f'\n[[axes]]\nparam = 'x'\nmin = 0\nmax = 1\n",
     "grid axis needs n"),
    ("[sweep]\nname = 'a'\nsystem = 'missing.toml'\n", "does not exist"),
    ("[sweep]\nname = 'a'\nfunction = 'm:f'\n[[axes]]\nparam = 'x'\nvalues = [1, 1]\n",
     "duplicate runs"),
])
def test_bad_sweep_files_are_named(tmp_path: Path, body: str, match: str) -> None:
    with pytest.raises(sw.SweepError, match=match):
        sw.load_sweep(_spec(tmp_path, body))


def test_shipped_sweep_loads() -> None:
    s = sw.load_sweep(REPO_ROOT / "examples" / "sweeps" / "vsm_variants_plant.toml")
    assert len(s.runs) == 16
    assert json.dumps(s.runs)  # plain data
    for name in ("robot_compensation", "assistive"):
        s = sw.load_sweep(REPO_ROOT / "examples" / "sweeps" / f"vsm_variants_{name}.toml")
        assert s.target == {"scenario": f"thesis.{name}"} and len(s.runs) == 6


def test_scenario_sweep_runs_the_scenario_with_the_overrides(tmp_path: Path) -> None:
    """A sweep over a scenario: each row holds the scenario's own metrics for its
    parameters, equal to `exo scenario run NAME --set ...` of the same configuration."""
    from orchestrator.scenarios.run import run_scenario

    body = """
[sweep]
name = "sc"
scenario = "thesis.sensorless_torque"
[[axes]]
name = "vsm"
cases = [{ "label.v" = "poly", "plant.vsm_type" = 1 },
         { "label.v" = "band N = 4", "plant.vsm_type" = 2, "plant.N_sections" = 4 }]
"""
    res = sw.run_sweep(_spec(tmp_path, body), tmp_path / "out", workers=1, progress=False)
    rows = pq.read_table(Path(res["table"])).to_pydict()
    assert rows["status"] == ["ok", "ok"]
    direct = run_scenario("thesis.sensorless_torque", tmp_path / "direct",
                          ["plant.vsm_type=2", "plant.N_sections=4"], plots=False)["metrics"]
    i = rows["param.label.v"].index("band N = 4")
    assert rows["metric.tau_error_nm"][i] == pytest.approx(direct["tau_error_nm"])
    assert rows["metric.tau_error_nm"][0] != pytest.approx(rows["metric.tau_error_nm"][1])


CRASH = """
[sweep]
name = "crash"
function = "tests.test_sweep:crashing"
[[axes]]
param = "x"
values = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0,
          10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0, 19.0]
[[axes]]
param = "crash_at"
values = [3.0]
"""


def test_a_crashing_run_is_isolated_and_recorded_with_its_signal(tmp_path: Path) -> None:
    """20 runs, one calls os.abort(): that run is recorded as crashed (SIGABRT), run once, not
    resubmitted; the 19 others complete."""
    spec = _spec(tmp_path, CRASH)
    log = tmp_path / "crashes.log"
    os.environ["EXO_TEST_SWEEP_LOG"] = str(log)
    try:
        res = sw.run_sweep(spec, tmp_path / "out", workers=2, progress=False)
    finally:
        del os.environ["EXO_TEST_SWEEP_LOG"]
    culprit = sw.run_key({"x": 3.0, "crash_at": 3.0})
    assert res["runs"] == 20 and res["ran"] == 20
    assert res["ok"] == 19 and res["crashed"] == 1 and res["failed"] == 0
    assert [p["key"] for p in res["problems"]] == [culprit]
    assert res["problems"][0]["params"] == {"x": 3.0, "crash_at": 3.0}
    rows = _rows(Path(res["table"]))
    assert len(rows) == 20
    assert rows[culprit]["status"] == "crashed" and "SIGABRT" in rows[culprit]["error"]
    assert all(r["status"] == "ok" for k, r in rows.items() if k != culprit)
    rec = json.loads((tmp_path / "out" / "runs" / f"{culprit}.json").read_text())
    assert rec["status"] == "crashed" and rec["signal"] == "SIGABRT"
    assert rec["exit_code"] == -signal.SIGABRT and rec["metrics"] == {}
    assert log.read_text().split().count(culprit) == 1   # run once, not resubmitted
    # a rerun keeps the record; --retry-failed runs the crashed run again (and it crashes again)
    again = sw.run_sweep(spec, tmp_path / "out", workers=2, progress=False)
    assert again["ran"] == 0 and again["crashed"] == 1
    retry = sw.run_sweep(spec, tmp_path / "out", workers=2, progress=False, retry_failed=True)
    assert retry["ran"] == 1 and retry["crashed"] == 1 and retry["ok"] == 19


def test_exo_sweep_run_exits_1_and_names_the_failed_and_crashed_runs(tmp_path: Path) -> None:
    body = CRASH.replace("values = [3.0]", "values = [3.0]\n[[axes]]\nparam = \"fail_at\"\n"
                         "values = [5.0]")
    spec = _spec(tmp_path, body)
    env = {**os.environ, "PYTHONPATH": str(REPO_ROOT)}
    cmd = [str(EXO), "sweep", "run", str(spec), "--out", str(tmp_path / "out"), "--workers", "3"]
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 1, done.stderr
    crashed = sw.run_key({"x": 3.0, "crash_at": 3.0, "fail_at": 5.0})
    failed = sw.run_key({"x": 5.0, "crash_at": 3.0, "fail_at": 5.0})
    text = done.stdout + done.stderr
    assert "20 runs" in text and "18 ok, 1 failed, 1 crashed" in text, text
    crash_line = next(line for line in text.splitlines() if crashed in line)
    assert "crashed" in crash_line and "SIGABRT" in crash_line and "x=3.0" in crash_line
    fail_line = next(line for line in text.splitlines() if failed in line)
    assert "failed" in fail_line and "diverged at x = 5.0" in fail_line and "x=5.0" in fail_line
    ok = _spec(tmp_path, body.replace("values = [3.0]", "values = [99.0]")
               .replace("values = [5.0]", "values = [99.0]"))
    cmd[3], cmd[5] = str(ok), str(tmp_path / "ok")
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert "20 ok, 0 failed, 0 crashed" in done.stdout


def test_dask_a_crashing_run_is_recorded_as_crashed_and_the_others_complete(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Dask retries a task whose worker died (distributed.scheduler.allowed-failures); beyond
    that the run is recorded as crashed with what Dask reports (KilledWorker)."""
    import dask
    from dask.distributed import Client, LocalCluster

    monkeypatch.setenv("PYTHONPATH", str(REPO_ROOT))
    body = CRASH.replace("10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0, 18.0, 19.0", "")
    spec = _spec(tmp_path, body.replace("9.0,", "9.0"))
    culprit = sw.run_key({"x": 3.0, "crash_at": 3.0})
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                         dashboard_address=None) as cluster, Client(cluster) as client:
        res = sw.run_sweep(spec, tmp_path / "out", scheduler=client, progress=False)
    assert res["runs"] == 10 and res["crashed"] == 1 and res["ok"] == 9, res["problems"]
    rec = json.loads((tmp_path / "out" / "runs" / f"{culprit}.json").read_text())
    assert rec["status"] == "crashed" and rec["error"].startswith("KilledWorker: ")
