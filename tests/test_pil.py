"""Processor in the loop: the firmware ELF's control step in Unicorn against the host build."""

from __future__ import annotations

import pytest

from orchestrator import firmware_build as fb

pytestmark = pytest.mark.skipif(
    fb.arm_toolchain() is None,
    reason="LOUD SKIP: arm-none-eabi-gcc is not installed (tools/setup.sh installs it; CI must have it)")


@pytest.fixture(scope="module")
def arm():
    if not fb.control_sources():
        pytest.skip("firmware/control/sources.txt does not exist yet: no control step to compare")
    from orchestrator import pil

    elf = fb.build_firmware()[0]
    return pil.ArmTarget(elf)


def test_instruction_count_matches_a_per_instruction_hook(arm):
    """The block-based counter against an independent per-instruction count (UC_HOOK_CODE)."""
    import unicorn

    from orchestrator import pil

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

    from orchestrator import pil

    host = pil.HostTarget()
    trace = pil.generated_trace(120, seed=3)
    for mode in (pil.MODES.index("gslqr_constant"), pil.MODES.index("lqri"),
                 pil.MODES.index("ekf")):
        r = pil.run_mode(arm, host, mode, trace, isr_steps=2, cost_every=40)
        s = r.summary()
        name = pil.MODES[mode]
        # the HAL outputs the board writes agree; floats agree to libm differences
        # (newlib's sinf/cosf against glibc's, used by the payload estimate and the EKF)
        assert r.max_abs_diff_by_output["enable"] == 0
        assert r.max_abs_diff_by_output["dir"] == 0
        assert r.max_abs_diff_by_output["duty"] <= 1
        for out in ("theta_p", "theta_m_n", "tau_vsm", "k_vsm"):
            assert r.max_abs_diff_by_output[out] <= 1e-5, (name, out)
        if name != "ekf":
            assert r.max_abs_diff <= 1e-6, (name, r.max_abs_diff_by_output)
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


def test_per_function_profile_adds_up_to_the_step_cost(arm):
    """The per-function breakdown (ELF symbol ranges) partitions the cycles that the totals
    count: its sum equals the summed step and ISR costs; the telemetry framing shows up only
    in the ISR, the EKF only in EKF mode, and calls to the soft-float multiply are counted."""
    from orchestrator import pil

    host = pil.HostTarget()
    assert arm.function_at(arm.sym("due_control_step") & ~1) == "due_control_step"
    assert arm.function_at(pil.SCRATCH) == "?"
    trace = pil.generated_trace(6, seed=1)
    for mode in ("gslqr_constant", "ekf"):
        r = pil.run_mode(arm, host, pil.MODES.index(mode), trace, isr_steps=2, cost_every=3)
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
