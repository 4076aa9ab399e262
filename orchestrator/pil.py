"""Processor in the loop: the firmware's ARM control step in an emulated Cortex-M3.

``exo pil`` loads ``build/firmware/exo_due.elf`` (pyelftools), runs its own machine code in
Unicorn (Thumb-2, M profile) on an input trace, and compares, step by step, the outputs of
``due_control_step`` with the host build of the same C files (orchestrator.firmware_build:
``due_control.c`` + the firmware/control sources of sources.txt, ``-ffp-contract=off``).
Identical results are the target wherever libm is not involved.

Cycle model (stated; Cortex-M3 TRM r2p1 Table 18-1, SAM3X datasheet 18.4.1.1):

* each executed basic block is disassembled once (Capstone) and costed per instruction class:
  data processing, MOV, compare, shifts, extend, IT: 1; MUL: 1; MLA/MLS: 2; UMULL/SMULL: 5,
  UMLAL/SMLAL: 7 (upper bounds of 3-5 and 4-7, early termination ignored); SDIV/UDIV: 12
  (upper bound of 2-12); single load or store: 2; LDRD/STRD: 3; LDM/STM/PUSH/POP: 1 + N
  registers; TBB/TBH: 2;
* a taken branch (the next block does not start where the previous one ended) costs the
  pipeline refill P = 2 (mid of 1-3) plus the flash wait states FWS = 4 at 84 MHz, because the
  SAM3X flash has no branch-target cache: the target's 128-bit line is a fresh 5-cycle access;
* sequential fetch: the flash delivers 16 bytes per FWS + 1 = 5 cycles, so a block costs at
  least ceil(bytes / 16) * 5 cycles;
* every data read from flash (constants, tables, literal pools) adds FWS = 4;
* no memory contention, no interrupt entry/exit (12 cycles each, added once per step).

Profile: every costed block and flash read is also booked to the ELF function symbol whose
address range holds it (self cost; a branch to a function's first instruction counts as a call);
``run`` writes the mean per step as ``pil_profile.txt`` and into ``pil_details.json``.

The same counts at zero wait states (FWS = 0) give a lower bound, reported beside.  The CPU
share is cycles per step over the 84,000 cycles of a 1 ms period.  Besides the control step,
the whole control interrupt (``control_timer_irq``: sensor reads, control step, safety layer,
ESCON write and the telemetry frame, COBS + CRC) is run with the peripheral registers mapped
as plain memory, which gives the step cost "with telemetry on".
"""

from __future__ import annotations

import bisect
import ctypes
import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.firmware_build import FIRMWARE_OUT, build_host_library

MCK_HZ = 84_000_000
PERIOD_1KHZ = MCK_HZ // 1000
FWS = 4
REFILL = 2
IRQ_ENTRY_EXIT = 24

MODES = ("gslqr_constant", "gslqr_adaptive", "gslqr_modified", "low_impedance", "lqri",
         "sensorless", "ekf", "position")

FLASH = (0x00080000, 512 * 1024)
RAM = (0x20070000, 96 * 1024)
PERIPH = (0x40000000, 0x00100000)
SYSTEM = (0xE0000000, 0x00100000)  # DWT, SCB, NVIC as plain memory
SCRATCH = 0x20084000  # above the firmware's stack, inside SRAM1
RETURN = FLASH[0] + FLASH[1] - 16


# ---- the HAL structs (due_control.h), identical on both ABIs ---------------------------------
class HalIn(ctypes.Structure):
    _fields_ = [("motor_counts", ctypes.c_int32), ("loadcell_raw", ctypes.c_int32),
                ("arm_adc", ctypes.c_uint16), ("loadcell_new", ctypes.c_uint8),
                ("reserved", ctypes.c_uint8)]


OUT_FLOATS = ("i_cmd", "theta_p", "theta_m_n", "theta_ref", "dtheta_p", "dtheta_m", "tau_act",
              "tau_vsm", "k_vsm", "tau_pay")
OUT_INTS = ("faults", "duty", "dir", "enable")


class HalOut(ctypes.Structure):
    _fields_ = [*[(n, ctypes.c_float) for n in OUT_FLOATS], ("faults", ctypes.c_uint32),
                ("duty", ctypes.c_uint16), ("dir", ctypes.c_uint8), ("enable", ctypes.c_uint8)]


class Params(ctypes.Structure):
    _fields_ = [("m_a", ctypes.c_float), ("b_a", ctypes.c_float), ("g_a", ctypes.c_float),
                ("advantage", ctypes.c_float), ("mode", ctypes.c_uint32)]


def _f2u(x: float) -> int:
    return struct.unpack("<I", struct.pack("<f", x))[0]


# ---- cycle model ----------------------------------------------------------------------------
def instruction_cycles(mnemonic: str, op_str: str) -> int:
    """Core cycles of one instruction (without branch refill and flash waits)."""
    m = mnemonic.split(".")[0].lower()
    base = m[:-2] if len(m) > 3 and m[-2:] in _CONDS and m[:-2] in _KNOWN else m
    if base in ("umull", "smull"):
        return 5
    if base in ("umlal", "smlal"):
        return 7
    if base in ("sdiv", "udiv"):
        return 12
    if base in ("mla", "mls"):
        return 2
    if base in ("ldrd", "strd"):
        return 3
    if base in ("push", "pop", "ldm", "stm", "ldmia", "stmia", "ldmdb", "stmdb", "ldmfd",
                "stmfd"):
        return 1 + max(1, op_str.count(",") + 1 - ("!" in op_str.split(",")[0]))
    if base in ("tbb", "tbh"):
        return 2
    if base.startswith(("ldr", "str")):
        return 2
    return 1


_CONDS = {"eq", "ne", "cs", "cc", "hs", "lo", "mi", "pl", "vs", "vc", "hi", "ls", "ge", "lt",
          "gt", "le", "al"}
_KNOWN = {"umull", "smull", "umlal", "smlal", "sdiv", "udiv", "mla", "mls", "ldrd", "strd", "pop",
          "push", "ldm", "stm", "tbb", "tbh", "ldr", "str", "ldrb", "strb", "ldrh", "strh", "b",
          "bx", "bl", "blx", "mov"}


@dataclass
class Cost:
    instructions: int = 0
    cycles: int = 0          # stated model (FWS = 4)
    cycles_zero_wait: int = 0  # FWS = 0 lower bound
    flash_reads: int = 0

    def add(self, other: Cost) -> None:
        self.instructions += other.instructions
        self.cycles += other.cycles
        self.cycles_zero_wait += other.cycles_zero_wait
        self.flash_reads += other.flash_reads


@dataclass
class _Block:
    instructions: int
    core: int
    nbytes: int


class ArmTarget:
    """The firmware ELF in Unicorn, with the cost hooks."""

    def __init__(self, elf: Path):
        import capstone
        import unicorn
        import unicorn.arm_const as A
        from elftools.elf.elffile import ELFFile

        self._A = A
        self.uc = unicorn.Uc(unicorn.UC_ARCH_ARM, unicorn.UC_MODE_THUMB | unicorn.UC_MODE_MCLASS)
        for base, size in (FLASH, RAM, PERIPH, SYSTEM):
            self.uc.mem_map(base, size)
        self.symbols: dict[str, int] = {}
        funcs: list[tuple[int, int, str]] = []
        with open(elf, "rb") as f:
            e = ELFFile(f)
            if e["e_machine"] != "EM_ARM":
                raise ValueError(f"{elf} is not an ARM ELF")
            for seg in e.iter_segments():
                if seg["p_type"] != "PT_LOAD" or seg["p_filesz"] == 0:
                    continue
                data = seg.data()
                self.uc.mem_write(seg["p_paddr"], data)
                if seg["p_vaddr"] != seg["p_paddr"]:
                    self.uc.mem_write(seg["p_vaddr"], data)  # .data initial values
            symtab = e.get_section_by_name(".symtab")
            if symtab is None:
                raise ValueError(f"{elf} has no symbol table")
            for s in symtab.iter_symbols():
                if s.name and s.entry["st_info"]["type"] in ("STT_FUNC", "STT_OBJECT", "STT_NOTYPE"):
                    self.symbols.setdefault(s.name, s["st_value"])
                if s.name and s.entry["st_info"]["type"] == "STT_FUNC" and s["st_size"] > 0:
                    funcs.append((s["st_value"] & ~1, s["st_size"], s.name))
        # function ranges for the per-function profile (Thumb symbols carry bit 0 set)
        funcs.sort()
        self._func_start = [a for a, _, _ in funcs]
        self._func_end = [a + n for a, n, _ in funcs]
        self._func_name = [name for _, _, name in funcs]
        self._func_start_set = set(self._func_start)
        self._block_func: dict[tuple[int, int], str] = {}
        self.profile: dict[str, list[int]] | None = None  # name -> [cycles, instructions, calls]
        self._cur_func = "?"
        self.uc.mem_write(RETURN, b"\x00\xbf" * 4)  # NOPs where calls return
        self.cs = capstone.Cs(capstone.CS_ARCH_ARM, capstone.CS_MODE_THUMB | capstone.CS_MODE_MCLASS)
        self._blocks: dict[tuple[int, int], _Block] = {}
        self._prev_end: int | None = None
        self.cost = Cost()
        self._unicorn = unicorn
        self._hooks: list[int] = []

    def _measure(self, on: bool) -> None:
        """Cost hooks on (slow: a Python call per executed block) or off (native speed)."""
        if on and not self._hooks:
            uc = self._unicorn
            self._hooks = [self.uc.hook_add(uc.UC_HOOK_BLOCK, self._on_block),
                           self.uc.hook_add(uc.UC_HOOK_MEM_READ, self._on_flash_read,
                                            begin=FLASH[0], end=FLASH[0] + FLASH[1] - 1)]
        elif not on and self._hooks:
            for h in self._hooks:
                self.uc.hook_del(h)
            self._hooks = []
        else:
            return
        # Blocks translated while the hooks were off (or on) carry that state: retranslate.
        self.uc.ctl_flush_tb()

    def sym(self, name: str) -> int:
        if name not in self.symbols:
            raise ValueError(f"symbol {name!r} is not in the firmware ELF")
        return self.symbols[name]

    # -- hooks --
    def _block(self, address: int, size: int) -> _Block:
        key = (address, size)
        b = self._blocks.get(key)
        if b is None:
            code = bytes(self.uc.mem_read(address, size))
            n = core = 0
            for ins in self.cs.disasm(code, address):
                n += 1
                core += instruction_cycles(ins.mnemonic, ins.op_str)
            b = _Block(n, core, size)
            self._blocks[key] = b
        return b

    def function_at(self, address: int) -> str:
        """Name of the ELF function symbol whose range holds address ('?' outside all)."""
        i = bisect.bisect_right(self._func_start, address) - 1
        if i >= 0 and address < self._func_end[i]:
            return self._func_name[i]
        return "?"

    def _on_block(self, uc: Any, address: int, size: int, _user: Any) -> None:
        b = self._block(address, size)
        taken = self._prev_end is not None and address != self._prev_end
        fetch = -(-b.nbytes // 16) * (FWS + 1)
        cycles = max(b.core, fetch) + (REFILL + FWS if taken else 0)
        self.cost.instructions += b.instructions
        self.cost.cycles += cycles
        self.cost.cycles_zero_wait += b.core + (REFILL if taken else 0)
        self._prev_end = address + size
        if self.profile is not None:
            key = (address, size)
            name = self._block_func.get(key)
            if name is None:
                name = self._block_func[key] = self.function_at(address)
            self._cur_func = name
            row = self.profile.setdefault(name, [0, 0, 0])
            row[0] += cycles
            row[1] += b.instructions
            if taken and address in self._func_start_set:
                row[2] += 1  # entered at its first instruction by a branch: a call

    def _on_flash_read(self, uc: Any, access: int, address: int, size: int, value: int,
                       _user: Any) -> None:
        self.cost.flash_reads += 1
        self.cost.cycles += FWS
        if self.profile is not None:
            self.profile.setdefault(self._cur_func, [0, 0, 0])[0] += FWS

    # -- calls --
    def call(self, name: str, *args: int, measure: bool = True) -> tuple[int, Cost]:
        """Call a firmware function with up to four word arguments (AAPCS, soft float);
        the cost is counted when ``measure``."""
        A = self._A
        self._measure(measure)
        regs = (A.UC_ARM_REG_R0, A.UC_ARM_REG_R1, A.UC_ARM_REG_R2, A.UC_ARM_REG_R3)
        for r, v in zip(regs, args):
            self.uc.reg_write(r, v & 0xFFFFFFFF)
        self.uc.reg_write(A.UC_ARM_REG_SP, self.sym("_estack"))
        self.uc.reg_write(A.UC_ARM_REG_LR, RETURN | 1)
        self.cost = Cost()
        self._prev_end = None
        self.uc.emu_start(self.sym(name) | 1, RETURN, timeout=0, count=50_000_000)
        return self.uc.reg_read(A.UC_ARM_REG_R0), self.cost

    def write(self, address: int, obj: ctypes.Structure) -> None:
        self.uc.mem_write(address, bytes(obj))

    def read(self, address: int, cls: type) -> Any:
        return cls.from_buffer_copy(bytes(self.uc.mem_read(address, ctypes.sizeof(cls))))

    def read_u32(self, address: int) -> int:
        return struct.unpack("<I", bytes(self.uc.mem_read(address, 4)))[0]

    def write_u32(self, address: int, value: int) -> None:
        self.uc.mem_write(address, struct.pack("<I", value & 0xFFFFFFFF))


class HostTarget:
    """The same C compiled for this machine (ctypes)."""

    def __init__(self) -> None:
        self.lib = ctypes.CDLL(str(build_host_library()))
        self.lib.due_control_init.argtypes = [ctypes.POINTER(Params), ctypes.c_float]
        self.lib.due_control_step.argtypes = [ctypes.POINTER(HalIn), ctypes.POINTER(HalOut)]

    def init(self, p: Params, ts: float) -> int:
        return int(self.lib.due_control_init(ctypes.byref(p), ts))

    def step(self, x: HalIn) -> HalOut:
        y = HalOut()
        self.lib.due_control_step(ctypes.byref(x), ctypes.byref(y))
        return y


# ---- input traces ------------------------------------------------------------------------------
@dataclass
class Trace:
    motor_counts: np.ndarray
    arm_adc: np.ndarray
    loadcell_raw: np.ndarray
    source: str

    def __len__(self) -> int:
        return len(self.arm_adc)


def generated_trace(steps: int, ts: float = 1e-3, seed: int = 0) -> Trace:
    """Raw sensor counts of a slow arm motion with interaction torque and noise, through the
    inverse of the Appendix C calibrations (theta_p = 1.5201e-3 raw - 3.0754, theta_m =
    -1.8021e-3 raw + 2.1791 with theta_m = n (theta_p + theta_d), n = 270) and Eq. 6.6
    (tau_act = 4.626e-5 raw + 0.2458).  The load cell updates at 80 Hz (HX711)."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps) * ts
    theta_p = 0.5 * np.sin(2 * np.pi * 0.5 * t) + 0.1
    theta_d = 0.02 * np.sin(2 * np.pi * 1.3 * t)
    theta_m = 270.0 * (theta_p + theta_d)
    tau_act = 0.8 * np.sin(2 * np.pi * 0.7 * t)
    arm = np.clip(np.round((theta_p + 3.0754) / 1.5201e-3 + rng.normal(0, 1.0, steps)), 0, 4095)
    motor = np.floor((theta_m - 2.1791) / -1.8021e-3)
    cell = np.round((tau_act - 0.2458) / 4.626e-5 + rng.normal(0, 20.0, steps))
    hold = np.floor(t * 80.0)  # HX711 sample-and-hold at 80 Hz
    idx = np.searchsorted(hold, hold, side="left")
    cell = cell[idx]
    return Trace(motor.astype(np.int32), arm.astype(np.uint16), cell.astype(np.int32),
                 f"generated (seed {seed}, {steps} steps)")


def trace_from_results(path: Path) -> Trace:
    """Raw counts from a simulation result (Parquet or CSV) with the plant's sensor outputs
    arm_encoder_raw, motor_encoder_raw, loadcell_raw (columns may carry an instance prefix)."""
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = pq.read_table(path) if path.suffix == ".parquet" else pacsv.read_csv(path)
    cols = {}
    for want in ("arm_encoder_raw", "motor_encoder_raw", "loadcell_raw"):
        names = [c for c in table.column_names if c == want or c.endswith("." + want)]
        if not names:
            raise ValueError(f"{path}: no column {want!r} (have {', '.join(table.column_names)})")
        cols[want] = np.asarray(table.column(names[0]).to_numpy(), dtype=np.float64)
    return Trace(cols["motor_encoder_raw"].astype(np.int32),
                 np.clip(cols["arm_encoder_raw"], 0, 4095).astype(np.uint16),
                 cols["loadcell_raw"].astype(np.int32), str(path))


# ---- the comparison ------------------------------------------------------------------------------
@dataclass
class ModeResult:
    mode: str
    steps: int
    max_abs_diff: float
    max_abs_diff_by_output: dict[str, float]
    mismatched_steps: int
    step_cost: list[Cost] = field(default_factory=list)
    isr_cost: list[Cost] = field(default_factory=list)
    # per-function self cost summed over the costed steps / ISR runs: name -> [cycles,
    # instructions, calls]; divide by len(step_cost) / len(isr_cost) for a mean per step
    step_profile: dict[str, list[int]] = field(default_factory=dict)
    isr_profile: dict[str, list[int]] = field(default_factory=dict)

    def profile_table(self, top: int = 25) -> list[dict[str, Any]]:
        """The mean self cost per step of each function (control step and whole ISR), largest
        first; the soft-float and libm helpers appear under their own names."""
        ns, ni = max(1, len(self.step_cost)), max(1, len(self.isr_cost))
        names = set(self.step_profile) | set(self.isr_profile)
        rows = []
        for n in names:
            c, i, k = self.step_profile.get(n, [0, 0, 0])
            ic, ii, ik = self.isr_profile.get(n, [0, 0, 0])
            rows.append({"function": n, "step_cycles": c / ns, "step_instructions": i / ns,
                         "step_calls": k / ns, "isr_cycles": ic / ni,
                         "isr_instructions": ii / ni, "isr_calls": ik / ni})
        rows.sort(key=lambda r: -r["isr_cycles"])
        return rows[:top]

    def summary(self) -> dict[str, float]:
        inst = np.array([c.instructions for c in self.step_cost], dtype=float)
        cyc = np.array([c.cycles for c in self.step_cost], dtype=float)
        cyc0 = np.array([c.cycles_zero_wait for c in self.step_cost], dtype=float)
        isr = np.array([c.cycles for c in self.isr_cost], dtype=float) + IRQ_ENTRY_EXIT
        m = self.mode
        return {
            f"max_abs_diff_{m}": self.max_abs_diff,
            f"mismatched_steps_{m}": float(self.mismatched_steps),
            f"instructions_mean_{m}": float(inst.mean()),
            f"instructions_max_{m}": float(inst.max()),
            f"cycles_step_mean_{m}": float(cyc.mean()),
            f"cycles_step_max_{m}": float(cyc.max()),
            f"cycles_step_max_zero_wait_{m}": float(cyc0.max()),
            f"cycles_isr_max_{m}": float(isr.max()),
            f"cpu_share_1khz_{m}": float(isr.max()) / PERIOD_1KHZ,
            f"cpu_share_1khz_control_only_{m}": float(cyc.max()) / PERIOD_1KHZ,
            f"cpu_share_1khz_zero_wait_{m}": float(cyc0.max() + isr.max() - cyc.max())
            / PERIOD_1KHZ,
        }


def _isr_costs(arm: ArmTarget, trace: Trace, n: int) -> list[Cost]:
    """Run the whole control interrupt n times with the peripherals as plain memory (the
    per-function profile goes on accumulating into arm.profile when that is set)."""
    adc_isr, adc_cdr7, qdec_cv, us_tcr = 0x400C0030, 0x400C006C, 0x40080010, 0x4009810C
    costs = []
    for k in range(n):
        arm.write_u32(adc_isr, 1 << 7)  # end of conversion of channel 7
        arm.write_u32(adc_cdr7, int(trace.arm_adc[k]))
        arm.write_u32(qdec_cv, int(trace.motor_counts[k]))
        arm.write_u32(us_tcr, 0)  # PDC idle: the telemetry frame goes out every step
        _, cost = arm.call("control_timer_irq")
        if arm.read_u32(us_tcr) == 0:
            raise RuntimeError("control_timer_irq sent no telemetry frame in the emulator")
        costs.append(cost)
    return costs


def run_mode(arm: ArmTarget, host: HostTarget, mode: int, trace: Trace, ts: float = 1e-3,
             isr_steps: int = 20, cost_every: int = 10) -> ModeResult:
    """Compare every step's outputs; count the cost of every ``cost_every``-th step (the
    per-step cost varies little: branches of the safety checks and clamps) and of
    ``isr_steps`` whole control interrupts."""
    p_arm, p_host = Params(mode=mode), Params(mode=mode)
    arm.write(SCRATCH, p_arm)
    ok_arm, _ = arm.call("due_control_init", SCRATCH, _f2u(ts), measure=False)
    ok_host = host.init(p_host, ts)
    if not (ok_arm and ok_host):
        raise RuntimeError(f"mode {mode}: due_control_init refused (ARM {ok_arm}, host {ok_host})")
    in_at, out_at = SCRATCH + 64, SCRATCH + 128
    diffs = {n: 0.0 for n in (*OUT_FLOATS, *OUT_INTS)}
    mismatched = 0
    costs = []
    last = -1
    step_profile: dict[str, list[int]] = {}
    for k in range(len(trace)):
        x = HalIn(motor_counts=int(trace.motor_counts[k]), loadcell_raw=int(trace.loadcell_raw[k]),
                  arm_adc=int(trace.arm_adc[k]), loadcell_new=int(trace.loadcell_raw[k] != last))
        last = int(trace.loadcell_raw[k])
        arm.write(in_at, x)
        measure = k % cost_every == 0
        arm.profile = step_profile if measure else None
        _, cost = arm.call("due_control_step", in_at, out_at, measure=measure)
        arm.profile = None
        if measure:
            costs.append(cost)
        ya = arm.read(out_at, HalOut)
        yh = host.step(x)
        bad = False
        for n in (*OUT_FLOATS, *OUT_INTS):
            a, h = float(getattr(ya, n)), float(getattr(yh, n))
            if a != h and not (math.isnan(a) and math.isnan(h)):
                bad = True
                d = abs(a - h) if math.isfinite(a) and math.isfinite(h) else math.inf
                diffs[n] = max(diffs[n], d)
        mismatched += bad
    isr_profile: dict[str, list[int]] = {}
    arm.profile = isr_profile
    try:
        isr = _isr_costs(arm, trace, min(isr_steps, len(trace)))
    finally:
        arm.profile = None
    return ModeResult(MODES[mode], len(trace), max(diffs.values()), diffs, mismatched, costs, isr,
                      step_profile, isr_profile)


def run(elf: Path, trace: Trace, modes: Sequence[int] = tuple(range(len(MODES))),
        out: Path | None = None, isr_steps: int = 20, cost_every: int = 10) -> dict[str, float]:
    """PIL over the given modes; writes metrics.json (and per-mode details) when out is set."""
    from orchestrator import results

    if not elf.is_file():
        raise FileNotFoundError(f"{elf} does not exist; build it with `make firmware`")
    arm = ArmTarget(elf)
    if arm.read_u32(arm.sym("due_hal_out_size")) != ctypes.sizeof(HalOut):
        raise RuntimeError("struct due_hal_out of the ELF differs from orchestrator.pil.HalOut")
    host = HostTarget()
    metrics: dict[str, float] = {}
    details = {}
    for m in modes:
        r = run_mode(arm, host, m, trace, isr_steps=isr_steps, cost_every=cost_every)
        metrics.update(r.summary())
        details[r.mode] = {"max_abs_diff_by_output": r.max_abs_diff_by_output,
                           "profile": r.profile_table()}
    if out is not None:
        config = {"elf": str(elf), "elf_sha256": results.sha256_file(elf), "trace": trace.source,
                  "steps": len(trace), "modes": [MODES[m] for m in modes],
                  "cost_every": cost_every, "isr_steps": isr_steps,
                  "cycle_model": {"fws": FWS, "refill": REFILL, "irq_entry_exit": IRQ_ENTRY_EXIT,
                                  "mck_hz": MCK_HZ, "doc": "orchestrator/pil.py module docstring"},
                  "details": details, "tools": results.tool_versions()}
        results.write_metrics(out, metrics, config)
        (out / "pil_details.json").write_text(json.dumps(details, indent=2, sort_keys=True) + "\n")
        (out / "pil_profile.txt").write_text(format_profile(details))
    return metrics


def format_profile(details: dict[str, Any]) -> str:
    """The per-function tables of run()'s details as text (mean self cycles per step)."""
    lines = []
    for mode, d in details.items():
        lines.append(f"== {mode}: self cycles per step (control step | whole ISR), calls per step")
        lines.append(f"{'function':32s} {'step cyc':>9s} {'calls':>6s} {'ISR cyc':>9s} {'calls':>6s}")
        for r in d["profile"]:
            lines.append(f"{r['function'][:32]:32s} {r['step_cycles']:9.0f} {r['step_calls']:6.1f} "
                         f"{r['isr_cycles']:9.0f} {r['isr_calls']:6.1f}")
        lines.append("")
    return "\n".join(lines)


DEFAULT_ELF = FIRMWARE_OUT / "exo_due.elf"
