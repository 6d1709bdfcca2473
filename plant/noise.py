"""Counter-based Gaussian noise: the values for (seed, step, pair of channels) are a pure
function of those three numbers, so a run's noise does not depend on how its steps are
chunked, which process computes them, or in what order (splitmix64 + Box-Muller, both
halves of each transform used)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_TWO53 = 2.0**-53


@njit(cache=True)
def _mix(z: np.uint64) -> np.uint64:
    z = z + _GOLDEN
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@njit(cache=True, inline="always")
def gaussian_pair(seed: int, step: int, pair: int) -> tuple:
    """Two independent standard normal deviates, fixed by (seed, step, pair): both halves
    of one Box-Muller transform (the sensor's six bridges take three pairs a step, half
    the hashing and logarithms of one deviate each)."""
    key = _mix(np.uint64(seed)) ^ _mix(np.uint64(step) * np.uint64(16) + np.uint64(pair))
    a = _mix(key)
    b = _mix(a)
    r = math.sqrt(-2.0 * math.log((float(a >> _S11) + 1.0) * _TWO53))
    phase = 2.0 * math.pi * float(b >> _S11) * _TWO53
    return r * math.cos(phase), r * math.sin(phase)
