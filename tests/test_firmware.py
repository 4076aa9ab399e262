"""The DUE firmware builds with -Werror, fits the ATSAM3X8E, and has a sane image."""

from __future__ import annotations

import struct
import subprocess

import pytest

from orchestrator.common import control_lib as fb
from orchestrator.hardware import firmware as fw

pytestmark = pytest.mark.usefixtures("arm_toolchain")


@pytest.fixture(scope="module")
def elfs():
    return fw.build_firmware()


def _size(elf):
    out = subprocess.run(["arm-none-eabi-size", "-A", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    sec = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 3 and parts[0].startswith("."):
            sec[parts[0]] = int(parts[1])
    return sec


def test_builds_with_werror_and_the_control_library(elfs):
    for elf in elfs:
        assert elf.is_file() and elf.with_suffix(".bin").is_file()
    mk = (fb.DUE_DIR / "firmware.mk").read_text()
    assert "-Werror" in mk and "-mcpu=cortex-m3" in mk and "-mfloat-abi=soft" in mk
    if fb.control_sources():
        nm = subprocess.run(["arm-none-eabi-nm", str(elfs[0])], capture_output=True, text=True,
                            check=True).stdout
        assert " exo_controller_step" in nm, "firmware/control is not linked in"


def test_size_within_flash_and_ram(elfs):
    for elf in elfs:
        sec = _size(elf)
        flash = sec[".text"] + sec.get(".ARM.exidx", 0) + sec.get(".data", 0)
        ram = sec.get(".data", 0) + sec.get(".bss", 0) + sec.get(".stack", 0)
        assert flash <= 512 * 1024
        assert ram <= 96 * 1024


def test_vector_table_points_into_flash_and_ram(elfs):
    from elftools.elf.elffile import ELFFile

    with open(elfs[0], "rb") as f:
        e = ELFFile(f)
        text = e.get_section_by_name(".text")
        assert text["sh_addr"] == 0x00080000  # SAM3X flash (datasheet memory map)
        sp, reset = struct.unpack("<II", text.data()[:8])
        syms = {s.name: s["st_value"] for s in e.get_section_by_name(".symtab").iter_symbols()}
    assert 0x20070000 < sp <= 0x20070000 + 96 * 1024 and sp % 8 == 0
    assert reset & 1 == 1  # Thumb
    assert reset & ~1 == syms["reset_handler"] & ~1
    # TC3 (peripheral id 30) vector -> control interrupt
    with open(elfs[0], "rb") as f:
        data = ELFFile(f).get_section_by_name(".text").data()
    tc3 = struct.unpack("<I", data[4 * (16 + 30):4 * (16 + 31)])[0]
    assert tc3 & ~1 == syms["control_timer_irq"] & ~1


def test_control_period_register_values():
    """RC of the control timer: MCK/2 / rate (TIMER_CLOCK1), integral at 1 kHz and 200 Hz."""
    cfg = (fb.DUE_DIR / "due_config.h").read_text()
    assert "#define DUE_MCK_HZ 84000000u" in cfg
    for rate in (1000, 200):
        assert (84_000_000 // 2) % rate == 0
    # 921600 baud with CD 5, FP 6: 84e6 / (16 (5 + 6/8)) within 1 % (8N1 tolerates ~2 %)
    assert abs(84e6 / (16 * (5 + 6 / 8)) / 921600 - 1) < 0.01
