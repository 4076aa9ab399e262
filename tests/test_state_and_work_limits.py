"""Issue 15: corrupted serialized FMU states and steps / time jumps too large to run.

A serialized state carries an FNV-1a checksum over its body, and a restored state is
re-validated (parameters and inputs against min/max and finiteness, the model's physical
checks, the controller memory's averaging windows) before anything is replaced.  A DoStep or a
Model Exchange time jump that needs more than 1e7 samples or internal steps is refused up
front.  The crash-prone cases run in a subprocess so that a crash fails the test instead of
killing the test run.
"""

from __future__ import annotations

import random
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

from tests.fmi_helpers import Instance, instance, raw_do_step, raw_time_event

REPO = Path(__file__).resolve().parents[1]
PLANT, CONTROLLER = "ExoskeletonPlant", "Lqri"
HEADER = 8 + 4 + 4 + 8 + 7 * 8   # the serialized header; the checksum is its last u64
BODY_FIXED = 4 + 2 + 6 * 8       # mode, flags, times, sample index and origin


def fnv1a64(data: bytes) -> int:
    h = 1469598103934665603
    for byte in data:
        h = ((h ^ byte) * 1099511628211) & 0xFFFFFFFFFFFFFFFF
    return h


def reseal(blob: bytes) -> bytes:
    """The blob with its checksum recomputed (a corruption the checksum cannot see)."""
    return blob[:HEADER - 8] + struct.pack("<Q", fnv1a64(blob[HEADER:])) + blob[HEADER:]


def _get_blob(inst: Instance) -> bytes:
    f = inst.fmu
    if inst.fmi_version == "2":
        return bytes(f.serializeFMUstate(f.getFMUstate()))
    return bytes(f.serializeFMUState(f.getFMUState()))


def _restore(inst: Instance, blob: bytes) -> None:
    f = inst.fmu
    if inst.fmi_version == "2":
        f.setFMUstate(f.deSerializeFMUstate(blob))
    else:
        f.setFMUState(f.deserializeFMUState(blob))


def _run(inst: Instance, t: float, n: int, h: float) -> tuple[float, list[float]]:
    outs = [n_ for n_, v in inst.vars.items()
            if v.causality == "output" and v.type in ("Real", "Float64")]
    for _ in range(n):
        inst.step(t, h)
        t += h
    return t, [inst.get(o) for o in outs]


def _step_of(model: str) -> float:
    return 0.001 if model == CONTROLLER else 0.005


def flip_bytes_child(model: str, version: str, seed: int, trials: int) -> None:
    """Run in a subprocess: flip random bytes of a serialized state; every DeSerialize is
    rejected with a message (or, should the checksum pass, the instance still behaves); the
    instance then continues exactly as from the good state."""
    rng = random.Random(seed)
    h = _step_of(model)
    with instance(model, version, "CS") as inst:
        t, _ = _run(inst, 0.0, 10, h)
        good = _get_blob(inst)
        _, ref = _run(inst, t, 5, h)
        _restore(inst, good)
        rejected = 0
        for _ in range(trials):
            bad = bytearray(good)
            for _ in range(rng.randint(1, 4)):
                k = rng.randrange(len(bad))
                bad[k] ^= 1 << rng.randrange(8)
            if bytes(bad) == good:
                continue
            inst.messages.clear()
            try:
                _restore(inst, bytes(bad))
            except FMICallException:
                assert inst.messages, "rejected without a message"
                rejected += 1
                continue
            _run(inst, t, 2, h)              # accepted: it must still step
            _restore(inst, good)
        _restore(inst, good)
        _, again = _run(inst, t, 5, h)
        assert again == ref
        print(f"rejected {rejected} of {trials}")


def _in_subprocess(call: str) -> subprocess.CompletedProcess[str]:
    code = f"import tests.test_state_and_work_limits as m; m.{call}"
    return subprocess.run([sys.executable, "-c", code], check=False, cwd=REPO, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.parametrize("version", ("2", "3"))
@pytest.mark.parametrize("model", (PLANT, CONTROLLER))
def test_flipped_bytes_of_a_serialized_state_are_rejected(model: str, version: str) -> None:
    r = _in_subprocess(f"flip_bytes_child({model!r}, {version!r}, 15, 300)")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "rejected 300 of 300" in r.stdout


def _controller_window_offset(blob: bytes) -> int:
    """Offset in blob of arm_diff.window (8) of the exo controller memory: arm_diff is window,
    initialised, avg[16]; motor_diff (window 2) follows it."""
    arm, motor = struct.pack("<ii", 8, 1), struct.pack("<ii", 2, 1)
    k = blob.find(arm)
    while k >= 0:
        if blob[k + 8 + 64:k + 8 + 64 + 8] == motor:
            return k
        k = blob.find(arm, k + 1)
    raise AssertionError("averaging window not found in the serialized memory")


def window_child(version: str) -> None:
    with instance(CONTROLLER, version, "CS") as inst:
        t, _ = _run(inst, 0.0, 10, 0.001)
        good = _get_blob(inst)
        k = _controller_window_offset(good)
        bad = good[:k] + struct.pack("<i", 100000) + good[k + 4:]
        with pytest.raises(FMICallException):
            _restore(inst, reseal(bad))
        assert any("arm_diff.window = 100000 is outside 1..16" in m for m in inst.messages), \
            inst.messages
        _run(inst, t, 5, 0.001)  # the instance is as it was
        print("ok")


@pytest.mark.parametrize("version", ("2", "3"))
def test_resealed_state_with_a_bad_averaging_window_is_rejected(version: str) -> None:
    r = _in_subprocess(f"window_child({version!r})")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ok" in r.stdout


@pytest.mark.parametrize("version", ("2", "3"))
def test_resealed_state_with_a_parameter_out_of_range_is_rejected(version: str) -> None:
    with instance(PLANT, version, "CS", initialize=False) as inst:
        name, v = next((n, v) for n, v in inst.vars.items()
                       if v.causality == "parameter" and v.type in ("Real", "Float64")
                       and v.min is not None and v.start is not None
                       and float(v.start) > float(v.min) and v.variability == "fixed")
        marker = float(v.start) * (1.0 + 1e-9)   # a value found once in the state
        below = float(v.min) - 1.0
        inst.initialize(**{name: marker})
        t, _ = _run(inst, 0.0, 4, 0.005)
        good = _get_blob(inst)
        start = HEADER + BODY_FIXED
        k = good.find(struct.pack("<d", marker), start)
        assert k >= 0
        assert good.find(struct.pack("<d", marker), k + 1) < 0
        bad = good[:k] + struct.pack("<d", below) + good[k + 8:]
        t0 = time.monotonic()
        with pytest.raises(FMICallException):
            _restore(inst, reseal(bad))
        assert any(f"restored state has {name} = {below:.17g} outside" in m
                   for m in inst.messages), \
            inst.messages
        _run(inst, t, 2, 0.005)
        assert inst.get(name) == marker
        assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize("version", ("2", "3"))
def test_checksum_mismatch_names_the_corruption(version: str) -> None:
    with instance(PLANT, version, "CS") as inst:
        good = _get_blob(inst)
        bad = bytearray(good)
        bad[-1] ^= 0x10
        with pytest.raises(FMICallException):
            _restore(inst, bytes(bad))
        assert any("serialized state is corrupt (checksum mismatch" in m
                   for m in inst.messages), inst.messages


# ---- work limits ----------------------------------------------------------------------------

@pytest.mark.parametrize("version", ("2", "3"))
def test_huge_sampled_step_is_refused(version: str) -> None:
    with instance(CONTROLLER, version, "CS") as inst:
        step = raw_do_step(inst)
        t0 = time.monotonic()
        assert step(0.0, 1e20) == 3
        assert any("communication step 1e+20 s needs 1e+23 samples of Ts" in m
                   and "more than the limit of 10000000 samples per DoStep" in m
                   for m in inst.messages), inst.messages
        assert step(0.0, 0.001) == 0   # nothing was run, the instance goes on
        assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize("version", ("2", "3"))
def test_huge_plant_step_is_refused(version: str) -> None:
    with instance(PLANT, version, "CS") as inst:
        step = raw_do_step(inst)
        t0 = time.monotonic()
        assert step(0.0, 1e300) == 3
        assert any("communication step 1.0000000000000001e+300 s needs at least" in m
                   and "internal steps of cs_max_step = 0.001" in m
                   and "more than the limit of 10000000 per DoStep" in m
                   for m in inst.messages), inst.messages
        assert step(0.0, 0.005) == 0
        assert time.monotonic() - t0 < 5.0


@pytest.mark.parametrize("version", ("2", "3"))
def test_me_time_jump_past_too_many_samples_is_refused(version: str) -> None:
    with instance(CONTROLLER, version, "ME") as inst:
        event = raw_time_event(inst)
        t0 = time.monotonic()
        status, _ = event(1e300)
        assert status == 3
        assert any("sample periods (Ts = 0.001" in m
                   and "more than the limit of 10000000 samples per call" in m
                   for m in inst.messages), inst.messages
        assert time.monotonic() - t0 < 5.0
