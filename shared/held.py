"""Output a lock-step stage has computed but the real board would not hold yet: records
that happen after the watermark's instant (a force record published after t_k+1, a field
write that lands after it) wait here for the tick whose watermark covers them. The force
DSP and the host hold their output this one way."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from shared.records import join


class Held:
    """Records in time order, released as they fall due. due_by(records, t_ns) says how
    many of them (a prefix) are out by t_ns: a compiled kernel over the records' own time
    field (force_dsp.core.published, host.forwarding.landed)."""

    def __init__(self, dtype: np.dtype, due_by: Callable[[np.ndarray, int], int]) -> None:
        self.rows = np.zeros(0, dtype)
        self.due_by = due_by

    def add(self, records: np.ndarray) -> None:
        """Hold records that follow every record held."""
        if records.size:
            self.rows = records if self.rows.size == 0 else join([self.rows, records])

    def release(self, t_ns: int) -> np.ndarray:
        """The held records out by t_ns (in order); the rest stay."""
        rows = self.rows
        if rows.size == 0:
            return rows
        n = self.due_by(rows, t_ns)
        out, self.rows = rows[:n], rows[n:]
        return out
