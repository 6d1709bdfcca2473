"""The four-process rig under the virtual clock: the same telemetry as the inline clock,
and clean ends, also when a processor dies. Every run here is bounded in time."""

from __future__ import annotations

import glob
import multiprocessing as mp
import os
import signal

import numpy as np
import pytest

from rig.inline import run_inline
from rig.launcher import RigFaultError, run_processes
from rig.recorder import channels_equal, read_channels
from shared.config import CONFIG_DIR, RigConfig, load_config


def _cfg(mode: int, *overrides: str) -> RigConfig:
    return load_config([CONFIG_DIR / "modes" / f"mode{mode}.toml"], list(overrides))


def _raw(path) -> dict:
    from mcap.reader import make_reader

    out: dict = {}
    with open(path, "rb") as f:
        for _s, ch, m in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            out.setdefault(ch.topic, []).append((m.log_time, m.data))
    return out


def _serialised(messages: dict) -> dict:
    from rig.recorder import encode

    return {t: [(ts, encode(t, m)) for ts, m in v] for t, v in messages.items()}


def _rig_segments() -> list[str]:
    # this process's rigs only (the launcher names its boards rig<pid>_...)
    return glob.glob(f"/dev/shm/rig{os.getpid()}_*")


@pytest.mark.parametrize("mode", [1, 5])
@pytest.mark.slow
def test_virtual_multiprocess_run_equals_the_inline_run(mode, tmp_path):
    before = set(_rig_segments())
    cfg = _cfg(mode)
    virtual, _ = run_processes(cfg, tmp_path)
    inline, _ = run_inline(cfg, None)
    assert channels_equal(virtual, inline) == []
    # and the log on disk holds exactly those messages, byte for byte
    assert _raw(tmp_path / "run.mcap") == _serialised(inline)
    assert set(_rig_segments()) == before


@pytest.mark.slow
def test_a_killed_processor_is_named_and_nothing_leaks(tmp_path):
    before = set(_rig_segments())
    killed = []

    def kill_plant(k: int, n: int) -> None:
        if k > 200 and not killed:
            for p in mp.active_children():
                if p.name == "plant":
                    os.kill(p.pid, signal.SIGKILL)
                    killed.append(p.pid)

    with pytest.raises(RigFaultError, match="plant"):
        run_processes(_cfg(5), tmp_path, progress=kill_plant)
    assert killed
    assert set(_rig_segments()) == before
    msgs = read_channels(tmp_path / "run.mcap")  # finished, CRCs valid
    assert "/plant/truth" in msgs and len(msgs["/servo/tick"]) >= 1
    (fault,) = [m for _, m in msgs["/rig/faults"]]  # the log says what ended the run
    assert fault["process"] == "plant" and "exited" in fault["reason"]


@pytest.mark.slow
def test_two_virtual_runs_with_one_seed_are_identical_and_another_seed_is_not():
    # through the impact (first contact near 3.4 s), which is where the runs could part
    cfg = _cfg(2, "task.cycles=1", "run.seed=11", "run.duration_s=4.5")
    a, fa = run_processes(cfg, None)
    assert set(fa["peak_rss_mb"]) == {"plant", "force_dsp", "host", "servo_dsp", "launcher"}
    b, _ = run_processes(cfg, None)
    assert channels_equal(a, b) == []
    c, _ = run_processes(_cfg(2, "task.cycles=1", "run.seed=12", "run.duration_s=4.5"), None)
    assert "/force_dsp/records" in channels_equal(a, c)  # the sensor noise changed


@pytest.mark.slow
def test_the_hand_off_trace_shows_the_tick_as_one_chain(tmp_path, monkeypatch):
    from scripts.tick_trace import CHAIN, load, report

    monkeypatch.setenv("RIG_TRACE", str(tmp_path / "trace"))
    run_processes(_cfg(2, "run.duration_s=1.6"), None)  # 400 ticks
    tr = load(tmp_path / "trace")
    n = min(t["value"].size for t in tr.values())
    assert n >= 399
    for p in CHAIN:
        t = tr[p]
        assert (np.diff(t["value"]) == 1).all()
        assert (t["wait_ns"] <= t["ready_ns"]).all() and (t["ready_ns"] <= t["publish_ns"]).all()
    # lock-step: each processor starts a tick only after its producer's watermark is out,
    # servo(k) -> plant(k) -> force DSP(k) -> host(k) -> servo(k+1)
    k = np.arange(n - 1)
    s, pl, f, h = (tr[p] for p in CHAIN)
    assert (s["publish_ns"][k] < pl["ready_ns"][k]).all()
    assert (pl["publish_ns"][k] < f["ready_ns"][k]).all()
    assert (f["publish_ns"][k] < h["ready_ns"][k]).all()
    assert (h["publish_ns"][k] < s["ready_ns"][k + 1]).all()
    assert "servo tick to tick" in report(tr)


@pytest.mark.slow
@pytest.mark.parametrize("contended", [True, False])
def test_waits_sleep_at_once_when_others_load_the_cores_and_poll_otherwise(
        tmp_path, monkeypatch, contended):
    """The launcher's measure of others' load (rig.scheduling.quiet) sets the waits'
    policy: on a contended machine a wait never polls (each look that finds nothing
    sleeps on the doorbell); on a quiet one the next processor polls while its producer
    computes. The telemetry is the same either way."""
    import rig.launcher
    import rig.scheduling
    from scripts.tick_trace import CHAIN, load

    monkeypatch.setattr(rig.launcher, "quiet", lambda share: not contended)
    monkeypatch.setattr(rig.scheduling, "quiet", lambda share: not contended)
    monkeypatch.setenv("RIG_TRACE", str(tmp_path / "trace"))
    cfg = _cfg(2, "run.duration_s=1.6")
    msgs, _ = run_processes(cfg, None)
    tr = load(tmp_path / "trace")
    if contended:
        # a look that finds nothing sleeps: at most one look a wait (two a servo tick)
        # finds the watermark without sleeping
        for p in CHAIN:
            assert (tr[p]["polls"] <= tr[p]["sleeps"] + 2).all(), p
    else:
        polls = sum(int(tr[p]["polls"].sum()) for p in CHAIN)
        sleeps = sum(int(tr[p]["sleeps"].sum()) for p in CHAIN)
        assert polls > 2 * sleeps
    inline, _ = run_inline(cfg, None)
    assert channels_equal(msgs, inline) == []
