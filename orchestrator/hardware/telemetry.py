"""Host side of the DUE telemetry and command protocol (firmware/due/due_protocol.h).

Frames are ``COBS(payload || CRC-16/CCITT-FALSE(payload), little-endian) || 0x00``.  The
telemetry record layout, the command ranges and the frame/command codes are read from the
firmware header itself (one declaration, docs/architecture.md, contract 1), so this decoder cannot
drift from the C that produces the frames.

``exo telemetry record --port PORT [--out DIR]`` reads a run from the board and writes the
same result format as the simulations (orchestrator/common/results.py): ``telemetry.parquet`` /
``.csv`` with a ``time`` column and the signals under the names the models use
(``theta_p``, ``tau_vsm``, ...), and ``metrics.json``. A malformed frame never ends a
recording: it is counted and skipped (``frames_bad_crc``: bad COBS, bad CRC or over-long;
``frames_bad_length``: a known type with the wrong length; ``frames_unknown_type``), the
counts are in the metrics and under ``malformed_frames`` in the configuration, and
``exo telemetry record`` prints them at the end.
"""

from __future__ import annotations

import hashlib
import math
import os
import re
import struct
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from orchestrator.common.errors import ExoError
from orchestrator.common.paths import REPO_ROOT

PROTOCOL_HEADER = REPO_ROOT / "firmware" / "due" / "due_protocol.h"

_WIRE = {"u8": "B", "u16": "H", "u32": "I", "i32": "i", "f32": "f"}


class ProtocolError(ExoError, ValueError):
    """A frame or command that the protocol rejects."""


class LinkError(ExoError, RuntimeError):
    """The serial link to the board: the port cannot be opened, or the board does not answer
    or refuses a command."""


# ---- the protocol declaration, read from the firmware header ---------------------------


@dataclass(frozen=True)
class Field:
    name: str
    wire: str
    unit: str
    description: str


@dataclass(frozen=True)
class Protocol:
    fields: tuple[Field, ...]
    defines: dict[str, float]
    header_sha256: str

    @property
    def record_format(self) -> str:
        return "<" + "".join(_WIRE[f.wire] for f in self.fields)

    @property
    def record_size(self) -> int:
        return struct.calcsize(self.record_format)

    def const(self, name: str) -> int:
        return int(self.defines[f"DUE_PROTOCOL_{name}"])

    def limit(self, name: str) -> float:
        return float(self.defines[f"DUE_PROTOCOL_{name}"])


_FIELD_RE = re.compile(r'X\((\w+),\s*(\w+),\s*"([^"]*)",\s*"([^"]*)"\)')
_DEFINE_RE = re.compile(r"^#define\s+(\w+)\s+\(?(-?[0-9][0-9a-fA-FxX.]*)[uUfF]*\)?\s*(?:/\*.*)?$")


@lru_cache(maxsize=4)
def load_protocol(header: Path = PROTOCOL_HEADER) -> Protocol:
    """Parse the telemetry X-macro and the numeric #defines of ``due_protocol.h``."""
    text = Path(header).read_text()
    start = text.find("#define DUE_PROTOCOL_TELEMETRY_FIELDS(X)")
    if start < 0:
        raise ProtocolError(f"{header}: no DUE_PROTOCOL_TELEMETRY_FIELDS declaration")
    block = []
    for line in text[start:].splitlines()[1:]:
        if not line.strip().startswith("X("):
            break
        block.append(line)
    fields = []
    for line in block:
        m = _FIELD_RE.search(line)
        if not m or m.group(2) not in _WIRE:
            raise ProtocolError(f"{header}: cannot read telemetry field line {line.strip()!r}")
        fields.append(Field(*m.groups()))
    defines: dict[str, float] = {}
    for line in text.splitlines():
        m = _DEFINE_RE.match(line.strip())
        if m:
            v = m.group(2)
            if v.lower().startswith("0x"):
                defines[m.group(1)] = float(int(v.rstrip("uU"), 16))
            else:
                defines[m.group(1)] = float(v.rstrip("uUfF"))
    return Protocol(tuple(fields), defines, hashlib.sha256(text.encode()).hexdigest())


# ---- CRC and COBS ------------------------------------------------------------------------


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE: polynomial 0x1021, initial 0xFFFF, no reflection, no final XOR."""
    crc = 0xFFFF
    for b in data:
        crc ^= b << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    """Consistent Overhead Byte Stuffing (Cheshire and Baker 1999); output has no zero byte."""
    out = bytearray([0])
    code_at, code = 0, 1
    for i, b in enumerate(data):
        if b == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(b)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                if i + 1 == len(data):
                    return bytes(out)  # a full block ends the input: no final code byte
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """Inverse of :func:`cobs_encode`; raises ProtocolError on a malformed block."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        i += 1
        if code == 0:
            raise ProtocolError("COBS: zero byte inside a frame")
        end = i + code - 1
        if end > n:
            raise ProtocolError("COBS: block runs past the end of the frame")
        block = data[i:end]
        if 0 in block:
            raise ProtocolError("COBS: zero byte inside a block")
        out += block
        i = end
        if code != 0xFF and i < n:
            out.append(0)
    return bytes(out)


def encode_frame(payload: bytes) -> bytes:
    """A whole frame: COBS(payload + CRC little-endian) + 0x00."""
    return cobs_encode(payload + struct.pack("<H", crc16(payload))) + b"\x00"


def decode_frame(frame: bytes) -> bytes:
    """Payload of one frame (without its 0x00 delimiter); ProtocolError if it is corrupt."""
    raw = cobs_decode(frame)
    if len(raw) < 3:
        raise ProtocolError(f"frame too short ({len(raw)} bytes after COBS)")
    payload, got = raw[:-2], struct.unpack("<H", raw[-2:])[0]
    want = crc16(payload)
    if got != want:
        raise ProtocolError(f"CRC mismatch (frame says {got:#06x}, payload gives {want:#06x})")
    return payload


@dataclass
class FrameReader:
    """Splits a byte stream at 0x00 delimiters and yields the payloads of good frames.

    Corrupt frames (bad COBS, bad CRC, over-long) are counted in ``rejected`` and dropped;
    the stream resynchronises at the next delimiter."""

    max_frame: int = 512
    rejected: int = 0
    accepted: int = 0
    _buf: bytearray = field(default_factory=bytearray)
    _overflow: bool = False

    def feed(self, data: bytes) -> Iterator[bytes]:
        for b in data:
            if b == 0:
                if self._buf and not self._overflow:
                    try:
                        payload = decode_frame(bytes(self._buf))
                    except ProtocolError:
                        self.rejected += 1
                    else:
                        self.accepted += 1
                        yield payload
                elif self._overflow:
                    self.rejected += 1
                self._buf.clear()
                self._overflow = False
            elif len(self._buf) < self.max_frame:
                self._buf.append(b)
            else:
                self._overflow = True


# ---- records ----------------------------------------------------------------------------


def decode_telemetry(payload: bytes, proto: Protocol | None = None) -> dict[str, float | int]:
    """The fields of a TELEMETRY payload (type byte first) by name."""
    proto = proto or load_protocol()
    if not payload or payload[0] != proto.const("FRAME_TELEMETRY"):
        raise ProtocolError("not a telemetry frame")
    if len(payload) != 1 + proto.record_size:
        raise ProtocolError(
            f"telemetry record of {len(payload) - 1} bytes; protocol declares {proto.record_size}")
    values = struct.unpack(proto.record_format, payload[1:])
    return {f.name: v for f, v in zip(proto.fields, values)}


def encode_telemetry(record: dict[str, float | int], proto: Protocol | None = None) -> bytes:
    """TELEMETRY payload from named values (tests and replay)."""
    proto = proto or load_protocol()
    values = [record[f.name] for f in proto.fields]
    return bytes([proto.const("FRAME_TELEMETRY")]) + struct.pack(proto.record_format, *values)


COMMANDS = ("PING", "ARM", "DISARM", "SET_MODE", "SET_ADMITTANCE", "SET_ADVANTAGE",
            "SET_DECIMATION", "CLEAR_FAULTS")
ACK_STATUS = {0: "ok", 1: "bad length", 2: "out of range", 3: "not allowed in this state",
              4: "unknown command", 5: "bad frame"}


def encode_command(seq: int, name: str, *args: float, check: bool = True,
                   proto: Protocol | None = None) -> bytes:
    """COMMAND payload.  With ``check`` the ranges of the header are enforced here too, so
    a bad value fails with a clear message before it reaches the board."""
    proto = proto or load_protocol()
    if name not in COMMANDS:
        raise ProtocolError(f"unknown command {name!r}; known: {', '.join(COMMANDS)}")
    cid = proto.const(f"CMD_{name}")
    head = bytes([proto.const("FRAME_COMMAND"), seq & 0xFF, cid])
    arity = {"SET_MODE": 1, "SET_ADMITTANCE": 3, "SET_ADVANTAGE": 1, "SET_DECIMATION": 1}
    if len(args) != arity.get(name, 0):
        raise ProtocolError(f"{name} takes {arity.get(name, 0)} argument(s), got {len(args)}")

    def need(label: str, v: float, lo: float, hi: float) -> None:
        if check and not (math.isfinite(v) and lo <= v <= hi):
            raise ProtocolError(f"{name}: {label} = {v} outside [{lo:g}, {hi:g}]")

    if name == "SET_MODE":
        need("mode", args[0], 0, proto.const("MODE_COUNT") - 1)
        return head + struct.pack("<B", int(args[0]) & 0xFF)
    if name == "SET_ADMITTANCE":
        for label, v, key in zip(("M_a", "B_a", "G_a"), args, ("MA", "BA", "GA")):
            need(label, v, proto.limit(f"{key}_MIN"), proto.limit(f"{key}_MAX"))
        return head + struct.pack("<fff", *args)
    if name == "SET_ADVANTAGE":
        need("advantage", args[0], proto.limit("ADV_MIN"), proto.limit("ADV_MAX"))
        return head + struct.pack("<f", args[0])
    if name == "SET_DECIMATION":
        need("decimation", args[0], proto.const("DECIM_MIN"), proto.const("DECIM_MAX"))
        return head + struct.pack("<H", int(args[0]) & 0xFFFF)
    return head


def decode_ack(payload: bytes, proto: Protocol | None = None) -> tuple[int, int, str]:
    """(sequence, command id, status text) of an ACK payload."""
    proto = proto or load_protocol()
    if len(payload) != 4 or payload[0] != proto.const("FRAME_ACK"):
        raise ProtocolError("not an ACK frame")
    return payload[1], payload[2], ACK_STATUS.get(payload[3], f"status {payload[3]}")


def decode_boot(payload: bytes, proto: Protocol | None = None) -> dict[str, int]:
    proto = proto or load_protocol()
    if len(payload) != 11 or payload[0] != proto.const("FRAME_BOOT"):
        raise ProtocolError("not a BOOT frame")
    return {"version": payload[1], "reset_type": payload[2], "watchdog_reset": payload[3],
            "control_hz": payload[4] | (payload[5] << 8), "controller_present": payload[6],
            "mode_count": payload[7], "record_bytes": payload[8], "hal_in_bytes": payload[9],
            "hal_out_bytes": payload[10]}


# ---- a recorded run ------------------------------------------------------------------------


@dataclass
class Recording:
    """Telemetry records of one run, with the link statistics."""

    records: list[dict[str, float | int]] = field(default_factory=list)
    boot: dict[str, int] | None = None
    acks: list[tuple[int, int, str]] = field(default_factory=list)
    rejected: int = 0
    lost: int = 0
    bad_length: int = 0
    unknown_type: int = 0
    _last_seq: int | None = None

    def add(self, payload: bytes, proto: Protocol) -> None:
        """Take one good frame (valid COBS and CRC).  A frame of a known type with the wrong
        length, or of an unknown type, is counted (``bad_length``, ``unknown_type``) and
        skipped: one malformed frame never ends a recording."""
        try:
            self._add(payload, proto)
        except ProtocolError:
            self.bad_length += 1

    def _add(self, payload: bytes, proto: Protocol) -> None:
        if not payload:
            raise ProtocolError("empty payload")
        kind = payload[0]
        if kind == proto.const("FRAME_TELEMETRY"):
            rec = decode_telemetry(payload, proto)
            seq = int(rec["seq"])
            if self._last_seq is not None:
                self.lost += (seq - self._last_seq - 1) & 0xFFFF
            self._last_seq = seq
            self.records.append(rec)
        elif kind == proto.const("FRAME_ACK"):
            self.acks.append(decode_ack(payload, proto))
        elif kind == proto.const("FRAME_BOOT"):
            self.boot = decode_boot(payload, proto)
        else:
            self.unknown_type += 1

    def malformed(self) -> dict[str, int]:
        """Malformed frames skipped, by kind (``bad_crc`` includes bad COBS and over-long
        frames: everything the frame layer drops)."""
        return {"bad_crc": self.rejected, "bad_length": self.bad_length,
                "unknown_type": self.unknown_type}

    def table(self, control_hz: float) -> Any:
        import numpy as np
        import pyarrow as pa

        proto = load_protocol()
        if not self.records:
            raise ProtocolError("no telemetry frame was received")
        cols: dict[str, Any] = {}
        ticks = np.array([r["tick"] for r in self.records], dtype=np.float64)
        cols["time"] = (ticks - ticks[0]) / control_hz
        for f in proto.fields:
            dtype = np.float64 if f.wire == "f32" else np.int64
            cols[f.name] = np.array([r[f.name] for r in self.records], dtype=dtype)
        return pa.table(cols)


def record(port: str, out: Path, duration: float, baud: int = 921600,
           control_hz: float | None = None, commands: Iterable[tuple[str, tuple[float, ...]]] = (),
           serial_factory: Any = None) -> dict[str, float]:
    """Record telemetry from ``port`` for ``duration`` seconds into ``out``.

    ``commands`` (name, args) are sent first, one at a time, each waiting for its ACK.
    Returns the metrics written to metrics.json."""
    from orchestrator.common import results

    proto = load_protocol()
    if serial_factory is None:
        import serial

        serial_factory = serial.Serial
    reader = FrameReader()
    rec = Recording()
    try:
        link_cm = serial_factory(port, baudrate=baud, timeout=0.05)
    except (OSError, ValueError) as exc:   # serial.SerialException is an OSError
        code = exc.errno if isinstance(exc, OSError) else None
        reason = os.strerror(code) if isinstance(code, int) and code > 0 else str(exc)
        raise LinkError(f"cannot open the serial port {port}: {reason} (is the board "
                        "connected? `python -m serial.tools.list_ports` lists the ports)"
                        ) from None
    with link_cm as link:
        for seq, (name, args) in enumerate(commands):
            link.write(encode_frame(encode_command(seq, name, *args, proto=proto)))
            deadline = time.monotonic() + 1.0
            while time.monotonic() < deadline and not any(a[0] == seq & 0xFF for a in rec.acks):
                for payload in reader.feed(link.read(4096)):
                    rec.add(payload, proto)
            got = [a for a in rec.acks if a[0] == seq & 0xFF]
            if not got:
                raise LinkError(f"no acknowledgement of {name} from {port} within 1 s")
            if got[-1][2] != "ok":
                raise LinkError(f"the board refused {name}{args}: {got[-1][2]}")
        t_end = time.monotonic() + duration
        while time.monotonic() < t_end:
            for payload in reader.feed(link.read(4096)):
                rec.add(payload, proto)
    rec.rejected = reader.rejected
    hz = float(control_hz or (rec.boot or {}).get("control_hz") or 1000.0)
    table = rec.table(hz)
    config = {"source": "telemetry", "port": port, "baud": baud, "control_hz": hz,
              "duration_s": duration, "protocol_version": proto.defines.get("PROTOCOL_VERSION"),
              "protocol_header_sha256": proto.header_sha256, "boot": rec.boot,
              "commands": [[n, list(a)] for n, a in commands], "acks": rec.acks,
              "malformed_frames": rec.malformed(), "tools": results.tool_versions()}
    out.mkdir(parents=True, exist_ok=True)
    results.write_timeseries(out, "telemetry", table, config)
    cycles = table.column("cycles").to_pylist()
    metrics = {"frames": float(len(rec.records)), "frames_lost": float(rec.lost),
               "frames_rejected": float(sum(rec.malformed().values())),
               "frames_bad_crc": float(rec.rejected),
               "frames_bad_length": float(rec.bad_length),
               "frames_unknown_type": float(rec.unknown_type),
               "cycles_max": float(max(cycles)),
               "cpu_share_measured_max": float(max(cycles)) * hz / 84e6,
               "faults_latched_final": float(rec.records[-1]["latched"])}
    results.write_metrics(out, metrics, config)
    return metrics
