"""The watchdogs judge a silent processor by what the kernel says it is doing
(shared/process.py SilenceJudge): stopped for the limit, asleep without beating,
spinning, or gone is hung; runnable but starved of a core, or in the kernel, is not. A
force DSP starved for longer than the host's 1 s DSP watchdog under the virtual clock
does not fault the run; one stopped by a signal still does. Every child has a timeout."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time

import pytest

from rig.launcher import RigFaultError, run_processes
from shared import process
from shared.config import CONFIG_DIR, RigConfig, load_config
from shared.process import SilenceJudge, process_state

SPIN = "import time\nt = time.monotonic()\nwhile time.monotonic() - t < 20: pass\n"


def _judge_over(judge: SilenceJudge, pid: int, span_s: float) -> str | None:
    """Look at pid as a watchdog does, through a silence that began now and lasts span_s
    of real time past the limit; the last verdict."""
    start = time.monotonic()
    verdict = None
    while time.monotonic() - start < judge.limit_s + span_s:
        now = time.monotonic()
        verdict = judge.verdict(pid, now - start, now)
        time.sleep(judge.look_s / 2)
    return verdict


@pytest.fixture
def child():
    procs = []

    def start(*argv: str) -> int:
        p = subprocess.Popen(argv)
        procs.append(p)
        return p.pid

    yield start
    for p in procs:
        p.kill()
        p.wait(10)


@pytest.mark.slow
def test_asleep_stopped_spinning_and_gone_are_hung(child):
    judge = SilenceJudge(0.5)
    asleep = child("sleep", "30")
    assert _judge_over(judge, asleep, 0.1) == "asleep without a heartbeat"
    stopped = child("sleep", "30")
    os.kill(stopped, signal.SIGSTOP)
    assert _judge_over(judge, stopped, 0.2) == "stopped by a signal"
    spinning = child(sys.executable, "-c", SPIN)
    assert _judge_over(judge, spinning, 0.3) == "spinning without a heartbeat"
    gone = child("true")
    time.sleep(0.2)
    assert _judge_over(judge, gone, 0.1) == "it is gone"


def test_a_stop_shorter_than_the_limit_is_not_hung_yet(child):
    judge = SilenceJudge(1.0)
    pid = child("sleep", "30")
    os.kill(pid, signal.SIGSTOP)
    while process_state(pid)[0] != "T":
        time.sleep(0.001)
    now = time.monotonic()
    assert judge.verdict(pid, 0.9, now) is None  # first seen stopped now
    assert judge.verdict(pid, 1.5, now + 0.6) is None  # stopped 0.6 s so far
    assert judge.verdict(pid, 2.0, now + 1.1) == "stopped by a signal"
    judge.beat(pid)  # it beat after all: its silence starts over
    assert judge.verdict(pid, 1.5, now + 1.2) is None


@pytest.mark.parametrize("state", ["R", "D"])
def test_runnable_but_starved_or_in_the_kernel_is_not_hung(monkeypatch, state):
    monkeypatch.setattr(process, "process_state", lambda pid: (state, 12.0))  # no CPU used
    judge = SilenceJudge(1.0)
    now = time.monotonic()
    for i in range(40):
        assert judge.verdict(12345, 1.0 + 0.1 * i, now + 0.1 * i) is None


def test_process_state_reads_the_kernels_view():
    state, cpu = process_state(os.getpid())
    assert state == "R" and cpu > 0
    assert process_state(2**22 + 12345) is None


def _cfg(*sets: str) -> RigConfig:
    return load_config([CONFIG_DIR / "modes" / "mode5.toml"], list(sets))


@pytest.mark.slow
@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="pins a busy loop to one core of two")
def test_a_force_dsp_starved_past_the_dsp_watchdog_is_not_called_hung(tmp_path):
    """Under the virtual clock: the force DSP at SCHED_IDLE on a core a busy loop holds,
    for 1.5 s (the DSP watchdog is 1 s): runnable, starved, silent. The run completes."""
    cfg = _cfg("run.duration_s=12.0")
    state: dict = {}

    def starve(k: int, n: int) -> None:
        if k < 250 or state:
            return
        from multiprocessing import active_children

        (dsp,) = [p.pid for p in active_children() if p.name == "force_dsp"]
        hog = subprocess.Popen([sys.executable, "-c", SPIN])
        os.sched_setaffinity(hog.pid, {0})
        affinity = os.sched_getaffinity(dsp)
        os.sched_setaffinity(dsp, {0})
        os.sched_setscheduler(dsp, os.SCHED_IDLE, os.sched_param(0))
        state["seen"] = []

        def release() -> None:
            t_end = time.monotonic() + 1.5
            while time.monotonic() < t_end:
                st = process_state(dsp)
                if st is not None:
                    state["seen"].append(st[0])
                time.sleep(0.05)
            hog.kill()
            hog.wait(10)
            with contextlib.suppress(ProcessLookupError):  # the run may be over by now
                os.sched_setscheduler(dsp, os.SCHED_OTHER, os.sched_param(0))
                os.sched_setaffinity(dsp, affinity)

        state["thread"] = threading.Thread(target=release, daemon=True)
        state["thread"].start()

    try:
        messages, _ = run_processes(cfg, tmp_path, progress=starve)
    finally:
        if "thread" in state:
            state["thread"].join(10)
    # it was there, and runnable, most of the time it was starved
    assert len(state["seen"]) > 10 and state["seen"].count("R") > len(state["seen"]) / 2
    assert "/rig/faults" not in messages


@pytest.mark.slow
def test_a_force_dsp_stopped_by_a_signal_is_still_detected_under_the_virtual_clock(
        tmp_path):
    cfg = _cfg("run.duration_s=6.0", 'inject.events=["force_dsp:stop@1.0"]')
    t0 = time.monotonic()
    with pytest.raises(RigFaultError, match="force_dsp stopped answering") as e:
        run_processes(cfg, tmp_path)
    assert e.value.process == "force_dsp" and "host's executive" in str(e.value)
    assert time.monotonic() - t0 < 60


@pytest.mark.slow
def test_a_recorder_stalled_for_seconds_holds_the_rig_up_and_loses_nothing():
    """The launcher's recording loop stops for 5 s (longer than the DSP watchdog): the
    telemetry mailboxes fill, every processor waits for room, beating, and nothing is
    written over: the log is the inline run's, message for message."""
    from rig.inline import run_inline
    from rig.recorder import channels_equal

    cfg = _cfg("run.duration_s=12.0")
    stalled: list[int] = []

    def stall(k: int, n: int) -> None:
        if k >= 250 and not stalled:
            stalled.append(k)
            time.sleep(5.0)

    messages, _ = run_processes(cfg, None, progress=stall)
    assert stalled
    oracle, _ = run_inline(cfg, None)
    assert channels_equal(messages, oracle) == []
