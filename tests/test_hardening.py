"""Issue 15, Python side: malformed input never ends a run, files stay in the output folder,
odd values are refused with their name, leftovers are cleaned, one run per output folder."""

from __future__ import annotations

import json
import os

import pytest

from orchestrator.common.paths import REPO_ROOT
from orchestrator.hardware import telemetry as tm


def _telemetry_payload(k: int) -> bytes:
    proto = tm.load_protocol()
    vals: dict = {}
    for f in proto.fields:
        vals[f.name] = 0.5 if f.wire == "f32" else 1
    vals["seq"] = k & 0xFFFF
    vals["tick"] = k
    return tm.encode_telemetry(vals, proto)


class _FakeSerial:
    """A serial port that delivers ``data`` in its first read, then nothing."""

    def __init__(self, data: bytes):
        self._data = data

    def __call__(self, port, baudrate, timeout):
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def write(self, data: bytes) -> int:
        return len(data)

    def read(self, n: int) -> bytes:
        # all at once: the whole stream is decoded whatever the recording's duration
        chunk, self._data = self._data, b""
        return chunk


def test_malformed_telemetry_frames_are_counted_and_skipped(tmp_path):
    """500 good + a valid-CRC frame of the wrong length + an unknown type + a bad CRC
    + 500 good: every good frame is recorded, each malformed one counted by kind."""
    import pyarrow.parquet as pq

    good = [tm.encode_frame(_telemetry_payload(k)) for k in range(1000)]
    short = tm.encode_frame(_telemetry_payload(500)[:-3])          # valid CRC, wrong length
    unknown = tm.encode_frame(b"\x7e\x01\x02\x03")                  # valid CRC, unknown type
    bad_crc = bytearray(tm.encode_frame(_telemetry_payload(501)))
    bad_crc[5] ^= 0x01 if bad_crc[5] != 1 else 0x03
    stream = b"".join(good[:500]) + short + unknown + bytes(bad_crc) + b"".join(good[500:])
    metrics = tm.record("fake", tmp_path, duration=0.2, control_hz=1000.0,
                        serial_factory=_FakeSerial(stream))
    assert metrics["frames"] == 1000
    assert metrics["frames_bad_length"] == 1
    assert metrics["frames_unknown_type"] == 1
    assert metrics["frames_bad_crc"] == 1
    assert metrics["frames_rejected"] == 3
    assert pq.read_table(tmp_path / "telemetry.parquet").num_rows == 1000
    config = json.loads((tmp_path / "metrics.json").read_text())["config"]
    assert config["malformed_frames"] == {"bad_crc": 1, "bad_length": 1, "unknown_type": 1}
    from orchestrator.common.results import read_config

    assert read_config(tmp_path / "telemetry.parquet")["malformed_frames"] == \
        config["malformed_frames"]


def test_telemetry_record_cli_reports_the_malformed_counts(tmp_path, monkeypatch, capsys):
    from orchestrator import cli

    good = [tm.encode_frame(_telemetry_payload(k)) for k in range(20)]
    stream = b"".join(good[:10]) + tm.encode_frame(_telemetry_payload(10)[:-1]) + b"".join(good[10:])
    real = tm.record

    def fake_record(*a, **kw):
        return real(*a, serial_factory=_FakeSerial(stream), **kw)

    monkeypatch.setattr(tm, "record", fake_record)
    rc = cli.main(["telemetry", "record", "--port", "fake", "--out", str(tmp_path),
                   "--duration", "0.1", "--rate", "1000"])
    out = capsys.readouterr().out
    assert rc == 0
    assert ("skipped 1 malformed frame(s): 0 bad CRC, 1 bad length, 0 unknown type"
            in out), out


# ---- output paths -------------------------------------------------------------------------

PLANT_ARM = REPO_ROOT / "examples" / "systems" / "plant_arm.toml"


def _exo(capsys, *argv):
    from orchestrator import cli

    rc = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def test_a_system_name_with_a_directory_is_refused_at_load(tmp_path, capsys):
    out = tmp_path / "a" / "out"
    rc, _, err = _exo(capsys, "simulate", PLANT_ARM, "--out", out, "--set",
                      "system.stop=0.01", "--set", "system.name=../../escaped")
    assert rc == 1
    assert ("system: 'name' must be a plain file name (it names the result files in the "
            "output folder; no '/', '\\', NUL, not '.' or '..'), got '../../escaped'") in err
    assert "Traceback" not in err
    assert not list(tmp_path.rglob("escaped*"))


def test_the_result_writer_refuses_a_name_outside_the_folder(tmp_path):
    import pyarrow as pa

    from orchestrator.common import results

    out = tmp_path / "out"
    with pytest.raises(results.OutputPathError) as e:
        results.write_timeseries(out, "../escaped", pa.table({"time": [0.0]}), {})
    assert str(e.value) == (f"{out}: refusing to write '../escaped.parquet' there: a result "
                            "file name must not contain '/', '\\' or NUL, nor be '.' or '..'")
    assert not list(tmp_path.rglob("escaped*"))


def test_an_absolute_plot_file_is_refused_at_load_and_by_the_writer(tmp_path, monkeypatch):
    from orchestrator.common import results
    from orchestrator.scenarios import plots
    from orchestrator.scenarios.definition import check_plot

    target = tmp_path / "elsewhere.png"
    problems = check_plot({"file": str(target), "panels": [{"y": ["time"]}]}, "plots[0]", [])
    assert problems == [(f"plots[0]: 'file' must be a .png file name (no directory), "
                        f"got {str(target)!r}")]

    class _Fig:
        def savefig(self, path, dpi):
            open(path, "wb").close()

    monkeypatch.setattr(plots, "scenario_figures", lambda *a, **k: [(str(target), _Fig())])
    monkeypatch.setattr(plots, "_pyplot", lambda: type("P", (), {"close": staticmethod(
        lambda fig: None)}))
    out = tmp_path / "out"
    out.mkdir()
    with pytest.raises(results.OutputPathError, match="refusing to write"):
        plots.plot_scenario(None, {}, out)
    assert not target.exists()


def test_a_scenario_name_with_a_directory_is_refused(tmp_path):
    from orchestrator.scenarios.definition import ScenarioError, load_scenario

    lib = REPO_ROOT / "orchestrator" / "scenarios" / "library" / "thesis.assistive.toml"
    text = lib.read_text().replace('name = "thesis.assistive"', 'name = "../../escaped"', 1)
    assert '"../../escaped"' in text
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(str(path))
    assert ("scenario: 'name' must be a plain file name (it names the results folder; no '/', "
            "'\\', NUL, not '.' or '..'), got '../../escaped'") in str(e.value)


# ---- leftovers ----------------------------------------------------------------------------

def _dead_pid() -> int:
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


SMALL_SWEEP = """
[sweep]
name = "quad"
function = "tests.test_sweep:quadratic"
timeseries = false
[[axes]]
param = "x"
values = [0.0, 1.0]
"""


def test_a_resumed_sweep_removes_the_temporaries_of_dead_processes(tmp_path):
    import subprocess
    import sys

    from orchestrator.sweeps import sweep as sw

    spec = tmp_path / "spec.toml"
    spec.write_text(SMALL_SWEEP)
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    (out / "timeseries").mkdir()
    dead = _dead_pid()
    stale = [out / f".results.{dead}.tmp", out / "timeseries" / f"abc.{dead}.tmp",
             out / "runs" / f".abc.json.{dead}.tmp", out / f".metrics.json.{dead}-3.tmp"]
    mine = out / f"notes.{dead}.tmp"      # not the tool's: left alone in the sweep folder
    mine.write_bytes(b"user")
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        kept = out / f".results.{live.pid}.tmp"
        for p in [*stale, kept]:
            p.write_bytes(b"partial")
        sw.run_sweep(spec, out, workers=1, progress=False)
        assert [p for p in stale if p.exists()] == []
        assert kept.exists()            # its writer is still running
        assert mine.exists()
    finally:
        live.kill()
        live.wait()
    assert (out / "results.parquet").is_file()


def test_result_files_honour_the_umask(tmp_path):
    import pyarrow as pa

    from orchestrator.common import results

    old = os.umask(0o022)
    try:
        parquet, csv = results.write_timeseries(tmp_path, "run", pa.table({"time": [0.0]}), {})
        metrics = results.write_metrics(tmp_path, {"a": 1.0}, {})
    finally:
        os.umask(old)
    for p in (parquet, csv, metrics):
        assert oct(p.stat().st_mode & 0o777) == "0o644", p
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json", "run.csv",
                                                           "run.parquet"]


def test_a_sweep_name_with_a_directory_is_refused(tmp_path):
    from orchestrator.sweeps import sweep as sw

    spec = tmp_path / "spec.toml"
    spec.write_text(SMALL_SWEEP.replace('name = "quad"', 'name = "../up"'))
    with pytest.raises(sw.SweepError) as e:
        sw.load_sweep(spec)
    assert str(e.value) == (f"{spec}: sweep 'name' must be a plain file name (it names the "
                            "results folder; no '/', '\\', NUL, not '.' or '..'), got '../up'")


# ---- odd values ---------------------------------------------------------------------------

def _plant_arm_raw():
    import tomllib

    return tomllib.loads(PLANT_ARM.read_text())


def _problems(raw) -> str:
    from orchestrator.cosim.system import SystemDescriptionError, build_system

    with pytest.raises(SystemDescriptionError) as e:
        build_system(raw, source=PLANT_ARM)
    return str(e.value)


def test_an_out_of_range_int32_parameter_is_refused_with_the_range(tmp_path, capsys):
    rc, _, err = _exo(capsys, "simulate", PLANT_ARM, "--out", tmp_path, "--set",
                      "system.stop=0.01", "--set", "plant.init_mode=99999999999")
    assert rc == 1
    assert ("fmus.plant.parameters.init_mode: out of range: an Integer (32-bit) needs a value "
            "in [-2147483648, 2147483647], got 99999999999") in err, err
    assert "1215752191" not in err
    assert not (tmp_path / "metrics.json").exists()


@pytest.mark.parametrize("key", ["frequency", "omega"])
def test_a_negative_sine_frequency_is_refused(key):
    raw = _plant_arm_raw()
    raw["signals"][0].pop("frequency")
    raw["signals"][0][key] = -1.0
    unit = "Hz" if key == "frequency" else "rad/s"
    assert f"signals[0]: '{key}' must be >= 0 {unit}, got -1.0" in _problems(raw)


def test_a_negative_chirp_frequency_is_refused():
    raw = _plant_arm_raw()
    raw["signals"][0] = {"to": "arm.tau_h", "type": "chirp", "amplitude": 1.0, "f0": -2.0,
                         "f1": 5.0, "duration": 1.0}
    assert "signals[0]: 'f0' must be >= 0 Hz, got -2.0" in _problems(raw)


def test_a_model_name_with_a_path_separator_is_refused():
    raw = _plant_arm_raw()
    raw["fmus"]["plant"]["model"] = "../fmi3/ExoskeletonPlant"
    assert ("fmus.plant: 'model' must be a project model name without a directory (an FMU "
            "file goes in 'path'), got '../fmi3/ExoskeletonPlant'") in _problems(raw)


def test_fast_must_be_a_toml_boolean(tmp_path):
    from orchestrator.scenarios.definition import ScenarioError, load_scenario

    lib = REPO_ROOT / "orchestrator" / "scenarios" / "library" / "thesis.assistive.toml"
    text = lib.read_text().replace('fast = true', 'fast = "yes"', 1)
    path = tmp_path / "s.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as e:
        load_scenario(str(path))
    assert "scenario: 'fast' must be a TOML boolean (true or false), got 'yes'" in str(e.value)


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "abc"])
def test_a_bad_stop_reports_only_the_real_message(value, capsys):
    rc, _, err = _exo(capsys, "simulate", PLANT_ARM, "--set", f"system.stop={value}")
    assert rc == 1
    lines = err.strip().splitlines()
    assert lines[0] == f"exo simulate: {PLANT_ARM}:", err
    want = {"nan": "nan", "inf": "inf", "-inf": "-inf", "abc": "'abc'"}[value]
    assert lines[1:] == [f"  system: 'stop' must be a finite number, got {want}"], err


# ---- one run at a time per output folder ------------------------------------------------

HOLD = """
import fcntl, os, sys, time
os.makedirs(sys.argv[1], exist_ok=True)
fd = os.open(os.path.join(sys.argv[1], ".exo.lock"), os.O_RDWR | os.O_CREAT, 0o666)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
os.write(fd, b"%d\\n" % os.getpid())
print("held", flush=True)
time.sleep(60)
"""


@pytest.fixture
def held_folder(tmp_path):
    """An output folder held by another process (pid, folder)."""
    import subprocess
    import sys

    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-c", HOLD, str(out)], stdout=subprocess.PIPE,
                         text=True, cwd=REPO_ROOT)
    try:
        assert p.stdout.readline().strip() == "held"
        yield p.pid, out
    finally:
        p.kill()
        p.wait()


def _locked_message(out, pid) -> str:
    return (f"{out}: another exo run (pid {pid}) is writing into this folder (lock "
            f"{out}/.exo.lock); wait until it ends or choose another output folder")


def test_a_second_simulate_into_a_held_folder_is_refused(held_folder, capsys):
    pid, out = held_folder
    rc, _, err = _exo(capsys, "simulate", PLANT_ARM, "--out", out, "--set", "system.stop=0.01")
    assert rc == 1
    assert err.strip() == f"exo simulate: {_locked_message(out, pid)}", err
    assert sorted(p.name for p in out.iterdir()) == [".exo.lock"]


def test_a_second_scenario_run_into_a_held_folder_is_refused(held_folder, capsys):
    pid, out = held_folder
    rc, _, err = _exo(capsys, "scenario", "run", "thesis.assistive", "--out", out)
    assert rc == 1
    assert _locked_message(out, pid) in err, err
    assert sorted(p.name for p in out.iterdir()) == [".exo.lock"]


def test_a_second_sweep_into_a_held_folder_is_refused(held_folder, tmp_path, capsys):
    pid, out = held_folder
    spec = tmp_path / "spec.toml"
    spec.write_text(SMALL_SWEEP)
    rc, _, err = _exo(capsys, "sweep", "run", spec, "--out", out)
    assert rc == 1
    assert _locked_message(out, pid) in err, err
    assert sorted(p.name for p in out.iterdir()) == [".exo.lock"]


def test_the_lock_is_released_and_reentrant(tmp_path):
    from orchestrator.common.results import output_lock

    out = tmp_path / "out"
    with output_lock(out), output_lock(out):
        pass
    with output_lock(out):          # released: taken again
        pass


def test_a_simulate_into_a_folder_removes_the_temporaries_of_dead_processes(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    dead = _dead_pid()
    stale = out / f".plant_arm.parquet.{dead}-0.tmp"
    stale.write_bytes(b"partial")
    rc, _, err = _exo(capsys, "simulate", PLANT_ARM, "--out", out, "--set", "system.stop=0.01")
    assert rc == 0, err
    assert not stale.exists()
    assert sorted(p.name for p in out.iterdir()) == [".exo.lock", "metrics.json",
                                                      "plant_arm.csv", "plant_arm.parquet"]
