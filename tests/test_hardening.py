"""Issue 15, Python side: malformed input never ends a run, files stay in the output folder,
odd values are refused with their name, leftovers are cleaned, one run per output folder."""

from __future__ import annotations

import json

from orchestrator.hardware import telemetry as tm


def _telemetry_payload(k: int) -> bytes:
    proto = tm.load_protocol()
    vals: dict = {}
    for f in proto.fields:
        vals[f.name] = 0.5 if f.wire == "f32" else 1
    vals["seq"] = k & 0xFFFF
    vals["tick"] = k
    return tm.encode_telemetry(vals, proto)


class _FakeSerial:
    """A serial port that delivers ``data`` once, then nothing."""

    def __init__(self, data: bytes):
        self._data = data

    def __call__(self, port, baudrate, timeout):
        return self

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False

    def write(self, data: bytes) -> int:
        return len(data)

    def read(self, n: int) -> bytes:
        chunk, self._data = self._data[:n], self._data[n:]
        return chunk


def test_malformed_telemetry_frames_are_counted_and_skipped(tmp_path):
    """500 good + a valid-CRC frame of the wrong length + an unknown type + a bad CRC
    + 500 good: every good frame is recorded, each malformed one counted by kind."""
    import pyarrow.parquet as pq

    good = [tm.encode_frame(_telemetry_payload(k)) for k in range(1000)]
    short = tm.encode_frame(_telemetry_payload(500)[:-3])          # valid CRC, wrong length
    unknown = tm.encode_frame(b"\x7e\x01\x02\x03")                  # valid CRC, unknown type
    bad_crc = bytearray(tm.encode_frame(_telemetry_payload(501)))
    bad_crc[5] ^= 0x01 if bad_crc[5] != 1 else 0x03
    stream = b"".join(good[:500]) + short + unknown + bytes(bad_crc) + b"".join(good[500:])
    metrics = tm.record("fake", tmp_path, duration=0.2, control_hz=1000.0,
                        serial_factory=_FakeSerial(stream))
    assert metrics["frames"] == 1000
    assert metrics["frames_bad_length"] == 1
    assert metrics["frames_unknown_type"] == 1
    assert metrics["frames_bad_crc"] == 1
    assert metrics["frames_rejected"] == 3
    assert pq.read_table(tmp_path / "telemetry.parquet").num_rows == 1000
    config = json.loads((tmp_path / "metrics.json").read_text())["config"]
    assert config["malformed_frames"] == {"bad_crc": 1, "bad_length": 1, "unknown_type": 1}


def test_telemetry_record_cli_reports_the_malformed_counts(tmp_path, monkeypatch, capsys):
    from orchestrator import cli

    good = [tm.encode_frame(_telemetry_payload(k)) for k in range(20)]
    stream = b"".join(good[:10]) + tm.encode_frame(_telemetry_payload(10)[:-1]) + b"".join(good[10:])
    real = tm.record

    def fake_record(*a, **kw):
        return real(*a, serial_factory=_FakeSerial(stream), **kw)

    monkeypatch.setattr(tm, "record", fake_record)
    rc = cli.main(["telemetry", "record", "--port", "fake", "--out", str(tmp_path),
                   "--duration", "0.1", "--rate", "1000"])
    out = capsys.readouterr().out
    assert rc == 0
    assert ("skipped 1 malformed frame(s): 0 bad CRC, 1 bad length, 0 unknown type"
            in out), out
