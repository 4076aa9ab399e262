"""Processor in the loop: the firmware ELF's control step in Unicorn against the host build."""

from __future__ import annotations

import pytest

from orchestrator.common import control_lib as fb
from orchestrator.hardware import firmware as fw

pytestmark = pytest.mark.usefixtures("arm_toolchain")


@pytest.fixture(scope="module")
def arm():
    from orchestrator.hardware import pil

    elf = fw.build_firmware()[0]
    return pil.ArmTarget(elf)


def test_instruction_count_matches_a_per_instruction_hook(arm):
    """The block-based counter against an independent per-instruction count (UC_HOOK_CODE)."""
    import unicorn

    from orchestrator.hardware import pil

    p = pil.Params(mode=0)
    arm.write(pil.SCRATCH, p)
    arm.call("due_control_init", pil.SCRATCH, pil._f2u(1e-3), measure=False)
    x = pil.HalIn(motor_counts=-1000, loadcell_raw=-5000, arm_adc=2100, loadcell_new=1)
    arm.write(pil.SCRATCH + 64, x)
    n = [0]
    it_covered = [0]

    def on_block(uc, address, size, _):
        for ins in arm.cs.disasm(bytes(uc.mem_read(address, size)), address):
            if ins.mnemonic.startswith("it"):
                it_covered[0] += len(ins.mnemonic) - 1  # it, itt, ite, ittt ... : 1..4

    hooks = [arm.uc.hook_add(unicorn.UC_HOOK_CODE, lambda *a: n.__setitem__(0, n[0] + 1)),
             arm.uc.hook_add(unicorn.UC_HOOK_BLOCK, on_block)]
    arm.uc.ctl_flush_tb()
    _, cost = arm.call("due_control_step", pil.SCRATCH + 64, pil.SCRATCH + 128)
    for h in hooks:
        arm.uc.hook_del(h)
    # Unicorn's per-instruction hook skips the instructions of an IT block whose condition
    # fails; the Cortex-M3 still spends a cycle on each (TRM 18.2), and the block counter
    # counts them.  So: code-hook count <= block count <= code-hook count + IT-covered.
    assert n[0] > 1000
    assert n[0] <= cost.instructions <= n[0] + it_covered[0]
    assert cost.cycles >= cost.cycles_zero_wait >= cost.instructions


def test_pil_matches_host_build_and_reports_budget(arm, tmp_path):
    import json

    from orchestrator.hardware import pil

    host = pil.HostTarget()
    trace = pil.generated_trace(120, seed=3)
    for name in ("gslqr_constant", "lqri", "ekf"):
        r = pil.run_mode(arm, host, pil.mode_number(arm, name), trace, isr_steps=2,
                         cost_every=40, fmu=False)
        s = r.summary()
        assert r.mode == name
        # bit for bit: no libm in the step (sin/cos are firmware/control/fastmath.c), float
        # arithmetic without contraction on both sides (-ffp-contract=off on the host)
        assert r.host_max_abs_diff == 0 and r.host_mismatched_steps == 0, (name, r.host_by_output)
        assert 0 < s[f"cpu_share_1khz_{name}"] < 5
        # the ISR contains a control step; compared with the mean step, because the largest
        # step is the first after init (all four gain polynomials; the firmware evaluates one
        # per sample afterwards, DUE_GAIN_UPDATE_EVERY) and the ISR runs are in steady state
        assert s[f"cycles_isr_max_{name}"] > s[f"cycles_step_mean_{name}"]
    m = pil.run(fb.FIRMWARE_OUT / "exo_due.elf", pil.generated_trace(30), modes=[0],
                out=tmp_path, isr_steps=1, cost_every=15)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert set(m) == set(doc["metrics"])
    assert "cpu_share_1khz_gslqr_constant" in m and "max_abs_diff_gslqr_constant" in m
    assert doc["config"]["details"]["gslqr_constant"]["fmu"] == "GsLqrConstant"
    with pytest.raises(ValueError, match="firmware mode 99"):
        pil.run(fb.FIRMWARE_OUT / "exo_due.elf", pil.generated_trace(3), modes=[99])


def test_per_function_profile_adds_up_to_the_step_cost(arm):
    """The per-function breakdown (ELF symbol ranges) partitions the cycles that the totals
    count: its sum equals the summed step and ISR costs; the telemetry framing shows up only
    in the ISR, the EKF only in EKF mode, and calls to the soft-float multiply are counted."""
    from orchestrator.hardware import pil

    host = pil.HostTarget()
    assert arm.function_at(arm.sym("due_control_step") & ~1) == "due_control_step"
    assert arm.function_at(pil.SCRATCH) == "?"
    trace = pil.generated_trace(6, seed=1)
    for mode in ("gslqr_constant", "ekf"):
        r = pil.run_mode(arm, host, pil.mode_number(arm, mode), trace, isr_steps=2, cost_every=3,
                         fmu=False)
        assert sum(v[0] for v in r.step_profile.values()) == sum(c.cycles for c in r.step_cost)
        assert sum(v[1] for v in r.step_profile.values()) == sum(c.instructions for c in r.step_cost)
        assert sum(v[0] for v in r.isr_profile.values()) == sum(c.cycles for c in r.isr_cost)
        assert "control_timer_irq" in r.isr_profile and "control_timer_irq" not in r.step_profile
        assert ("ekf_predict" in r.step_profile) == (mode == "ekf")
        assert r.step_profile["exo_controller_step"][2] == len(r.step_cost)  # one call a step
        rows = r.profile_table(top=5)
        assert len(rows) == 5 and rows[0]["isr_cycles"] >= rows[-1]["isr_cycles"]
        text = pil.format_profile({mode: {"profile": rows}})
        assert rows[0]["function"][:32] in text


# ---- the controller FMUs on a trace recorded from a co-simulation -----------------------------
@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    from orchestrator.hardware import pil

    path = pil.record_trace(tmp_path_factory.mktemp("pil_trace"), steps=300)
    return pil.trace_from_results(path)


def test_mode_table_is_read_from_the_firmware_and_the_fmus(arm):
    """Every firmware mode runs one distinct library preset, and the FMU named for it runs
    the same preset: checked against the built FMU's own modelDescription (its constant
    'configuration'), and its parameter starts against the values the firmware's
    due_control_init writes back (M_a, B_a, G_a, advantage in float)."""
    import numpy as np
    from fmpy import read_model_description

    from orchestrator.common.paths import fmu_path
    from orchestrator.hardware import pil

    table = pil.mode_table(arm)
    assert len(table) == arm.call("due_control_mode_count", measure=False)[0] == 8
    assert len({i.preset for i in table}) == len(table)
    for info in table:
        assert info.fmu is not None, info
        md = read_model_description(str(fmu_path(info.fmu)))
        v = {x.name: x for x in md.modelVariables}
        assert int(v["configuration"].start) == info.preset, info
        back = arm.init_mode(info.mode, 1e-3)
        for fmu_name, field in (("M_a", "m_a"), ("B_a", "b_a"), ("G_a", "g_a"),
                                ("advantage", "advantage")):
            assert np.float32(float(v[fmu_name].start)) == np.float32(getattr(back, field)), \
                (info, fmu_name)
    with pytest.raises(ValueError, match="no firmware mode runs preset 'nonsense'"):
        pil.mode_number(arm, "nonsense")


def test_arm_step_equals_the_controller_fmu_on_a_recorded_trace(arm, recorded):
    """The emulated ARM step and the controller FMU (FMPy, doStep(Ts) per sample) fed the raw
    counts a co-simulation recorded: every shared output (duty, dir, enable, current command,
    reference, filtered angles and speeds, VSM torque and stiffness, payload estimate, faults)
    is bit-identical at every sample, in GS-LQR (gain schedule), LQRI and EKF (fastmath
    sin/cos) modes, with the firmware as flashed: it evaluates one gain polynomial per sample
    (DUE_GAIN_UPDATE_EVERY 4) and the FMU is started with its gain_update_every = 4 (the FMU's
    own default is the library's 1, every sample)."""
    import numpy as np

    from orchestrator.hardware import pil

    assert recorded.interval == pytest.approx(1e-3, rel=1e-9)
    assert len(recorded) == 300
    # a trace that moves: the load cell and the motor encoder change over the 0.3 s
    assert np.ptp(recorded.loadcell_raw) > 1000 and np.ptp(recorded.motor_counts) > 100
    host = pil.HostTarget()
    for name, fmu in (("gslqr_constant", "GsLqrConstant"), ("lqri", "Lqri"),
                      ("ekf", "GsLqrEkf")):
        r = pil.run_mode(arm, host, pil.mode_number(arm, name), recorded, isr_steps=0,
                         cost_every=0)
        assert r.fmu == fmu
        assert set(r.max_abs_diff_by_output) == set(pil.OUTPUTS)
        assert r.max_abs_diff == 0 and r.mismatched_steps == 0, (name, r.max_abs_diff_by_output)
        assert r.host_max_abs_diff == 0, (name, r.host_by_output)
        assert r.fmu_start_differs == {"gain_update_every": [1.0, 4]}
        assert r.fmu_params["Ts"] == np.float32(1e-3)
        assert r.fmu_params["gain_update_every"] == 4
        flashed = r.flashed_vs_fmu_by_output
        assert max(flashed.values()) == 0, (name, flashed)
        s = r.summary()
        assert s[f"max_abs_diff_{name}"] == 0
        assert f"cpu_share_1khz_{name}" not in s  # nothing costed


def test_recorded_trace_errors(tmp_path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    from orchestrator.hardware import pil

    with pytest.raises(ValueError, match="at least 2 samples"):
        pil.record_trace(tmp_path, steps=1)
    pq.write_table(pa.table({"time": [0.0, 1e-3], "plant.arm_encoder_raw": [1.0, 2.0],
                             "plant.motor_encoder_raw": [0.0, 0.5],
                             "plant.loadcell_raw": [0.0, 0.0]}), tmp_path / "bad.parquet")
    with pytest.raises(ValueError, match="motor_encoder_raw.*row 1 is 0.5"):
        pil.trace_from_results(tmp_path / "bad.parquet")
    pq.write_table(pa.table({"time": [0.0], "plant.arm_encoder_raw": [1.0]}), tmp_path / "few.parquet")
    with pytest.raises(ValueError, match="no column 'motor_encoder_raw'"):
        pil.trace_from_results(tmp_path / "few.parquet")


def test_every_controller_parameter_reaches_the_pil_comparison():
    """Each tunable parameter of the exo controller FMUs (exo_variables.toml and the controller
    manifests) is written into the firmware's exo_params for the ARM-vs-FMU comparison, except
    `reference`, which selects the high level instead of setting a field (exo_adapter.c)."""
    import tomllib
    from pathlib import Path

    from orchestrator.hardware import pil

    root = Path(__file__).resolve().parent.parent / "firmware" / "controllers"
    names = set()
    for f in [root / "exo_variables.toml", *root.glob("*/manifest.toml")]:
        doc = tomllib.loads(f.read_text())
        if f.name == "manifest.toml" and "../exo_variables.toml" not in doc["model"].get(
                "include", []):
            continue   # the VSA-MC controllers have their own adapter
        names |= {v["name"] for v in doc.get("variables", []) if v["causality"] == "parameter"}
    assert names - set(pil.FMU_PARAMS) == {"reference"}
