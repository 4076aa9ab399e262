"""Telemetry protocol: host decoder against standard vectors and the firmware's own C."""

from __future__ import annotations

import ctypes
import itertools
import math
import os
import random
import struct
import threading
import time

import pytest

from orchestrator.common.control_lib import build_host_library
from orchestrator.hardware import telemetry as tm

# COBS examples of Cheshire and Baker's encoding (as tabulated in the COBS literature).
COBS_VECTORS = [
    (b"\x00", b"\x01\x01"),
    (b"\x00\x00", b"\x01\x01\x01"),
    (b"\x00\x11\x00", b"\x01\x02\x11\x01"),
    (b"\x11\x22\x00\x33", b"\x03\x11\x22\x02\x33"),
    (b"\x11\x22\x33\x44", b"\x05\x11\x22\x33\x44"),
    (b"\x11\x00\x00\x00", b"\x02\x11\x01\x01\x01"),
    (bytes(range(1, 255)), b"\xff" + bytes(range(1, 255))),
    (bytes(range(255)), b"\x01\xff" + bytes(range(1, 255))),
    (bytes(range(1, 256)), b"\xff" + bytes(range(1, 255)) + b"\x02\xff"),
    (bytes(range(2, 256)) + b"\x00", b"\xff" + bytes(range(2, 256)) + b"\x01\x01"),
    (bytes(range(3, 256)) + b"\x00\x01", b"\xfe" + bytes(range(3, 256)) + b"\x02\x01"),
]


@pytest.fixture(scope="module")
def clib():
    lib = ctypes.CDLL(str(build_host_library()))
    lib.protocol_crc16.restype = ctypes.c_uint16
    lib.protocol_cobs_encode.restype = ctypes.c_size_t
    lib.protocol_cobs_decode.restype = ctypes.c_long
    lib.protocol_frame_encode.restype = ctypes.c_size_t
    lib.protocol_frame_decode.restype = ctypes.c_long
    lib.protocol_telemetry_pack.restype = ctypes.c_size_t
    lib.protocol_command_parse.restype = ctypes.c_uint8
    lib.protocol_ack_pack.restype = ctypes.c_size_t
    for f in ("protocol_cobs_encode", "protocol_cobs_decode", "protocol_frame_encode",
              "protocol_frame_decode"):
        getattr(lib, f).argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p,
                                    ctypes.c_size_t]
    lib.protocol_crc16.argtypes = [ctypes.c_char_p, ctypes.c_size_t]
    return lib


def c_cobs(lib, data: bytes) -> bytes:
    out = ctypes.create_string_buffer(len(data) + len(data) // 254 + 2)
    n = lib.protocol_cobs_encode(data, len(data), out, len(out))
    return out.raw[:n]


def c_frame(lib, payload: bytes) -> bytes:
    out = ctypes.create_string_buffer(300)
    n = lib.protocol_frame_encode(payload, len(payload), out, len(out))
    assert n > 0
    return out.raw[:n]


def c_unframe(lib, frame: bytes) -> bytes | None:
    out = ctypes.create_string_buffer(300)
    n = lib.protocol_frame_decode(frame, len(frame), out, len(out))
    return None if n < 0 else out.raw[:n]


def test_crc16_check_value(clib):
    # CRC-16/CCITT-FALSE check value (catalogue of parametrised CRC algorithms)
    assert tm.crc16(b"123456789") == 0x29B1
    assert clib.protocol_crc16(b"123456789", 9) == 0x29B1
    assert clib.protocol_crc16(b"", 0) == 0xFFFF


def _crc16_bitwise(data: bytes) -> int:
    """CRC-16/CCITT-FALSE by its definition: MSB first, one polynomial step per bit."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
            crc &= 0xFFFF
    return crc


def test_table_driven_crc16_equals_the_bitwise_definition(clib):
    """The firmware's table CRC: every one of the 256 entries is reached by a single-byte message
    (crc = 0xFF00 ^ T[0xFF ^ b]), then random messages of every length up to a frame."""
    for b in range(256):
        assert clib.protocol_crc16(bytes([b]), 1) == _crc16_bitwise(bytes([b])), b
    rng = random.Random(7)
    for n in range(80):
        msg = bytes(rng.randrange(256) for _ in range(n))
        assert clib.protocol_crc16(msg, n) == _crc16_bitwise(msg), n


@pytest.mark.parametrize("raw,enc", COBS_VECTORS)
def test_cobs_vectors_python_and_c(clib, raw, enc):
    assert tm.cobs_encode(raw) == enc
    assert c_cobs(clib, raw) == enc
    assert tm.cobs_decode(enc) == raw
    out = ctypes.create_string_buffer(400)
    assert clib.protocol_cobs_decode(enc, len(enc), out, len(out)) == len(raw)
    assert out.raw[:len(raw)] == raw


def test_random_frames_agree_between_c_and_python(clib):
    rng = random.Random(7)
    for _ in range(300):
        payload = bytes(rng.choice([0, 0, 1, 255, rng.randrange(256)])
                        for _ in range(rng.randrange(1, 129)))
        f = c_frame(clib, payload)
        assert f == tm.encode_frame(payload)
        assert f[-1] == 0 and 0 not in f[:-1]
        assert tm.decode_frame(f[:-1]) == payload
        assert c_unframe(clib, f[:-1]) == payload


def test_corrupted_truncated_and_fuzzed_frames_are_rejected(clib):
    rng = random.Random(11)
    payload = bytes(range(40))
    good = tm.encode_frame(payload)[:-1]
    # every single-bit flip is caught (CRC-16 detects all 1- and 2-bit errors)
    for i in range(len(good)):
        for bit in range(8):
            bad = bytearray(good)
            bad[i] ^= 1 << bit
            if 0 in bad:
                continue  # a delimiter splits the frame; covered by the reader test
            with pytest.raises(tm.ProtocolError):
                tm.decode_frame(bytes(bad))
            assert c_unframe(clib, bytes(bad)) is None
    for cut in range(1, len(good)):
        with pytest.raises(tm.ProtocolError):
            tm.decode_frame(good[:cut])
        assert c_unframe(clib, good[:cut]) is None
    # random garbage: never crashes; whatever it accepts must carry a valid CRC
    reader = tm.FrameReader()
    accepted = list(reader.feed(bytes(rng.randrange(256) for _ in range(20000))))
    for p in accepted:
        assert len(p) >= 1
    assert reader.rejected > 0
    # resynchronisation: the first good frame after the next delimiter is recovered
    out = list(reader.feed(b"\x13\x37\x00" + tm.encode_frame(payload)))
    assert out[-1] == payload


def _c_telemetry_frame(clib, values: dict) -> bytes:
    proto = tm.load_protocol()
    ctype = {"u8": ctypes.c_uint8, "u16": ctypes.c_uint16, "u32": ctypes.c_uint32,
             "i32": ctypes.c_int32, "f32": ctypes.c_float}

    class T(ctypes.Structure):
        _fields_ = [(f.name, ctype[f.wire]) for f in proto.fields]

    t = T(**values)
    buf = ctypes.create_string_buffer(200)
    n = clib.protocol_telemetry_pack(ctypes.byref(t), buf, len(buf))
    assert n == 1 + proto.record_size
    return c_frame(clib, buf.raw[:n])


def _sample(k: int) -> dict:
    proto = tm.load_protocol()
    vals = {}
    for i, f in enumerate(proto.fields):
        if f.wire == "f32":
            vals[f.name] = struct.unpack("<f", struct.pack("<f", math.sin(k + i) * 10 ** (i % 4)))[0]
        elif f.wire == "i32":
            vals[f.name] = (-1) ** k * (k * 1000 + i)
        else:
            vals[f.name] = (k * 7 + i) % 200
    vals["seq"] = k
    vals["tick"] = k
    vals["version"] = 1
    return vals


def test_c_telemetry_record_decodes_field_by_field(clib):
    for k in range(20):
        vals = _sample(k)
        payload = tm.decode_frame(_c_telemetry_frame(clib, vals)[:-1])
        assert tm.decode_telemetry(payload) == vals
        assert tm.encode_telemetry(vals) == payload


def _c_parse(clib, payload: bytes):
    class Cmd(ctypes.Structure):
        _fields_ = [("seq", ctypes.c_uint8), ("id", ctypes.c_uint8), ("mode", ctypes.c_uint8),
                    ("decimation", ctypes.c_uint16), ("m_a", ctypes.c_float),
                    ("b_a", ctypes.c_float), ("g_a", ctypes.c_float),
                    ("advantage", ctypes.c_float)]

    c = Cmd()
    status = clib.protocol_command_parse(payload, len(payload), ctypes.byref(c))
    return status, c


def test_command_range_checks_in_the_firmware_parser(clib):
    proto = tm.load_protocol()
    ok = tm.encode_command(3, "SET_ADMITTANCE", 0.06, 3.0, 1.0)
    status, c = _c_parse(clib, ok)
    assert status == 0 and c.seq == 3 and abs(c.m_a - 0.06) < 1e-7 and c.b_a == 3.0
    head = bytes([proto.const("FRAME_COMMAND"), 1, proto.const("CMD_SET_ADMITTANCE")])
    for bad in ((0.0, 3.0, 1.0), (0.06, 3.0, -0.1), (0.06, 51.0, 1.0), (math.nan, 3.0, 1.0),
                (0.06, math.inf, 1.0)):
        assert _c_parse(clib, head + struct.pack("<fff", *bad))[0] == 2  # OUT_OF_RANGE
        with pytest.raises(tm.ProtocolError):
            tm.encode_command(1, "SET_ADMITTANCE", *bad)
    adv = bytes([proto.const("FRAME_COMMAND"), 1, proto.const("CMD_SET_ADVANTAGE")])
    assert _c_parse(clib, adv + struct.pack("<f", 0.73))[0] == 0
    assert _c_parse(clib, adv + struct.pack("<f", 5.01))[0] == 2
    assert _c_parse(clib, adv + struct.pack("<f", -0.01))[0] == 2
    assert _c_parse(clib, adv + b"\x00\x00")[0] == 1  # BAD_LENGTH
    dec = bytes([proto.const("FRAME_COMMAND"), 1, proto.const("CMD_SET_DECIMATION")])
    assert _c_parse(clib, dec + struct.pack("<H", 0))[0] == 2
    assert _c_parse(clib, dec + struct.pack("<H", 1000))[0] == 0
    mode = bytes([proto.const("FRAME_COMMAND"), 1, proto.const("CMD_SET_MODE")])
    assert _c_parse(clib, mode + b"\x07")[0] == 0 and _c_parse(clib, mode + b"\x08")[0] == 2
    assert _c_parse(clib, bytes([proto.const("FRAME_COMMAND"), 1, 0x55]))[0] == 4  # UNKNOWN
    assert _c_parse(clib, b"\x01\x02")[0] == 5  # BAD_FRAME
    arm = bytes([proto.const("FRAME_COMMAND"), 1, proto.const("CMD_ARM")])
    assert _c_parse(clib, arm)[0] == 0 and _c_parse(clib, arm + b"\x00")[0] == 1


def test_link_budget(clib):
    # 77-byte frames (1 + 72 record + 2 CRC + COBS code + delimiter) at 1 kHz: 770 kbit/s,
    # inside 90 % of 921600 baud (829 kbit/s); 2 kHz would not be.
    rec = tm.load_protocol().record_size
    frame = len(tm.encode_frame(bytes(1 + rec)))
    assert frame == 1 + rec + 2 + 1 + 1
    assert clib.protocol_link_fits(921600, 1000, 1, frame) == (frame * 10 * 1000 <= 0.9 * 921600)
    assert clib.protocol_link_fits(921600, 2000, 1, frame) == 0
    assert clib.protocol_link_fits(921600, 2000, 2, frame) == 1


class _Safety(ctypes.Structure):
    _fields_ = [("state", ctypes.c_int), ("latched", ctypes.c_uint16), ("active", ctypes.c_uint16),
                ("controller_present", ctypes.c_uint8)]


class _Limits(ctypes.Structure):
    _fields_ = [("adc_min", ctypes.c_uint16), ("adc_max", ctypes.c_uint16),
                ("theta_p_min", ctypes.c_float), ("theta_p_max", ctypes.c_float),
                ("deflection_max", ctypes.c_float), ("i_max", ctypes.c_float),
                ("loadcell_timeout_ms", ctypes.c_uint16)]


class _SIn(ctypes.Structure):
    _fields_ = [("arm_adc", ctypes.c_uint16), ("loadcell_raw", ctypes.c_int32),
                ("loadcell_age_ms", ctypes.c_uint16), ("loadcell_valid", ctypes.c_uint8),
                ("adc_timeout", ctypes.c_uint8), ("qdec_error", ctypes.c_uint8),
                ("overrun", ctypes.c_uint8), ("controller_fault", ctypes.c_uint8),
                ("theta_p", ctypes.c_float), ("theta_m_n", ctypes.c_float),
                ("i_cmd", ctypes.c_float), ("outputs_sum", ctypes.c_float)]


def test_safety_arming_faults_and_watchdog(clib):
    s, lim = _Safety(), _Limits()
    clib.due_safety_limits_default(ctypes.byref(lim))
    good = {"arm_adc": 2000, "loadcell_raw": 1000, "loadcell_age_ms": 10, "loadcell_valid": 1,
                "theta_p": 0.1, "theta_m_n": 0.12, "i_cmd": 1.0, "outputs_sum": 0.0}

    def check(**kw):
        return clib.due_safety_check(ctypes.byref(s), ctypes.byref(lim),
                                     ctypes.byref(_SIn(**{**good, **kw}))) & 0xFFFF

    clib.due_safety_init(ctypes.byref(s), 0, 1)
    assert s.state == 0 and clib.due_safety_motor_enabled(ctypes.byref(s)) == 0  # boot: disarmed
    assert check() == 0 and clib.due_safety_arm(ctypes.byref(s)) == 1
    assert clib.due_safety_motor_enabled(ctypes.byref(s)) == 1
    cases = {0x0002: {"arm_adc": 4095}, 0x0004: {"theta_m_n": 0.1 + 0.61},
             0x0008: {"loadcell_age_ms": 251}, 0x0010: {"loadcell_raw": 0x7FFFFF},
             0x0020: {"outputs_sum": math.nan}, 0x0040: {"theta_p": 1.8},
             0x0080: {"overrun": 1}, 0x0100: {"adc_timeout": 1}, 0x0200: {"controller_fault": 1}}
    for code, kw in cases.items():
        clib.due_safety_init(ctypes.byref(s), 0, 1)
        check()
        assert clib.due_safety_arm(ctypes.byref(s)) == 1
        assert check(**kw) & code
        assert s.state == 2 and clib.due_safety_motor_enabled(ctypes.byref(s)) == 0
        assert clib.due_safety_arm(ctypes.byref(s)) == 0  # latched: no re-arm
        assert clib.due_safety_clear(ctypes.byref(s)) == 0  # cause still active
        check()
        assert clib.due_safety_clear(ctypes.byref(s)) == 1 and s.state == 0
    assert check(i_cmd=-5.5) & 0x0040
    clib.due_safety_init(ctypes.byref(s), 1, 1)  # after a watchdog reset
    assert s.state == 2 and s.latched & 0x0001
    clib.due_safety_init(ctypes.byref(s), 0, 0)  # no controller: reported, arming refused
    assert check() == 0x0400 and clib.due_safety_arm(ctypes.byref(s)) == 0


def test_record_over_a_pseudo_terminal(clib, tmp_path):
    """The board side (the firmware's C encoder and command parser, host build) writes
    frames into a pty; `telemetry.record` reads the other end with pyserial."""
    import pyarrow.parquet as pq

    master, slave = os.openpty()
    import tty
    tty.setraw(master)
    tty.setraw(slave)
    stop = threading.Event()
    sent = []

    def board():
        k = 0
        buf = b""
        os.set_blocking(master, False)
        while not stop.is_set():
            try:
                buf += os.read(master, 256)
            except BlockingIOError:
                pass
            while b"\x00" in buf:
                raw, buf = buf.split(b"\x00", 1)
                payload = c_unframe(clib, raw)
                if payload is None:
                    continue
                status, c = _c_parse(clib, payload)
                ack = ctypes.create_string_buffer(4)
                clib.protocol_ack_pack(c.seq, c.id, status, ack, 4)
                os.write(master, c_frame(clib, ack.raw))
            vals = _sample(k)
            if k == 5:
                os.write(master, b"\x42\x17\x99\x00")  # a corrupt frame in the stream
            if k != 9:  # frame 9 is lost
                os.write(master, _c_telemetry_frame(clib, vals))
                sent.append(vals)
            k += 1
            time.sleep(0.002)

    th = threading.Thread(target=board, daemon=True)
    th.start()
    try:
        metrics = tm.record(os.ttyname(slave), tmp_path, duration=0.6, control_hz=1000.0,
                            commands=[("SET_ADVANTAGE", (0.5,)), ("PING", ())])
    finally:
        stop.set()
        th.join(2)
        os.close(master)
        os.close(slave)
    table = pq.read_table(tmp_path / "telemetry.parquet")
    assert (tmp_path / "telemetry.csv").is_file() and (tmp_path / "metrics.json").is_file()
    got = table.to_pylist()
    assert metrics["frames"] == len(got) > 20
    by_seq = {v["seq"]: v for v in sent}
    for row in got:
        ref = by_seq[row["seq"]]
        for name, v in ref.items():
            assert row[name] == pytest.approx(v, rel=0, abs=0), name
    seqs = [r["seq"] for r in got]
    assert metrics["frames_lost"] == sum(b - a - 1 for a, b in itertools.pairwise(seqs))
    assert 9 not in seqs or seqs[0] > 9
    assert metrics["frames_rejected"] >= (1 if seqs[0] <= 5 else 0)
    assert got[1]["time"] - got[0]["time"] == pytest.approx((got[1]["tick"] - got[0]["tick"]) / 1e3)
