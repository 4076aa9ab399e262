"""firmware/control builds under the contract-3 flags, for the host and (if installed) the
Cortex-M3, has no writable globals, and one source list covers every .c file."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from codegen import gains
from tests import control_lib as cl
from tests.toolchain import require_arm_toolchain


def test_sources_list_every_c_file_once() -> None:
    listed = [p.name for p in cl.sources()]
    assert len(listed) == len(set(listed))
    assert sorted(listed) == sorted(p.name for p in cl.CONTROL.glob("*.c"))


def test_ctypes_mirrors_match_c_layout() -> None:
    assert cl.layout_mismatches() == []


def test_double_promotion_flag_is_effective(tmp_path) -> None:
    # The flag set must reject an implicit float -> double promotion, else the compile check below
    # would prove nothing.
    bad = tmp_path / "bad.c"
    bad.write_text("float f(float x) { return x * 1.5; }\n")
    res = subprocess.run([cl.compiler(), *cl.CFLAGS, "-c", str(bad), "-o", str(tmp_path / "b.o")],
                         check=False, capture_output=True, text=True)
    assert res.returncode != 0 and "double-promotion" in res.stderr


@pytest.mark.parametrize("cross", [False, True], ids=["host", "cortex-m3"])
def test_compiles_with_contract_flags_and_no_globals(tmp_path, cross: bool) -> None:
    gen = gains.generate(tmp_path / "gen")
    if cross:
        cc = require_arm_toolchain()
        flags = ["-mcpu=cortex-m3", "-mthumb", *[f for f in cl.CFLAGS if f != "-ffp-contract=off"]]
        objdump = shutil.which("arm-none-eabi-objdump")
    else:
        cc, flags, objdump = cl.compiler(), cl.CFLAGS, shutil.which("objdump")
    objs = []
    for src in cl.sources():
        obj = tmp_path / (src.stem + ".o")
        res = subprocess.run([cc, *flags, "-Wconversion", f"-I{cl.CONTROL}", f"-I{gen}", "-c",
                              str(src), "-o", str(obj)], check=False,
                             capture_output=True, text=True)
        assert res.returncode == 0, res.stderr
        objs.append(str(obj))
    if objdump:
        # symbols in writable sections (.data, .bss, COMMON); const tables live in .rodata or,
        # with -fPIC and pointer members, .data.rel.ro (read-only after relocation)
        res = subprocess.run([objdump, "-t", *objs], capture_output=True, text=True, check=True)
        writable = []
        for ln in res.stdout.splitlines():
            parts = ln.split()
            secs = [w for w in parts if w.startswith((".data", ".bss", "*COM*", ".sdata", ".sbss"))]
            if " O " in ln and secs and not secs[0].startswith(".data.rel.ro"):
                writable.append(ln)
        assert writable == [], "writable data in the control library (docs/architecture.md, contract 3)"
