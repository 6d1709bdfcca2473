"""The host's force filters of modes 4 and 5 (docs/model.md), run once per force record
as the host forwards it: ForceFilters (shared/force_filter.py) like any plug-in, named
"sliding" and "variable" in host.filter.

Mode 4's n-sample sliding average delays the force by (n - 1)/2 samples. Mode 5 shortens
that at the moment it matters: when a sample crosses the contact threshold (|F_xy| goes
from below to at or above it) the window drops to one sample, so the crossing itself goes
straight through, and grows back by one per sample to n; steady contact is smoothed as in
mode 4. The batch kernel is compiled: the host runs it for every sample at up to 4 kHz.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared.force_filter import HOST, FilteredForce, FilterSetup, ForceFilter, ForceSamples

SLIDING, VARIABLE = 1, 2
_output = FilteredForce._make
# What the window carries from batch to batch.
WINDOW_STATE = np.dtype([("seen", np.int64), ("window", np.int64), ("above", np.bool_)])


@njit(cache=True)
def _run(kind: int, n: int, threshold: float, x: np.ndarray, ring: np.ndarray,
         state: np.ndarray, out: np.ndarray, windows: np.ndarray) -> None:
    """The first c columns of x (m, >= c) through the window into out (m, c); ring (n, c)
    holds the last n samples. state: a WINDOW_STATE record (state[0]: samples seen, the
    current window, whether the last sample was above the threshold), updated."""
    st = state[0]
    seen, window, above_prev = st.seen, st.window, st.above
    cols = out.shape[1]
    for i in range(x.shape[0]):
        slot = seen % n
        for j in range(cols):
            ring[slot, j] = x[i, j]
        seen += 1
        above = math.hypot(x[i, 0], x[i, 1]) >= threshold
        if kind == VARIABLE and above and not above_prev:
            window = 1
        else:
            window = min(window + 1, n)
        above_prev = above
        w = min(window, seen) if kind == VARIABLE else min(n, seen)
        for j in range(cols):
            acc = 0.0
            for m in range(w):
                acc += ring[(seen - 1 - m) % n, j]
            out[i, j] = acc / w
        windows[i] = w
    st.seen, st.window, st.above = seen, window, above_prev


class SlidingAverage(ForceFilter):
    """Mode 4: the mean of the last n records' forces (n = host.filter_length). It
    filters Fx, Fy, Fz, what the host forwards, and outputs those three columns."""

    where = HOST
    _kind = SLIDING

    def __init__(self, setup: FilterSetup) -> None:
        super().__init__(setup)
        self.n = setup.length
        self.threshold = setup.contact_threshold_N
        self.ring = np.zeros((self.n, 3))
        self.state = np.zeros(1, WINDOW_STATE)
        self.state[0]["window"] = self.n
        self._grow(64)

    def _grow(self, size: int) -> None:
        # output buffers, reused from call to call (FilteredForce allows it)
        self._index = np.arange(size)
        self._out = np.empty((size, 3))
        self._windows = np.empty(size, np.int32)

    def filter(self, batch: ForceSamples) -> FilteredForce:
        m = batch.wrench.shape[0]
        if m > self._index.shape[0]:
            self._grow(2 * m)
        out, windows = self._out[:m], self._windows[:m]
        _run(self._kind, self.n, self.threshold, batch.wrench, self.ring, self.state, out,
             windows)
        return _output((self._index[:m], out, windows))  # FilteredForce(...), faster

    def group_delay_s(self) -> float:
        """(n - 1)/2 sample periods (mode 5: at its full window)."""
        return (self.n - 1) / 2.0 / self.setup.rate_hz


class VariableSlidingAverage(SlidingAverage):
    """Mode 5: as mode 4, the window collapsing to 1 at a contact-threshold crossing."""

    _kind = VARIABLE
