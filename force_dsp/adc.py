"""The sensor controller's 12-bit ADC: the force DSP samples the bridge voltages (the
plant's analog lines) through it at its own clock, so the conversion lives on this side
of the DPRAM."""

from __future__ import annotations

import numpy as np
from numba import njit

from shared.config import RigConfig


@njit(cache=True)
def _quantise(volts: np.ndarray, lsb: float, lo: int, hi: int, counts: np.ndarray,
              saturated: np.ndarray) -> None:
    for i in range(volts.shape[0]):
        sat = False
        for c in range(volts.shape[1]):
            r = np.rint(volts[i, c] / lsb)
            if r < lo:
                r, sat = lo, True
            elif r > hi:
                r, sat = hi, True
            counts[i, c] = np.int32(r)
        saturated[i] = sat


class Adc:
    """A bipolar ADC: volts in, integer counts out, with the saturation the sensor DSP's
    check looks for."""

    def __init__(self, bits: int, range_v: float) -> None:
        self.bits = bits
        self.range_v = range_v
        self.lsb = 2.0 * range_v / 2**bits
        self.lo, self.hi = -(2 ** (bits - 1)), 2 ** (bits - 1) - 1

    @classmethod
    def from_config(cls, cfg: RigConfig) -> Adc:
        s = cfg.plant.sensor
        return cls(s.adc_bits, s.adc_range_v)

    def convert(self, volts: np.ndarray) -> tuple[np.ndarray, bool]:
        """(counts, saturated): counts rounded to the nearest code, clipped to the range."""
        raw = np.rint(np.asarray(volts) / self.lsb)
        counts = np.clip(raw, self.lo, self.hi).astype(np.int32)
        return counts, bool(np.any((raw < self.lo) | (raw > self.hi)))

    def convert_many(self, volts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(counts, saturated per row) for rows of channel voltages."""
        counts = np.empty(volts.shape, np.int32)
        saturated = np.empty(volts.shape[0], np.bool_)
        _quantise(volts, self.lsb, self.lo, self.hi, counts, saturated)
        return counts, saturated

    def volts(self, counts: np.ndarray) -> np.ndarray:
        """The voltage a code stands for."""
        return np.asarray(counts, dtype=float) * self.lsb
