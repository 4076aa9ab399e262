"""Results users can trace (issue 14 item 7): the report's provenance (date, exo version, git
commit, the SHA-256 of every FMU used, links to the result folders, a page that fits narrow
windows), ``--strict`` for CI on ``exo scenario run`` and ``exo report``, and Parquet columns
that carry their units and keep their Integer/Boolean types.

The references are independent of the code under test: the FMUs' checksums computed here with
hashlib, the commit asked of git here, the units and types read here from modelDescription.xml
with ElementTree."""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from orchestrator.cli import main
from orchestrator.common.paths import FMU_DIR, REPO_ROOT
from orchestrator.common.results import source_revision
from tests.project_data import REFERENCE_FMUS_MISSING, reference_fmus

# a tiny scenario: PositionControl holding the link at 1 rad for 0.3 s; its one requirement
# (the largest link angle <= 1.5 rad) holds from theta_p = 1 rad and fails from 2 rad
TINY = """
[scenario]
name = "test.tiny_position"
title = "Tiny position-control run (test)"
source = "tests/test_traceable_results.py"
description = "ExoskeletonPlant under PositionControl for 0.3 s from theta_p = 1 rad."
fast = true

[system]
name = "tiny_position"
stop = 0.3
output_interval = 0.002

[fmus.plant]
model = "ExoskeletonPlant"
kind = "ME"
parameters = { input_mode = 2, M_payload = 0.0, theta_p = 1.0, init_mode = 2 }

[fmus.ctl]
model = "PositionControl"
kind = "CS"
period = 1e-3
parameters = { gainset_id = 2 }

[[connections]]
from = "plant.arm_encoder_raw"
to = "ctl.arm_encoder_raw"
[[connections]]
from = "plant.motor_encoder_raw"
to = "ctl.motor_encoder_raw"
[[connections]]
from = "plant.loadcell_raw"
to = "ctl.loadcell_raw"
[[connections]]
from = "ctl.duty"
to = "plant.duty"
[[connections]]
from = "ctl.dir"
to = "plant.dir"
[[connections]]
from = "ctl.enable"
to = "plant.enable"

[[signals]]
to = "ctl.theta_ref_ext"
type = "constant"
value = 1.0

[record]
variables = ["plant.theta_p", "plant.omega_m", "ctl.faults", "ctl.dir", "ctl.enable",
             "ctl.duty_counts", "ctl.i_cmd"]

[[metrics]]
key = "theta_max_rad"
kind = "max_abs"
expr = "plant.theta_p"
unit = "rad"
requirement = { value = 1.5, relation = "<=", text = "test: the link stays below 1.5 rad" }
"""
BREAK = "plant.theta_p=2.0"      # --set that breaks the requirement


def exo(capsys: pytest.CaptureFixture[str], *args: object) -> tuple[int, str, str]:
    try:
        rc = main([str(a) for a in args])
    except SystemExit as exc:
        rc = int(exc.code or 0)
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err
    return rc, cap.out, cap.err


@pytest.fixture()
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


def md_variables(fmu: Path) -> dict[str, dict[str, str | None]]:
    """{name: {"type", "unit", "declaredType"}} read from the FMU's modelDescription.xml with
    ElementTree (FMI 2.0 and 3.0; the unit from the variable, else from its declared type)."""
    root = ET.fromstring(zipfile.ZipFile(fmu).read("modelDescription.xml"))
    types: dict[str, str | None] = {}
    for t in root.iter():
        if t.tag == "SimpleType":                                   # FMI 2.0
            types[t.get("name", "")] = next(iter(t)).get("unit")
        elif t.tag.endswith("Type") and t.get("name"):              # FMI 3.0 Float64Type, ...
            types[t.get("name", "")] = t.get("unit")
    out: dict[str, dict[str, str | None]] = {}
    if root.get("fmiVersion", "").startswith("2"):
        for sv in root.iter("ScalarVariable"):
            el = next(iter(sv))
            declared = el.get("declaredType")
            out[sv.get("name", "")] = {"type": el.tag, "declaredType": declared,
                                       "unit": el.get("unit") or types.get(declared or "")}
    else:
        variables = root.find("ModelVariables")
        for el in [] if variables is None else list(variables):
            declared = el.get("declaredType")
            out[el.get("name", "")] = {"type": el.tag, "declaredType": declared,
                                       "unit": el.get("unit") or types.get(declared or "")}
    return out


def meta(field: pa.Field) -> dict[str, str]:
    return {k.decode(): v.decode() for k, v in (field.metadata or {}).items()}


# ---- Parquet: units in the field metadata, Integer/Boolean kept --------------------------------


def test_scenario_parquet_columns_carry_units_and_types(tiny: Path, tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    rc, _, _ = exo(capsys, "scenario", "run", tiny, "--out", out)
    assert rc == 0
    schema = pq.read_schema(out / "main.parquet")
    assert b"exo.config" in schema.metadata          # the configuration is still there
    assert meta(schema.field("time"))["unit"] == "s"
    fmus = {"plant": FMU_DIR / "fmi2" / "ExoskeletonPlant.fmu",
            "ctl": FMU_DIR / "fmi2" / "PositionControl.fmu"}
    arrow = {"Real": pa.float64(), "Integer": pa.int32(), "Boolean": pa.bool_()}
    seen = set()
    for field in schema:
        if field.name == "time":
            continue
        inst, var = field.name.split(".", 1)
        want = md_variables(fmus[inst])[var]
        got = meta(field)
        assert got.get("unit") == want["unit"], field.name
        assert got["type"] == want["type"] and got["fmu"] == inst and got["variable"] == var
        assert field.type == arrow[str(want["type"])], field.name
        seen.add(str(want["type"]))
    assert seen == {"Real", "Integer", "Boolean"}
    assert meta(schema.field("plant.theta_p"))["unit"] == "rad"
    table = pq.read_table(out / "main.parquet")
    assert set(table.column("ctl.dir").to_pylist()) <= {True, False}
    assert table.column("ctl.duty_counts").to_pylist()[0] > 0
    # the CSV keeps the numbers as before (a Boolean as 0/1, readable as an input file)
    header, first = (out / "main.csv").read_text().splitlines()[:2]
    row = dict(zip(header.replace('"', "").split(","), first.split(","), strict=True))
    assert row["ctl.dir"] in ("0", "1") and row["ctl.enable"] in ("0", "1")


def test_system_parquet_columns_carry_units(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    """``exo simulate SYSTEM.toml`` (the cosim writer, unchanged) gets the same metadata."""
    rc, _, _ = exo(capsys, "simulate", REPO_ROOT / "examples" / "systems" / "plant_arm.toml",
                   "--stop-time", "0.1", "--out", tmp_path)
    assert rc == 0
    schema = pq.read_schema(tmp_path / "plant_arm.parquet")
    arm = md_variables(FMU_DIR / "fmi2" / "HumanArm.fmu")
    assert meta(schema.field("arm.tau_act"))["unit"] == arm["tau_act"]["unit"] == "N.m"
    assert meta(schema.field("plant.omega_p"))["unit"] == "rad/s"


REF = reference_fmus()
if REF is None and os.environ.get("EXO_REQUIRE_REFERENCE_FMUS"):
    raise RuntimeError(REFERENCE_FMUS_MISSING)


@pytest.mark.skipif(REF is None, reason=REFERENCE_FMUS_MISSING)
@pytest.mark.parametrize("version", ["2", "3"])
def test_declared_types_and_integers_of_an_outside_fmu(tmp_path: Path, version: str,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    """The Reference FMUs give units through declared types (BouncingBall: h is a Position in
    m) and count with an Integer (Stair); ``exo simulate MODEL.fmu`` writes bare names."""
    assert REF is not None
    ball = REF / f"fmi{version}" / "BouncingBall.fmu"
    rc, _, _ = exo(capsys, "simulate", ball, "--interface", "me", "--out", tmp_path / "ball")
    assert rc == 0
    field = pq.read_schema(tmp_path / "ball" / "BouncingBall.parquet").field("h")
    want = md_variables(ball)["h"]
    assert meta(field)["unit"] == want["unit"] == "m"
    assert meta(field)["declaredType"] == want["declaredType"] == "Position"
    stair = REF / f"fmi{version}" / "Stair.fmu"
    rc, _, _ = exo(capsys, "simulate", stair, "--interface", "me", "--out", tmp_path / "stair")
    assert rc == 0
    table = pq.read_table(tmp_path / "stair" / "Stair.parquet")
    assert table.schema.field("counter").type == pa.int32()
    assert meta(table.schema.field("counter"))["type"] == md_variables(stair)["counter"]["type"]
    # counts from 1 each second; at t = 9 it reaches 10 and asks to terminate (the run ends)
    assert table.column("counter").to_pylist()[-1] == 10


# ---- --strict ----------------------------------------------------------------------------------


def test_strict_scenario_run_exits_1_naming_the_failed_requirement(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = exo(capsys, "scenario", "run", tiny, "--out", tmp_path / "ok", "--strict")
    assert rc == 0 and "--strict" not in err
    # without --strict a failed requirement is reported but not an error (as before)
    rc, out, _ = exo(capsys, "scenario", "run", tiny, "--out", tmp_path / "bad", "--set", BREAK)
    assert rc == 0 and "theta_max_rad=2 FAIL" in out
    rc, _, err = exo(capsys, "scenario", "run", tiny, "--out", tmp_path / "bad", "--set", BREAK,
                     "--strict")
    assert rc == 1
    assert ("exo scenario run: --strict: test.tiny_position: theta_max_rad = 2 rad, "
            "requirement <= 1.5 rad (test: the link stays below 1.5 rad): FAIL") in err
    assert "1 failure, exit 1" in err


def test_strict_report_exits_1_on_a_failed_requirement(tiny: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    results = tmp_path / "results"
    assert exo(capsys, "scenario", "run", tiny, "--out", results / "ok")[0] == 0
    rc, _, err = exo(capsys, "report", "--results", results, "--strict")
    assert rc == 0 and "--strict" not in err
    assert exo(capsys, "scenario", "run", tiny, "--out", results / "bad", "--set", BREAK)[0] == 0
    assert exo(capsys, "report", "--results", results)[0] == 0
    rc, out, err = exo(capsys, "report", "--results", results, "--strict")
    assert rc == 1 and (results / "report.html").is_file() and "report.html" in out
    assert "test.tiny_position: theta_max_rad = 2 rad" in err and "FAIL" in err
    # a scenario that did not run is not a pass either
    (results / "broken").mkdir()
    (results / "broken" / "error.txt").write_text("boom\n")
    (results / "bad" / "metrics.json").unlink()
    (results / "bad" / "error.txt").write_text("boom\n")
    rc, _, err = exo(capsys, "report", "--results", results, "--strict")
    assert rc == 1 and "broken: did not run" in err


# ---- the report ----------------------------------------------------------------------------


def test_report_carries_date_version_commit_checksums_and_links(
        tiny: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from orchestrator import __version__

    results = tmp_path / "results"
    assert exo(capsys, "scenario", "run", tiny, "--out", results / "tiny")[0] == 0
    site = tmp_path / "site"
    rc, _, _ = exo(capsys, "report", "--results", results, "--out", site)
    assert rc == 0
    text = (site / "report.html").read_text()
    # the commit as git gives it (this checkout), or "unknown" where it is not one
    head = subprocess.run(["git", "-C", str(REPO_ROOT), "rev-parse", "HEAD"],
                          check=False, capture_output=True, text=True)
    commit = head.stdout.strip() if head.returncode == 0 else "unknown"
    assert commit in text
    # the checksum of every FMU the run used, computed here
    for fmu in ("ExoskeletonPlant", "PositionControl"):
        digest = hashlib.sha256((FMU_DIR / "fmi2" / f"{fmu}.fmu").read_bytes()).hexdigest()
        assert digest in text, fmu
    assert re.search(r"<th>written</th><td>\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00</td>", text)
    assert f"<td>{__version__} (fmpy " in text
    # links to the result folder and its files, relative to the page
    links = re.findall(r'href="([^"#]+)"', text)
    assert "../results/tiny/" in links and "../results/tiny/main.parquet" in links
    for href in links:
        assert (site / href).exists(), href
    # a page for narrow windows: the viewport, tables in boxes that scroll sideways
    assert "<meta name='viewport' content='width=device-width, initial-scale=1'>" in text
    assert ".scroll { overflow-x: auto;" in text
    assert text.count("<table") == text.count('<div class="scroll"><table') \
        + text.count("<div class='scroll'><table")


def test_report_flags_an_fmu_changed_since_the_run(tiny: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    results = tmp_path / "results"
    assert exo(capsys, "scenario", "run", tiny, "--out", results / "tiny")[0] == 0
    doc = (results / "tiny" / "metrics.json").read_text()
    sha = hashlib.sha256((FMU_DIR / "fmi2" / "PositionControl.fmu").read_bytes()).hexdigest()
    (results / "tiny" / "metrics.json").write_text(doc.replace(sha, "0" * 64))
    assert exo(capsys, "report", "--results", results)[0] == 0
    page = (results / "report.html").read_text()
    assert "0" * 64 in page and f"changed: <code>{sha}</code>" in page


def test_source_revision_outside_a_checkout_is_unknown(tmp_path: Path) -> None:
    assert source_revision(tmp_path) == {"commit": "unknown", "dirty": None}
    rev = source_revision()
    if rev["commit"] != "unknown":
        assert re.fullmatch(r"[0-9a-f]{40}", rev["commit"]) and isinstance(rev["dirty"], bool)
