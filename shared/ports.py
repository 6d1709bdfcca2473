"""The boards' ports: one table naming every part of every board, its record, its one
writer and its readers (after Drake's declared ports and iceoryx2's typed publish and
subscribe handles). Everything else about the wiring is derived from it:

- the boards' memory maps (shared/boards.py `layouts`);
- each processor's handles: a write handle only for what it writes, a read handle only
  for what it reads (`Handles`); asking for anything else fails at start-up in one line
  (`PortError`);
- the lock-step clocks' order within a tick (`CHAIN`, which the inline clock steps and the
  virtual clock's hand-offs follow), each processor's waits (`waits`) and whom its
  hand-off wakes (`wakes`).

A tick hand-off is a port with a `lag`: the reader's tick k reads the writer's output of
tick k - lag (0: the same tick, earlier in the chain; 1: the tick before). A watermark is
a count of ticks published: after its tick j a processor's watermark is j + 1 - its
FIRST_TICK (the plant publishes its initial state, the resolver reading and the analog
lines at t = 0, as its tick -1).

`python3 -m shared.ports` prints the table as docs/rig.md holds it (tests/test_ports.py
checks that the two agree)."""

from __future__ import annotations

import sys
from dataclasses import dataclass

import numpy as np

from shared.board import Board, MailboxSpec, Part, RegisterSpec, RingSpec
from shared.dpram import Mailbox, Register, Ring, Segment
from shared.records import ANALOG, FORCE_FIELD, FORCE_RECORD, RESOLVER, TORQUE

PROCESSORS = ("plant", "force_dsp", "host", "servo_dsp")
LAUNCHER = "launcher"  # creates and unlinks every board; records and supervises

I64 = np.dtype(np.int64)
TABLE_ROW = np.dtype([
    ("q", np.float64, 2), ("qd", np.float64, 2), ("qdd", np.float64, 2),
    ("phase", np.int64), ("contact_force", np.float64),
    ("surf", np.float64, 6),
])
TELEMETRY_BYTES = 1 << 21
COMMAND_BYTES = 1 << 12
TABLE = -1  # a ring sized to the run's trajectory table (one slot per row)

# The first tick whose output each processor publishes (see the module's docstring).
FIRST_TICK = {"plant": -1, "force_dsp": 0, "host": 0, "servo_dsp": 0}

_RECORDS = {"int64": I64, "TORQUE": TORQUE, "RESOLVER": RESOLVER, "ANALOG": ANALOG,
            "FORCE_RECORD": FORCE_RECORD, "FORCE_FIELD": FORCE_FIELD,
            "TABLE_ROW": TABLE_ROW, "msgpack": None}


class PortError(RuntimeError):
    """A processor asked for a board part the table does not give it."""


@dataclass(frozen=True)
class Port:
    board: str
    part: str
    kind: str  # "register", "ring" or "mailbox"
    record: str  # a name of _RECORDS: the dtype, or msgpack messages (a mailbox)
    writer: str
    readers: tuple[str, ...]
    doc: str
    size: int = 0  # a ring's slots (TABLE: the table's rows), a mailbox's bytes
    lag: int | None = None  # a tick hand-off: the reader's tick k reads the writer's k - lag

    @property
    def name(self) -> str:
        return f"{self.board}.{self.part}"

    def spec(self, table_rows: int) -> Part:
        """The board part this port is, for a run whose table has table_rows rows."""
        if self.kind == "register":
            return RegisterSpec(self.part, _RECORDS[self.record])
        if self.kind == "ring":
            return RingSpec(self.part, _RECORDS[self.record],
                            max(1, table_rows) if self.size == TABLE else self.size)
        return MailboxSpec(self.part, self.size)


def _reg(part: str, writer: str, readers: tuple[str, ...], doc: str) -> Port:
    return Port("clock", part, "register", "int64", writer, readers, doc)


def _each(part: str, readers: dict[str, tuple[str, ...]], doc: str) -> tuple[Port, ...]:
    """One register per processor, each written by its processor."""
    return tuple(_reg(f"{part}_{p}", p, readers[p], doc) for p in PROCESSORS)


_ALL = PROCESSORS
PORTS: tuple[Port, ...] = (
    # Watermarks: read by those that wait on the writer, and by those whose poll watches
    # it (the writer is computing for them once its own inputs are in); the launcher shows
    # the servo's as the run's progress.
    *_each("wm", {"plant": ("force_dsp", "host", "servo_dsp"),
                  "force_dsp": ("host", "servo_dsp"),
                  "host": ("plant", "servo_dsp"),
                  "servo_dsp": ("plant", "force_dsp", LAUNCHER)},
           "ticks published (lock-step)"),
    *_each("hb", {"plant": (LAUNCHER,), "force_dsp": (LAUNCHER, "host"),
                  "host": (LAUNCHER,), "servo_dsp": (LAUNCHER, "host")},
           "heartbeat: the watchdogs see it advance"),
    # An asleep flag is read by those that ring its processor's doorbell (wakes()).
    *_each("asleep", {"plant": ("host", "servo_dsp"), "force_dsp": ("plant", "servo_dsp"),
                      "host": ("plant", "force_dsp"), "servo_dsp": ("force_dsp", "host")},
           "asleep on its doorbell: ring it"),
    *_each("pid", {"plant": (), "force_dsp": ("host",), "host": (),
                   "servo_dsp": ("host",)},
           "its process id, for the executive's judge of a silent DSP"),
    _reg("table_rows", "host", ("servo_dsp",), "rows of the downloaded table (its go)"),
    _reg("start_ns", LAUNCHER, _ALL, "the start instant: the handshake's go"),
    # The abort line has one writer, the launcher: a processor never raises it but says
    # why it stops through its own lines (an error or a safe stop in its telemetry, the
    # host's silent_dsp, its exit status), and the launcher, the one that sees all of
    # them, stops the rig. Inside the launcher its main thread and the death watch both
    # act for it, one at a time (rig/launcher.py, _ABORT_LOCK).
    _reg("abort", LAUNCHER, _ALL, "stop now (a peer died, hung or tripped)"),
    _reg("contended", LAUNCHER, _ALL,
         "others load the cores: wait asleep, never poll (lock-step)"),
    _reg("faulted", LAUNCHER, ("servo_dsp",), "which processor the stop is for (1 + index)"),
    _reg("estop_request", LAUNCHER, ("host",), "the operator's e-stop (Ctrl-C)"),
    _reg("silent_dsp", "host", (LAUNCHER,), "the DSP the executive found silent (1 + index)"),
    _reg("release", LAUNCHER, _ALL, "the launcher has read the rig's memory: exit"),
    Port("motor", "torque", "ring", "TORQUE", "servo_dsp", ("plant",),
         "torque commands (tick, output time, tau)", 64, lag=0),
    Port("motor", "resolver", "ring", "RESOLVER", "plant", ("servo_dsp",),
         "resolver readings (tick, quantised q, RDC qd)", 64, lag=1),
    Port("analog", "lines", "ring", "ANALOG", "plant", ("force_dsp",),
         "the sensor's analog lines, one row per plant step", 2048, lag=0),
    Port("force", "records", "ring", "FORCE_RECORD", "force_dsp", ("host",),
         "force records", 4096, lag=0),
    Port("servo", "field", "ring", "FORCE_FIELD", "host", ("servo_dsp",),
         "force-field writes", 1024, lag=1),
    Port("servo", "table", "ring", "TABLE_ROW", "host", ("servo_dsp",),
         "the downloaded trajectory table (before time starts)", TABLE),
    Port("servo", "estop", "register", "int64", "host", ("servo_dsp",),
         "the emergency-stop line (read every tick)"),
    *(Port("telemetry", p, "mailbox", "msgpack", p, (LAUNCHER,),
           "its telemetry, to the recorder", TELEMETRY_BYTES) for p in PROCESSORS),
    Port("command", "force_dsp", "mailbox", "msgpack", "host", ("force_dsp",),
         "the force DSP's set-up command", COMMAND_BYTES),
)

_BY_NAME = {p.name: p for p in PORTS}
assert len(_BY_NAME) == len(PORTS), "two ports of one name"


def port(name: str) -> Port:
    """The port called board.part; PortError if there is none."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise PortError(f"no board part {name!r} (shared/ports.py)") from None


def layouts(table_rows: int) -> dict[str, tuple[Part, ...]]:
    """Board name -> its parts in the table's order, for a table of table_rows rows."""
    out: dict[str, tuple[Part, ...]] = {}
    for p in PORTS:
        out[p.board] = (*out.get(p.board, ()), p.spec(table_rows))
    return out


# --- the lock-step wiring, derived from the tick hand-offs ---------------------------

def _chain() -> tuple[str, ...]:
    """The processors in the order they compute within a tick: a writer before each
    reader of a same-tick hand-off (lag 0). There must be exactly one such order (the
    lock-step clocks are a strict chain: one processor computes at a time)."""
    before = {p: {q.writer for q in PORTS if q.lag == 0 and p in q.readers} for p in PROCESSORS}
    order: list[str] = []
    while len(order) < len(PROCESSORS):
        ready = [p for p in PROCESSORS if p not in order and before[p] <= set(order)]
        if len(ready) != 1:
            raise AssertionError(f"the same-tick hand-offs do not chain the processors: "
                                 f"after {order}, {ready or 'none'} could run")
        order.append(ready[0])
    return tuple(order)


CHAIN = _chain()


def after(p: str, k: int) -> int:
    """p's watermark once its tick k is published."""
    return k + 1 - FIRST_TICK[p]


@dataclass(frozen=True)
class Wait:
    """Before its tick k a processor waits until producer's watermark >= k + need. While
    it waits it polls if `busy` is given (the producer is computing for it when every
    (processor, offset) there has watermark >= k + offset), else sleeps on its doorbell."""

    producer: str
    need: int
    busy: tuple[tuple[str, int], ...] | None


def _needs(me: str) -> dict[str, int]:
    """producer -> offset: my tick k needs its watermark >= k + offset."""
    out: dict[str, int] = {}
    for q in PORTS:
        if q.lag is not None and me in q.readers:
            out[q.writer] = max(out.get(q.writer, -10**9), after(q.writer, -q.lag))
    # the nearest producer before me in the chain first: they hand over in that order
    n = len(CHAIN)
    return dict(sorted(out.items(),
                       key=lambda w: (CHAIN.index(w[0]) - CHAIN.index(me)) % n))


def waits(me: str) -> tuple[Wait, ...]:
    """What my tick k waits for, in order. I poll only for the processor just before me
    in the chain (the one that hands over to me): it is computing my input once its own
    inputs, other than mine, are in."""
    pred = CHAIN[CHAIN.index(me) - 1]
    out = []
    for w, need in _needs(me).items():
        busy = None
        if w == pred:
            j = need - after(w, 0)  # the tick of w that publishes k + need, less k
            busy = tuple((v, j + o) for v, o in _needs(w).items() if v != me)
        out.append(Wait(w, need, busy))
    return tuple(out)


def wakes(me: str) -> tuple[str, ...]:
    """Whom my hand-off rings (if asleep), in chain order: those whose last wait is on me
    (they may run now) and those whose poll watches me (their producer is busy now)."""
    out = []
    for r in PROCESSORS:
        ws = waits(r)
        if r != me and ws and (ws[-1].producer == me
                               or any(me in dict(w.busy or ()) for w in ws)):
            out.append(r)
    n = len(CHAIN)
    return tuple(sorted(out, key=lambda r: (CHAIN.index(r) - CHAIN.index(me)) % n))


def consumers(me: str) -> tuple[str, ...]:
    """The processors that read any tick hand-off of mine (my first hand-off rings them)."""
    return tuple(r for r in PROCESSORS
                 if any(q.writer == me and q.lag is not None and r in q.readers
                        for q in PORTS))


# --- handles ----------------------------------------------------------------------

def _refuser(name: str, what: str):  # noqa: ANN202
    def refuse(self, *args: object, **kwargs: object) -> None:  # noqa: ANN001
        raise PortError(f"{self.owner}: {name} on a read handle of {self.port} "
                        f"(it may only {what})")
    return refuse


class RegisterReader(Register):
    """A read handle of a register: get, read, read_into."""

    write = _refuser("write", "read it")
    put = _refuser("put", "read it")


class RingReadHandle(Ring):
    """A read handle of a ring: what a shared.dpram.RingReader or BoardLines reads."""

    write = _refuser("write", "read it")
    reserve = _refuser("reserve", "read it")


class MailboxWriter(Mailbox):
    """The write handle of a mailbox: send."""

    receive = _refuser("receive", "send")


class MailboxReader(Mailbox):
    """The read handle of a mailbox: receive (the reader owns the tail)."""

    send = _refuser("send", "receive")


_READ = {"register": RegisterReader, "ring": RingReadHandle, "mailbox": MailboxReader}
_WRITE = {"register": Register, "ring": Ring, "mailbox": MailboxWriter}


class Handles:
    """One process's handles on the boards (attached by name, each segment once): what
    the table gives it, and nothing else."""

    def __init__(self, owner: str, names: dict[str, str], table_rows: int,
                 segments: dict[str, Segment] | None = None) -> None:
        """names: board -> its segment's name; segments: boards this process holds
        already (the launcher, which created them), used as they are and left open."""
        self.owner = owner
        self.names = names
        self.table_rows = table_rows
        self._held = dict(segments or {})
        self._segments: dict[str, Segment] = dict(self._held)
        self._offsets: dict[str, dict[str, int]] = {}
        self._made: dict[tuple[str, str], object] = {}

    def writer(self, name: str):  # noqa: ANN201 - a Register, Ring or MailboxWriter
        """The write handle of board part `name` ("board.part"), if I am its writer."""
        p = port(name)
        if p.writer != self.owner:
            raise PortError(f"{self.owner} may not write {name}: its one writer is "
                            f"{p.writer} (shared/ports.py)")
        return self._handle(p, "write", _WRITE[p.kind])

    def reader(self, name: str):  # noqa: ANN201 - a RegisterReader, RingReadHandle, ...
        """The read handle of board part `name`, if the table lists me among its readers
        (a writer reads what it wrote through its write handle)."""
        p = port(name)
        if self.owner not in p.readers:
            who = ", ".join(p.readers) or "nobody"
            raise PortError(f"{self.owner} may not read {name}: it is {p.writer}'s, read by "
                            f"{who} (shared/ports.py)")
        return self._handle(p, "read", _READ[p.kind])

    def _handle(self, p: Port, mode: str, cls: type) -> object:
        key = (p.name, mode)
        if key not in self._made:
            seg = self._segments.get(p.board)
            if seg is None:
                seg = self._segments[p.board] = Segment.attach(self.names[p.board])
            if p.board not in self._offsets:
                self._offsets[p.board] = Board.offsets(layouts(self.table_rows)[p.board])
            spec = p.spec(self.table_rows)
            off = self._offsets[p.board][p.part]
            if p.kind == "register":
                h = cls(seg.buf, off, spec.dtype)
            elif p.kind == "ring":
                h = cls(seg.buf, off, spec.dtype, spec.slots)
            else:
                h = cls(seg.buf, off, spec.capacity)
            h.owner, h.port = self.owner, p.name
            self._made[key] = h
        return self._made[key]

    def close(self) -> None:
        """Drop every handle and detach (the segments stay for the others)."""
        self._made.clear()
        for board, seg in self._segments.items():
            if board not in self._held:
                seg.close()
        self._segments.clear()


# --- the table in docs/rig.md -------------------------------------------------------

def markdown() -> str:
    """The table as docs/rig.md shows it (one row per port; per-processor registers of
    the clock board grouped)."""
    rows = ["| board | part | record | writer | readers | lock-step | what |",
            "|---|---|---|---|---|---|---|"]
    for p in PORTS:
        size = ("" if p.kind == "register" else
                " x table rows" if p.size == TABLE else
                f" x {p.size}" if p.kind == "ring" else f", {p.size // 1024} KiB")
        lag = "" if p.lag is None else ("same tick" if p.lag == 0 else f"tick k - {p.lag}")
        rows.append(f"| {p.board} | {p.part} | {p.kind} of {p.record}{size} | {p.writer} "
                    f"| {', '.join(p.readers) or '-'} | {lag} | {p.doc} |")
    rows.append("")
    rows.append(f"Chain within a tick: {' -> '.join(CHAIN)}.")
    rows.append("")
    rows.append("| processor | tick k waits for | polls while | its hand-off rings |")
    rows.append("|---|---|---|---|")
    for me in CHAIN:
        ws = waits(me)
        wait = "; ".join(f"wm_{w.producer} >= {_plus(w.need)}" for w in ws)
        busy = "; ".join(", ".join(f"wm_{v} >= {_plus(o)}" for v, o in w.busy)
                         for w in ws if w.busy) or "-"
        rows.append(f"| {me} | {wait} | {busy} | {', '.join(wakes(me))} |")
    return "\n".join(rows) + "\n"


def _plus(o: int) -> str:
    return "k" if o == 0 else f"k + {o}" if o > 0 else f"k - {-o}"


if __name__ == "__main__":
    sys.stdout.write(markdown())
