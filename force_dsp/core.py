"""The force-sensor DSP's program: ADC counts in, a calibrated tool-frame wrench out.

Per sample (SPEC.md section 1): counts -> volts, subtract the bias measured unloaded at
start-up (it holds the bridge offsets and the tool's weight), compensate the temperature
drift since then, calibrate with the 6x6 matrix, transfer the moment reference from the
sensor origin to the tool tip, and flag saturation and overload. In mode 3 it then averages
blocks of block_length samples and publishes one record per block.

The sensor frame turns with link 2; the DSP does not know q, so it leaves the wrench in
the tool frame. Turning it into world and constraint axes is the servo's job.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared.records import (
    FLAG_OVER_LIMIT,
    FLAG_SATURATED,
    FORCE_RECORD,
    to_ns,
)


@njit(cache=True)
def _calibrate(counts: np.ndarray, temperature: np.ndarray, saturated: np.ndarray, lsb: float,
               bias_v: np.ndarray, bias_temp: float, drift: np.ndarray, C: np.ndarray,
               tip_offset: float, limit: float, w: np.ndarray, flags: np.ndarray) -> None:
    """Per sample: volts less bias and temperature drift, calibrated, moments moved to the
    tip (r = (tip_offset, 0, 0): M_tip = M_sensor - r x F), saturation and overload flags."""
    volts = np.empty(6)
    for i in range(counts.shape[0]):
        dtemp = temperature[i] - bias_temp
        for c in range(6):
            volts[c] = counts[i, c] * lsb - bias_v[c] - drift[c] * dtemp
        for r in range(6):
            acc = 0.0
            for c in range(6):
                acc += C[r, c] * volts[c]
            w[i, r] = acc
        w[i, 4] += tip_offset * w[i, 2]
        w[i, 5] -= tip_offset * w[i, 1]
        f = FLAG_SATURATED if saturated[i] else 0
        if math.sqrt(w[i, 0] ** 2 + w[i, 1] ** 2 + w[i, 2] ** 2) > limit:
            f |= FLAG_OVER_LIMIT
        flags[i] = f


class ForceDspCore:
    """Step function of the sensor DSP: process(samples) -> force records."""

    def __init__(self, cfg: dict) -> None:
        s, d = cfg["plant"]["sensor"], cfg["force_dsp"]
        self.calibration = np.array(s["calibration"], dtype=float)
        self.drift = np.array(s["drift_v_per_c"], dtype=float)  # from the calibration sheet
        self.lsb = 2.0 * s["adc_range_v"] / 2 ** s["adc_bits"]
        self.tip_offset = s["tip_offset_m"]
        self.limit = d["safety_limit_N"]
        self.block = d["block_length"] if d["filter"] == "block" else 1
        self.compute_ns = to_ns(d["compute_time_s"])
        self.bias_samples = d["bias_samples"]
        self._bias_acc: list[np.ndarray] = []
        self._bias_temp: list[float] = []
        self.bias_v: np.ndarray | None = None
        self.bias_temp = 0.0
        self._pending: list[np.ndarray] = []  # wrenches of the block being averaged
        self._pending_flags = 0
        self.seq = 0

    def wrench(self, counts: np.ndarray, temperature: np.ndarray,
               saturated: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Tool-frame wrenches (n, 6) and flags (n,) from counts (n, 6) and the temperature
        channel (n,)."""
        n = counts.shape[0]
        w = np.empty((n, 6))
        flags = np.empty(n, np.uint32)
        sat = np.zeros(n, np.bool_) if saturated is None else saturated
        _calibrate(counts, temperature, sat, self.lsb, self.bias_v, self.bias_temp, self.drift,
                   self.calibration, self.tip_offset, self.limit, w, flags)
        return w, flags

    def process(self, sample_ns: np.ndarray, counts: np.ndarray, saturated: np.ndarray,
                temperature: np.ndarray) -> np.ndarray:
        """Process a batch of samples (in time order); returns the records it publishes."""
        out = []
        start = 0
        n = sample_ns.size
        if self.bias_v is None:  # start-up: average unloaded samples for the bias
            take = min(self.bias_samples - len(self._bias_acc), n)
            self._bias_acc.extend(counts[:take] * self.lsb)
            self._bias_temp.extend(temperature[:take])
            start = take
            if len(self._bias_acc) >= self.bias_samples:
                self.bias_v = np.mean(self._bias_acc, axis=0)
                self.bias_temp = float(np.mean(self._bias_temp))
        if self.bias_v is None or start >= n:
            return np.zeros(0, FORCE_RECORD)
        w, flags = self.wrench(counts[start:], temperature[start:], saturated[start:])
        times = sample_ns[start:]
        if self.block == 1:
            rec = np.zeros(times.size, FORCE_RECORD)
            rec["sample_ns"] = times
            rec["publish_ns"] = times + self.compute_ns
            rec["seq"] = self.seq + np.arange(times.size)
            rec["wrench"] = w
            rec["count"] = 1
            rec["flags"] = flags
            self.seq += times.size
            return rec
        for i in range(times.size):  # mode 3: one record per completed block
            self._pending.append(w[i])
            self._pending_flags |= int(flags[i])
            if len(self._pending) == self.block:
                r = np.zeros(1, FORCE_RECORD)
                r["sample_ns"] = times[i]
                r["publish_ns"] = times[i] + self.compute_ns
                r["seq"] = self.seq
                r["wrench"] = np.mean(self._pending, axis=0)
                r["count"] = self.block
                r["flags"] = self._pending_flags
                self.seq += 1
                out.append(r)
                self._pending = []
                self._pending_flags = 0
        return np.concatenate(out) if out else np.zeros(0, FORCE_RECORD)


def sample_times_ns(cfg: dict, t0_ns: int, t1_ns: int) -> np.ndarray:
    """The force DSP's sampling instants in [t0, t1): its own clock at rate_hz from
    phase_s, or (mode 1) the servo ticks."""
    d = cfg["force_dsp"]
    if d["sync_with_servo"]:
        period = to_ns(cfg["servo"]["period_s"])
        phase = 0
    else:
        period = 1e9 / d["rate_hz"]
        phase = to_ns(d["phase_s"])
    i0 = int(np.ceil((t0_ns - phase) / period - 1e-9))
    i1 = int(np.ceil((t1_ns - phase) / period - 1e-9))
    i = np.arange(max(i0, 0), max(i1, 0))
    return phase + np.rint(i * period).astype(np.int64)
