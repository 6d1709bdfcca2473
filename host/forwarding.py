"""The host's force forwarding in polling mode: every poll period it takes the records the
force DSP has published since the last poll from the force DPRAM ring, runs them through
the host's filter (host.filter, a shared.force_filter.ForceFilter; none in modes 1-3), and
writes the newest result into the servo DPRAM's force field, forward_time after the poll.
The force field keeps the sample time of the newest sample it was made from, so the
servo's sample delay is measured end to end."""

from __future__ import annotations

import copy

import numpy as np
from numba import njit

from shared.config import RigConfig
from shared.force_filter import HOST, ForceSamples, check_output, index_increases, make_filter
from shared.records import FORCE_FIELD, FORCE_RECORD, to_ns

_samples = ForceSamples._make  # ForceSamples(...), a little faster per poll


class ForwarderCore:
    """Step function: forward(records) -> force-field writes (one per poll that found data)."""

    def __init__(self, cfg: RigConfig) -> None:
        h = cfg.host
        self.poll_ns = to_ns(h.poll_period_s)
        self.forward_ns = to_ns(h.forward_time_s)
        self.filter = make_filter(cfg, HOST)  # None: the records' forces as they are
        self.seq = 0
        self._pend = np.zeros(1, np.uint32)  # flags of records after the last write

    def poll_time(self, publish_ns: np.ndarray) -> np.ndarray:
        """The first poll at or after each publication."""
        return -(-publish_ns // self.poll_ns) * self.poll_ns

    def forward(self, records: np.ndarray) -> np.ndarray:
        """Field writes for records (FORCE_RECORD, in publish order)."""
        if records.size == 0:
            return np.zeros(0, FORCE_FIELD)
        out = np.empty(records.size, FORCE_FIELD)
        f = self.filter
        if f is None:
            m = _forward(records, self.poll_ns, self.forward_ns, self.seq, self._pend, out)
        else:
            index, value, window = check_output(f, records.size, f.filter(_samples((
                records["sample_ns"], records["wrench"], records["count"]))))
            m = _writes(records, index, value, window, self.poll_ns, self.forward_ns,
                        self.seq, self._pend, out)
            if m < 0:
                raise RuntimeError(f"host.filter {f.setup.path} returned an index that is "
                                   f"not increasing within 0..{records.size - 1}")
        self.seq += m
        return out[:m]

    def prime(self) -> None:
        """Load the compiled forwarding path and the filter's kernels (see ServoCore.prime)
        on a throw-away copy, with batches of one record (the wall clock's) and of several
        (the lock-step clocks'). No state changes."""
        spare = copy.deepcopy(self)
        if spare.filter is not None:
            spare.filter.prime()
        for n in (1, 3):
            records = np.zeros(n, FORCE_RECORD)
            records["publish_ns"] = np.arange(n) * self.poll_ns
            spare.forward(records)


@njit(cache=True)
def _forward(records: np.ndarray, poll_ns: int, forward_ns: int, seq0: int,
             pend: np.ndarray, out: np.ndarray) -> int:
    """The field writes of unfiltered records, in one call."""
    n = records.shape[0]
    value = np.empty((n, 6))
    for i in range(n):
        for j in range(6):
            value[i, j] = records[i].wrench[j]
    return _writes(records, np.arange(n), value, np.ones(n, np.int32), poll_ns, forward_ns,
                   seq0, pend, out)


@njit(cache=True)
def landed(writes: np.ndarray, t_ns: int) -> int:
    """How many of writes (FORCE_FIELD, in order) have landed by t_ns."""
    n = 0
    while n < writes.shape[0] and writes[n].write_ns <= t_ns:
        n += 1
    return n


@njit(cache=True)
def _writes(records: np.ndarray, index: np.ndarray, value: np.ndarray, window: np.ndarray,
            poll_ns: int, forward_ns: int, seq0: int, pend: np.ndarray, out: np.ndarray
            ) -> int:
    """One write per poll that found filter outputs: the newest output's value and the
    flags of every record since the previous write (none is lost; pend[0] holds those of
    records after a batch's last output), written forward_ns after the poll (the first
    poll at or after the publication of the record the output follows, records[index[j]]).
    -1 if the index does not increase within the records."""
    n = index.shape[0]
    if not index_increases(index, records.shape[0]):
        return -1
    m = 0
    i = 0  # records whose flags are taken
    flags = np.uint32(pend[0])
    for j in range(n):
        while i <= index[j]:
            flags |= records[i].flags
            i += 1
        r = records[index[j]]
        poll = -(-r.publish_ns // poll_ns) * poll_ns
        if j + 1 < n:
            nxt = -(-records[index[j + 1]].publish_ns // poll_ns) * poll_ns
            if nxt == poll:
                continue
        out[m].sample_ns = r.sample_ns
        out[m].write_ns = poll + forward_ns
        out[m].seq = seq0 + m
        for c in range(3):
            out[m].force[c] = value[j, c]
        out[m].window = window[j]
        out[m].flags = flags
        flags = np.uint32(0)
        m += 1
    while i < records.shape[0]:
        flags |= records[i].flags
        i += 1
    pend[0] = flags
    return m
