"""The host's force forwarding in polling mode: every poll period it takes the records the
force DSP has published since the last poll from the force DPRAM ring, runs each through
the mode's filter, and writes the newest result into the servo DPRAM's force field,
forward_time after the poll. The force field keeps the sample time of the newest sample
it was made from, so the servo's sample delay is measured end to end."""

from __future__ import annotations

import numpy as np
from numba import njit

from host.filters import _run, make_filter
from shared.records import FORCE_FIELD, to_ns


class ForwarderCore:
    """Step function: forward(records) -> force-field writes (one per poll that found data)."""

    def __init__(self, cfg: dict) -> None:
        h = cfg["host"]
        self.poll_ns = to_ns(h["poll_period_s"])
        self.forward_ns = to_ns(h["forward_time_s"])
        self.filter = make_filter(cfg)
        self.seq = 0

    def poll_time(self, publish_ns: np.ndarray) -> np.ndarray:
        """The first poll at or after each publication."""
        return -(-publish_ns // self.poll_ns) * self.poll_ns

    def forward(self, records: np.ndarray) -> np.ndarray:
        """Field writes for records (FORCE_RECORD, in publish order)."""
        if records.size == 0:
            return np.zeros(0, FORCE_FIELD)
        f = self.filter
        out = np.empty(records.size, FORCE_FIELD)
        m = _forward(records, f.kind, f.n, f.threshold, f.ring, f.state, self.poll_ns,
                     self.forward_ns, self.seq, out)
        self.seq += m
        return out[:m]


@njit(cache=True)
def _forward(records: np.ndarray, kind: int, n: int, threshold: float, ring: np.ndarray,
             state: np.ndarray, poll_ns: int, forward_ns: int, seq0: int, out: np.ndarray
             ) -> int:
    """Filter the records' forces (host.filters) and make the field writes, in one call."""
    x = np.empty((records.shape[0], 3))
    for i in range(records.shape[0]):
        for j in range(3):
            x[i, j] = records[i].wrench[j]
    value = np.empty((records.shape[0], 3))
    window = np.empty(records.shape[0], np.int32)
    _run(kind, n, threshold, x, ring, state, value, window)
    return _writes(records, value, window, poll_ns, forward_ns, seq0, out)


@njit(cache=True)
def landed(writes: np.ndarray, t_ns: int) -> int:
    """How many of writes (FORCE_FIELD, in order) have landed by t_ns."""
    n = 0
    while n < writes.shape[0] and writes[n].write_ns <= t_ns:
        n += 1
    return n


@njit(cache=True)
def _writes(records: np.ndarray, value: np.ndarray, window: np.ndarray, poll_ns: int,
            forward_ns: int, seq0: int, out: np.ndarray) -> int:
    """One write per poll that found records: the newest record's filtered value and the
    flags of all of them, written forward_ns after the poll (the first poll at or after
    its publication)."""
    m = 0
    n = records.shape[0]
    flags = np.uint32(0)  # every flag raised since the last write: none is lost
    for i in range(n):
        flags |= records[i].flags
        poll = -(-records[i].publish_ns // poll_ns) * poll_ns
        if i + 1 < n:
            nxt = -(-records[i + 1].publish_ns // poll_ns) * poll_ns
            if nxt == poll:
                continue
        out[m].sample_ns = records[i].sample_ns
        out[m].write_ns = poll + forward_ns
        out[m].seq = seq0 + m
        for j in range(3):
            out[m].force[j] = value[i, j]
        out[m].window = window[i]
        out[m].flags = flags
        flags = np.uint32(0)
        m += 1
    return m
