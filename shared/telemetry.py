"""The rig's telemetry channels: what each processor logs, one MCAP channel per stream,
each with a schema Foxglove decodes (the recorder writes the batched ones as protobuf,
rig/protolog.py, the events as JSON with a JSON Schema). High-rate streams send one
message per batch, every field an array of the batch's values, each row with its own
time, so nothing is dropped or decimated.

A processor hands a batched channel its rows as one structured array (the channel's
`rows` dtype: a record layout of shared.records or the channel's own); the Batcher joins
them and splits the columns out once per message, not once per tick.

Integer fields are exact; physical quantities of the plant's 10 kHz truth stream are
logged as float32 (7 significant digits) to keep the file small; everything else is
float64."""

from __future__ import annotations

from collections import namedtuple
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shared.records import FORCE_FIELD as FIELD_RECORD
from shared.records import FORCE_RECORD, TRUTH, join


@dataclass(frozen=True)
class Channel:
    topic: str
    description: str
    fields: dict[str, str]  # name -> "integer" | "number" | "string"; arrays in batched
    batched: bool
    rows: np.dtype | None = None  # batched: the layout of the rows a processor sends
    # batched: message field -> (row field, column of a vector field or None), if not 1:1
    columns: dict[str, tuple[str, int | None]] | None = None
    convert: Callable[[np.ndarray], dict] | None = None  # batched: rows -> message, if not
    more: str | None = None  # the kind of further fields a run may add (None: no others)

    def schema(self) -> dict:
        def prop(kind: str) -> dict:
            return {"type": "array", "items": {"type": kind}} if self.batched else {"type": kind}

        out = {
            "type": "object", "title": self.topic, "description": self.description,
            "properties": {name: prop(kind) for name, kind in self.fields.items()},
            "required": list(self.fields),
        }
        if self.more is not None:
            out["additionalProperties"] = prop(self.more)
        return out

    def message(self, rows: np.ndarray) -> dict:
        """A batched channel's message from its rows: one contiguous array per field."""
        if self.convert is not None:
            return self.convert(rows)
        cols = self.columns or {name: (name, None) for name in self.fields}
        return {name: np.ascontiguousarray(rows[f] if i is None else rows[f][:, i])
                for name, (f, i) in cols.items()}


_I, _N, _S = "integer", "number", "string"

PLANT_TRUTH = Channel("/plant/truth", "True plant state at every integration step", {
    "t_ns": _I, "q1": _N, "q2": _N, "qd1": _N, "qd2": _N, "f_n": _N, "f_t": _N, "pen": _N,
}, batched=True, rows=TRUTH)
PLANT_EVENTS = Channel("/plant/events", "True contact events: touch (penetration > 0) and "
                       "loss (tip left by more than the loss gap)",
                       {"t_ns": _I, "kind": _S}, batched=False)
FORCE_SAMPLES = Channel("/force_dsp/records", "Records the force DSP published", {
    "sample_ns": _I, "publish_ns": _I, "seq": _I, "fx": _N, "fy": _N, "fz": _N, "mx": _N,
    "my": _N, "mz": _N, "count": _I, "flags": _I,
}, batched=True, rows=FORCE_RECORD, columns={
    "sample_ns": ("sample_ns", None), "publish_ns": ("publish_ns", None), "seq": ("seq", None),
    **{c: ("wrench", i) for i, c in enumerate(("fx", "fy", "fz", "mx", "my", "mz"))},
    "count": ("count", None), "flags": ("flags", None)})
FORCE_FIELD = Channel("/host/force_field", "Writes of the servo DPRAM force field", {
    "sample_ns": _I, "write_ns": _I, "seq": _I, "fx": _N, "fy": _N, "fz": _N, "window": _I,
    "flags": _I,
}, batched=True, rows=FIELD_RECORD, columns={
    "sample_ns": ("sample_ns", None), "write_ns": ("write_ns", None), "seq": ("seq", None),
    **{c: ("force", i) for i, c in enumerate(("fx", "fy", "fz"))},
    "window": ("window", None), "flags": ("flags", None)})
_TICK_FIELDS = {
    "k": _I, "t_ns": _I, "out_ns": _I, "law": _I, "phase": _I, "cycle": _I,
    "q1": _N, "q2": _N, "qd1": _N, "qd2": _N, "q1_d": _N, "q2_d": _N, "qd1_d": _N,
    "qd2_d": _N, "ev1": _N, "ev2": _N, "tau1": _N, "tau2": _N, "f_n": _N, "f_t": _N,
    "f_nd": _N, "sample_ns": _I, "window": _I, "beta1": _N, "beta2": _N, "beta3": _N,
    "xi_hat": _N, "e_vfn": _N, "fault": _I,
}
# One tick's row as the servo builds it: SERVO_TICK's fields by name, in its order.
TickRow = namedtuple("TickRow", tuple(_TICK_FIELDS))
SERVO_TICK = Channel("/servo/tick", "One servo tick: what it read, decided and output",
                     _TICK_FIELDS, batched=True, rows=np.dtype(
                         [(n, np.int64 if k == _I else np.float64)
                          for n, k in _TICK_FIELDS.items()]))
SERVO_EVENTS = Channel("/servo/events", "Law switches, impacts and faults", {
    "t_ns": _I, "kind": _S, "detail": _S,
}, batched=False)

def _columns(rows: np.ndarray) -> dict:
    return {name: np.ascontiguousarray(rows[name]) for name in rows.dtype.names}


# Its fields beyond k and t_ns are the ones the law declares (ServoLaw.telemetry, less the
# estimates that /servo/tick carries), so its rows' layout is the run's (law_rows).
SERVO_LAW = Channel("/servo/law", "The control law's own telemetry scalars, one row per "
                    "tick, named as the law declares them", {"k": _I, "t_ns": _I},
                    batched=True, convert=_columns, more=_N)

RIG_FAULTS = Channel("/rig/faults", "What ended a run early: the processor and why "
                     "(written by the launcher, the recorder, as it stops the rig)", {
                         "t_ns": _I, "process": _S, "reason": _S,
                     }, batched=False)

RIG_INJECTIONS = Channel("/rig/injections", "Faults injected on purpose (--inject, "
                         "inject.events), logged by the processor as it carries one out", {
                             "t_ns": _I, "process": _S, "action": _S,
                         }, batched=False)

CHANNELS = (PLANT_TRUTH, PLANT_EVENTS, FORCE_SAMPLES, FORCE_FIELD, SERVO_TICK, SERVO_EVENTS,
            RIG_FAULTS, RIG_INJECTIONS, SERVO_LAW)
BY_TOPIC = {c.topic: c for c in CHANNELS}


def as_message(topic: str, msg: dict | np.ndarray) -> dict:
    """A message as the log holds it, from what a Batcher(rows=True) sent: a batch's
    joined rows (their bytes, as a mailbox delivers a structured array) or the message."""
    if isinstance(msg, np.ndarray):
        ch = BY_TOPIC[topic]
        return ch.message(msg.view(ch.rows))
    return msg


def tick_rows(ticks: list[tuple]) -> np.ndarray:
    """/servo/tick rows from one TickRow (or tuple in SERVO_TICK's field order) per tick."""
    return np.array(ticks, SERVO_TICK.rows)


def law_rows(names: tuple[str, ...], ticks: list[tuple]) -> np.ndarray:
    """/servo/law rows from one (k, t_ns, *values) tuple per tick."""
    return np.array(ticks, [("k", np.int64), ("t_ns", np.int64),
                            *((n, np.float64) for n in names)])


class Batcher:
    """Joins a batched channel's rows over a span of rig time into one message (fewer,
    larger messages: the recorder's cost is per message as much as per byte).

    deferred: a batch that is due waits for emit_due() instead of going out at once, so a
    processor can hand its output to the next one first and pack its telemetry while
    that one computes (packing a batch takes a few hundred microseconds).
    rows: a batch of a channel with a fixed row layout goes out as its joined rows, not
    as the message; the receiver makes the message (Channel.message). Splitting 29
    columns into arrays and packing each costs the servo 200 us a batch, sending the rows
    30: the recorder, which runs where the processors leave a core idle, does the rest."""

    def __init__(self, emit, span_ns: int, deferred: bool = False,  # noqa: ANN001
                 rows: bool = False) -> None:
        self.emit = emit
        self.span_ns = span_ns
        self.deferred = deferred
        self.rows = rows
        self._parts: dict[str, list[np.ndarray]] = {}
        self._t0: dict[str, int] = {}
        self._due: list[str] = []

    def __call__(self, topic: str, t_ns: int, msg: dict | np.ndarray) -> None:
        """msg: a dict for an unbatched channel, the rows for a batched one."""
        if not BY_TOPIC[topic].batched:
            self.emit(topic, t_ns, msg)
            return
        dt = BY_TOPIC[topic].rows
        if dt is not None and msg.dtype is not dt and msg.dtype != dt:
            raise TypeError(f"{topic} takes rows of {dt}, got {msg.dtype}")
        parts = self._parts.get(topic)
        if parts is None:
            parts = self._parts[topic] = []
            self._t0[topic] = t_ns
        parts.append(msg)
        if t_ns - self._t0[topic] >= self.span_ns:
            if not self.deferred:
                self._flush(topic)
            elif topic not in self._due:
                self._due.append(topic)

    def emit_due(self) -> None:
        """Emit the batches that are due (deferred mode)."""
        while self._due:
            self._flush(self._due.pop(0))

    def _flush(self, topic: str) -> None:
        parts = self._parts.pop(topic)
        t0 = self._t0.pop(topic)
        ch = BY_TOPIC[topic]
        rows = join(parts)
        self.emit(topic, t0, rows if self.rows and ch.rows is not None else ch.message(rows))

    def flush(self) -> None:
        """Emit everything held (end of run)."""
        self._due.clear()
        for topic in list(self._parts):
            self._flush(topic)
