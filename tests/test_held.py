"""shared.held.Held: what a lock-step stage computed is released only once due, in order,
and what is not due stays for a later tick (the force DSP and the host hold this way)."""

from __future__ import annotations

import numpy as np

from force_dsp.core import published
from host.forwarding import landed
from shared.held import Held
from shared.records import FORCE_FIELD, FORCE_RECORD


def _rows(dtype: np.dtype, field: str, times: list[int]) -> np.ndarray:
    rows = np.zeros(len(times), dtype)
    rows[field] = times
    return rows


def test_records_are_released_as_they_fall_due_and_the_rest_wait():
    for dtype, field, due_by in ((FORCE_RECORD, "publish_ns", published),
                                 (FORCE_FIELD, "write_ns", landed)):
        held = Held(dtype, due_by)
        assert held.release(10).size == 0
        held.add(_rows(dtype, field, [3, 7, 12]))
        assert held.release(7)[field].tolist() == [3, 7]
        held.add(_rows(dtype, field, [15]))
        held.add(_rows(dtype, field, []))
        assert held.release(11).size == 0  # 12 is not out by 11
        assert held.release(20)[field].tolist() == [12, 15]
        assert held.rows.size == 0
