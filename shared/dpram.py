"""Dual-port RAM on shared memory: the only way the rig's processes talk (docs/model.md,
"The software: boards, records, watermarks, clocks").

One named segment per board, created and unlinked by the launcher. Inside a segment:
- Register: the latest value, single writer, seqlock (sequence odd while writing). A reader
  never blocks the writer and never returns a torn value: it retries until it has copied
  the payload between two equal, even sequence numbers.
- Ring: fixed slots of a numpy structured dtype, single writer, a monotonically increasing
  write sequence. Each slot carries the sequence it holds, so a reader that falls behind
  learns exactly how many records it lost; it never skips one silently.
- Mailbox: variable-length msgpack records in a byte ring (commands, events, faults).
No cross-process mutex anywhere: a dead holder would freeze the rig.

Memory ordering: the writer's stores and the reader's loads happen in program order in
CPython, and x86-64 keeps store-store and load-load order (TSO), which is what a seqlock
needs. On a weakly ordered CPU (ARM) this needs fences that Python cannot express; the
rig is specified for x86-64 (see docs). Every synchronisation point is commented.
"""

from __future__ import annotations

import _posixshmem
import os
import re
import threading
import time
from multiprocessing import resource_tracker, shared_memory

import msgpack
import numpy as np

from shared.records import join

_U64 = np.dtype(np.uint64)
_I64 = np.dtype(np.int64)
_ALIGN = 64  # cache line: keep the writer's sequence away from the readers' data


def _align(n: int) -> int:
    return (n + _ALIGN - 1) // _ALIGN * _ALIGN


_FENCE = threading.Lock()


def fence() -> None:
    """A full memory barrier. x86-64 keeps stores in order and loads in order (all the
    seqlock and the ring need) but lets a load pass an earlier store to another address.
    The doorbell's handshake is "store my flag, then load yours" on both sides (Dekker):
    without a fence both loads may see the old values, the producer does not ring and the
    consumer sleeps out its timeout. Taking an uncontended lock is a locked
    read-modify-write (sem_trywait / sem_post), which orders every earlier store before
    every later load; it costs about 0.1 us."""
    _FENCE.acquire()
    _FENCE.release()


_I64 = np.dtype(np.int64).char  # numpy's int64 as a buffer format ("l" on LP64 Linux)


def _words(buf: memoryview, offset: int, nbytes: int, fmt: str = "B") -> memoryview:
    """nbytes of buf at offset as a memoryview of fmt items. Made through a numpy view,
    so, like the numpy views, it holds the segment's mapping until it is garbage: a
    close() meanwhile is refused (Segment.close) instead of failing later in __del__."""
    mv = memoryview(np.ndarray((nbytes,), np.uint8, buf, offset))
    return mv if fmt == "B" else mv.cast(fmt)


# Where POSIX shared memory lives on Linux (shm_open names are files here).
SHM_DIR = "/dev/shm"


class Segment:
    """A named shared-memory segment. The launcher creates and unlinks; processes attach.

    No segment is registered with multiprocessing's resource tracker: the tracker is one
    more process that a signal to the launcher's process group kills with it (then every
    later unregister starts a new tracker that knows nothing and prints a traceback), and
    one that outlives a launcher whose processors have already unlinked the boards warns
    of "leaked" segments that are gone. The rig unlinks its boards itself: the launcher
    when the run ends, its processors when the launcher is gone (shared/process.py), and
    the next launcher those of a rig whose every process was killed (remove_dead)."""

    def __init__(self, name: str, size: int = 0, create: bool = False) -> None:
        self.name = name
        self.owner = create
        register = resource_tracker.register
        resource_tracker.register = lambda *_a, **_k: None
        try:
            self.shm = shared_memory.SharedMemory(name=name, create=create, size=size)
        finally:
            resource_tracker.register = register
        if create:
            try:
                # take the memory now: a /dev/shm too small for the board fails here, in
                # one line, instead of a SIGBUS at the first write to a page it lacks
                os.posix_fallocate(self.shm._fd, 0, size)
            except OSError:
                self.shm.close()
                self.unlink()
                raise

    @classmethod
    def create(cls, name: str, size: int) -> Segment:
        return cls(name, size, create=True)

    @classmethod
    def attach(cls, name: str) -> Segment:
        return cls(name)

    @property
    def buf(self) -> memoryview:
        return self.shm.buf

    def close(self) -> None:
        """Detach this process. If numpy views into the buffer are still alive the mapping
        stays until they go (the process exit unmaps it); the name is unaffected."""
        try:
            self.shm.close()
        except BufferError:
            pass

    def unlink(self) -> None:
        """Remove the name; safe to call twice (remove)."""
        remove(self.name)


def remove(name: str) -> None:
    """Unlink a segment by name, from any process, without the resource tracker; a name
    already gone is fine (the launcher and its processors may race to it)."""
    try:
        _posixshmem.shm_unlink("/" + name)
    except FileNotFoundError:
        pass


def remove_dead(prefix: str = "rig") -> list[str]:
    """Unlink the segments of rigs whose launcher and processors were all killed at once
    (nobody was left to unlink them): names PREFIX<pid>_..., pid no longer alive. A live
    pid's segments are never touched (another rig, or a dying one's processors)."""
    gone = []
    try:
        names = os.listdir(SHM_DIR)
    except OSError:
        return gone
    for name in names:
        m = re.match(rf"{re.escape(prefix)}(\d+)_", name)
        if m is None:
            continue
        try:
            os.kill(int(m.group(1)), 0)
            continue  # alive (or not ours to signal): leave it
        except ProcessLookupError:
            pass
        except PermissionError:
            continue
        remove(name)
        gone.append(name)
    return gone


class Register:
    """Seqlock register of one record of `dtype` at `offset` in a buffer.

    A plain int64 (a watermark, a heartbeat, a flag: every register of the rig) is read
    and written through memoryview casts of the segment, plain Python ints: a hand-off
    costs a fraction of a microsecond and touches little code, which matters to four
    processes taking turns on two cores with caches the others keep evicting. A record
    moves as its bytes, through a memoryview of the payload: numpy's scalar indexing and
    np.void copies cost microseconds per record (docs/rig.md, "Latency benchmark")."""

    def __init__(self, buf: memoryview, offset: int, dtype: np.dtype) -> None:
        self.dtype = np.dtype(dtype)
        self._sq = _words(buf, offset, 8, "Q")
        self._int = self.dtype == _I64
        self._vq = _words(buf, offset + _ALIGN, 8, "q") if self._int else None
        self._vb = _words(buf, offset + _ALIGN, self.dtype.itemsize)  # the payload's bytes

    @staticmethod
    def size(dtype: np.dtype) -> int:
        return _ALIGN + _align(np.dtype(dtype).itemsize)

    def write(self, value: np.ndarray | np.void | int | bytes | bytearray | memoryview) -> None:
        """Publish a record: its bytes (the dtype's itemsize), a one-record array, an
        np.void, or anything numpy makes a record of; an int for an int64 register."""
        if self._int:
            self.put(int(value))
            return
        if isinstance(value, np.ndarray) and value.dtype is self.dtype:
            value = value.tobytes()  # one record's bytes (a copy of 64 B: cheaper than a view)
        elif not isinstance(value, (bytes, bytearray, memoryview)):
            value = np.asarray(value, self.dtype).tobytes()  # an np.void, a tuple
        sq = self._sq
        s = sq[0]
        sq[0] = s + 1  # sync: odd = writing; readers that see it retry
        self._vb[:] = value
        sq[0] = s + 2  # sync: even again, the payload is whole

    def put(self, value: int) -> None:
        """write() of an int64 register."""
        sq = self._sq
        s = sq[0]
        sq[0] = s + 1  # sync: odd = writing; readers that see it retry
        self._vq[0] = value
        sq[0] = s + 2  # sync: even again, the payload is whole

    def get(self) -> int:
        """The value of an int64 register (read()[0] without the copy and the tuple)."""
        sq = self._sq
        s1 = sq[0]  # sync: sample the sequence before the payload
        if not s1 & 1:
            value = self._vq[0]
            if sq[0] == s1:  # sync: unchanged after the copy, not torn
                return value
        return self.read()[0]

    def read_into(self, into: memoryview | bytearray, timeout_s: float = 1.0) -> int:
        """Copy the record's bytes into `into` (the dtype's itemsize) and return its
        sequence number (0 = never written): read() without making a numpy record, for a
        reader that takes the bytes. Retries while a write is in progress, as read()."""
        sq, vb = self._sq, self._vb
        s1 = sq[0]  # sync: sample the sequence before the payload
        if not s1 & 1:
            into[:] = vb
            if sq[0] == s1:  # sync: unchanged after the copy, not torn
                return s1 // 2
        return self._retry(vb, into, timeout_s)

    def read(self, timeout_s: float = 1.0) -> tuple[np.void | int, int]:
        """(a copy of the value, its sequence number: 0 = never written). Retries while a
        write is in progress (spinning, then yielding the core); a writer that stays
        mid-write for timeout_s has died or been stopped: TimeoutError."""
        if self._int:
            sq = self._sq
            s1 = sq[0]  # sync: sample the sequence before the payload
            if not s1 & 1:
                value = self._vq[0]
                if sq[0] == s1:  # sync: unchanged after the copy, not torn
                    return value, s1 // 2
            into = bytearray(8)
            seq = self._retry(self._vq, memoryview(into).cast("q"), timeout_s)
            return int.from_bytes(into, "little", signed=True), seq
        data = bytearray(self.dtype.itemsize)
        seq = self.read_into(data, timeout_s)
        return np.frombuffer(data, self.dtype)[0], seq

    def _retry(self, payload: memoryview, into: memoryview | bytearray, timeout_s: float) -> int:
        """The seqlock's slow path: a write is in progress (or was while we copied), so
        copy again until the sequence is even and unchanged across the copy."""
        deadline = None
        tries = 0
        sq = self._sq
        while True:
            s1 = sq[0]  # sync: sample the sequence before the payload
            if not s1 & 1:
                into[:] = payload
                if sq[0] == s1:  # sync: unchanged after the copy, not torn
                    return s1 // 2
            tries += 1
            if tries > 100:  # the writer may be descheduled mid-write: let it run
                now = time.monotonic()
                if deadline is None:
                    deadline = now + timeout_s
                elif now > deadline:
                    raise TimeoutError("register: the writer stayed mid-write "
                                       f"for {timeout_s} s (dead or stopped?)")
                time.sleep(1e-5)


class Ring:
    """Single-writer ring of `slots` records of `dtype`.

    Layout: the head (records ever written), then one int64 stamp per slot (the sequence
    number the slot holds, -1 while it is rewritten), then the slots' records back to
    back. Both ends move plain bytes through memoryviews of the segment, over at most two
    contiguous runs of slots (the wrap): a hand-off is a memcpy or two, and touches far
    less code than numpy's indexing would."""

    def __init__(self, buf: memoryview, offset: int, dtype: np.dtype, slots: int) -> None:
        self.dtype = np.dtype(dtype)
        self.slots = slots
        self._isz = isz = self.dtype.itemsize
        self._hq = _words(buf, offset, 8, "Q")  # records ever written
        base = offset + _ALIGN
        # each slot's stamp, in numpy's int64 format, so a batch's stamps go in and are
        # checked as one memoryview of an np.arange (building them from a range of Python
        # ints was most of a 40-record hand-off)
        self._sq = _words(buf, base, 8 * slots, _I64)
        self._rb = _words(buf, base + _align(8 * slots), isz * slots)  # the records' bytes
        self._rewriting = memoryview(np.full(slots, -1, np.int64))
        self._view: np.ndarray | None = None  # the slots in place, for reserve()
        self.empty = np.empty(0, self.dtype)  # what a reader gets when nothing is new

    @staticmethod
    def size(dtype: np.dtype, slots: int) -> int:
        return _ALIGN + _align(8 * slots) + _align(slots * np.dtype(dtype).itemsize)

    @property
    def written(self) -> int:
        return self._hq[0]

    def slots_view(self) -> np.ndarray:
        """The slots in place, (slots,) records of the ring's dtype: slot seq % slots holds
        record seq. For a reader that reads in place, which is safe only where nothing
        rewrites the slots it reads meanwhile (the lock-step clocks' consumer of a
        producer that waits for it); it checks what it reads with holds()."""
        return np.frombuffer(self._rb, self.dtype)

    def stamps(self, first: int, n: int) -> bytes:
        """The stamps (int64) of the slots of records first .. first + n - 1, as they are
        now: a reader takes them after its data, and a stamp that is not its record's
        sequence number says the slot was rewritten (lapped) meanwhile or before."""
        i = first % self.slots
        if i + n <= self.slots:
            return bytes(self._sq[i:i + n])
        return bytes(self._sq[i:]) + bytes(self._sq[:n - (self.slots - i)])

    def holds(self, first: int, n: int) -> bool:
        """Whether the slots of records first .. first + n - 1 hold exactly those."""
        i = first % self.slots
        if i + n <= self.slots:  # one run of slots: compared as Python ints, which touches
            # less code than numpy would (a lock-step reader runs this with cold caches)
            return self._sq[i:i + n].tolist() == [*range(first, first + n)]
        return self.stamps(first, n) == np.arange(first, first + n, dtype=np.int64).tobytes()

    def spans(self, first: int, n: int) -> list[tuple[int, int, int]]:
        """Sequence numbers first .. first + n - 1 as (slot_from, slot_to, offset) runs."""
        i = first % self.slots
        a = min(n, self.slots - i)
        return [(i, i + a, 0)] if a == n else [(i, i + a, 0), (0, n - a, a)]

    def reserve(self, n: int) -> Reservation | None:
        """The next n slots to fill in place, as a view of the ring's records, marked as
        being rewritten; publish them with commit() before anything else is written.
        None where they would wrap round the ring's end (write a copy instead)."""
        first = self._hq[0]
        i = first % self.slots
        if n <= 0 or i + n > self.slots:
            return None
        self._sq[i:i + n] = self._rewriting[:n]  # sync: these slots are being rewritten
        if self._view is None:
            self._view = self.slots_view()
        return Reservation(self, first, self._view[i:i + n])

    def write(self, records: np.ndarray | bytes | bytearray) -> None:
        """Append records: an array of the ring's dtype, or the bytes of whole records
        (any number; a batch larger than the ring keeps its tail)."""
        if isinstance(records, np.ndarray):
            if records.dtype is not self.dtype and records.dtype != self.dtype:
                records = records.astype(self.dtype)
            data = records.tobytes()  # one contiguous copy, in order (C order if 2-D)
        else:
            data = records
        sq, rb, isz = self._sq, self._rb, self._isz
        n = len(data) // isz
        head = self._hq[0]
        if n == 1:  # the usual hand-off: one record
            i = head % self.slots
            sq[i] = -1  # sync: this slot is being rewritten
            rb[i * isz:(i + 1) * isz] = data
            sq[i] = head  # sync: now it holds record `head`
            self._hq[0] = head + 1  # sync: publish after the slot is whole
            return
        keep = min(n, self.slots)  # a batch larger than the ring: only its tail survives,
        first = head + n - keep    # but every record still takes its sequence number
        src = memoryview(data)[(n - keep) * isz:]
        stamps = memoryview(np.arange(first, first + keep, dtype=np.int64))
        i = first % self.slots
        if i + keep <= self.slots:  # one run of slots
            sq[i:i + keep] = self._rewriting[:keep]  # sync: these slots are being rewritten
            rb[i * isz:(i + keep) * isz] = src
            sq[i:i + keep] = stamps  # sync: now they hold their records
        else:
            for s0, s1, r0 in self.spans(first, keep):
                sq[s0:s1] = self._rewriting[:s1 - s0]  # sync: these are being rewritten
                rb[s0 * isz:s1 * isz] = src[r0 * isz:(r0 + s1 - s0) * isz]
                sq[s0:s1] = stamps[r0:r0 + s1 - s0]  # sync: now they hold their records
        self._hq[0] = head + n  # sync: publish after the slots are whole


class Reservation:
    """The next slots of a ring, filled in place by the producer (Ring.reserve), then
    published (commit): the same protocol as Ring.write without the copy."""

    __slots__ = ("ring", "first", "rows")

    def __init__(self, ring: Ring, first: int, rows: np.ndarray) -> None:
        self.ring, self.first, self.rows = ring, first, rows

    def commit(self) -> None:
        """Publish the slots: their stamps, then the head."""
        ring, n, i = self.ring, self.rows.shape[0], self.first % self.ring.slots
        ring._sq[i:i + n] = memoryview(np.arange(self.first, self.first + n,  # noqa: SLF001
                                                 dtype=np.int64))  # sync: they hold them
        ring._hq[0] = self.first + n  # noqa: SLF001  sync: publish after the slots are whole


class RingReader:
    """One reader's position in a Ring. `lost` counts records overwritten before it read
    them; read() returns the rest, in order (a writable array of the ring's dtype)."""

    def __init__(self, ring: Ring, latest_only: bool = False) -> None:
        self.ring = ring
        self.latest_only = latest_only
        # "latest" reads like a register: the newest record is there even if it was
        # written before this reader existed
        self.next = max(0, ring.written - 1) if latest_only else 0
        self.lost = 0
        self.read_count = 0  # records returned
        self._slots: np.ndarray | None = None  # the ring's slots in place (read_in_place)

    def _skip_lapped(self, head: int) -> None:
        """The writer lapped me: the records older than the ring's window are gone
        (counted lost); read on from the oldest it still holds."""
        self.lost += head - self.ring.slots - self.next
        self.next = head - self.ring.slots

    def read_in_place(self) -> np.ndarray:
        """read() for a lock-step consumer: the new records as a view of the ring's slots
        (a copy only where they wrap round its end), not copied out. Safe only while
        nothing rewrites those slots: under the lock-step clocks the producer writes again
        only after this consumer has handed off (and the caller is done with the view).
        Lost records are counted as read() counts them; stamps that are not the sequence
        (a flood) count the batch lost."""
        ring = self.ring
        head = ring.written  # sync: records below head are whole
        if head - self.next > ring.slots:
            self._skip_lapped(head)
        n = head - self.next
        if n <= 0:
            return ring.empty
        first = self.next
        self.next = head
        if not ring.holds(first, n):
            self.lost += n
            return ring.empty
        self.read_count += n
        i = first % ring.slots
        if self._slots is None:
            self._slots = ring.slots_view()
        if i + n <= ring.slots:
            return self._slots[i:i + n]
        return join([self._slots[i:], self._slots[:n - (ring.slots - i)]])

    def read_one(self, into: memoryview) -> bool:
        """The lock-step hand-off of exactly one record (a tick's torque, a resolver
        reading): its bytes into the caller's buffer (the ring's itemsize), with no
        array made. True if the one record that follows was there and whole. False if
        none or several were new (the caller's protocol is broken; new() says by how
        much), or the slot was rewritten meanwhile; lost records count as read() counts
        them. A latest-only reader takes the newest record if any is new."""
        ring = self.ring
        head = ring._hq[0]  # noqa: SLF001  sync: records below head are whole
        if self.latest_only and head > self.next:  # a register: the newest, if any is new
            self.next = head - 1
        first = self.next
        if head - first != 1:
            if head - first > ring.slots:
                self._skip_lapped(head)
            return False
        i = first % ring.slots
        isz = ring._isz  # noqa: SLF001
        into[:] = ring._rb[i * isz:(i + 1) * isz]  # noqa: SLF001  copy the record first,
        ok = ring._sq[i] == first  # noqa: SLF001  sync: then its stamp
        self.next = head
        if ok:
            self.read_count += 1
            return True
        self.lost += 1
        return False

    def new(self) -> int:
        """How many records are there to read."""
        return self.ring.written - self.next

    def read(self, max_records: int | None = None) -> np.ndarray:
        ring = self.ring
        head = ring._hq[0]  # noqa: SLF001  sync: records below head are whole (or being overwritten)
        if self.latest_only and head > self.next:
            self.next = head - 1
        if head - self.next > ring.slots:
            self._skip_lapped(head)
        n = head - self.next
        if max_records is not None:
            n = min(n, max_records)
        if n <= 0:
            return ring.empty
        sq, rb, isz = ring._sq, ring._rb, ring._isz  # noqa: SLF001
        first = self.next
        if n == 1:  # the usual hand-off: one record
            i = first % ring.slots
            data = bytearray(rb[i * isz:(i + 1) * isz])  # copy the record first,
            ok = sq[i] == first  # sync: then its stamp
            self.next += 1
            if ok:
                self.read_count += 1
                return np.frombuffer(data, ring.dtype)
            self.lost += 1
            return ring.empty
        i = first % ring.slots
        if i + n <= ring.slots:  # one run of slots
            data = bytearray(rb[i * isz:(i + n) * isz])  # copy the records first,
        else:  # the run wraps round the ring's end: copy the records first, too
            data = bytearray(rb[i * isz:]) + rb[:(n - (ring.slots - i)) * isz]
        stamps = ring.stamps(first, n)  # sync: then the stamps
        self.next += n
        out = np.frombuffer(data, ring.dtype)
        # a stamp that is not the sequence wanted: the slot was rewritten while (or
        # before) it was copied, by a writer that lapped this reader
        want = np.arange(first, first + n, dtype=np.int64)
        if stamps == want.tobytes():
            self.read_count += n
            return out
        ok = np.frombuffer(stamps, np.int64) == want
        good = int(np.count_nonzero(ok))
        self.lost += n - good
        self.read_count += good
        return out[ok]


class Mailbox:
    """Single-writer, single-reader byte ring of msgpack records.

    The reader publishes how far it has read (tail), so a writer that must not lose
    anything (telemetry under the virtual clock) can wait for room; a writer that must
    never wait (commands, faults) sends anyway and a lapped reader counts the loss."""

    _HDR = 4

    def __init__(self, buf: memoryview, offset: int, capacity: int) -> None:
        self.capacity = capacity
        self._head = np.ndarray((1,), _U64, buf, offset)  # bytes ever written (writer)
        self._tail = np.ndarray((1,), _U64, buf, offset + 8)  # bytes ever read (reader)
        self._data = np.ndarray((capacity,), np.uint8, buf, offset + _ALIGN)
        self._pos = int(self._tail[0])
        self.lost = 0

    @staticmethod
    def size(capacity: int) -> int:
        return _ALIGN + _align(capacity)

    def _put(self, pos: int, data: bytes) -> None:
        arr = np.frombuffer(data, np.uint8)
        i = pos % self.capacity
        first = min(arr.size, self.capacity - i)
        self._data[i:i + first] = arr[:first]
        self._data[:arr.size - first] = arr[first:]

    def _get(self, pos: int, n: int) -> bytes:
        i = pos % self.capacity
        first = min(n, self.capacity - i)
        return bytes(self._data[i:i + first]) + bytes(self._data[:n - first])

    def free(self) -> int:
        """Bytes the writer can send without overwriting unread ones."""
        return self.capacity - (int(self._head[0]) - int(self._tail[0]))  # sync: reader's tail

    def send(self, obj: object, wait_s: float | None = None) -> bool:
        """Send one record. With wait_s, wait up to that long for room (False if there
        was none: the reader is gone or stuck); without, never wait."""
        payload = msgpack.packb(obj, default=_pack_default)
        need = len(payload) + self._HDR
        if need > self.capacity:
            raise ValueError(f"mailbox message of {len(payload)} bytes exceeds its capacity")
        if wait_s is not None and self.free() < need:
            if not wait_until(lambda: self.free() >= need, wait_s):
                return False
        head = int(self._head[0])
        self._put(head, len(payload).to_bytes(self._HDR, "little") + payload)
        self._head[0] = head + need  # sync: publish the whole message
        return True

    def receive(self) -> list:
        """Every message sent since the last call (oldest first)."""
        head = int(self._head[0])  # sync: bytes below head are whole messages
        out = []
        if head - self._pos > self.capacity:  # lapped: drop to the writer's window
            self.lost += 1
            self._pos = head  # message boundaries are lost with the bytes
            self._tail[0] = head
            return out
        while self._pos < head:
            n = int.from_bytes(self._get(self._pos, self._HDR), "little")
            out.append(msgpack.unpackb(self._get(self._pos + self._HDR, n),
                                       ext_hook=_unpack_ext))
            self._pos += self._HDR + n
        self._tail[0] = self._pos  # sync: the writer may reuse these bytes now
        return out


_ND_EXT = 1  # msgpack extension code of a numpy array


def _pack_default(obj: object) -> object:
    """numpy arrays travel as (dtype, shape, raw bytes), so they arrive bit-identical and
    serialise to the same JSON as the sender's; numpy scalars as Python numbers."""
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        return msgpack.ExtType(_ND_EXT, msgpack.packb(
            [arr.dtype.str, list(arr.shape), arr.tobytes()]))
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot send a {type(obj).__name__} through a mailbox")


def _unpack_ext(code: int, data: bytes) -> object:
    if code != _ND_EXT:
        return msgpack.ExtType(code, data)
    dtype, shape, raw = msgpack.unpackb(data)
    return np.frombuffer(raw, dtype=np.dtype(dtype)).reshape(shape).copy()


class Doorbell:
    """A wake-up for one waiting process: the producer rings after it publishes, the
    consumer blocks on it instead of polling. A POSIX semaphore, not a lock: it has no
    holder, so a process that dies cannot leave it held; a missed or extra ring only costs
    the waiter one more look at the data it waits for. Create it in the launcher, before
    the processes start, and hand it to both ends."""

    def __init__(self, ctx=None) -> None:  # noqa: ANN001
        import multiprocessing as mp

        self._sem = (ctx or mp).Semaphore(0)

    def ring(self) -> None:
        self._sem.release()

    def wait(self, timeout_s: float) -> bool:
        return self._sem.acquire(timeout=timeout_s)


def wait_until(predicate, timeout_s: float, bell: Doorbell | None = None,  # noqa: ANN001
               spin_s: float = 5e-6, max_sleep_s: float = 1e-3) -> bool:
    """Spin briefly, then block: on the doorbell if there is one (the producer rings it),
    else sleep with a growing back-off (two cores serve five processes: a busy loop would
    steal the core the writer needs). True when predicate() held."""
    t0 = time.perf_counter()
    deadline = t0 + timeout_s
    while time.perf_counter() - t0 < spin_s:
        if predicate():
            return True
    sleep = 1e-5
    while True:
        if predicate():
            return True
        now = time.perf_counter()
        if now >= deadline:
            return False
        if bell is not None:
            bell.wait(min(max_sleep_s * 10, deadline - now))  # a ring, or look again
        else:
            time.sleep(min(sleep, deadline - now))
            sleep = min(sleep * 2, max_sleep_s)
