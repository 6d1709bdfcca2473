"""What the thesis's records show: peak force and rebounds as the servo saw them.

Every figure and table of the thesis comes from what its servo DSP logged: the normal
force it read from its DPRAM once per control tick, after the mode's filtering. A bounce
shorter than a tick, or smoothed away by a filter, is not in that record; an impact peak
between two reads is not either. These functions count the same things from a once-per-
read series of the force, so the rig's tables can set the observed figures beside the
true ones (the plant's own contact state and force).

An observed rebound is the read force falling to about zero after contact and coming
back: contact begins when the force read first reaches ON_N; it is lost when a read is
at or below OFF_N; each loss followed by a read at ON_N or more again is one rebound.
ON_N is the servo's default impact threshold; OFF_N is ten ADC steps of the normal force
above zero (the force DSP's 12-bit reading resolves about 0.1 N), so sensor noise and the
tool's shaking in free space cannot make or break a contact.
"""

from __future__ import annotations

import numpy as np

ON_N = 3.0
OFF_N = 1.0


def observed_rebounds(f_n: np.ndarray, on_n: float = ON_N, off_n: float = OFF_N) -> int:
    """Rebounds in a series of normal-force reads (N), with the hysteresis above."""
    counter = ReboundCounter(on_n, off_n)
    counter.feed(f_n)
    return counter.rebounds


class ReboundCounter:
    """observed_rebounds over a series fed in pieces (the summary counts them as the
    servo's batches arrive): the same hysteresis, its state kept between pieces."""

    def __init__(self, on_n: float = ON_N, off_n: float = OFF_N) -> None:
        if on_n <= off_n:
            raise ValueError(f"on threshold {on_n} N must be above off threshold {off_n} N")
        self.on_n, self.off_n = on_n, off_n
        self.in_contact, self.lost, self.rebounds = False, False, 0

    def feed(self, f_n: np.ndarray) -> None:
        """The next reads of the series, in order."""
        on_n, off_n = self.on_n, self.off_n
        in_contact, lost, rebounds = self.in_contact, self.lost, self.rebounds
        for x in np.asarray(f_n, dtype=float):
            if not in_contact:
                if x >= on_n:
                    in_contact = True
                    if lost:
                        rebounds += 1
            elif x <= off_n:
                in_contact, lost = False, True
        self.in_contact, self.lost, self.rebounds = in_contact, lost, rebounds


def observed_peak(f_n: np.ndarray) -> float:
    """The largest normal force read (0 for no reads)."""
    f = np.asarray(f_n, dtype=float)
    return float(np.max(f)) if f.size else 0.0
