"""The host's force filters of modes 4 and 5 (SPEC.md section 4), run once per force sample
as the host forwards it.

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

NONE, SLIDING, VARIABLE = 0, 1, 2


@njit(cache=True)
def _run(kind: int, n: int, threshold: float, x: np.ndarray, ring: np.ndarray,
         state: np.ndarray, out: np.ndarray, windows: np.ndarray) -> None:
    """state = (samples seen, current window, last sample above threshold)."""
    seen, window, above_prev = int(state[0]), int(state[1]), state[2] > 0.5
    for i in range(x.shape[0]):
        slot = seen % n
        for j in range(3):
            ring[slot, j] = x[i, j]
        seen += 1
        if kind == NONE:
            w = 1
        else:
            above = math.hypot(x[i, 0], x[i, 1]) >= threshold
            if kind == VARIABLE and above and not above_prev:
                window = 1
            else:
                window = min(window + 1, n)
            above_prev = above
            w = min(window, seen) if kind == VARIABLE else min(n, seen)
        for j in range(3):
            acc = 0.0
            for m in range(w):
                acc += ring[(seen - 1 - m) % n, j]
            out[i, j] = acc / w
        windows[i] = w
    state[0], state[1], state[2] = seen, window, 1.0 if above_prev else 0.0


class ForceFilter:
    """Passthrough (modes 1-3), sliding average (mode 4) or variable sliding average (5)."""

    def __init__(self, kind: str, n: int, threshold: float) -> None:
        self.kind = {"none": NONE, "sliding": SLIDING, "variable": VARIABLE}[kind]
        self.n = n if self.kind != NONE else 1
        self.threshold = threshold
        self.ring = np.zeros((self.n, 3))
        self.state = np.array([0.0, float(self.n), 0.0])

    def run(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Filter a batch (m, 3) in order: (filtered (m, 3), window length per sample)."""
        out = np.empty((x.shape[0], 3))
        windows = np.empty(x.shape[0], np.int32)
        _run(self.kind, self.n, self.threshold, np.ascontiguousarray(x, dtype=np.float64),
             self.ring, self.state, out, windows)
        return out, windows


def make_filter(cfg: dict) -> ForceFilter:
    """The host filter a config asks for."""
    h = cfg["host"]
    return ForceFilter(h["filter"], h["filter_length"], h["contact_threshold_N"])
