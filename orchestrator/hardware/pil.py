"""Processor in the loop: the firmware's ARM control step in an emulated Cortex-M3.

``exo pil`` loads ``build/firmware/exo_due.elf`` (pyelftools) and runs its own machine code in
Unicorn (Thumb-2, M profile) on an input trace of raw counts: by default one recorded from a
short co-simulation (record_trace: the plant + controller system of a scenario, output
interval = Ts), or a simulation result given with ``--trace``.  Sample by sample it compares
the outputs of ``due_control_step``

* with the controller FMU of the same preset (FMPy, FMU2Slave, doStep(Ts) per sample, the same
  parameters; ``max_abs_diff_<mode>``).  The FMU is compared with the ARM step in the FMU's
  configuration: the firmware evaluates one gain polynomial per sample (due_config.h
  DUE_GAIN_UPDATE_EVERY), the FMU all four, so the emulated controller gets the preset's
  gain_update_every before the comparison (_fmu_pass); the firmware as flashed against the FMU
  is reported beside (``max_abs_diff_fmu_as_flashed_<mode>``);
* with the host build of the same C files, as flashed (orchestrator.common.control_lib:
  ``due_control.c`` + the firmware/control sources of sources.txt, ``-ffp-contract=off``;
  ``max_abs_diff_host_<mode>``).

Identical results are the target wherever libm is not involved (the step calls none: sin/cos
are firmware/control/fastmath.c).  Which preset a firmware mode runs is read from the firmware
(mode_table: its exo_params after due_control_init against exo_params_set_preset of every
EXO_PRESET_* of exo_controller.h), which FMU runs a preset from the manifests' constant
``configuration`` (controller_fmus); no mode table is written here.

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
import re
import struct
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from orchestrator.common.control_lib import CONTROL_DIR, FIRMWARE_OUT, build_host_library
from orchestrator.common.paths import REPO_ROOT

MCK_HZ = 84_000_000
PERIOD_1KHZ = MCK_HZ // 1000
FWS = 4
REFILL = 2
IRQ_ENTRY_EXIT = 24

EXO_CONTROLLER_H = CONTROL_DIR / "exo_controller.h"
CONTROLLERS_DIR = REPO_ROOT / "firmware" / "controllers"
EXO_ADAPTER = "exo_adapter.c"


def preset_names() -> dict[int, str]:
    """The library's controller presets, number -> name: the ``EXO_PRESET_<NAME> = <n>``
    enumerators of firmware/control/exo_controller.h, lower-cased (the mode names of the
    metrics keys)."""
    text = EXO_CONTROLLER_H.read_text(encoding="utf-8")
    found = re.findall(r"\bEXO_PRESET_(\w+)\s*=\s*(\d+)", text)
    if not found:
        raise RuntimeError(f"{EXO_CONTROLLER_H}: no EXO_PRESET_* enumerators")
    return {int(v): n.lower() for n, v in found}


# names of the library presets in preset order; which firmware mode runs which preset is read
# from the firmware itself (mode_table), not from this order
MODES = tuple(name for _, name in sorted(preset_names().items()))


def controller_fmus() -> dict[int, str]:
    """Preset -> controller FMU name, from the manifests firmware/controllers/<Name>/manifest.toml
    that build on exo_adapter.c: their constant ``configuration`` is the preset they run."""
    out: dict[int, str] = {}
    for manifest in sorted(CONTROLLERS_DIR.glob("*/manifest.toml")):
        doc = tomllib.loads(manifest.read_text(encoding="utf-8"))
        if not any(Path(src).name == EXO_ADAPTER for src in doc["model"].get("sources", [])):
            continue  # another controller family (e.g. the VSA-MC adapter, its own presets)
        conf = [v for v in doc.get("variables", []) if v.get("name") == "configuration"]
        if len(conf) != 1 or "start" not in conf[0]:
            raise RuntimeError(f"{manifest}: no constant 'configuration' (the exo preset)")
        preset = int(conf[0]["start"])
        name = doc["model"]["name"]
        if preset in out:
            raise RuntimeError(f"presets: {out[preset]} and {name} both run preset {preset}")
        out[preset] = name
    return out


@dataclass(frozen=True)
class ModeInfo:
    mode: int          # firmware mode (struct due_params.mode, SET_MODE)
    preset: int        # EXO_PRESET_* it runs
    name: str          # preset name (metrics keys)
    fmu: str | None    # controller FMU running the same preset


@dataclass(frozen=True)
class ParamsLayout:
    """Byte offsets of the exo_params fields the PIL touches (host build; every field is 4
    bytes, so the ARM layout is the same, checked against the size of the ELF's object)."""
    size: int
    offsets: dict[str, int]


# fields of exo_params the firmware glue sets over the preset (due_control_init) and the
# controller FMU's parameters with the same meaning (FMU variable -> exo_params field)
GLUE_FIELDS = ("ts", "input_units", "gain_update_every")
FMU_PARAMS = {"Ts": "ts", "input_units": "input_units", "gainset_id": "gainset_id",
              "M_a": "M_a", "B_a": "B_a", "G_a": "G_a", "advantage": "advantage",
              "tau_pay_hand": "tau_pay_hand", "tau_pay_init": "tau_pay_init",
              "lqri_G_p": "lqri_G_p", "gain_update_every": "gain_update_every",
              "payload_gain": "payload_gain", "ff_stiffness": "ff_stiffness",
              "theta_d_max": "theta_d_max", "omega_m_max": "omega_m_max"}
INT_FIELDS = {"input_units", "gainset_id", "gain_update_every", "ff_stiffness"}


def params_layout() -> ParamsLayout:
    from orchestrator.common.control_lib import struct_defaults

    fields = sorted({*GLUE_FIELDS, *FMU_PARAMS.values(), "n_gear"})
    exprs = {"size": "sizeof p", **{f: f"(char *)&p.{f} - (char *)&p" for f in fields}}
    v = struct_defaults("exo_controller.h", "exo_params", "exo_params_set_defaults", exprs)
    return ParamsLayout(int(v.pop("size")), {k: int(x) for k, x in v.items()})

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
        # file-scope (static) objects: (source file, name) -> (address, size)
        self.local_objects: dict[tuple[str, str], tuple[int, int]] = {}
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
            current_file = ""
            for s in symtab.iter_symbols():
                kind = s.entry["st_info"]["type"]
                if kind == "STT_FILE":
                    current_file = s.name
                    continue
                if (s.name and kind == "STT_OBJECT"
                        and s.entry["st_info"]["bind"] == "STB_LOCAL"):
                    self.local_objects[(current_file, s.name)] = (s["st_value"], s["st_size"])
                if s.name and kind in ("STT_FUNC", "STT_OBJECT", "STT_NOTYPE"):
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

    def glue_object(self, name: str, source: str = "due_control.c") -> tuple[int, int]:
        """Address and size of a file-scope object of the firmware glue (e.g. the controller's
        exo_params ``P`` and exo_state ``S`` of due_control.c)."""
        hits = [v for (f, n), v in self.local_objects.items() if n == name and Path(f).name == source]
        if len(hits) != 1:
            raise ValueError(f"the ELF has {len(hits)} static objects {name!r} of {source}")
        return hits[0]

    def init_mode(self, mode: int, ts: float) -> Params:
        """due_control_init of firmware mode ``mode``; the parameters it wrote back."""
        self.write(SCRATCH, Params(mode=mode))
        ok, _ = self.call("due_control_init", SCRATCH, _f2u(ts), measure=False)
        if not ok:
            raise RuntimeError(f"firmware mode {mode}: due_control_init refused")
        return self.read(SCRATCH, Params)


def _word(buf: bytes, offset: int, field: str) -> float:
    return struct.unpack_from("<i" if field in INT_FIELDS else "<f", buf, offset)[0]


def mode_table(arm: ArmTarget, ts: float = 1e-3) -> list[ModeInfo]:
    """Which library preset each firmware mode runs, read from the firmware itself: for every
    mode 0..due_control_mode_count()-1, the exo_params the glue holds after due_control_init
    (its static ``P``) is compared with exo_params_set_preset(k) of every preset k of
    exo_controller.h, both run in the emulator, apart from the fields the glue sets over the
    preset (GLUE_FIELDS); exactly one preset must match.  The controller FMU of a preset is
    the manifest whose ``configuration`` is that preset (controller_fmus)."""
    cached = getattr(arm, "_mode_table", None)
    if cached is not None and cached[0] == ts:
        return cached[1]
    layout = params_layout()
    p_addr, p_size = arm.glue_object("P")
    if p_size != layout.size:
        raise RuntimeError(f"exo_params is {p_size} bytes in the ELF, {layout.size} on the host")
    names, fmus = preset_names(), controller_fmus()
    buf = SCRATCH + 0x400
    presets = {}
    for k in names:
        rc, _ = arm.call("exo_params_set_preset", buf, k, measure=False)
        if rc != 0:
            raise RuntimeError(f"exo_params_set_preset({k}) refused in the firmware")
        presets[k] = bytes(arm.uc.mem_read(buf, layout.size))
    masked = {layout.offsets[f] // 4 for f in GLUE_FIELDS}

    def words(b: bytes) -> list[bytes]:
        return [b[i:i + 4] for i in range(0, len(b), 4) if i // 4 not in masked]

    count, _ = arm.call("due_control_mode_count", measure=False)
    table = []
    for m in range(count):
        arm.init_mode(m, ts)
        held = words(bytes(arm.uc.mem_read(p_addr, layout.size)))
        hits = [k for k, b in presets.items() if words(b) == held]
        if len(hits) != 1:
            raise RuntimeError(f"firmware mode {m}: its exo_params match presets {hits} "
                               f"(expected exactly one of {sorted(names)})")
        table.append(ModeInfo(m, hits[0], names[hits[0]], fmus.get(hits[0])))
    arm._mode_table = (ts, table)  # type: ignore[attr-defined]
    arm._presets = presets  # type: ignore[attr-defined]
    return table


def mode_number(arm: ArmTarget, name: str) -> int:
    """Firmware mode of a preset name (gslqr_constant, ekf, ...)."""
    table = mode_table(arm)
    for info in table:
        if info.name == name:
            return info.mode
    raise ValueError(f"no firmware mode runs preset {name!r} (modes: "
                     f"{', '.join(i.name for i in table)})")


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


# the HAL outputs (due_hal_out) and the controller FMU output each is compared with (firmware
# due_control.c: theta_m_n = theta_m / n_gear in float, duty = duty_counts clamped to 0..4095)
OUTPUTS = (*OUT_FLOATS, *OUT_INTS)
FMU_OUTPUT = {"i_cmd": "i_cmd", "theta_p": "theta_p", "theta_m_n": "theta_m",
              "theta_ref": "theta_ref", "dtheta_p": "omega_p", "dtheta_m": "omega_m",
              "tau_act": "tau_act", "tau_vsm": "tau_vsm", "k_vsm": "k_vsm",
              "tau_pay": "tau_pay_hat", "faults": "faults", "duty": "duty_counts", "dir": "dir",
              "enable": "enable"}


class FmuTarget:
    """A controller FMU (build/fmus/fmi2/<name>.fmu) in FMPy as FMU2Slave, doStep(Ts) per sample."""

    def __init__(self, name: str) -> None:
        from fmpy import extract, read_model_description
        from fmpy.fmi2 import FMU2Slave

        from orchestrator.common.paths import fmu_path

        path = fmu_path(name, "2")
        md = read_model_description(str(path))
        if md.coSimulation is None:
            raise ValueError(f"{path} has no Co-Simulation interface")
        self.name = name
        self.vars = {v.name: v for v in md.modelVariables}
        missing = [n for n in (*FMU_OUTPUT.values(), "arm_encoder_raw", "motor_encoder_raw",
                               "loadcell_raw") if n not in self.vars]
        if missing:
            raise ValueError(f"{path}: no variables {', '.join(missing)}")
        self.dir = extract(str(path))
        self.fmu = FMU2Slave(guid=md.guid, unzipDirectory=self.dir, instanceName=name,
                             modelIdentifier=md.coSimulation.modelIdentifier)
        self.fmu.instantiate(loggingOn=False)
        self._in = [self.vars[n].valueReference
                    for n in ("arm_encoder_raw", "motor_encoder_raw", "loadcell_raw")]
        by_type: dict[str, list[tuple[str, int]]] = {"Real": [], "Integer": [], "Boolean": []}
        for hal, fmu_var in FMU_OUTPUT.items():
            v = self.vars[fmu_var]
            by_type[v.type].append((hal, v.valueReference))
        self._out = by_type

    def start(self, params: dict[str, float]) -> None:
        self.fmu.setupExperiment(startTime=0.0)
        for n, value in params.items():
            v = self.vars[n]
            if v.type == "Real":
                self.fmu.setReal([v.valueReference], [float(value)])
            else:
                self.fmu.setInteger([v.valueReference], [int(value)])
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def start_value(self, name: str) -> float | None:
        v = self.vars.get(name)
        return None if v is None or v.start is None else float(v.start)

    def step(self, t: float, h: float, x: HalIn) -> dict[str, float]:
        self.fmu.setReal(self._in, [float(x.arm_adc), float(x.motor_counts), float(x.loadcell_raw)])
        self.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=h)
        y: dict[str, float] = {}
        for kind, get in (("Real", self.fmu.getReal), ("Integer", self.fmu.getInteger),
                          ("Boolean", self.fmu.getBoolean)):
            pairs = self._out[kind]
            if pairs:
                for (hal, _), val in zip(pairs, get([vr for _, vr in pairs])):
                    y[hal] = float(val)
        return y

    def close(self) -> None:
        import shutil

        try:
            self.fmu.terminate()
        finally:
            self.fmu.freeInstance()
            shutil.rmtree(self.dir, ignore_errors=True)


def _fmu_as_hal(y: dict[str, float], n_gear: np.float32) -> dict[str, float]:
    """The FMU's outputs in the firmware's HAL terms (the glue's float conversions)."""
    out = dict(y)
    out["theta_m_n"] = float(np.float32(y["theta_m_n"]) / n_gear)
    out["duty"] = float(min(4095, max(0, int(y["duty"]))))
    return out


def _hal_values(y: HalOut) -> dict[str, float]:
    return {n: float(getattr(y, n)) for n in OUTPUTS}


def _accumulate(diffs: dict[str, float], a: dict[str, float], b: dict[str, float]) -> bool:
    """Largest |a - b| per output (inf when only one is finite; both NaN agree); True if any
    output differs."""
    bad = False
    for n in OUTPUTS:
        x, y = a[n], b[n]
        if x != y and not (math.isnan(x) and math.isnan(y)):
            bad = True
            d = abs(x - y) if math.isfinite(x) and math.isfinite(y) else math.inf
            diffs[n] = max(diffs[n], d)
    return bad


# ---- input traces ------------------------------------------------------------------------------
@dataclass
class Trace:
    motor_counts: np.ndarray
    arm_adc: np.ndarray
    loadcell_raw: np.ndarray
    source: str
    interval: float | None = None  # spacing of the recorded samples [s], when known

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
        bad = ~np.isfinite(cols[want]) | (cols[want] != np.round(cols[want]))
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f"{path}: column {names[0]!r} row {k} is {float(cols[want][k])!r}, "
                             "not an integer count")
    if len(cols["arm_encoder_raw"]) == 0:
        raise ValueError(f"{path}: no rows")
    interval = None
    if "time" in table.column_names and table.num_rows > 1:
        interval = float(np.median(np.diff(np.asarray(table.column("time").to_numpy(), float))))
    return Trace(cols["motor_encoder_raw"].astype(np.int32),
                 np.clip(cols["arm_encoder_raw"], 0, 4095).astype(np.uint16),
                 cols["loadcell_raw"].astype(np.int32), str(path), interval)


RAW_OUTPUTS = ("arm_encoder_raw", "motor_encoder_raw", "loadcell_raw")
DEFAULT_SCENARIO = "thesis.gslqr_robustness_m0"


def record_trace(out: Path, scenario: str = DEFAULT_SCENARIO, steps: int = 1000,
                 ts: float = 1e-3) -> Path:
    """Run the system of a scenario (plant + controller, the co-simulation master) for
    ``steps`` samples with the output interval = the control period ``ts``, record the
    plant's raw sensor outputs (the values the controller read at each sample instant), and
    write them to ``out/pil_trace.parquet`` (+ CSV, run configuration in the metadata)."""
    import pyarrow as pa

    from orchestrator.common import results
    from orchestrator.cosim import master
    from orchestrator.cosim.system import Ref, apply_overrides, build_system
    from orchestrator.scenarios.definition import load_scenario

    if steps < 2:
        raise ValueError(f"steps = {steps}: a trace needs at least 2 samples")
    sc = load_scenario(scenario)
    start = float(sc.system_raw.get("system", {}).get("start", 0.0))
    sets = [*sc.overrides, f"system.stop={start + (steps - 1) * ts!r}",
            f"system.output_interval={ts!r}"]
    system = build_system(apply_overrides(sc.system_raw, sets), source=sc.path)
    plants = [n for n, f in system.fmus.items()
              if all(r in f.variables and f.variables[r].causality == "output" for r in RAW_OUTPUTS)]
    if len(plants) != 1:
        raise ValueError(f"scenario {scenario}: {len(plants)} FMUs output {', '.join(RAW_OUTPUTS)} "
                         "(need exactly one plant)")
    refs = [Ref(plants[0], r) for r in RAW_OUTPUTS]
    res = master.simulate(system, record=refs)
    if len(res.time) != steps:
        raise RuntimeError(f"scenario {scenario}: {len(res.time)} samples recorded, {steps} asked")
    out.mkdir(parents=True, exist_ok=True)
    cfg = master.run_config(system, res)
    cfg["pil_trace"] = {"scenario": scenario, "steps": steps, "ts": ts}
    parquet, _ = results.write_timeseries(out, "pil_trace",
                                          pa.table({"time": res.time, **res.values}), cfg)
    return parquet


def recorded_trace(out: Path, scenario: str = DEFAULT_SCENARIO, steps: int = 1000,
                   ts: float = 1e-3) -> Trace:
    """record_trace, read back as a Trace (what ``exo pil`` runs without --trace)."""
    path = record_trace(out, scenario, steps, ts)
    trace = trace_from_results(path)
    trace.source = f"co-simulation of scenario {scenario}, {steps} samples ({path})"
    return trace


# ---- the comparison ------------------------------------------------------------------------------
@dataclass
class ModeResult:
    mode: str
    steps: int
    fmu: str | None
    # the ARM step in the controller FMU's configuration against the FMU (NaN: no FMU)
    max_abs_diff: float
    max_abs_diff_by_output: dict[str, float]
    mismatched_steps: int
    # the ARM step as flashed (due_config.h) against the host build of the same C
    host_max_abs_diff: float
    host_by_output: dict[str, float]
    host_mismatched_steps: int
    # the ARM step as flashed against the FMU (differs by the firmware's own settings, e.g. the
    # gain schedule evaluated one polynomial per sample, DUE_GAIN_UPDATE_EVERY)
    flashed_vs_fmu_by_output: dict[str, float] = field(default_factory=dict)
    fmu_params: dict[str, float] = field(default_factory=dict)
    fmu_start_differs: dict[str, list[float]] = field(default_factory=dict)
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
        flashed = max(self.flashed_vs_fmu_by_output.values(), default=math.nan)
        out = {
            f"max_abs_diff_{m}": self.max_abs_diff,
            f"mismatched_steps_{m}": float(self.mismatched_steps),
            f"max_abs_diff_host_{m}": self.host_max_abs_diff,
            f"mismatched_steps_host_{m}": float(self.host_mismatched_steps),
            f"max_abs_diff_fmu_as_flashed_{m}": flashed,
        }
        if len(cyc):
            out.update({
                f"instructions_mean_{m}": float(inst.mean()),
                f"instructions_max_{m}": float(inst.max()),
                f"cycles_step_mean_{m}": float(cyc.mean()),
                f"cycles_step_max_{m}": float(cyc.max()),
                f"cycles_step_max_zero_wait_{m}": float(cyc0.max()),
            })
        if len(isr) and len(cyc):
            out.update({
                f"cycles_isr_max_{m}": float(isr.max()),
                f"cpu_share_1khz_{m}": float(isr.max()) / PERIOD_1KHZ,
                f"cpu_share_1khz_control_only_{m}": float(cyc.max()) / PERIOD_1KHZ,
                f"cpu_share_1khz_zero_wait_{m}": float(cyc0.max() + isr.max() - cyc.max())
                / PERIOD_1KHZ,
            })
        return out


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


def _inputs(trace: Trace) -> list[HalIn]:
    """The HAL input of every sample (loadcell_new when the reading changed)."""
    xs, last = [], None
    for k in range(len(trace)):
        cell = int(trace.loadcell_raw[k])
        xs.append(HalIn(motor_counts=int(trace.motor_counts[k]), loadcell_raw=cell,
                        arm_adc=int(trace.arm_adc[k]), loadcell_new=int(cell != last)))
        last = cell
    return xs


IN_AT, OUT_AT = SCRATCH + 64, SCRATCH + 128


def _arm_step(arm: ArmTarget, x: HalIn, measure: bool) -> tuple[HalOut, Cost]:
    arm.write(IN_AT, x)
    _, cost = arm.call("due_control_step", IN_AT, OUT_AT, measure=measure)
    return arm.read(OUT_AT, HalOut), cost


def _fmu_pass(arm: ArmTarget, info: ModeInfo, xs: list[HalIn], ts: float,
              flashed: list[dict[str, float]]) -> dict[str, Any]:
    """The ARM step in the controller FMU's configuration against the FMU, sample by sample.

    The FMU's exo_params are its preset with its parameters written over (exo_adapter.c); the
    firmware's are the same preset with GLUE_FIELDS set by due_control_init.  So: initialise
    the firmware mode, give its ``P`` the preset's value of every glue field the FMU has no
    parameter for (none left since the FMUs have gain_update_every), re-run exo_controller_init(&S, &P) in the emulator, and
    start the FMU with every parameter it shares with exo_params set to the firmware's value."""
    assert info.fmu is not None
    layout = params_layout()
    off = layout.offsets
    p_addr, _ = arm.glue_object("P")
    s_addr, _ = arm.glue_object("S")
    arm.init_mode(info.mode, ts)
    held = bytearray(arm.uc.mem_read(p_addr, layout.size))
    preset = arm._presets[info.preset]  # type: ignore[attr-defined]
    for f in GLUE_FIELDS:
        if f not in FMU_PARAMS.values():
            held[off[f]:off[f] + 4] = preset[off[f]:off[f] + 4]
    arm.uc.mem_write(p_addr, bytes(held))
    arm.call("exo_controller_init", s_addr, p_addr, measure=False)

    fmu = FmuTarget(info.fmu)
    try:
        params = {n: _word(held, off[f], f) for n, f in FMU_PARAMS.items() if n in fmu.vars}
        starts = {}
        for n, value in params.items():
            st = fmu.start_value(n)
            same = st is not None and (float(np.float32(st)) == value if FMU_PARAMS[n] not in
                                       INT_FIELDS else int(st) == value)
            if not same:
                starts[n] = [st, value]
        fmu.start(params)
        h = params.get("Ts", ts)
        n_gear = np.float32(_word(held, off["n_gear"], "n_gear"))
        diffs = dict.fromkeys(OUTPUTS, 0.0)
        flashed_diffs = dict.fromkeys(OUTPUTS, 0.0)
        mismatched = 0
        for k, x in enumerate(xs):
            ya = _hal_values(_arm_step(arm, x, measure=False)[0])
            yf = _fmu_as_hal(fmu.step(k * h, h, x), n_gear)
            mismatched += _accumulate(diffs, ya, yf)
            _accumulate(flashed_diffs, flashed[k], yf)
    finally:
        fmu.close()
    return {"by_output": diffs, "mismatched": mismatched, "flashed": flashed_diffs,
            "params": params, "start_differs": starts}


def run_mode(arm: ArmTarget, host: HostTarget, mode: int, trace: Trace, ts: float = 1e-3,
             isr_steps: int = 20, cost_every: int = 10, fmu: bool = True) -> ModeResult:
    """Firmware mode ``mode`` on the trace: the ARM step as flashed against the host build
    (every step), its cost (every ``cost_every``-th step; the per-step cost varies little:
    branches of the safety checks and clamps) and that of ``isr_steps`` whole control
    interrupts; then, when ``fmu`` and a controller FMU runs the mode's preset, the ARM step in
    the FMU's configuration against the FMU (_fmu_pass)."""
    info = mode_table(arm, ts)[mode]
    arm.init_mode(mode, ts)
    if not host.init(Params(mode=mode), ts):
        raise RuntimeError(f"mode {mode}: due_control_init refused by the host build")
    xs = _inputs(trace)
    host_diffs = dict.fromkeys(OUTPUTS, 0.0)
    host_bad = 0
    costs = []
    flashed = []
    step_profile: dict[str, list[int]] = {}
    for k, x in enumerate(xs):
        measure = cost_every > 0 and k % cost_every == 0
        arm.profile = step_profile if measure else None
        ya, cost = _arm_step(arm, x, measure)
        arm.profile = None
        if measure:
            costs.append(cost)
        flashed.append(_hal_values(ya))
        host_bad += _accumulate(host_diffs, flashed[-1], _hal_values(host.step(x)))
    isr_profile: dict[str, list[int]] = {}
    arm.profile = isr_profile
    try:
        isr = _isr_costs(arm, trace, min(isr_steps, len(trace)))
    finally:
        arm.profile = None
    r = ModeResult(info.name, len(trace), info.fmu, math.nan, {}, 0, max(host_diffs.values()),
                   host_diffs, host_bad, step_cost=costs, isr_cost=isr,
                   step_profile=step_profile, isr_profile=isr_profile)
    if fmu and info.fmu is not None:
        f = _fmu_pass(arm, info, xs, ts, flashed)
        r.max_abs_diff = max(f["by_output"].values())
        r.max_abs_diff_by_output = f["by_output"]
        r.mismatched_steps = f["mismatched"]
        r.flashed_vs_fmu_by_output = f["flashed"]
        r.fmu_params = f["params"]
        r.fmu_start_differs = f["start_differs"]
    return r


def run(elf: Path, trace: Trace, modes: Sequence[int] | None = None, out: Path | None = None,
        isr_steps: int = 20, cost_every: int = 10, ts: float = 1e-3,
        fmu: bool = True) -> dict[str, float]:
    """PIL over the given firmware modes (default: all); writes metrics.json (and per-mode
    details) when out is set."""
    from orchestrator.common import results

    if not elf.is_file():
        raise FileNotFoundError(f"{elf} does not exist; build it with `make firmware`")
    arm = ArmTarget(elf)
    if arm.read_u32(arm.sym("due_hal_out_size")) != ctypes.sizeof(HalOut):
        raise RuntimeError("struct due_hal_out of the ELF differs from orchestrator.hardware.pil.HalOut")
    table = mode_table(arm, ts)
    modes = list(range(len(table))) if modes is None else list(modes)
    for m in modes:
        if not 0 <= m < len(table):
            raise ValueError(f"firmware mode {m} does not exist (0..{len(table) - 1})")
    host = HostTarget()
    metrics: dict[str, float] = {}
    details = {}
    for m in modes:
        r = run_mode(arm, host, m, trace, ts=ts, isr_steps=isr_steps, cost_every=cost_every,
                     fmu=fmu)
        metrics.update(r.summary())
        details[r.mode] = {"firmware_mode": m, "preset": table[m].preset, "fmu": r.fmu,
                           "max_abs_diff_by_output": r.max_abs_diff_by_output,
                           "mismatched_steps": r.mismatched_steps,
                           "host_max_abs_diff_by_output": r.host_by_output,
                           "fmu_as_flashed_max_abs_diff_by_output": r.flashed_vs_fmu_by_output,
                           "fmu_parameters": r.fmu_params,
                           "fmu_start_differs": r.fmu_start_differs,
                           "profile": r.profile_table()}
    if out is not None:
        note = None
        if trace.interval is not None and abs(trace.interval - ts) > 1e-9 * ts + 1e-12:
            note = (f"the trace's samples are {trace.interval:g} s apart; they are fed one per "
                    f"control period Ts = {ts:g} s")
        config = {"elf": str(elf), "elf_sha256": results.sha256_file(elf), "trace": trace.source,
                  "trace_interval_s": trace.interval, "trace_note": note, "ts": ts,
                  "steps": len(trace), "modes": [table[m].name for m in modes],
                  "mode_table": [vars(i) for i in table],
                  "cost_every": cost_every, "isr_steps": isr_steps,
                  "cycle_model": {"fws": FWS, "refill": REFILL, "irq_entry_exit": IRQ_ENTRY_EXIT,
                                  "mck_hz": MCK_HZ, "doc": "orchestrator/hardware/pil.py module docstring"},
                  "details": details, "tools": results.tool_versions()}
        out.mkdir(parents=True, exist_ok=True)
        results.write_metrics(out, metrics, config)
        (out / "pil_details.json").write_text(json.dumps(details, indent=2, sort_keys=True,
                                                         default=_json_number) + "\n")
        (out / "pil_profile.txt").write_text(format_profile(details))
    return metrics


def _json_number(x: Any) -> Any:
    return float(x) if isinstance(x, (np.floating, np.integer)) else str(x)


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
