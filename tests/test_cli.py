"""The ``exo`` command never shows a Python traceback (issue 14 item 6): every failure a new
user hit prints ``exo <command>: <message>`` naming the problem and exits 1 (2 for a usage
error); every option has a help text and the files its examples name exist."""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
from pathlib import Path

import pytest

from orchestrator.cli import main, make_parser
from orchestrator.common.paths import REPO_ROOT

PLANT_ARM = REPO_ROOT / "examples" / "systems" / "plant_arm.toml"


def exo(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    """(exit code, stdout, stderr) of ``exo ARGS`` run through :func:`main`."""
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:          # argparse's own usage errors and --version
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err and "Traceback" not in cap.out
    return rc, cap.out, cap.err


def test_the_console_script_prints_a_message_not_a_traceback() -> None:
    """The real entry point, in a subprocess (what a user sees)."""
    run = subprocess.run([sys.executable, "-m", "orchestrator.cli", "build", "fmus",
                          "NoSuchModel"], capture_output=True, text=True, cwd=REPO_ROOT,
                         timeout=120, check=False)
    assert run.returncode == 1
    assert "Traceback" not in run.stderr
    assert run.stderr.startswith("exo build fmus: no model 'NoSuchModel'")
    assert "known models: ExoskeletonPlant" in run.stderr


def test_build_an_unknown_model(capsys) -> None:
    rc, _, err = exo(capsys, "build", "fmus", "NoSuchModel")
    assert rc == 1 and err.startswith("exo build fmus: no model 'NoSuchModel'")
    assert "HumanArm" in err                                   # the known models are listed


def test_build_a_bad_manifest(tmp_path, capsys) -> None:
    bad = tmp_path / "Bad" / "manifest.toml"
    bad.parent.mkdir()
    bad.write_text('[model]\nname = "Bad"\n[[variables]]\nname = "x"\ntype = "Real"\n'
                   'causality = "output"\nvariability = "continuous"\nunit = "rad"\n')
    rc, _, err = exo(capsys, "build", "fmus", bad.parent, "--out", tmp_path / "build")
    assert rc == 1 and err.startswith("exo build fmus: ")
    assert f"{bad}: [model]: 'description' is required" in err
    assert f"{bad}: variable 'x': 'description' is required" in err
    broken = tmp_path / "broken.toml"
    broken.write_text("[model\n")
    rc, _, err = exo(capsys, "build", "fmus", broken, "--out", tmp_path / "build")
    assert rc == 1 and f"{broken}: not valid TOML" in err


def test_telemetry_on_a_port_that_does_not_exist(capsys) -> None:
    rc, _, err = exo(capsys, "telemetry", "record", "--port", "/dev/nonexistent",
                     "--duration", "0.1")
    assert rc == 1
    assert err.startswith("exo telemetry record: cannot open the serial port /dev/nonexistent: "
                          "No such file or directory")
    rc, _, err = exo(capsys, "telemetry", "record", "--port", "/dev/nonexistent",
                     "--command", "set_mode:x")
    assert rc == 2 and "--command 'set_mode:x': the arguments after NAME must be numbers" in err


def test_set_a_number_to_text(capsys) -> None:
    rc, _, err = exo(capsys, "simulate", PLANT_ARM, "--set", "system.stop=abc")
    assert rc == 1 and err.startswith(f"exo simulate: {PLANT_ARM}:")
    assert "system: 'stop' must be a finite number, got 'abc'" in err
    assert "NaN to integer" not in err


def test_a_huge_output_grid_is_refused_before_allocating(tmp_path, capsys) -> None:
    """stop = 1e9 s every 1e-6 s: 1e15 rows; refused with the rows and the memory named (no
    allocation is attempted: it would fail or swap)."""
    rc, _, err = exo(capsys, "simulate", PLANT_ARM, "--set", "system.stop=1e9", "--set",
                     "system.output_interval=1e-6", "--out", tmp_path)
    assert rc == 1
    assert "the output grid has 1,000,000,000,000,001 rows" in err
    assert "PiB, more than 50% of this machine's memory" in err
    assert "refused before allocating; raise output_interval or shorten the run" in err
    # the sine signal's table would be 1e13 points: refused the same way
    assert "signals[0]: its table over 0 .. 1e+09 s every 0.0001 s has 10,000,000,000,001 " \
        "points" in err
    assert not list(tmp_path.iterdir())
    # the same for one FMU
    fmu = REPO_ROOT / "build" / "fmus" / "fmi2" / "HumanArm.fmu"
    rc, _, err = exo(capsys, "simulate", fmu, "--interface", "me", "--stop-time", "1e9",
                     "--output-interval", "1e-6", "--out", tmp_path)
    assert rc == 1 and "the output grid has 1,000,000,000,000,001 rows" in err


def _system_with_csv(tmp_path: Path, text: str) -> Path:
    (tmp_path / "rec.csv").write_text(text)
    system = tmp_path / "arm.toml"
    system.write_text('[system]\nstop = 1.0\n[fmus.arm]\nmodel = "HumanArm"\n'
                      '[[signals]]\nto = "arm.tau_h"\ntype = "csv"\nfile = "rec.csv"\n'
                      'column = "tau"\n')
    return system


@pytest.mark.parametrize(("text", "message"), [
    ("time,tau\n0,1\n1\n", "rec.csv row 3: 1 cell, the header has 2 (time, tau)"),
    ("time,tau\n0,1\n0.5,2,3\n", "rec.csv row 3: 3 cells, the header has 2 (time, tau)"),
    ("time,tau\n0,1\n1,abc\n", "rec.csv row 3, column 'tau': 'abc' is not a number"),
    ("time,tau\n0,1\n\n1,nan\n", "rec.csv row 4, column 'tau': 'nan' is not a finite number"),
    ("time,tau\n0,1\n1,2\n1,3\n", ("column 'time' must increase strictly; row 4 (1.0) does "
                                  "not come after row 3 (1.0)")),
    ("time,torque\n0,1\n", "has no column 'tau' (columns: time, torque)"),
])
def test_a_bad_csv_names_the_file_and_the_row(tmp_path, capsys, text, message) -> None:
    system = _system_with_csv(tmp_path, text)
    rc, _, err = exo(capsys, "simulate", system, "--out", tmp_path / "out")
    assert rc == 1 and err.startswith(f"exo simulate: {system}:")
    assert f"signals[0]: {tmp_path / 'rec.csv'}" in err
    assert message in err


def test_a_csv_that_is_not_utf8(tmp_path, capsys) -> None:
    system = _system_with_csv(tmp_path, "")
    (tmp_path / "rec.csv").write_bytes("time,tau\n0,1\n# caf\xe9\n".encode("latin-1"))
    rc, _, err = exo(capsys, "simulate", system, "--out", tmp_path / "out")
    assert rc == 1 and f"{tmp_path / 'rec.csv'} is not UTF-8 text (byte 0xe9" in err


def test_a_system_file_that_is_not_utf8(tmp_path, capsys) -> None:
    system = tmp_path / "latin1.toml"
    system.write_bytes('[system]\nname = "caf\xe9"\n'.encode("latin-1"))
    rc, _, err = exo(capsys, "simulate", system)
    assert rc == 1
    assert err.startswith(f"exo simulate: {system}:\n  not UTF-8 text: byte 0xe9 at line 2, "
                          "column 12")
    rc, _, err = exo(capsys, "validate", system)
    assert rc == 1 and str(system) in err and "not UTF-8 text" in err
    scenario = tmp_path / "latin1_scenario.toml"
    scenario.write_bytes('[scenario]\nname = "caf\xe9"\n'.encode("latin-1"))
    rc, _, err = exo(capsys, "scenario", "run", scenario)
    assert rc == 1 and str(scenario) in err and "not UTF-8 text: byte 0xe9 at line 2" in err


def test_set_on_a_connected_input_is_an_error(capsys) -> None:
    rc, _, err = exo(capsys, "simulate", PLANT_ARM, "--set", "arm.theta_p=1")
    assert rc == 1
    assert "'arm.theta_p': this input is driven by the connection from plant.theta_p" in err
    rc, _, err = exo(capsys, "simulate", PLANT_ARM, "--set", "arm.tau_h=1")
    assert rc == 1 and "'arm.tau_h': this input is driven by a sine signal" in err


def test_report_on_one_scenario_folder(tmp_path, capsys) -> None:
    """`exo scenario run NAME --out DIR` then `exo report --results DIR`: the report of that
    one scenario (it said "no scenario results (metrics.json)" beside a metrics.json)."""
    out = tmp_path / "one"
    rc, _, _ = exo(capsys, "scenario", "run", "thesis.sensorless_torque", "--set",
                   "system.stop=1", "--out", out)
    assert rc == 0 and (out / "metrics.json").is_file()
    rc, stdout, _ = exo(capsys, "report", "--results", out)
    assert rc == 0 and str(out / "report.html") in stdout
    assert "thesis.sensorless_torque" in (out / "report.html").read_text()
    (tmp_path / "empty").mkdir()
    rc, _, err = exo(capsys, "report", "--results", tmp_path / "empty")
    assert rc == 1 and "no scenario results (metrics.json) under" in err
    assert "one scenario's directory" in err


def test_usage_errors_exit_2(capsys) -> None:
    rc, _, err = exo(capsys, "scenario", "run")
    assert rc == 2 and err.startswith("exo scenario run: give scenario names or --all")
    rc, _, err = exo(capsys, "simulate", PLANT_ARM, "--start-value", "k=2")
    assert rc == 2 and "--start-value applies to one FMU" in err
    rc, _, err = exo(capsys, "simulate", "system.ssp", "--step-size", "1")
    assert rc == 2 and "--step-size applies to one FMU" in err
    rc, _, err = exo(capsys, "simulate")                       # argparse's own
    assert rc == 2 and "required" in err


def test_an_unexpected_error_is_an_internal_error_and_traceback_shows_it(
        monkeypatch, capsys) -> None:
    from orchestrator import cli

    def broken(args: argparse.Namespace) -> int:
        raise KeyError("oops")

    monkeypatch.setattr(cli, "_scenario_list", broken)
    rc, _, err = exo(capsys, "scenario", "list")
    assert rc == 1
    assert err.startswith("exo scenario list: internal error (KeyError: 'oops'); run again "
                          "with `exo --traceback ...`")
    with pytest.raises(KeyError):
        main(["--traceback", "scenario", "list"])


def test_version(capsys) -> None:
    rc, out, _ = exo(capsys, "--version")
    assert rc == 0 and re.match(r"exo \d+\.\d+\.\d+ \(FMPy [\d.]+, Python 3\.\d+", out)


def _parsers(parser: argparse.ArgumentParser, path: str = "exo"):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield from _parsers(sub, f"{path} {name}")


def test_every_option_has_a_help_text() -> None:
    missing = [f"{path} {a.option_strings or a.dest}" for path, p in _parsers(make_parser())
               for a in p._actions
               if not isinstance(a, (argparse._HelpAction, argparse._SubParsersAction))
               and not (a.help or "").strip()]
    assert missing == []
    subcommands = [f"{path} {name}" for path, p in _parsers(make_parser())
                   for a in p._actions if isinstance(a, argparse._SubParsersAction)
                   for name, c in a.choices.items()
                   if not any(ca.help for ca in a._choices_actions if ca.dest == name)]
    assert subcommands == []


def test_help_examples_name_files_that_exist() -> None:
    """Paths in help texts under the repository's own folders exist (the FMUs after `make
    fmus`, which the test session builds)."""
    texts = [t for _, p in _parsers(make_parser())
             for t in [p.description or "", *(a.help or "" for a in p._actions)]]
    paths = {m for t in texts for m in re.findall(
        r"(?<![\w/])((?:examples|orchestrator|firmware|fmus|build/fmus)/[\w./-]*\w)", t)}
    assert "examples/systems/plant_arm.toml" in paths
    assert "build/fmus/fmi2/HumanArm.fmu" in paths
    assert sorted(p for p in paths if not (REPO_ROOT / p).exists()) == []


def test_help_runs_for_every_command(capsys) -> None:
    for path, _ in _parsers(make_parser()):
        rc, out, _ = exo(capsys, *path.split()[1:], "--help")
        assert rc == 0 and out.startswith("usage: "), path

