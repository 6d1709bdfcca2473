"""Resolver-to-digital conversion: joint angles arrive at the servo as whole counts."""

from __future__ import annotations

import math

import numpy as np
from numba import njit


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


@njit(cache=True)
def reading(state: np.ndarray, rad_per_count: np.ndarray, vel_lsb: float, k: int,
            row: np.ndarray) -> None:
    """The converter's output for tick k into a RESOLVER row: angles as Resolver.read
    quantises them, velocities to whole vel_lsb (0: unquantised)."""
    for j in range(2):
        row[0].q[j] = math.floor(state[j] / rad_per_count[j]) * rad_per_count[j]
        qd = state[2 + j]
        row[0].qd[j] = np.rint(qd / vel_lsb) * vel_lsb if vel_lsb > 0 else qd
    row[0].k = k
