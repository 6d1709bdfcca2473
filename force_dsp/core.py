"""The force-sensor DSP's program: ADC counts in, a calibrated tool-frame wrench out.

Per sample (docs/model.md): counts -> volts, subtract the bias measured unloaded at
start-up (it holds the bridge offsets and the tool's weight), compensate the temperature
drift since then, calibrate with the 6x6 matrix, transfer the moment reference from the
sensor origin to the tool tip, and flag saturation and overload. In mode 3 it then averages
blocks of block_length samples and publishes one record per block.

The sensor frame turns with link 2; the DSP does not know q, so it leaves the wrench in
the tool frame. Turning it into world and constraint axes is the servo's job.
"""

from __future__ import annotations

import copy
import math

import numpy as np
from numba import njit

from force_dsp.adc import Adc, _quantise
from shared.analog import AnalogLines, _interpolate
from shared.config import RigConfig
from shared.force_filter import (
    FORCE_DSP,
    ForceSamples,
    check_output,
    index_increases,
    make_filter,
)
from shared.records import (
    ANALOG,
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


@njit(cache=True)
def _emit(w: np.ndarray, flags: np.ndarray, times: np.ndarray, compute_ns: int,
          st: np.ndarray, out: np.ndarray) -> int:
    """One record per calibrated sample into out (no filter). st = (next seq, unused,
    flags pending). Returns how many records."""
    for i in range(times.shape[0]):
        r = out[i]
        r.sample_ns, r.publish_ns, r.seq = times[i], times[i] + compute_ns, st[0]
        for c in range(6):
            r.wrench[c] = w[i, c]
        r.count, r.flags = 1, flags[i]
        st[0] += 1
    return times.shape[0]


@njit(cache=True)
def _emit_filtered(index: np.ndarray, value: np.ndarray, window: np.ndarray,
                   flags: np.ndarray, times: np.ndarray, compute_ns: int, st: np.ndarray,
                   out: np.ndarray) -> int:
    """One record per filter output into out, stamped with the sample it follows; its
    flags are those of every sample since the previous output (st[2] holds them across
    batches). st = (next seq, unused, flags pending). Returns how many records, -1 if the
    index does not increase within the batch (nothing published)."""
    m = index.shape[0]
    if not index_increases(index, times.shape[0]):
        return -1
    j = 0
    for i in range(times.shape[0]):
        st[2] |= flags[i]
        if j < m and index[j] == i:
            r = out[j]
            r.sample_ns, r.publish_ns, r.seq = times[i], times[i] + compute_ns, st[0]
            for c in range(6):
                r.wrench[c] = value[j, c]
            r.count, r.flags = window[j], st[2]
            st[0] += 1
            st[2] = 0
            j += 1
    return m


@njit(cache=True)
def _samples(ring: np.ndarray, pos: np.ndarray, h: float, times: np.ndarray, adc_lsb: float,
             lo: int, hi: int, lsb: float, bias_v: np.ndarray, bias_temp: float,
             drift: np.ndarray, C: np.ndarray, tip_offset: float, limit: float,
             w: np.ndarray, flags: np.ndarray) -> bool:
    """Once biased, sample the analog lines (ring and pos of shared.analog.AnalogLines) at
    a batch of sampling instants (ns), convert and calibrate into w (n, 6) and flags (n,).
    False if a time is outside the lines' span (nothing done)."""
    n = times.shape[0]
    t = times * 1e-9
    first = max(pos[0], pos[1] - ring.shape[0]) * h
    if pos[0] < 0 or t[0] < first - 1e-12 or t[n - 1] > (pos[1] - 1) * h + 1e-12:
        return False
    lines = np.empty((n, ring.shape[1]))
    _interpolate(ring, h, pos[1] - 1, t, lines)
    counts = np.empty((n, 6), np.int32)
    sat = np.empty(n, np.bool_)
    _quantise(lines[:, :6], adc_lsb, lo, hi, counts, sat)
    _calibrate(counts, lines[:, 6], sat, lsb, bias_v, bias_temp, drift, C, tip_offset, limit,
               w, flags)
    return True


@njit(cache=True)
def _program(ring: np.ndarray, pos: np.ndarray, h: float, times: np.ndarray, adc_lsb: float,
             lo: int, hi: int, lsb: float, bias_v: np.ndarray, bias_temp: float,
             drift: np.ndarray, C: np.ndarray, tip_offset: float, limit: float,
             compute_ns: int, st: np.ndarray, out: np.ndarray) -> int:
    """The DSP's whole program without a filter, in one call: _samples, then one record
    per sample. Returns how many records went into out, -1 if a time is outside the
    lines' span (nothing done)."""
    n = times.shape[0]
    w = np.empty((n, 6))
    flags = np.empty(n, np.uint32)
    if not _samples(ring, pos, h, times, adc_lsb, lo, hi, lsb, bias_v, bias_temp, drift, C,
                    tip_offset, limit, w, flags):
        return -1
    return _emit(w, flags, times, compute_ns, st, out)


class ForceDspCore:
    """Step function of the sensor DSP: process(samples) -> force records."""

    def __init__(self, cfg: RigConfig) -> None:
        s, d = cfg.plant.sensor, cfg.force_dsp
        self.calibration = np.array(s.calibration, dtype=float)
        self.drift = np.array(s.drift_v_per_c, dtype=float)  # from the calibration sheet
        self.lsb = 2.0 * s.adc_range_v / 2 ** s.adc_bits
        self.tip_offset = s.tip_offset_m
        self.limit = d.safety_limit_N
        self.filter = make_filter(cfg, FORCE_DSP)  # None: every sample is a record
        self.compute_ns = to_ns(d.compute_time_s)
        self.bias_samples = d.bias_samples
        self._bias_acc: list[np.ndarray] = []
        self._bias_temp: list[float] = []
        self.bias_v: np.ndarray | None = None
        self.bias_temp = 0.0
        # (next seq, unused, flags of the samples since the filter's last output)
        self._st = np.zeros(3, np.int64)

    @property
    def seq(self) -> int:
        return int(self._st[0])

    def prime(self, adc: Adc) -> None:
        """Load the compiled program and the filter's kernels (see ServoCore.prime) on a
        throw-away copy, biased, with batches of one sample (the wall clock's) and of
        several. No state changes."""
        spare = copy.deepcopy(self)
        if spare.filter is not None:
            spare.filter.prime()
        lines = AnalogLines(1e-4, 16)
        lines.append(0, np.zeros((16, 7)))
        # and the lock-step DSP's: the analog board's ring in place (shared.analog
        # BoardLines), its voltages a strided view of the ANALOG records
        board = AnalogLines(1e-4, 16)
        board.ring, board.pos[:] = np.zeros(16, ANALOG)["v"], (0, 16)
        spare.bias_v = np.zeros(6)
        for ring in (lines, board):
            ring.sample(np.array([1e-4]))  # the unbiased path's interpolation
            for n in (1, 4):
                spare.sample_and_process(ring, adc, np.arange(n, dtype=np.int64) * 100_000)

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
        return self._publish(np.ascontiguousarray(sample_ns[start:], dtype=np.int64), w, flags)

    def _publish(self, times: np.ndarray, w: np.ndarray, flags: np.ndarray) -> np.ndarray:
        """The records of calibrated samples: one each, or the filter's outputs."""
        out = np.empty(times.size, FORCE_RECORD)
        f = self.filter
        if f is None:
            return out[:_emit(w, flags, times, self.compute_ns, self._st, out)]
        index, value, window = check_output(f, times.size, f.filter(ForceSamples(
            times, w, np.ones(times.size, np.int32))))
        m = _emit_filtered(index, value, window, flags, times, self.compute_ns, self._st, out)
        if m < 0:
            raise RuntimeError(f"force_dsp.filter {f.setup.path} returned an index that is "
                               f"not increasing within 0..{times.size - 1}")
        return out[:m]

    def sample_and_process(self, lines: AnalogLines, adc: Adc, sample_ns: np.ndarray
                           ) -> np.ndarray:
        """process() of the ADC's conversions of the analog lines at sample_ns (in time
        order); once the bias is known and without a filter, in one compiled call."""
        n = sample_ns.size
        if self.bias_v is None or n == 0:
            rows = lines.sample(sample_ns * 1e-9)
            counts, sat = adc.convert_many(rows[:, :6])
            return self.process(sample_ns, counts, sat, rows[:, 6])
        args = (lines.ring, lines.pos, lines.h, sample_ns, adc.lsb, adc.lo, adc.hi, self.lsb,
                self.bias_v, self.bias_temp, self.drift, self.calibration, self.tip_offset,
                self.limit)
        if self.filter is None:
            out = np.empty(n, FORCE_RECORD)
            m = _program(*args, self.compute_ns, self._st, out)
            if m < 0:
                lines.sample(sample_ns * 1e-9)  # raises, naming the span
            return out[:m]
        w = np.empty((n, 6))
        flags = np.empty(n, np.uint32)
        if not _samples(*args, w, flags):
            lines.sample(sample_ns * 1e-9)  # raises, naming the span
        return self._publish(sample_ns, w, flags)


@njit(cache=True)
def published(records: np.ndarray, t_ns: int) -> int:
    """How many of records (FORCE_RECORD, in publish order) are published by t_ns."""
    n = 0
    while n < records.shape[0] and records[n].publish_ns <= t_ns:
        n += 1
    return n


def sampling_clock(cfg: RigConfig) -> tuple[float | int, int]:
    """(period, phase) in ns of the force DSP's sampling: instant i is at
    phase + rint(i * period), i >= 0 (its own clock at rate_hz from phase_s, or in mode 1
    the servo ticks)."""
    d = cfg.force_dsp
    if d.sync_with_servo:
        return to_ns(cfg.servo.period_s), 0
    return 1e9 / d.rate_hz, to_ns(d.phase_s)


def sample_indices(cfg: RigConfig, t0_ns: int, t1_ns: int) -> tuple[int, int]:
    """[i0, i1): the indices of the sampling instants in [t0, t1)."""
    period, phase = sampling_clock(cfg)
    i0 = int(np.ceil((t0_ns - phase) / period - 1e-9))
    i1 = int(np.ceil((t1_ns - phase) / period - 1e-9))
    return max(i0, 0), max(i1, 0)


def sample_times_ns(cfg: RigConfig, t0_ns: int, t1_ns: int) -> np.ndarray:
    """The force DSP's sampling instants in [t0, t1) (sampling_clock)."""
    period, phase = sampling_clock(cfg)
    i = np.arange(*sample_indices(cfg, t0_ns, t1_ns))
    return phase + np.rint(i * period).astype(np.int64)
