"""The MCAP recorder hands its writer thread a chunk's worth of messages at a time (one
wake-up per chunk, not per message) and still writes every message, in order."""

from __future__ import annotations

import pytest

from rig import recorder
from rig.recorder import Recorder, read_channels
from shared.telemetry import SERVO_EVENTS


def test_messages_reach_the_writer_a_chunk_at_a_time_and_read_back_in_order(tmp_path,
                                                                            monkeypatch):
    # by bytes only (the time bound: tests/test_log_survives.py)
    monkeypatch.setattr(recorder, "CHUNK_S", 1e9)
    bundles = []
    with Recorder(tmp_path / "run.mcap") as rec:
        put = rec._q.put
        monkeypatch.setattr(rec._q, "put", lambda b: (bundles.append(b), put(b)))
        pad = "x" * 100_000  # ten messages make a chunk
        for i in range(35):
            rec.write(SERVO_EVENTS.topic, i, {"t_ns": i, "kind": "law", "detail": f"{i} {pad}"})
            if i == 8:
                assert bundles == []  # nothing handed over before a chunk is full
    sizes = [len(items) for items, _ in (b for b in bundles if b is not None)]
    assert sizes == [11, 11, 11, 2]  # three full chunks, and the rest at close
    got = read_channels(tmp_path / "run.mcap")[SERVO_EVENTS.topic]
    assert [t for t, _ in got] == list(range(35))
    assert [int(m["detail"].split()[0]) for _, m in got] == list(range(35))


def test_a_writer_failure_is_raised_to_the_caller(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder, "CHUNK_BYTES", 1)  # every message its own bundle
    rec = Recorder(tmp_path / "run.mcap")

    def broken(**_):
        raise OSError("disk full")

    monkeypatch.setattr(rec._w, "add_message", broken)
    rec.write(SERVO_EVENTS.topic, 0, {"t_ns": 0, "kind": "law", "detail": "a"})
    with pytest.raises(RuntimeError, match="disk full"):
        rec.close()
