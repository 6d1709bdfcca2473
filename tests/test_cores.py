"""Unit tests of the processor cores' step functions, without the rig around them."""

from __future__ import annotations

import numpy as np
import pytest

from force_dsp.core import ForceDspCore, sample_times_ns
from host.filters import SlidingAverage, VariableSlidingAverage
from host.forwarding import ForwarderCore
from host.trajectory import TrajectoryError, generate
from servo_dsp.supervisor import Supervisor
from shared.config import layer, load_config
from shared.force_filter import HOST, FilterSetup, ForceSamples
from shared.records import (
    CONSTRAINED,
    CONTACT,
    FLAG_OVER_LIMIT,
    FLAG_SATURATED,
    FORCE_RECORD,
    LEAVE,
    MOTION,
    TRANSITION,
)


def _x(values):
    v = np.zeros((len(values), 6))
    v[:, 0] = values
    n = len(values)
    return ForceSamples(np.arange(n, dtype=np.int64), v, np.ones(n, np.int32))


def _host_filter(cls, n):
    return cls(FilterSetup("host.filters:" + cls.__name__, HOST, 2000.0, n, 5.0, None, {}))


def test_sliding_average_is_the_mean_of_the_last_n():
    f = _host_filter(SlidingAverage, 4)
    index, out, w = f.filter(_x([4.0, 8.0, 0.0, 4.0, 12.0]))
    assert index.tolist() == [0, 1, 2, 3, 4]
    np.testing.assert_allclose(out[:, 0], [4.0, 6.0, 4.0, 4.0, 6.0])
    assert w.tolist() == [1, 2, 3, 4, 4]


def test_variable_window_collapses_at_the_threshold_crossing_and_grows_back():
    f = _host_filter(VariableSlidingAverage, 4)
    _, out, w = f.filter(_x([1.0, 1.0, 1.0, 1.0, 9.0, 9.0, 9.0, 9.0, 9.0]))
    assert w.tolist() == [1, 2, 3, 4, 1, 2, 3, 4, 4]
    assert out[4, 0] == 9.0  # the crossing sample goes straight through
    assert out[3, 0] == 1.0 and out[8, 0] == 9.0
    g = _host_filter(SlidingAverage, 4)
    _, slow, _ = g.filter(_x([1.0, 1.0, 1.0, 1.0, 9.0]))
    assert slow[4, 0] == 3.0  # mode 4 smears the same step over its window


def test_forwarder_writes_the_newest_record_of_each_poll_after_the_forward_time(cfg):
    fwd = ForwarderCore(cfg)  # poll 100 us, forward 20 us, variable filter
    rec = np.zeros(4, FORCE_RECORD)
    rec["sample_ns"] = [0, 30_000, 250_000, 260_000]
    rec["publish_ns"] = rec["sample_ns"] + 30_000
    rec["wrench"][:, 0] = [1.0, 1.0, 2.0, 2.0]
    out = fwd.forward(rec)
    # publications at 30, 60, 280, 290 us -> polls at 100 and 300 us
    assert out["write_ns"].tolist() == [120_000, 320_000]
    assert out["sample_ns"].tolist() == [30_000, 260_000]
    assert out["seq"].tolist() == [0, 1]


def _dsp_batch(dsp: ForceDspCore, n: int, volts: np.ndarray, t0: int = 0) -> np.ndarray:
    times = t0 + np.arange(n, dtype=np.int64) * 500_000
    counts = np.tile(np.rint(volts / dsp.lsb).astype(np.int32), (n, 1))
    return dsp.process(times, counts, np.zeros(n, bool), np.full(n, 22.0))


def test_force_dsp_measures_its_bias_first_then_removes_it(cfg):
    dsp = ForceDspCore(cfg)
    unloaded = np.array([0.12, -0.08, 0.31 - 0.3, 0.05, -0.04 + 0.36, 0.02])
    assert _dsp_batch(dsp, cfg.force_dsp.bias_samples, unloaded).size == 0
    loaded = unloaded + np.linalg.solve(dsp.calibration, [10.0, -5.0, 0, 0, 0, 0])
    rec = _dsp_batch(dsp, 3, loaded, t0=10**9)
    np.testing.assert_allclose(rec["wrench"][:, 0], 10.0, atol=0.1)
    np.testing.assert_allclose(rec["wrench"][:, 1], -5.0, atol=0.1)
    assert rec["publish_ns"][0] - rec["sample_ns"][0] == 30_000


def test_force_dsp_block_average_publishes_once_per_block(cfg):
    cfg = layer(cfg, values={"force_dsp.filter": "block"})
    dsp = ForceDspCore(cfg)
    _dsp_batch(dsp, cfg.force_dsp.bias_samples, np.zeros(6))
    rec = _dsp_batch(dsp, 20, np.zeros(6), t0=10**9)
    assert rec.size == 2 and rec["count"].tolist() == [8, 8]
    assert rec["sample_ns"][0] == 10**9 + 7 * 500_000  # the block's newest sample


def test_force_dsp_flags_saturation_and_overload(cfg):
    dsp = ForceDspCore(cfg)
    _dsp_batch(dsp, cfg.force_dsp.bias_samples, np.zeros(6))
    counts = np.zeros((2, 6), np.int32)
    counts[1, 0] = int(9.9 / dsp.lsb)  # about 200 N of Fx
    rec = dsp.process(np.array([0, 1]), counts, np.array([True, False]), np.full(2, 22.0))
    assert rec["flags"][0] & FLAG_SATURATED and not rec["flags"][0] & FLAG_OVER_LIMIT
    assert rec["flags"][1] & FLAG_OVER_LIMIT


def test_sample_clock_and_mode_1_sync(cfg):
    t = sample_times_ns(cfg, 0, 4_000_000)
    assert t.tolist() == list(range(0, 4_000_000, 500_000))
    cfg = layer(cfg, values={"force_dsp.sync_with_servo": True})
    assert sample_times_ns(cfg, 0, 8_000_000).tolist() == [0, 4_000_000]


def test_trajectory_is_c2_and_lands_tangent_at_a(cfg):
    traj = generate(cfg)
    T = traj.period
    for x, xd in ((traj.q, traj.qd), (traj.qd, traj.qdd), (traj.p, traj.v), (traj.v, traj.a)):
        # central differences of each quantity agree with its derivative everywhere:
        # no jump at any segment join
        num = (x[2:] - x[:-2]) / (2 * T)
        assert np.max(np.abs(num - xd[1:-1])) < 2e-2 * (1 + np.max(np.abs(xd)))
    a = int(np.argmax(traj.phase == CONTACT))
    n = -np.array([np.cos(0.046), np.sin(0.046)])
    assert abs(n @ traj.v[a]) < 1e-9 and np.linalg.norm(traj.v[a]) == pytest.approx(0.068, 1e-6)
    assert np.any(traj.phase == LEAVE)


@pytest.mark.parametrize("overrides,needle", [
    (["task.wall.contact_centre_m=0.5"], "leaves the workspace"),
    (["plant.motor.torque_limit=[245.0, 0.5]"], "over its limit"),
    (["task.min_sin_q2=0.99"], "singular point"),
    (["plant.motor.speed_limit_rev_s=0.01"], "joint speed limit"),
])
def test_trajectory_checks_refuse_impossible_plans(overrides, needle):
    with pytest.raises(TrajectoryError, match=needle):
        generate(load_config(overrides=overrides))


def test_supervisor_transition_control_sequence(cfg):
    sup = Supervisor(cfg)  # impact > 5 N; stable: > 2 N for 10 ticks
    assert sup.step(1, 0, 1.0).law == MOTION
    d = sup.step(1, 0, 8.0)
    assert d.law == TRANSITION and d.impact
    for _ in range(8):
        assert sup.step(1, 0, 3.0).law == TRANSITION
    assert sup.step(1, 0, 0.5).law == TRANSITION  # a rebound restarts the count
    laws = [sup.step(2, 0, 3.0) for _ in range(10)]
    assert laws[-1].law == CONSTRAINED and laws[-1].settled
    assert sup.step(LEAVE, 0, 40.0).law == MOTION
    assert sup.step(0, 1, 0.0).law == MOTION  # a new cycle starts over


def test_supervisor_direct_switch_follows_the_plan_only(cfg):
    cfg = layer(cfg, values={"servo.control": "direct"})
    sup = Supervisor(cfg)
    assert sup.step(1, 0, 80.0).law == MOTION  # contact ignored
    assert sup.step(CONTACT, 0, 0.0).law == CONSTRAINED
    assert sup.step(LEAVE, 0, 0.0).law == MOTION


def test_supervisor_direct_switch_at_impact_skips_the_transition_law(cfg):
    cfg = layer(cfg, values={"servo.control": "direct", "servo.direct_switch": "impact"})
    sup = Supervisor(cfg)
    assert sup.step(1, 0, 0.0).law == MOTION  # approaching, no contact yet
    d = sup.step(1, 0, 80.0)  # the first impact: straight to the constrained law
    assert d.law == CONSTRAINED and not d.impact  # no trajectory modification
    assert sup.step(1, 0, 0.0).law == CONSTRAINED  # a rebound does not switch back
    assert sup.step(CONTACT, 0, 40.0).law == CONSTRAINED
    assert sup.step(LEAVE, 0, 40.0).law == MOTION
    assert sup.step(0, 1, 0.0).law == MOTION  # a new cycle starts in free space


@pytest.mark.parametrize("block", ["none", "block"])
def test_force_dsp_compiled_program_matches_its_steps(cfg, block):
    """sample_and_process (one compiled call once biased) gives the records of sampling,
    converting and processing step by step, block averages straddling batches included."""
    import copy

    from force_dsp.adc import Adc
    from shared.analog import AnalogLines

    cfg = layer(cfg, values={"force_dsp.filter": block})
    h = cfg.plant.integration.step_s
    lines = AnalogLines(h, 200)
    rng = np.random.default_rng(4)
    rows = np.cumsum(rng.normal(0.0, 0.01, (200, 7)), axis=0)
    rows[:, 6] += 22.0
    lines.append(0, rows)
    adc = Adc.from_config(cfg)
    fast, slow = ForceDspCore(cfg), ForceDspCore(cfg)
    times = np.arange(0, int(199 * h * 1e9), 250_000, dtype=np.int64)
    for part in np.array_split(times, 7):  # the first batches measure the bias
        got = fast.sample_and_process(lines, adc, part)
        v = lines.sample(part * 1e-9)
        counts, sat = adc.convert_many(v[:, :6])
        want = slow.process(part, counts, sat, v[:, 6])
        assert got.tobytes() == want.tobytes()
    assert fast.seq == slow.seq > 0
    with pytest.raises(ValueError, match="outside"):
        copy.deepcopy(fast).sample_and_process(lines, adc, times[-1:] + 10**9)
