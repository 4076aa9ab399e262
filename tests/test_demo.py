"""The default demo's section 3.2.3 experiments run end to end and write complete results."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pyarrow.parquet as pq

from orchestrator.common.results import read_config
from orchestrator.interop import verification as experiments


def test_section_3_2_3_experiments_write_results(tmp_path: Path) -> None:
    metrics = experiments.run_all(tmp_path)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["metrics"] == metrics
    assert (tmp_path / "section_3_2_3.png").stat().st_size > 10_000
    for exp in experiments.EXPERIMENTS:
        for tag in ("me", "cs"):
            table = pq.read_table(tmp_path / f"{exp.name}_{tag}.parquet")
            assert table.num_rows > 100
            assert (tmp_path / f"{exp.name}_{tag}.csv").is_file()
            config = read_config(tmp_path / f"{exp.name}_{tag}.parquet")
            assert len(config["fmu_sha256"]) == 64 and config["experiment"] == exp.name
        # CVode on Model Exchange and the FMU's own Dormand-Prince agree
        assert metrics[f"{exp.name}.max_abs_diff_me_cs"] < 1e-4
    for name in ("free_vibration_M0", "free_vibration_M1.1"):
        f, f_lin = metrics[f"{name}.frequency_hz"], metrics[f"{name}.frequency_linear_hz"]
        # friction and the large release angle shift it, but it is the link's mode
        assert math.isfinite(f) and abs(f / f_lin - 1.0) < 0.15
    # the motor steps lift the arm (positive current drives theta_p positive)
    assert metrics["motor_input_M0_0.25A.theta_p_final"] > 0.1
    assert metrics["motor_input_M1.1_1A.theta_p_final"] > 0.1
