"""The force sensor's analog front end and ADC: tool lines, aliasing, quantisation."""

from __future__ import annotations

import numpy as np
import pytest

from force_dsp.adc import Adc
from plant.core import Plant
from plant.dynamics import RECORD_WIDTH
from plant.noise import gaussian_pair
from plant.sensor import AnalogFrontEnd, sensor_wrench, temperature
from shared.config import RigConfig, layer


def _sample_at_rest(cfg: RigConfig, rate_hz: float, seconds: float, seed: int = 3) -> np.ndarray:
    """Fx as the force DSP would reconstruct it, sampled at rate_hz from an arm at rest
    in free space with the tool running."""
    plant = Plant(cfg, seed, np.array([0.3, 1.2]))
    adc = Adc.from_config(cfg)
    fe = plant.front_end
    chunk = int(round(0.004 / plant.h))
    n = int(round(seconds * rate_hz))
    times = np.arange(n) / rate_hz
    out = np.empty((n, 6))
    i = 0
    while i < n:
        plant.advance(np.zeros(2), chunk)
        _, hi = fe.span()
        while i < n and times[i] <= hi:
            counts, _ = adc.convert(fe.sample(times[i]))
            out[i] = fe.calibration @ (adc.volts(counts) - fe.bias)
            i += 1
    return out[:, 0]


def _peaks(x: np.ndarray, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    x = (x - x.mean()) * np.hanning(x.size)
    spec = np.abs(np.fft.rfft(x))
    return np.fft.rfftfreq(x.size, 1.0 / rate_hz), spec


def test_tool_line_sits_at_shaft_speed_at_4khz(cfg):
    f_tool = cfg.plant.tool.speed_rpm / 60.0
    f, s = _peaks(_sample_at_rest(cfg, 4000.0, 1.0), 4000.0)
    band = f > 5.0
    peak = f[band][np.argmax(s[band])]
    assert abs(peak - f_tool) <= 1.0  # one FFT bin
    second = s[np.argmin(abs(f - 2 * f_tool))]
    assert second > 20 * np.median(s[band])  # the 2x line is there too


def test_tool_lines_alias_at_250hz(cfg):
    f_tool = cfg.plant.tool.speed_rpm / 60.0

    def alias(fr: float, fs: float) -> float:
        r = fr % fs
        return min(r, fs - r)

    f, s = _peaks(_sample_at_rest(cfg, 250.0, 4.0), 250.0)
    band = f > 2.0
    peak = f[band][np.argmax(s[band])]
    assert abs(peak - alias(f_tool, 250.0)) <= 0.25  # 357.5 Hz folds to 107.5 Hz
    a2 = alias(2 * f_tool, 250.0)  # 715 Hz folds to 35 Hz: the rig's 30-40 Hz component
    assert 30.0 <= a2 <= 40.0
    assert s[np.argmin(abs(f - a2))] > 20 * np.median(s[band])


@pytest.mark.slow
def test_constant_force_reads_back_through_the_adc_within_one_count(cfg):
    cfg = layer(cfg, values={"plant.sensor.noise_v": 0.0, "plant.tool.running": False})
    fe = AnalogFrontEnd(cfg, 1)
    adc = Adc.from_config(cfg)
    rec = np.zeros((400, RECORD_WIDTH))
    rec[:, 0] = (np.arange(400) + 1) * fe.params.step
    rec[:, 1], rec[:, 2] = 0.4, 0.9
    rec[:, 5], rec[:, 6] = -31.7, 6.2
    fe.process(rec)
    w = np.empty(6)
    t_end = rec[-1, 0]
    for t in (t_end - 0.0075, t_end - 0.0049, t_end - 0.0001):  # within its 8 ms of history
        sensor_wrench(t, 1.3, -31.7, 6.2, fe.params, w)
        ideal = (fe.gauge_of_wrench @ w + fe.bias
                 + fe.drift * (temperature(t, fe.params) - fe.params.ambient)) / adc.lsb
        counts, saturated = adc.convert(fe.sample(t))
        assert not saturated
        assert np.all(np.abs(counts - ideal) <= 1.0)


def test_adc_saturates_and_says_so(cfg):
    adc = Adc.from_config(cfg)
    counts, saturated = adc.convert(np.array([0.0, 12.0, -12.0, 1.0, 2.0, 3.0]))
    assert saturated and counts[1] == 2047 and counts[2] == -2048
    assert not adc.convert(np.zeros(6))[1]


def test_noise_is_seeded_and_independent_of_chunking(cfg):
    rec = np.zeros((300, RECORD_WIDTH))
    rec[:, 0] = (np.arange(300) + 1) * cfg.plant.integration.step_s
    whole = AnalogFrontEnd(cfg, 5).process(rec)
    fe = AnalogFrontEnd(cfg, 5)
    parts = np.vstack((fe.process(rec[:123]), fe.process(rec[123:])))
    np.testing.assert_array_equal(whole, parts)
    other = AnalogFrontEnd(cfg, 6).process(rec)
    assert not np.array_equal(whole, other)


def test_both_halves_of_a_noise_pair_are_independent_standard_normals():
    pairs = np.array([gaussian_pair(7, step, pair) for step in range(20_000)
                      for pair in range(3)])
    assert pairs.shape == (60_000, 2)
    for half in pairs.T:
        assert abs(half.mean()) < 0.02 and abs(half.std() - 1.0) < 0.02
        assert abs(np.mean(half**4) - 3.0) < 0.15  # Gaussian tails, not a uniform's
    assert abs(np.corrcoef(pairs.T)[0, 1]) < 0.02
    by_pair = pairs.reshape(20_000, 3, 2)
    assert abs(np.corrcoef(by_pair[:, 0, 0], by_pair[:, 1, 0])[0, 1]) < 0.03
    assert gaussian_pair(7, 11, 2) == gaussian_pair(7, 11, 2) != gaussian_pair(8, 11, 2)


def test_sampling_outside_the_integrated_span_is_refused(cfg):
    plant = Plant(cfg, 1, np.array([0.3, 1.2]))
    plant.advance(np.zeros(2), 10)
    with pytest.raises(ValueError, match="outside"):
        plant.front_end.sample(1.0)
