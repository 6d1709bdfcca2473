"""A run's memory does not grow with its simulated time (issue 16): the trajectory table,
and what the servo builds from it, hold one task cycle; the force DSP computes its
sampling instants a window at a time; the summary is accumulated as the messages come
(rig.summary.Summarizer) and a run with a log keeps no message. These tests check the
mechanisms, not memory figures: the summary streamed in any interleaving of the topics
equals the one computed from every message, and what each part holds stays put as the
run gets longer."""

from __future__ import annotations

import json
import random

import numpy as np
import pytest

import rig
from force_dsp.core import sample_times_ns
from force_dsp.stage import ForceDspStage
from host.trajectory import generate
from rig.inline import InlineRig, run_inline, table_of
from rig.launcher import run_processes
from rig.recorder import read_channels
from rig.summary import TOPICS, Summarizer, summarize
from servo_dsp.core import ServoCore
from shared.config import RigConfig, load_config
from shared.records import FORCE_RECORD, FREE

# the wall task at high speed, its segments a quarter as long: 3 s cycles
SHORT = {"task.wall.high_speed_time_scale": 0.25, "task.speed": "high"}


def _cfg(cycles: int, **more: object) -> RigConfig:
    sets = {**SHORT, "task.cycles": cycles, **more}
    return load_config(overrides=[f"{k}={json.dumps(v)}" for k, v in sets.items()])


@pytest.fixture(scope="module")
def kept():
    """An inline run of three cycles with every message kept (no summarizer)."""
    cfg = _cfg(3, **{"run.clock": "inline"})
    messages, facts = run_inline(cfg, None)
    return cfg, messages, facts


def _same(a: dict, b: dict) -> bool:
    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_the_table_holds_one_cycle_and_the_run_repeats_it():
    one, three = generate(_cfg(1)), generate(_cfg(3))
    assert three.rows == one.rows and three.cycles == 3 and len(three) == 3 * one.rows
    for key in ("q", "qd", "qdd", "phase", "contact_force", "surf"):
        assert np.array_equal(getattr(three, key), getattr(one, key))
    table = table_of(three)
    assert table["cycles"] == 3 and table["phase"].size == one.rows


def test_the_servo_holds_one_cycles_plan_and_reads_tick_k_from_its_row(kept):
    cfg, messages, _ = kept
    traj = generate(cfg)
    core = ServoCore(cfg, table_of(traj))
    law = core.law
    assert len(core._plan) == len(core._phase) == traj.rows
    assert len(law.modifier._plan) == len(law.modifier._surf) == traj.rows
    tick = {k: np.concatenate([m[k] for _, m in messages["/servo/tick"]])
            for k in ("k", "phase", "cycle", "q1_d")}
    rows = traj.rows
    assert np.array_equal(tick["cycle"], tick["k"] // rows)
    assert np.array_equal(tick["phase"], traj.phase[tick["k"] % rows])
    # the plan's own rows where no impact has modified them (each cycle's free move)
    free = tick["phase"] == FREE
    assert free.sum() > 2 * np.sum(traj.phase == FREE)
    assert np.array_equal(tick["q1_d"][free], traj.q[tick["k"][free] % rows, 0])


def test_the_summary_streamed_in_any_order_equals_the_one_from_every_message(kept):
    cfg, messages, facts = kept
    whole = summarize(cfg, messages, facts)
    assert len(whole["tracking_error_l2"]["tip_m"]) == 3 and whole["force_error_l2"]
    for seed in range(3):  # each topic in its order, the topics interleaved at random
        rnd = random.Random(seed)
        queues = {t: list(messages.get(t, [])) for t in TOPICS}
        s = Summarizer(cfg)
        while any(queues.values()):
            topic = rnd.choice([t for t, q in queues.items() if q])
            s.add(topic, *queues[topic].pop(0))
        assert _same(s.summary(facts), whole)


def _shifted(messages: dict, cycles: int, rows: int, tick_ns: int) -> list:
    """The three-cycle run's messages as a run of 3 * cycles cycles, in log time order."""
    span = 3 * rows * tick_ns
    out = []
    for rep in range(cycles):
        for topic in TOPICS:
            for t_ns, m in messages.get(topic, []):
                m = dict(m)
                for key in ("t_ns", "out_ns"):
                    if key in m:
                        m[key] = np.asarray(m[key]) + rep * span
                if "sample_ns" in m:
                    s = np.asarray(m["sample_ns"])
                    m["sample_ns"] = np.where(s >= 0, s + rep * span, s)
                if "cycle" in m:
                    m["cycle"] = np.asarray(m["cycle"]) + 3 * rep
                if "k" in m:
                    m["k"] = np.asarray(m["k"]) + 3 * rep * rows
                out.append((t_ns + rep * span, topic, m))
    out.sort(key=lambda x: x[0])
    return out


def test_what_the_summarizer_holds_does_not_grow_with_the_ticks_fed(kept):
    cfg, messages, _ = kept
    rows = generate(cfg).rows
    tick_ns = round(cfg.servo.period_s * 1e9)
    held = {}
    for reps in (1, 4):
        s = Summarizer(cfg)
        for t_ns, topic, m in _shifted(messages, reps, rows, tick_ns):
            s.add(topic, t_ns, m)
        n_rise = sum(a.size for a in s._rise_t)
        held[reps] = (s._truth_t.size, n_rise, len(s.delays), sum(a.size for a in s._steady),
                      max(sum(a.size for a in col) for col in s._track))
        assert s.n_ticks == reps * 3 * rows and len(s.cycles) == 3 * reps
        # what grows is per constrained tick: its force error and joints, no message
        assert s._e.n == s.n_cons and all(c.n == s.n_cons for c in s._cons_q)
        assert s._pend_t.size == 0  # every constrained tick met its truth as it came
    assert held[4] == held[1]
    assert held[1][0] < 50 and held[1][4] <= rows  # a few truth rows; one cycle's errors


def test_the_launcher_with_a_summarizer_keeps_no_message(tmp_path):
    cfg = _cfg(2, **{"run.duration_s": 2.0})
    s = Summarizer(cfg)
    messages, facts = run_processes(cfg, tmp_path, summarizer=s)
    assert messages == {}
    logged = read_channels(tmp_path / "run.mcap")
    assert _same(s.summary(facts), summarize(cfg, logged, facts))


def test_a_run_with_a_log_reads_its_messages_back_from_it(tmp_path):
    r = rig.run(clock="inline", cycles=1, set={**SHORT, "run.duration_s": 1.0}, out=tmp_path)
    assert r.kept is None  # nothing held while it ran
    ticks = r.messages["/servo/tick"]
    assert r.kept is not None and sum(len(m["k"]) for _, m in ticks) == 250
    assert r.frame("/servo/tick")["law"].isin([0, 1, 2, 3]).all()


@pytest.mark.parametrize("rate", [None, 777.0, 3000.0])
def test_the_force_dsp_samples_a_window_of_ticks_at_a_time(rate):
    sets = {"force_dsp.phase_s": 0.000123}
    if rate is not None:
        sets["force_dsp.rate_hz"] = rate
    cfg = _cfg(1, **sets)
    n = 2600
    stage = ForceDspStage(cfg, n, lambda *_: None)
    whole = sample_times_ns(cfg, 0, n * stage.T)
    bounds = np.searchsorted(whole, np.arange(n + 1) * stage.T)
    got: dict[int, np.ndarray] = {}
    now = [0]

    def sample(times: np.ndarray) -> np.ndarray:  # what tick now[0] samples
        got[now[0]] = times.copy()
        return np.zeros(0, FORCE_RECORD)

    stage.sample = sample
    for k in range(n + 1):  # the tick past the end samples nothing
        now[0] = k
        stage.step(k)
        assert stage._times.size < whole.size
    assert all(np.array_equal(got.get(k, whole[:0]), whole[bounds[k]:bounds[k + 1]])
               for k in range(n))
    assert n not in got
    # the wall clock's interrupt schedule: the same instants, each computed when asked
    schedule = stage.schedule
    assert schedule.size == whole.size
    assert [schedule[i] for i in range(schedule.size)] == whole.tolist()
    with pytest.raises(IndexError):
        schedule[schedule.size]


def test_a_longer_inline_run_builds_the_same_servo(kept):
    """What the rig builds before time starts holds one cycle, whatever the cycles."""
    small, large = InlineRig(_cfg(1)), InlineRig(_cfg(12))
    for a, b in ((small.servo.core, large.servo.core),
                 (small.servo.core.law.modifier, large.servo.core.law.modifier)):
        assert len(a._plan) == len(b._plan)
    assert large.n_ticks == 12 * small.n_ticks
    assert large.dsp._times.size == small.dsp._times.size
