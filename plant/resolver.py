"""Resolver-to-digital conversion: joint angles arrive at the servo as whole counts."""

from __future__ import annotations

import math

import numpy as np


class Resolver:
    """Quantises joint angles to counts_per_rev steps per revolution (floor, like a
    tracking converter's position counter)."""

    def __init__(self, counts_per_rev: list[int]) -> None:
        self.counts_per_rev = np.asarray(counts_per_rev, dtype=np.int64)
        self.rad_per_count = 2.0 * math.pi / self.counts_per_rev

    def counts(self, q: np.ndarray) -> np.ndarray:
        """The converter's position counts for angles q (rad)."""
        return np.floor(np.asarray(q) / self.rad_per_count).astype(np.int64)

    def angles(self, counts: np.ndarray) -> np.ndarray:
        """The angle a count stands for (its lower edge)."""
        return np.asarray(counts, dtype=float) * self.rad_per_count

    def read(self, q: np.ndarray) -> np.ndarray:
        """The quantised angle the servo sees."""
        return self.angles(self.counts(q))
