"""What really happened at the tip, for metrics: the plant knows the true contact state,
which no processor of the rig can see.

Contact starts the instant penetration becomes positive (found by linear interpolation
between plant steps) and is lost only when the tip has left the surface by more than
plant.contact.loss_gap_m. That hysteresis keeps a tip resting on a rough, shaking surface
from counting chatter as rebounds; every loss after the first touch is one rebound.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from plant.dynamics import PEN, T

# The contact state the tracker carries from chunk to chunk.
MONITOR_STATE = np.dtype([("in_contact", np.bool_), ("last_t", np.float64),
                          ("last_pen", np.float64)])


@njit(cache=True)
def _track(t: np.ndarray, pen: np.ndarray, gap: float, state: np.ndarray,
           touches: np.ndarray, losses: np.ndarray) -> tuple:
    """state: a MONITOR_STATE record (state[0]), updated. Returns how many touches and
    losses were written."""
    nt = 0
    nl = 0
    st = state[0]
    in_contact, last_t, last_pen = st.in_contact, st.last_t, st.last_pen
    for k in range(t.shape[0]):
        if not in_contact and pen[k] > 0.0:
            in_contact = True
            if last_pen < 0.0 and pen[k] != last_pen:
                touches[nt] = last_t + (t[k] - last_t) * (-last_pen) / (pen[k] - last_pen)
            else:
                touches[nt] = t[k]
            nt += 1
        elif in_contact and pen[k] < -gap:
            in_contact = False
            losses[nl] = t[k]
            nl += 1
        last_t, last_pen = t[k], pen[k]
    st.in_contact, st.last_t, st.last_pen = in_contact, last_t, last_pen
    return nt, nl


class ContactMonitor:
    """Touches, losses and the first-contact time, from the plant's own records."""

    def __init__(self, loss_gap_m: float) -> None:
        self.gap = loss_gap_m
        self._state = np.zeros(1, MONITOR_STATE)
        self._state[0]["last_pen"] = -1.0
        self.touches: list[float] = []
        self.losses: list[float] = []

    def update(self, records: np.ndarray) -> None:
        """Fold one chunk of plant records into the contact history."""
        n = records.shape[0]
        touches, losses = np.empty(n), np.empty(n)
        nt, nl = _track(records[:, T], records[:, PEN], self.gap, self._state, touches, losses)
        self.touches.extend(touches[:nt].tolist())
        self.losses.extend(losses[:nl].tolist())

    @property
    def in_contact(self) -> bool:
        return bool(self._state[0]["in_contact"])

    @property
    def first_contact_s(self) -> float | None:
        return self.touches[0] if self.touches else None

    @property
    def rebounds(self) -> int:
        return len(self.losses)
