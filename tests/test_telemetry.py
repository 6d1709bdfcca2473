"""The processors' telemetry batching: a deferred batcher holds a due batch until the
processor has handed off its tick, and loses or reorders nothing."""

from __future__ import annotations

import numpy as np

from shared.records import FORCE_RECORD
from shared.telemetry import FORCE_SAMPLES, Batcher

TOPIC = FORCE_SAMPLES.topic


def _rows(seq0: int, n: int) -> np.ndarray:
    rows = np.zeros(n, FORCE_RECORD)
    rows["seq"] = np.arange(seq0, seq0 + n)
    rows["sample_ns"] = rows["seq"] * 250_000
    return rows


def _beside_an_eager_one(**variant) -> tuple[list, Batcher, list, Batcher]:
    """(what an eager batcher emits, it, what one with variant emits, it), same span."""
    eager, other = [], []
    return (eager, Batcher(lambda *m: eager.append(m), span_ns=1_000_000),
            other, Batcher(lambda *m: other.append(m), span_ns=1_000_000, **variant))


def test_a_deferred_batch_waits_for_emit_due_and_keeps_every_row_in_order():
    eager, b_now, late, b_late = _beside_an_eager_one(deferred=True)
    for i in range(10):
        rows = _rows(4 * i, 4)
        t = int(rows["sample_ns"][0])
        b_now(TOPIC, t, rows)
        held = len(late)
        b_late(TOPIC, t, rows)
        assert len(late) == held  # nothing goes out before the processor asks
        b_late.emit_due()
        assert len(late) == len(eager)  # then what the eager batcher sent at this tick
    b_now.flush()
    b_late.flush()
    assert len(late) > 1
    assert [(t, m["seq"].tolist()) for _, t, m in late] == \
        [(t, m["seq"].tolist()) for _, t, m in eager]
    assert np.concatenate([m["seq"] for _, _, m in late]).tolist() == list(range(40))


def test_a_batched_channel_round_trips_through_its_protobuf_message_bit_for_bit():
    from rig import protolog
    from shared.telemetry import PLANT_TRUTH, SERVO_TICK

    lay = protolog.layout(FORCE_SAMPLES)
    msg = FORCE_SAMPLES.message(_rows(0, 5))
    msg["fx"] = np.array([0.1, -2.5e-300, np.inf, np.nan, 1.0])
    got = protolog.decode(lay, protolog.encode(lay, msg))
    assert list(got) == list(FORCE_SAMPLES.fields)
    for name, values in msg.items():
        assert got[name].tobytes() == np.asarray(values, got[name].dtype).tobytes(), name
    # the truth stream is float32 on the wire; the events and extendable channels stay JSON
    assert {f[2] for f in protolog.layout(PLANT_TRUTH).fields} == {"sfixed64", "float"}
    assert protolog.layout(SERVO_TICK) is not None


def test_a_batch_that_does_not_fit_its_schema_is_refused():
    import pytest

    from rig import protolog
    from shared.telemetry import PLANT_EVENTS

    lay = protolog.layout(FORCE_SAMPLES)
    msg = FORCE_SAMPLES.message(_rows(0, 2))
    msg["surprise"] = np.zeros(2)
    with pytest.raises(ValueError, match="surprise"):
        protolog.encode(lay, msg)
    assert protolog.layout(PLANT_EVENTS) is None


def test_rows_sent_through_a_mailbox_become_the_same_message_at_the_recorder():
    import msgpack

    from shared.dpram import _pack_default, _unpack_ext
    from shared.telemetry import as_message

    eager, b_msg, raw, b_rows = _beside_an_eager_one(rows=True)
    for i in range(6):
        rows = _rows(4 * i, 4)
        b_msg(TOPIC, int(rows["sample_ns"][0]), rows)
        b_rows(TOPIC, int(rows["sample_ns"][0]), rows)
    b_msg.flush()
    b_rows.flush()
    assert len(raw) == len(eager) > 1
    for (_, t_a, msg), (_, t_b, sent) in zip(eager, raw, strict=True):
        assert isinstance(sent, np.ndarray) and sent.dtype == FORCE_RECORD
        wire = msgpack.unpackb(msgpack.packb(sent, default=_pack_default), ext_hook=_unpack_ext)
        got = as_message(TOPIC, wire)
        assert t_a == t_b and list(got) == list(msg)
        for name in msg:
            np.testing.assert_array_equal(got[name], msg[name])
