"""The sensor's analog lines as the force DSP sees them: one row per plant step (six
bridge voltages and the temperature channel), sampled at any instant by linear
interpolation. The plant fills it as it integrates; the DSP, in its own process, fills
its copy from the analog-lines ring, or under the lock-step clocks samples that ring in
place (BoardLines). One implementation, so both see the same numbers."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

WIDTH = 7  # six bridges + temperature


@njit(cache=True)
def _interpolate(ring: np.ndarray, h: float, last_step: int, times: np.ndarray,
                 out: np.ndarray) -> None:
    """Row k of ring holds step k (mod len); steps are uniform, so the two rows around
    time t are found by division."""
    n = ring.shape[0]
    for i in range(times.shape[0]):
        x = times[i] / h
        k = int(math.floor(x))
        if k >= last_step:
            k, a = last_step - 1, 1.0
        else:
            a = x - k
        k0, k1 = k % n, (k + 1) % n  # (element access: a row view costs two atomics)
        for c in range(ring.shape[1]):
            out[i, c] = (1.0 - a) * ring[k0, c] + a * ring[k1, c]


@njit(cache=True)
def append_rows(ring: np.ndarray, pos: np.ndarray, step0: int, rows: np.ndarray) -> None:
    """Rows (n, 7) for steps step0, step0 + 1, ... into the ring; pos = (first step ever
    recorded, step after the newest). Compiled: the plant's chunk kernel calls it too."""
    if pos[0] < 0:
        pos[0] = step0
    n, keep = rows.shape[0], ring.shape[0]
    for i in range(max(0, n - keep), n):
        j = (step0 + i) % keep
        for c in range(rows.shape[1]):
            ring[j, c] = rows[i, c]
    pos[1] = step0 + n


@njit(cache=True)
def append_records(ring: np.ndarray, pos: np.ndarray, rows: np.ndarray) -> None:
    """append_rows for ANALOG records (step, v), in step order, as the plant sends them."""
    if pos[0] < 0:
        pos[0] = rows[0].step
    n, keep = rows.shape[0], ring.shape[0]
    step0 = rows[0].step
    for i in range(max(0, n - keep), n):
        j = (step0 + i) % keep
        for c in range(ring.shape[1]):
            ring[j, c] = rows[i].v[c]
    pos[1] = step0 + n


class AnalogLines:
    """The last `keep` steps of the analog lines."""

    def __init__(self, step_s: float, keep: int) -> None:
        self.h = step_s
        self.ring = np.zeros((keep, WIDTH))
        self.pos = np.array([-1, 0], np.int64)  # first step ever recorded, step after newest

    @property
    def _first(self) -> int:
        return int(self.pos[0])

    @property
    def _next(self) -> int:
        return int(self.pos[1])

    def append(self, step0: int, rows: np.ndarray) -> None:
        """Rows (n, 7) for steps step0, step0 + 1, ..."""
        append_rows(self.ring, self.pos, step0, rows)

    def append_lines(self, rows: np.ndarray) -> None:
        """ANALOG records (shared.records) for consecutive steps."""
        if rows.size:
            append_records(self.ring, self.pos, rows)

    def span(self) -> tuple[float, float]:
        """The time span sample() can answer for."""
        first = max(self._first, self._next - self.ring.shape[0])
        return first * self.h, (self._next - 1) * self.h

    def sample(self, times: np.ndarray) -> np.ndarray:
        """Rows (n, 7) at the given times (s), in time order."""
        if times.size == 0:
            return np.empty((0, WIDTH))
        lo, hi = self.span()
        if self._first < 0 or times[0] < lo - 1e-12 or times[-1] > hi + 1e-12:
            raise ValueError(f"analog lines sampled at {times[0]:.6f}..{times[-1]:.6f} s "
                             f"outside the recorded span")
        out = np.empty((times.size, WIDTH))
        _interpolate(self.ring, self.h, self._next - 1, times, out)
        return out


class BoardLines(AnalogLines):
    """The analog board's ring (shared.dpram.Ring of ANALOG records, one per plant step
    from step 0, so record k is step k), sampled in place: the lock-step DSP samples the
    rows the plant has written without copying them out first (the copy and the append
    were 27 us of the DSP's tick, mostly cache lines moving from the plant's core).

    Only under a lock-step clock: the plant writes the next rows only after the servo's
    next torque, which waits for the host, which waits for the DSP, so no slot the DSP
    samples changes while it samples. catch_up() checks each tick's new rows by their
    stamps (a flood or an overrun shows as lost rows, as a copying reader would count)."""

    def __init__(self, ring, step_s: float) -> None:  # noqa: ANN001 - a shared.dpram.Ring
        self.h = step_s
        self.board = ring
        slots = ring.slots_view()
        self.ring = slots["v"]  # (slots, 7), the slots' voltages in place
        # each slot's step as a Python int, read through a memoryview (numpy's scalar
        # indexing touches far more code, and this runs with cold caches every tick)
        self._steps = memoryview(slots["step"])
        self.pos = np.array([0, 0], np.int64)  # first step, step after the newest
        self._seen = 0  # pos[1] as a Python int
        self.lost = 0

    def catch_up(self) -> int:
        """Take in the rows written since the last call; returns how many were lost (a
        ring overrun, or rows that are not the steps that follow)."""
        board = self.board
        head = board.written  # sync: rows below head are whole
        seen = self._seen
        n = head - seen
        if n <= 0:
            return 0
        if n > board.slots:  # overrun: the oldest of them are gone, as a copying reader
            lost = n - board.slots  # would count
        elif (not board.holds(seen, n) or self._steps[seen % board.slots] != seen
              or self._steps[(head - 1) % board.slots] != head - 1):
            lost = n  # not the steps that follow (rewritten, or not one row a step)
        else:
            self.pos[1] = self._seen = head
            return 0
        self.lost += lost
        return lost
