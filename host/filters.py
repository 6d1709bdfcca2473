"""The host's force filters of modes 4 and 5 (SPEC.md section 4), run once per force sample
as the host forwards it.

Mode 4's n-sample sliding average delays the force by (n - 1)/2 samples. Mode 5 shortens
that at the moment it matters: when a sample crosses the contact threshold the window
drops to one sample (the crossing itself goes straight through) and grows back by one per
sample to n, so the impact reaches the servo unfiltered and steady contact is smoothed.
"""

from __future__ import annotations

from collections import deque

import numpy as np


class SlidingAverage:
    """Mean of the last n samples (fewer at start-up)."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.buf: deque[np.ndarray] = deque(maxlen=n)

    def step(self, x: np.ndarray) -> tuple[np.ndarray, int]:
        """(filtered value, window length used)."""
        self.buf.append(x)
        return np.mean(self.buf, axis=0), len(self.buf)


class VariableSlidingAverage(SlidingAverage):
    """Sliding average whose window collapses to 1 on a threshold crossing and grows back."""

    def __init__(self, n: int, threshold: float) -> None:
        super().__init__(n)
        self.threshold = threshold
        self.window = n
        self._above = False

    def step(self, x: np.ndarray) -> tuple[np.ndarray, int]:
        above = float(np.linalg.norm(x[:2])) >= self.threshold
        if above and not self._above:
            self.window = 1
        else:
            self.window = min(self.window + 1, self.n)
        self._above = above
        self.buf.append(x)
        recent = list(self.buf)[-self.window:]
        return np.mean(recent, axis=0), len(recent)


class Passthrough:
    """No filter (modes 1-3)."""

    def step(self, x: np.ndarray) -> tuple[np.ndarray, int]:
        return x, 1


def make_filter(cfg: dict) -> Passthrough | SlidingAverage:
    """The host filter a config asks for."""
    h = cfg["host"]
    if h["filter"] == "sliding":
        return SlidingAverage(h["filter_length"])
    if h["filter"] == "variable":
        return VariableSlidingAverage(h["filter_length"], h["contact_threshold_N"])
    return Passthrough()
