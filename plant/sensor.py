"""The force/torque sensor's analog side (docs/model.md, "The force sensor and its noise").

Six strain-gauge bridges see the wrench on the tool: the contact reaction, the tool's
weight and the shaking of the air vane motor's unbalance (1x and 2x shaft speed). Each
bridge adds its offset, a temperature drift and electrical noise, then goes through a
2nd-order Butterworth anti-alias low-pass. The force DSP samples these voltages (at any
instant: linear interpolation between plant steps) through its 12-bit ADC.

Noise therefore appears for physical reasons: the tool lines are real vibration; what the
DSP sees of them depends on its sampling rate (aliasing); its ADC (force_dsp/adc.py)
adds quantisation.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from plant.dynamics import FX, FY, Q1, Q2, T
from plant.noise import gaussian_pair
from shared.analog import AnalogLines, append_rows
from shared.config import RigConfig
from shared.records import ANALOG

N_GAUGES = 6
# The phase of the unbalance's 2x line against its 1x line.
_COS_2X, _SIN_2X = math.cos(0.7), math.sin(0.7)


class SensorParams(NamedTuple):
    """The front end's constants, flat for numba."""

    tip_offset: float
    tool_weight: float
    tool_com: float
    unbalance1: float
    unbalance2: float
    tool_omega: float
    noise_v: float
    ambient: float
    warmup_rise: float
    warmup_tau: float
    seed: int
    step: float


def sensor_params(cfg: RigConfig, seed: int) -> SensorParams:
    """Build the front end's constants from a validated config."""
    s, tool = cfg.plant.sensor, cfg.plant.tool
    on = tool.running
    return SensorParams(
        s.tip_offset_m, s.tool_weight_N, s.tool_com_m,
        tool.unbalance_N if on else 0.0, tool.unbalance_2x_N if on else 0.0,
        2.0 * math.pi * tool.speed_rpm / 60.0, s.noise_v,
        s.ambient_c, s.warmup_rise_c, s.warmup_time_constant_s,
        int(seed), cfg.plant.integration.step_s,
    )


def butterworth2(cutoff_hz: float, sample_rate_hz: float) -> np.ndarray:
    """(b0, b1, b2, a1, a2) of a 2nd-order Butterworth low-pass by the bilinear transform
    with pre-warping (the RBJ cookbook form), unit gain at DC."""
    w0 = 2.0 * math.pi * min(cutoff_hz, 0.45 * sample_rate_hz) / sample_rate_hz
    alpha = math.sin(w0) / (2.0 * (1.0 / math.sqrt(2.0)))
    cw = math.cos(w0)
    a0 = 1.0 + alpha
    return np.array([(1 - cw) / 2 / a0, (1 - cw) / a0, (1 - cw) / 2 / a0,
                     -2 * cw / a0, (1 - alpha) / a0])


@njit(cache=True)
def temperature(t: float, sp: SensorParams) -> float:
    """Sensor body temperature: ambient plus an exponential warm-up."""
    return sp.ambient + sp.warmup_rise * (1.0 - math.exp(-t / sp.warmup_tau))


@njit(cache=True, inline="always")
def sensor_wrench(t: float, theta: float, fx: float, fy: float, sp: SensorParams,
                  out: np.ndarray) -> None:
    """The wrench (Fx, Fy, Fz, Mx, My, Mz) on the sensor, in its frame, which turns with
    link 2 (theta = q1 + q2): the contact reaction at the tip, the tool's weight, and the
    unbalance force of the spinning tool at its centre of mass."""
    c, s = math.cos(theta), math.sin(theta)
    fxs = c * fx + s * fy
    fys = -s * fx + c * fy
    w = sp.tool_omega * t
    cw, sw = math.cos(w), math.sin(w)
    c2w, s2w = cw * cw - sw * sw, 2.0 * sw * cw  # the 2x line, phase 0.7 rad behind
    vx = sp.unbalance1 * cw + sp.unbalance2 * (c2w * _COS_2X - s2w * _SIN_2X)
    vy = sp.unbalance1 * sw + sp.unbalance2 * (s2w * _COS_2X + c2w * _SIN_2X)
    out[0] = fxs + vx
    out[1] = fys + vy
    out[2] = -sp.tool_weight
    out[3] = 0.0
    out[4] = sp.tool_com * sp.tool_weight
    out[5] = sp.tip_offset * fys + sp.tool_com * vy


@njit(cache=True)
def analog_chunk(records: np.ndarray, sp: SensorParams, gauge_of_wrench: np.ndarray,
                 bias: np.ndarray, drift: np.ndarray, lp: np.ndarray, lp_state: np.ndarray,
                 primed: bool, out: np.ndarray) -> None:
    """Bridge voltages after the anti-alias filter and the temperature channel, one row
    (N_GAUGES + 1 columns) per plant record."""
    w = np.empty(N_GAUGES)
    raw = np.empty(N_GAUGES)
    noise = np.empty(N_GAUGES)
    b0, b1, b2, a1, a2 = lp[0], lp[1], lp[2], lp[3], lp[4]
    for k in range(records.shape[0]):
        t = records[k, T]
        sensor_wrench(t, records[k, Q1] + records[k, Q2], records[k, FX], records[k, FY], sp, w)
        temp = temperature(t, sp)
        out[k, N_GAUGES] = temp
        dtemp = temp - sp.ambient
        step = int(round(t / sp.step))
        for i in range(0, N_GAUGES, 2):
            noise[i], noise[i + 1] = gaussian_pair(sp.seed, step, i // 2)
        for i in range(N_GAUGES):
            acc = 0.0
            for j in range(N_GAUGES):
                acc += gauge_of_wrench[i, j] * w[j]
            raw[i] = acc + bias[i] + drift[i] * dtemp + sp.noise_v * noise[i]
        if not primed and k == 0:
            for i in range(N_GAUGES):  # start the filter at rest on its first input
                lp_state[i, 0] = (1.0 - b0) * raw[i]
                lp_state[i, 1] = (b2 - a2) * raw[i]
        for i in range(N_GAUGES):  # direct form II transposed
            x = raw[i]
            y = b0 * x + lp_state[i, 0]
            lp_state[i, 0] = b1 * x - a1 * y + lp_state[i, 1]
            lp_state[i, 1] = b2 * x - a2 * y
            out[k, i] = y


@njit(cache=True)
def front_end_chunk(records: np.ndarray, sp: SensorParams, gauge_of_wrench: np.ndarray,
                    bias: np.ndarray, drift: np.ndarray, lp: np.ndarray, lp_state: np.ndarray,
                    primed: bool, ring: np.ndarray, ring_pos: np.ndarray, v: np.ndarray,
                    steps: np.ndarray) -> int:
    """The analog lines of one chunk of plant records: v (n, 7), the six filtered bridges
    and the temperature channel, at plant steps `steps` (n,); also kept in the ring of the
    recent past. Returns the step of the first row."""
    analog_chunk(records, sp, gauge_of_wrench, bias, drift, lp, lp_state, primed, v)
    step0 = int(round(records[0, T] / sp.step))
    for k in range(records.shape[0]):
        steps[k] = step0 + k
    append_rows(ring, ring_pos, step0, v)
    return step0


class AnalogFrontEnd:
    """The six bridge signals as continuous voltages the force DSP can sample at any time
    within the recent span the plant has integrated (the last two servo periods)."""

    def __init__(self, cfg: RigConfig, seed: int) -> None:
        s = cfg.plant.sensor
        self.params = sensor_params(cfg, seed)
        self.calibration = np.array(s.calibration, dtype=float)
        self.gauge_of_wrench = np.linalg.inv(self.calibration)
        self.bias = np.array(s.bias_v, dtype=float)
        self.drift = np.array(s.drift_v_per_c, dtype=float)
        self.lp = butterworth2(s.analog_cutoff_hz, 1.0 / self.params.step)
        self._state = np.zeros((N_GAUGES, 2))
        self._primed = False
        # The recent past of the analog lines (bridges + temperature), one row per plant
        # step: the DSP can sample anywhere in the last two servo periods.
        keep = max(4, int(round(2 * cfg.servo.period_s / self.params.step)) + 2)
        self.lines = AnalogLines(self.params.step, keep)
        self.last_lines = np.empty(0, ANALOG)  # the analog-line records of the last chunk

    def process(self, records: np.ndarray) -> np.ndarray:
        """Filter one chunk of plant records into bridge voltages (n, 6) and keep them
        for sampling."""
        lines = np.empty(records.shape[0], ANALOG)
        v = lines["v"]
        front_end_chunk(records, self.params, self.gauge_of_wrench, self.bias, self.drift,
                        self.lp, self._state, self._primed, self.lines.ring, self.lines.pos,
                        v, lines["step"])
        self._primed = True
        self.last_lines = lines
        return v[:, :N_GAUGES]

    def span(self) -> tuple[float, float]:
        """The time span sample() can answer for."""
        return self.lines.span()

    def sample(self, t: float) -> np.ndarray:
        """Bridge voltages at time t (linear interpolation between plant steps)."""
        return self.sample_many(np.array([t]))[0]

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        """Bridge voltages (n, 6) at the given times (s), in time order."""
        return self.lines.sample(times)[:, :N_GAUGES]

    def temperature(self, t: float) -> float:
        """The sensor's temperature channel at time t, degC."""
        return temperature(t, self.params)

