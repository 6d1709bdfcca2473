"""The rig's telemetry channels: what each processor logs, one MCAP channel per stream,
JSON messages with a JSON Schema each (so Foxglove decodes them). High-rate streams send
one message per batch, every field an array of the batch's values, each row with its own
time, so nothing is dropped or decimated.

Integer fields are exact; physical quantities of the plant's 20 kHz truth stream are
logged as float32 (7 significant digits) to keep the file small; everything else is
float64."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Channel:
    topic: str
    description: str
    fields: dict[str, str]  # name -> "integer" | "number" | "string"; arrays in batched
    batched: bool

    def schema(self) -> dict:
        def prop(kind: str) -> dict:
            return {"type": "array", "items": {"type": kind}} if self.batched else {"type": kind}

        return {
            "type": "object", "title": self.topic, "description": self.description,
            "properties": {name: prop(kind) for name, kind in self.fields.items()},
            "required": list(self.fields),
        }


_I, _N, _S = "integer", "number", "string"

PLANT_TRUTH = Channel("/plant/truth", "True plant state at every integration step", {
    "t_ns": _I, "q1": _N, "q2": _N, "qd1": _N, "qd2": _N, "f_n": _N, "f_t": _N, "pen": _N,
}, batched=True)
PLANT_EVENTS = Channel("/plant/events", "True contact events: touch (penetration > 0) and "
                       "loss (tip left by more than the loss gap)",
                       {"t_ns": _I, "kind": _S}, batched=False)
FORCE_SAMPLES = Channel("/force_dsp/records", "Records the force DSP published", {
    "sample_ns": _I, "publish_ns": _I, "seq": _I, "fx": _N, "fy": _N, "fz": _N, "mx": _N,
    "my": _N, "mz": _N, "count": _I, "flags": _I,
}, batched=True)
FORCE_FIELD = Channel("/host/force_field", "Writes of the servo DPRAM force field", {
    "sample_ns": _I, "write_ns": _I, "seq": _I, "fx": _N, "fy": _N, "fz": _N, "window": _I,
    "flags": _I,
}, batched=True)
SERVO_TICK = Channel("/servo/tick", "One servo tick: what it read, decided and output", {
    "k": _I, "t_ns": _I, "out_ns": _I, "law": _I, "phase": _I, "cycle": _I,
    "q1": _N, "q2": _N, "qd1": _N, "qd2": _N, "q1_d": _N, "q2_d": _N, "qd1_d": _N,
    "qd2_d": _N, "ev1": _N, "ev2": _N, "tau1": _N, "tau2": _N, "f_n": _N, "f_t": _N,
    "f_nd": _N, "sample_ns": _I, "window": _I, "beta1": _N, "beta2": _N, "beta3": _N,
    "xi_hat": _N, "e_vfn": _N, "fault": _I,
}, batched=True)
SERVO_EVENTS = Channel("/servo/events", "Law switches, impacts and faults", {
    "t_ns": _I, "kind": _S, "detail": _S,
}, batched=False)

CHANNELS = (PLANT_TRUTH, PLANT_EVENTS, FORCE_SAMPLES, FORCE_FIELD, SERVO_TICK, SERVO_EVENTS)
BY_TOPIC = {c.topic: c for c in CHANNELS}


# Columns of the plant's step records (plant.dynamics) the truth stream logs, in order.
_TRUTH_COLUMNS = (1, 2, 3, 4, 7, 8, 9)


@njit(cache=True)
def _truth_columns(records: np.ndarray, t_ns: np.ndarray, x: np.ndarray) -> None:
    for k in range(records.shape[0]):
        t_ns[k] = np.int64(np.rint(records[k, 0] * 1e9))
        for j in range(len(_TRUTH_COLUMNS)):
            x[j, k] = np.float32(records[k, _TRUTH_COLUMNS[j]])


def plant_truth_message(records: np.ndarray) -> dict:
    """A /plant/truth batch from plant step records (columns of plant.dynamics)."""
    n = records.shape[0]
    t_ns = np.empty(n, np.int64)
    x = np.empty((len(_TRUTH_COLUMNS), n), np.float32)
    _truth_columns(records, t_ns, x)
    return {"t_ns": t_ns, "q1": x[0], "q2": x[1], "qd1": x[2], "qd2": x[3], "f_n": x[4],
            "f_t": x[5], "pen": x[6]}


def force_records_message(rec: np.ndarray) -> dict:
    w = rec["wrench"]
    return {"sample_ns": rec["sample_ns"], "publish_ns": rec["publish_ns"], "seq": rec["seq"],
            "fx": w[:, 0], "fy": w[:, 1], "fz": w[:, 2], "mx": w[:, 3], "my": w[:, 4],
            "mz": w[:, 5], "count": rec["count"], "flags": rec["flags"]}


def force_field_message(rec: np.ndarray) -> dict:
    f = rec["force"]
    return {"sample_ns": rec["sample_ns"], "write_ns": rec["write_ns"], "seq": rec["seq"],
            "fx": f[:, 0], "fy": f[:, 1], "fz": f[:, 2], "window": rec["window"],
            "flags": rec["flags"]}


class TickBatch:
    """Collects servo ticks and emits them as one /servo/tick batch."""

    def __init__(self) -> None:
        self.rows: list[dict] = []

    def add(self, t_ns: int, tel: dict, f_nd: float) -> None:
        self.rows.append({
            "k": tel["k"], "t_ns": t_ns, "out_ns": tel["out_ns"], "law": tel["law"],
            "phase": tel["phase"], "cycle": tel["cycle"], "q1": tel["q"][0], "q2": tel["q"][1],
            "qd1": tel["qd"][0], "qd2": tel["qd"][1], "q1_d": tel["q_d"][0],
            "q2_d": tel["q_d"][1], "qd1_d": tel["qd_d"][0], "qd2_d": tel["qd_d"][1],
            "ev1": tel["ev"][0], "ev2": tel["ev"][1], "tau1": tel["tau"][0],
            "tau2": tel["tau"][1], "f_n": tel["f_n"], "f_t": tel["f_t"], "f_nd": f_nd,
            "sample_ns": tel["sample_ns"], "window": tel["window"],
            "beta1": tel["beta_hat"][0], "beta2": tel["beta_hat"][1],
            "beta3": tel["beta_hat"][2], "xi_hat": tel["xi_hat"], "e_vfn": tel["e_vfn"],
            "fault": tel["fault"],
        })

    def take(self) -> dict:
        names = SERVO_TICK.fields
        msg = {}
        for name, kind in names.items():
            vals = [r[name] for r in self.rows]
            msg[name] = np.array(vals, dtype=np.int64 if kind == "integer" else np.float64)
        self.rows = []
        return msg


class Batcher:
    """Joins a batched channel's messages over a span of rig time into one message (fewer,
    larger messages: the recorder's cost is per message as much as per byte)."""

    def __init__(self, emit, span_ns: int) -> None:  # noqa: ANN001
        self.emit = emit
        self.span_ns = span_ns
        self._parts: dict[str, list[dict]] = {}
        self._t0: dict[str, int] = {}

    def __call__(self, topic: str, t_ns: int, msg: dict) -> None:
        if not BY_TOPIC[topic].batched:
            self.emit(topic, t_ns, msg)
            return
        if topic not in self._parts:
            self._parts[topic] = []
            self._t0[topic] = t_ns
        self._parts[topic].append(msg)
        if t_ns - self._t0[topic] >= self.span_ns:
            self._flush(topic)

    def _flush(self, topic: str) -> None:
        parts = self._parts.pop(topic)
        t0 = self._t0.pop(topic)
        joined = parts[0] if len(parts) == 1 else {
            k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
        self.emit(topic, t0, joined)

    def flush(self) -> None:
        """Emit everything held (end of run)."""
        for topic in list(self._parts):
            self._flush(topic)
