"""The launcher's threads step aside while a rig runs (rig/scheduling.py), only on an
otherwise idle machine, and come back."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time

import pytest

import rig.scheduling as scheduling

needs_restore = pytest.mark.skipif(not scheduling.can_leave_idle_policy(),
                                   reason="this user may not leave SCHED_IDLE again")


def _policy(tid: int) -> int:
    return os.sched_getscheduler(tid)


@needs_restore
def test_the_threads_run_idle_inside_and_normal_again_after():
    stop = threading.Event()
    t = threading.Thread(target=stop.wait, args=(30,), daemon=True)
    t.start()
    me = threading.get_native_id()
    try:
        with scheduling.Background(t, None) as bg:
            assert bg.active
            assert _policy(me) == os.SCHED_IDLE
            assert _policy(t.native_id) == os.SCHED_IDLE
        assert _policy(me) == os.SCHED_OTHER
        assert _policy(t.native_id) == os.SCHED_OTHER
    finally:
        stop.set()
        t.join(5)


def test_nothing_changes_where_it_could_not_be_undone_or_was_not_asked(monkeypatch):
    me = threading.get_native_id()
    before = _policy(me)
    with scheduling.Background(enabled=False) as bg:
        assert not bg.active and _policy(me) == before
    monkeypatch.setattr(scheduling, "can_leave_idle_policy", lambda: False)
    with scheduling.Background() as bg:
        assert not bg.active and _policy(me) == before
    assert _policy(me) == before


@needs_restore
def test_an_error_inside_still_restores_the_policy():
    me = threading.get_native_id()
    with pytest.raises(RuntimeError), scheduling.Background():
        raise RuntimeError("the rig faulted")
    assert _policy(me) == os.SCHED_OTHER


@needs_restore
def test_it_comes_back_for_the_rest_of_the_run_when_others_take_the_cores(monkeypatch):
    monkeypatch.setattr(scheduling, "LOOK_S", 0.0)
    monkeypatch.setattr(scheduling, "quiet", lambda share: False)
    me = threading.get_native_id()
    with scheduling.Background() as bg:
        assert bg.active
        bg.tick()
        assert not bg.active and _policy(me) == os.SCHED_OTHER


def test_others_load_counts_other_programs_but_not_the_rigs_own_processes():
    load = scheduling.OtherLoad()
    spin = subprocess.Popen([sys.executable, "-c",
                             "import time\nt = time.time()\nwhile time.time() - t < 5: pass"])
    try:
        time.sleep(0.8)
        as_others = load.share()  # the spinner is someone else's program
        as_ours = load.share([spin.pid])  # the spinner is one of the rig's processes
    finally:
        spin.kill()
        spin.wait(timeout=30)
    assert as_others is not None and as_ours is not None
    cores = os.cpu_count() or 1
    # a spinning process is about a core's worth of the machine while it runs
    assert as_others - as_ours > 0.3 / cores


@pytest.mark.slow
def test_a_look_during_the_run_still_sees_other_programs_after_the_rigs_first_second():
    # the looks the launcher takes every 0.5 s of a run: the rig's processes have run
    # (and spent CPU) for a while by then; only what they take from the look on is theirs
    code = "import time\nt = time.time()\nwhile time.time() - t < {}: pass"
    ours = subprocess.Popen([sys.executable, "-c", code.format(6)])
    other = None
    try:
        time.sleep(1.5)  # the rig's process has about 1.5 s of CPU behind it
        other = subprocess.Popen([sys.executable, "-c", code.format(4)])
        time.sleep(0.3)
        load = scheduling.OtherLoad([ours.pid])
        time.sleep(0.8)
        share = load.share([ours.pid])
    finally:
        for p in (ours, other):
            if p is not None:
                p.kill()
                p.wait(timeout=30)
    assert share is not None
    cores = os.cpu_count() or 1
    # the other program spun for the whole look: about a core's worth of the machine
    assert share > 0.3 / cores


@needs_restore
def test_the_chain_is_pinned_to_alternate_cores_while_idle_and_freed_after():
    cpus = sorted(os.sched_getaffinity(0))
    if len(cpus) < 2:
        pytest.skip("one core: nothing to alternate")
    kids = [subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
            for _ in range(4)]
    try:
        pids = [k.pid for k in kids]
        with scheduling.Background(chain=pids):
            got = [os.sched_getaffinity(p) for p in pids]
            assert all(len(a) == 1 for a in got)
            # consecutive processors of the chain (and the last with the first) never share
            assert all(got[i] != got[(i + 1) % 4] for i in range(4))
        assert all(os.sched_getaffinity(p) == set(cpus) for p in pids)
    finally:
        for k in kids:
            k.kill()
            k.wait(timeout=30)


class _Line:
    """A stand-in for the launcher's `clock.contended` register: what was put on it."""

    def __init__(self) -> None:
        self.values: list[int] = []

    def put(self, value: int) -> None:
        self.values.append(value)


@pytest.mark.parametrize("others_busy", [True, False])
def test_each_look_tells_the_lock_step_waits_whether_others_load_the_cores(
        monkeypatch, others_busy):
    monkeypatch.setattr(scheduling, "LOOK_S", 0.0)
    monkeypatch.setattr(scheduling, "quiet", lambda share: not others_busy)
    line = _Line()
    with scheduling.Background(enabled=False, contended=line) as bg:
        bg.tick()
        bg.tick()
    assert line.values == [int(others_busy)] * 2


def test_the_waits_are_told_again_when_others_stop_loading_the_cores(monkeypatch):
    monkeypatch.setattr(scheduling, "LOOK_S", 0.0)
    shares = iter([0.9, 0.0])
    monkeypatch.setattr(scheduling.OtherLoad, "share", lambda self, children=(): next(shares))
    line = _Line()
    with scheduling.Background(enabled=False, contended=line) as bg:
        bg.tick()
        bg.tick()
    assert line.values == [1, 0]
