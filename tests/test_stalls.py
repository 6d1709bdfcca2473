"""Stalls of the wall clock: a synthetic lateness series gives the stall counts; fake
/proc files give the stolen share and a processor's kernel counters."""

from __future__ import annotations

import os

import pytest

from rig.stalls import cpu_times, flag, per_processor, process_times, stolen_share
from shared.pacing import Pacer, Stalls
from tests.conftest import fifo_allowed

MS = 1_000_000


def test_a_run_of_late_wake_ups_is_one_stall_as_long_as_its_latest():
    s = Stalls(threshold_ns=1 * MS)
    # on time; a 10 ms stall caught up over four wake-ups (4 kHz); on time; a 2 ms one
    # at the very end, still open when reported
    for late in (0, 20_000, 10 * MS, int(9.75 * MS), int(9.5 * MS), 3 * MS, 5_000,
                 int(0.9 * MS), 2 * MS):
        s.add(late)
    assert s.report() == {"count": 2, "longest_s": pytest.approx(0.010),
                          "total_s": pytest.approx(0.012)}


def test_a_wake_up_at_the_threshold_is_no_stall():
    s = Stalls(threshold_ns=MS)
    for late in (MS, MS, 0):
        s.add(late)
    assert s.report()["count"] == 0


def test_the_pacer_counts_stalls_from_the_wake_ups_it_records():
    p = Pacer(0, stall_ns=MS)
    for late in (0, 5 * MS, 4 * MS, 0, 0, 2 * MS, 0):
        p._record(late)
    r = p.report()
    assert r["stalls"] == {"count": 2, "longest_s": pytest.approx(0.005),
                           "total_s": pytest.approx(0.007)}
    assert r["wakeups"] == 7


def test_the_stolen_share_is_the_steal_column_over_all_the_cores_time(tmp_path):
    stat = tmp_path / "stat"
    # user nice system idle iowait irq softirq steal guest guest_nice
    stat.write_text("cpu  100 0 50 800 10 0 0 40 0 0\ncpu0 50 0 25 400 5 0 0 20 0 0\n")
    before = cpu_times(str(stat))
    stat.write_text("cpu  300 0 100 1400 10 0 0 190 0 0\n")
    after = cpu_times(str(stat))
    assert before == (1000, 40) and after == (2000, 190)
    assert stolen_share(before, after) == pytest.approx(0.15)
    assert stolen_share(before, before) is None  # no time went by
    assert cpu_times(str(tmp_path / "missing")) is None


def test_bare_metal_without_a_steal_column_steals_nothing(tmp_path):
    stat = tmp_path / "stat"
    stat.write_text("cpu  100 0 50 800\n")
    a = cpu_times(str(stat))
    stat.write_text("cpu  200 0 50 900\n")
    assert stolen_share(a, cpu_times(str(stat))) == 0.0


def test_a_processors_kernel_counters_come_from_its_proc_files(tmp_path):
    d = tmp_path / "42"
    d.mkdir()
    # pid (comm with a ") " in it) state ppid ... minflt(10) cminflt majflt(12) ...
    # utime(14) stime(15)
    (d / "stat").write_text("42 (servo) dsp) S 1 42 42 0 -1 0 777 0 3 0 120 30 0 0\n")
    (d / "status").write_text("Name:\tpython3\nnonvoluntary_ctxt_switches:\t19\n")
    (d / "schedstat").write_text("5000000 2500000 40\n")
    assert process_times(42, str(tmp_path)) == {
        "wait_ns": 2_500_000, "involuntary": 19, "minflt": 777, "majflt": 3,
        "cpu_ticks": 150}
    assert process_times(43, str(tmp_path)) is None  # gone


def test_the_summary_stalls_and_the_bench_flag():
    timing = {"servo_dsp": {"stalls": {"count": 1, "longest_s": 0.004, "total_s": 0.004}},
              "plant": {"stalls": {"count": 2, "longest_s": 0.006, "total_s": 0.008}}}
    kernel = {"servo_dsp": {"run_queue_wait_s": 0.1}, "plant": None}
    stalls = per_processor(timing, kernel)
    assert stalls["servo_dsp"] == {"count": 1, "longest_s": 0.004, "total_s": 0.004,
                                   "run_queue_wait_s": 0.1}
    assert stalls["plant"]["count"] == 2
    summary = {"stalls": stalls, "machine": {"stolen_share": 0.01, "others_share": 0.5}}
    assert flag(summary) == {"stalls": 3, "longest_s": 0.006, "stolen_share": 0.01,
                             "others_share": 0.5}
    quiet = {name: {**s, "count": 0} for name, s in stalls.items()}
    assert flag({"stalls": quiet}) is None
    assert flag({"stalls": None}) is None  # a lock-step run


def _policy_in_child(realtime: int, out) -> None:  # noqa: ANN001 - a multiprocessing pipe end
    from shared.process import _raise_priority

    _raise_priority(realtime)
    out.send((os.sched_getscheduler(0), os.getpriority(os.PRIO_PROCESS, 0)))


@pytest.mark.parametrize("realtime", [0, 10])
def test_a_wall_processor_asks_for_the_real_time_policy_where_it_may(realtime):
    """wall.realtime_priority > 0: SCHED_FIFO at that priority where this user may, the
    normal policy at nice -10 besides (and alone where it may not); 0: nice -10 only.
    Checked in a child, which the test leaves behind at its own policy."""
    import multiprocessing as mp

    from rig.stalls import policy

    ctx = mp.get_context("fork")
    a, b = ctx.Pipe()
    child = ctx.Process(target=_policy_in_child, args=(realtime, b))
    child.start()
    assert a.poll(30), "the child did not answer"
    sched, nice = a.recv()
    child.join(30)
    allowed = policy(os.getpid()) is not None and fifo_allowed()
    if realtime and allowed:
        assert sched == os.SCHED_FIFO
    else:
        assert sched == os.SCHED_OTHER
    assert nice in (-10, os.getpriority(os.PRIO_PROCESS, 0))  # -10 where raising is allowed
