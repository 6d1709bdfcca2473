"""DPRAM primitives across real processes: no torn register values, rings that deliver
every record in order or say exactly how many were lost, msgpack mailboxes, segments that
outlive an attached child and leave nothing in /dev/shm. Every child has a timeout."""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import uuid

import numpy as np
import pytest

from shared.dpram import Mailbox, Register, Ring, RingReader, Segment, wait_until

REC = np.dtype([("a", np.int64), ("b", np.int64), ("c", np.float64), ("pad", np.float64, 5)])
CTX = mp.get_context("fork")


def _name() -> str:
    return f"rigtest_{uuid.uuid4().hex[:12]}"


@pytest.fixture
def segment():
    seg = Segment.create(_name(), 1 << 20)
    yield seg
    seg.close()
    seg.unlink()
    assert not os.path.exists(f"/dev/shm/{seg.name}")


def _register_writer(name: str, n: int) -> None:
    seg = Segment.attach(name)
    reg = Register(seg.buf, 0, REC)
    v = np.zeros(1, REC)[0]
    row = np.zeros(1, REC)
    for i in range(1, n + 1):  # the three forms a record is written in, in turn
        if i % 3 == 0:
            v["a"], v["b"], v["c"], v["pad"] = i, i, float(i), float(i)
            reg.write(v)
        else:
            row["a"], row["b"], row["c"], row["pad"] = i, i, float(i), float(i)
            reg.write(row if i % 3 == 1 else bytearray(row.tobytes()))
    del reg, v
    seg.close()


def _join(p: mp.Process, timeout: float = 30.0) -> None:
    p.join(timeout)
    if p.is_alive():
        p.kill()
        p.join(5)
        pytest.fail("child process timed out")
    assert p.exitcode == 0


def test_register_never_returns_a_torn_value(segment):
    reg = Register(segment.buf, 0, REC)
    p = CTX.Process(target=_register_writer, args=(segment.name, 200_000))
    p.start()
    seen, last = 0, 0
    deadline = time.monotonic() + 30
    while p.is_alive() and time.monotonic() < deadline:
        v, seq = reg.read()
        if seq:
            assert v["a"] == v["b"] == v["c"] and np.all(v["pad"] == v["c"])
            assert v["a"] >= last  # the register only moves forward
            last = int(v["a"])
            seen += 1
    _join(p)
    v, seq = reg.read()
    assert v["a"] == 200_000 and seq == 200_000 and seen > 10


def test_register_bytes_read_never_returns_a_torn_value(segment):
    reg = Register(segment.buf, 0, REC)
    p = CTX.Process(target=_register_writer, args=(segment.name, 200_000))
    p.start()
    into = bytearray(REC.itemsize)
    v = np.frombuffer(into, REC)[0]  # a view: each read_into shows through it
    seen, last = 0, 0
    deadline = time.monotonic() + 30
    while p.is_alive() and time.monotonic() < deadline:
        seq = reg.read_into(into)
        if seq:
            assert v["a"] == v["b"] == v["c"] and np.all(v["pad"] == v["c"])
            assert v["a"] >= last and seq == v["a"]  # forward, and one sequence per write
            last = int(v["a"])
            seen += 1
    _join(p)
    assert reg.read_into(into) == 200_000 and v["a"] == 200_000 and seen > 10


def test_a_ring_written_as_bytes_reads_as_written_as_records(segment):
    a = Ring(segment.buf, 0, REC, 16)
    b = Ring(segment.buf, Ring.size(REC, 16), REC, 16)
    rows = np.zeros(20, REC)
    rows["a"] = np.arange(20)
    for i in range(0, 20, 5):
        a.write(rows[i:i + 5])
        b.write(rows[i:i + 5].tobytes())
    b.write(bytearray(rows[:1].tobytes()))  # one record, as the latency benchmark writes it
    a.write(rows[:1])
    ra, rb = RingReader(a), RingReader(b)
    got_a, got_b = ra.read(), rb.read()
    assert got_a.tobytes() == got_b.tobytes() and got_a["a"].tolist()[-1] == 0
    assert ra.lost == rb.lost == 5  # 21 written into 16 slots


def test_register_read_of_a_writer_that_died_mid_write_times_out(segment):
    reg = Register(segment.buf, 0, REC)
    reg._sq[0] = 7  # noqa: SLF001  the writer was killed between its two stores
    with pytest.raises(TimeoutError):
        reg.read(timeout_s=0.05)
    with pytest.raises(TimeoutError):
        reg.read_into(bytearray(REC.itemsize), timeout_s=0.05)


def _ring_writer(name: str, slots: int, n: int, pause_every: int,
                 read_to: int | None = None) -> None:
    """n records in batches of 10; with read_to (the offset of a register where the reader
    says how far it has read) it never laps the reader, however long that is descheduled."""
    seg = Segment.attach(name)
    ring = Ring(seg.buf, 0, REC, slots)
    reader_at = Register(seg.buf, read_to, np.int64) if read_to is not None else None
    batch = np.zeros(10, REC)
    for start in range(0, n, 10):
        if reader_at is not None:
            assert wait_until(lambda s=start: s + 10 - reader_at.get() <= slots, 10)
        batch["a"] = np.arange(start, start + 10)
        ring.write(batch)
        if pause_every and start % pause_every == 0:
            time.sleep(0.0005)
    del ring, batch
    reader_at = None  # its views of the segment, before the close
    seg.close()


def test_ring_delivers_every_record_in_order_across_processes(segment):
    ring = Ring(segment.buf, 0, REC, 8192)
    reader = RingReader(ring)
    read_to = Ring.size(REC, 8192)  # the reader's position, so the writer never laps it
    reader_at = Register(segment.buf, read_to, np.int64)
    p = CTX.Process(target=_ring_writer, args=(segment.name, 8192, 50_000, 1000, read_to))
    p.start()
    got = []
    while p.is_alive():  # across the wrap, six times round
        got.append(reader.read())
        reader_at.put(reader.next)
        wait_until(lambda: ring.written > reader.next or not p.is_alive(), 5)
    _join(p)
    got.append(reader.read())
    values = np.concatenate(got)["a"]
    np.testing.assert_array_equal(values, np.arange(50_000))
    assert reader.lost == 0
    del reader_at


def test_slow_reader_is_told_exactly_how_many_records_it_lost(segment):
    ring = Ring(segment.buf, 0, REC, 256)
    reader = RingReader(ring)
    p = CTX.Process(target=_ring_writer, args=(segment.name, 256, 20_000, 0))
    p.start()
    got = []
    while p.is_alive():
        got.append(reader.read(max_records=50))
        time.sleep(0.001)  # deliberately slow
    _join(p)
    got.append(reader.read())
    values = np.concatenate(got)["a"]
    assert np.all(np.diff(values) > 0)  # in order, never duplicated
    assert reader.lost > 0
    assert values.size + reader.lost == 20_000  # every record read or counted lost


def test_latest_only_reader_skips_to_the_newest(segment):
    ring = Ring(segment.buf, 0, REC, 64)
    batch = np.zeros(10, REC)
    batch["a"] = np.arange(10)
    ring.write(batch)
    r = RingReader(ring, latest_only=True)
    assert r.read()["a"].tolist() == [9]  # like a register: the value written before
    assert r.read().size == 0             # nothing new since
    batch["a"] += 10
    ring.write(batch)
    assert r.read()["a"].tolist() == [19]


def test_a_latest_only_one_record_read_takes_the_newest_into_the_buffer(segment):
    ring = Ring(segment.buf, 0, REC, 64)
    batch = np.zeros(10, REC)
    batch["a"] = np.arange(10)
    ring.write(batch)
    r, buf = RingReader(ring, latest_only=True), memoryview(bytearray(REC.itemsize))
    assert r.read_one(buf) and np.frombuffer(buf, REC)["a"].tolist() == [9]
    assert not r.read_one(buf) and np.frombuffer(buf, REC)["a"].tolist() == [9]  # untouched
    batch["a"] += 10
    ring.write(batch)
    assert r.read_one(buf) and np.frombuffer(buf, REC)["a"].tolist() == [19]
    assert r.lost == 0


def _mail_writer(name: str, n: int) -> None:
    seg = Segment.attach(name)
    box = Mailbox(seg.buf, 0, 4096)
    for i in range(n):
        box.send({"cmd": "rate", "hz": 1000 + i, "note": "x" * (i % 50)}, wait_s=10.0)
        time.sleep(0.0001)
    del box
    seg.close()


def test_mailbox_carries_msgpack_records_across_the_wrap(segment):
    box = Mailbox(segment.buf, 0, 4096)
    p = CTX.Process(target=_mail_writer, args=(segment.name, 2000))
    p.start()
    got = []
    while p.is_alive() or not got or got[-1]["hz"] != 2999:
        got.extend(box.receive())
        time.sleep(0.0002)
        if not p.is_alive() and len(got) >= 2000:
            break
    _join(p)
    got.extend(box.receive())
    assert [m["hz"] for m in got] == list(range(1000, 3000)) and box.lost == 0
    assert got[7]["note"] == "x" * 7


def _attach_and_exit(name: str) -> None:
    seg = Segment.attach(name)
    seg.buf[0] = 42
    seg.close()


def test_an_attached_child_exiting_does_not_unlink_the_board(segment):
    p = CTX.Process(target=_attach_and_exit, args=(segment.name,))
    p.start()
    _join(p)
    assert os.path.exists(f"/dev/shm/{segment.name}") and segment.buf[0] == 42


def test_wait_until_blocks_without_spinning_and_times_out():
    t0 = time.process_time()
    w0 = time.monotonic()
    assert not wait_until(lambda: False, 0.2)
    assert time.monotonic() - w0 >= 0.2
    assert time.process_time() - t0 < 0.1  # it slept, it did not burn the core


def test_mailbox_carries_numpy_arrays_bit_identical(segment):
    import orjson

    box = Mailbox(segment.buf, 0, 1 << 16)
    msg = {"t_ns": np.arange(5, dtype=np.int64), "f_n": np.linspace(0, 1, 5).astype(np.float32),
           "q": np.random.default_rng(1).normal(size=5), "kind": "touch", "n": np.int64(3)}
    box.send(msg)
    (got,) = box.receive()
    for k in ("t_ns", "f_n", "q"):
        assert got[k].dtype == msg[k].dtype
        np.testing.assert_array_equal(got[k], msg[k])
    opt = orjson.OPT_SERIALIZE_NUMPY
    assert orjson.dumps(got, option=opt) == orjson.dumps({**msg, "n": 3}, option=opt)


def _fast_writer(name: str, n: int) -> None:
    seg = Segment.attach(name)
    box = Mailbox(seg.buf, 0, 1024)
    for i in range(n):
        assert box.send({"i": i, "pad": b"x" * 100}, wait_s=10.0)
    del box
    seg.close()


def test_mailbox_writer_that_waits_for_room_loses_nothing(segment):
    box = Mailbox(segment.buf, 0, 1024)  # room for about 9 messages
    p = CTX.Process(target=_fast_writer, args=(segment.name, 3000))
    p.start()
    got = []
    while p.is_alive() or len(got) < 3000:
        got.extend(m["i"] for m in box.receive())
        if not p.is_alive() and len(got) < 3000:
            got.extend(m["i"] for m in box.receive())
            break
        time.sleep(0.0005)  # a slow reader
    _join(p)
    assert got == list(range(3000)) and box.lost == 0


def test_mailbox_writer_gives_up_when_the_reader_is_gone(segment):
    box = Mailbox(segment.buf, 0, 256)
    while box.send({"pad": b"x" * 50}, wait_s=0.0):
        pass
    assert not box.send({"pad": b"x" * 50}, wait_s=0.05)


BOARD = None


def _board_parts():
    from shared.board import MailboxSpec, RegisterSpec, RingSpec

    return (RegisterSpec("watermark", np.dtype(np.int64)), RingSpec("records", REC, 128),
            MailboxSpec("commands", 4096))


def _board_child(name: str, bell) -> None:
    from shared.board import Board

    b = Board.attach(name, _board_parts())
    batch = np.zeros(3, REC)
    batch["a"] = [1, 2, 3]
    b.records.write(batch)
    b.commands.send({"cmd": "bias"})
    b.watermark.write(np.int64(3_000_000))
    bell.ring()
    b.close()


def test_a_board_laid_out_once_is_found_the_same_by_an_attached_process():
    from shared.board import Board
    from shared.dpram import Doorbell

    b = Board.create(_name(), _board_parts())
    try:
        bell = Doorbell(CTX)
        reader = RingReader(b.records)
        p = CTX.Process(target=_board_child, args=(b.segment.name, bell))
        p.start()
        assert wait_until(lambda: b.watermark.read()[1] > 0, 20, bell=bell)
        _join(p)
        assert int(b.watermark.read()[0]) == 3_000_000
        assert reader.read()["a"].tolist() == [1, 2, 3]
        assert b.commands.receive() == [{"cmd": "bias"}]
    finally:
        b.close()
        b.unlink()
    assert not os.path.exists(f"/dev/shm/{b.segment.name}")


def test_doorbell_wakes_a_blocked_waiter_quickly():
    from shared.dpram import Doorbell

    bell = Doorbell(CTX)
    flag = CTX.Value("i", 0)

    def ring_later() -> None:
        time.sleep(0.05)
        flag.value = 1
        bell.ring()

    p = CTX.Process(target=ring_later)
    t0 = time.monotonic()
    p.start()
    assert wait_until(lambda: flag.value == 1, 10, bell=bell)
    waited = time.monotonic() - t0
    _join(p)
    assert 0.04 < waited < 2.0


def test_ring_sequence_survives_many_laps(segment):
    ring = Ring(segment.buf, 0, REC, 8)
    reader = RingReader(ring)
    got = []
    batch = np.zeros(5, REC)
    for start in range(0, 100_000, 5):  # 12,500 laps of an 8-slot ring
        batch["a"] = np.arange(start, start + 5)
        ring.write(batch)
        got.append(reader.read())
    values = np.concatenate(got)["a"]
    np.testing.assert_array_equal(values, np.arange(100_000))
    assert reader.lost == 0 and ring.written == 100_000
    ring.write(np.zeros(20, REC))  # more than the ring holds at once
    assert reader.read().size == 8 and reader.lost == 12


def _lines(first_step: int, n: int) -> np.ndarray:
    from shared.records import ANALOG

    rows = np.zeros(n, ANALOG)
    rows["step"] = np.arange(first_step, first_step + n)
    rows["v"] = np.sin(np.arange(first_step, first_step + n))[:, None] * np.arange(1, 8)
    return rows


def test_lines_sampled_in_place_read_as_a_copy_does_and_a_flood_is_lost_rows(segment):
    from shared.analog import AnalogLines, BoardLines

    h = 1e-4
    ring = Ring(segment.buf, 0, _lines(0, 1).dtype, 64)
    board, copied = BoardLines(ring, h), AnalogLines(h, ring.slots)
    reader = RingReader(ring)
    for first, n in [(0, 1), *((s, 40) for s in range(1, 200, 40))]:  # as the plant writes
        ring.write(_lines(first, n))  # (step 0, then a tick's steps), round a 64-slot ring
        copied.append_lines(reader.read())
        assert board.catch_up() == 0
        span = copied.span()
        times = span[0] + (span[1] - span[0]) * np.array([0.0, 0.31, 0.8, 1.0])
        np.testing.assert_array_equal(board.sample(times), copied.sample(times))
    assert board.lost == 0
    ring.write(np.repeat(_lines(400, 1), ring.slots + 1))  # a flood: more than the ring holds
    assert board.catch_up() == 1 and board.lost == 1  # as a copying reader would count
    other = Ring(segment.buf, 1 << 19, ring.dtype, 64)
    skipped = BoardLines(other, h)
    other.write(_lines(0, 1))
    assert skipped.catch_up() == 0
    other.write(_lines(2, 40))  # step 1 missing: these are not the steps that follow
    assert skipped.catch_up() == 40


def test_an_in_place_read_gives_the_records_a_copying_read_would(segment):
    ring = Ring(segment.buf, 0, REC, 8)
    in_place, copying = RingReader(ring), RingReader(ring)
    batch = np.zeros(5, REC)
    for start in range(0, 400, 5):  # round an 8-slot ring: views, and copies at the wrap
        batch["a"] = np.arange(start, start + 5)
        ring.write(batch)
        np.testing.assert_array_equal(in_place.read_in_place(), copying.read())
    assert in_place.read_count == copying.read_count == 400
    ring.write(np.zeros(20, REC))  # more than the ring holds: lost, counted as read() does
    assert in_place.read_in_place().size == copying.read().size == 8
    assert in_place.lost == copying.lost == 12


def test_a_one_record_read_gives_each_record_whole_or_says_why_not(segment):
    ring = Ring(segment.buf, 0, REC, 8)
    reader, buf = RingReader(ring), memoryview(bytearray(REC.itemsize))
    assert not reader.read_one(buf) and reader.new() == 0  # nothing yet
    rec = np.zeros(1, REC)
    for i in range(20):  # round the ring: every record, in order, into the caller's buffer
        rec["a"], rec["c"] = i, i / 3
        ring.write(rec)
        assert reader.read_one(buf)
        assert np.frombuffer(buf, REC)[0] == rec[0]
    ring.write(np.zeros(2, REC))  # two where one was due: refused, nothing consumed
    assert not reader.read_one(buf) and reader.new() == 2 and reader.lost == 0
    ring.write(np.zeros(10, REC))  # 12 new in an 8-slot ring: 4 lost, as read() counts
    assert not reader.read_one(buf) and reader.lost == 4 and reader.new() == 8
    assert reader.read().size == 8
    ring.write(rec)
    ring._sq[(ring.written - 1) % ring.slots] = -1  # noqa: SLF001  caught mid-rewrite
    assert not reader.read_one(buf) and reader.lost == 5 and reader.read_count == 28


def test_slots_filled_in_place_read_as_a_written_copy_and_not_before_their_commit(segment):
    ring = Ring(segment.buf, 0, REC, 8)
    reader, copying = RingReader(ring), RingReader(ring)
    for start in range(0, 30, 3):  # round the 8-slot ring: a reservation, or None at the wrap
        batch = np.zeros(3, REC)
        batch["a"] = np.arange(start, start + 3)
        slots = ring.reserve(3)
        if slots is None:
            assert ring.written % ring.slots + 3 > ring.slots  # only where it would wrap
            ring.write(batch)
        else:
            slots.rows[:] = batch  # the producer fills them in place
            assert reader.read().size == 0  # nothing new before the commit,
            assert not ring.holds(start, 3)  # and the slots say they are being rewritten
            slots.commit()
        np.testing.assert_array_equal(reader.read(), batch)
    assert reader.lost == 0 and reader.read_count == 30
    # a reader that fell behind finds the newest 8 whole (in place or copied alike)
    assert copying.read()["a"].tolist() == list(range(22, 30)) and copying.lost == 22
