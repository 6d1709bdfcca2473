"""Mode 3's filter on the force DSP (docs/model.md), a ForceFilter like any plug-in:
average each block of block_length samples and publish one record per block, stamped
with its newest sample. Its group delay is (n - 1)/2 sample periods; the record rate falls
to rate/n."""

from __future__ import annotations

import numpy as np
from numba import njit

from shared.force_filter import FORCE_DSP, FilteredForce, FilterSetup, ForceFilter, ForceSamples


@njit(cache=True)
def _block(w: np.ndarray, block: int, st: np.ndarray, pend: np.ndarray, index: np.ndarray,
           value: np.ndarray, window: np.ndarray) -> int:
    """Block means of w (n, 6) into index/value/window; st = (samples pending in the
    block), pend = their sum (in order, as numpy's mean sums rows). Returns how many."""
    m = 0
    for i in range(w.shape[0]):
        for c in range(6):
            pend[c] = w[i, c] if st[0] == 0 else pend[c] + w[i, c]
        st[0] += 1
        if st[0] == block:
            index[m] = i
            for c in range(6):
                value[m, c] = pend[c] / block
            window[m] = block
            st[0] = 0
            m += 1
    return m


class BlockAverage(ForceFilter):
    """The mean of each block of setup.length (force_dsp.block_length) samples."""

    where = FORCE_DSP

    def __init__(self, setup: FilterSetup) -> None:
        super().__init__(setup)
        self.n = setup.length
        self._st = np.zeros(1, np.int64)
        self._pend = np.zeros(6)

    def filter(self, batch: ForceSamples) -> FilteredForce:
        n = batch.wrench.shape[0]
        index = np.empty(n, np.int64)
        value = np.empty((n, 6))
        window = np.empty(n, np.int32)
        m = _block(batch.wrench, self.n, self._st, self._pend, index, value, window)
        return FilteredForce(index[:m], value[:m], window[:m])

    def group_delay_s(self) -> float:
        return (self.n - 1) / 2.0 / self.setup.rate_hz

    def prime(self) -> None:
        _block(np.zeros((0, 6)), self.n, self._st.copy(), self._pend.copy(),
               np.empty(0, np.int64), np.empty((0, 6)), np.empty(0, np.int32))
