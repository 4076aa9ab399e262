"""exo report: the HTML page from scenario results."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator.scenarios.report import write_report
from orchestrator.scenarios.run import run_scenario


def test_report_lists_metrics_figures_and_failures(tmp_path: Path) -> None:
    results = tmp_path / "scenarios"
    run_scenario("thesis.sensorless_torque", results / "thesis.sensorless_torque",
                 overrides=["system.stop=4.0"])
    (results / "broken").mkdir()
    (results / "broken" / "error.txt").write_text("boom: the master failed\n")
    page = write_report(results, tmp_path / "site")
    text = page.read_text()
    assert "thesis.sensorless_torque" in text and "tau_error_nm" in text
    assert "Table 7.6" in text and "did not run" in text and "boom" in text
    assert 'class="pass"' in text or 'class="fail"' in text
    imgs = list((tmp_path / "site" / "figures").glob("*.png"))
    assert imgs and all(i.name in text for i in imgs)


def test_report_without_results_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="does not exist"):
        write_report(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no scenario results"):
        write_report(tmp_path / "empty")
