"""The wall clock: deadline bookkeeping, the host's commands, a short real-time run of the
four processes, and the watchdog that names a hung processor. Tests check mechanisms, not
how fast this machine is; every run is bounded in time."""

from __future__ import annotations

import glob
import multiprocessing as mp
import os
import signal
import time

import numpy as np
import pytest

from rig.launcher import RigFaultError, run_processes
from rig.summary import summarize
from shared.commands import FORCE_DSP_SETTINGS, apply_force_dsp_setup, force_dsp_setup
from shared.config import CONFIG_DIR, load_config
from shared.pacing import Pacer
from shared.process import pss_mib
from tests.conftest import fifo_allowed, run_wall, wait_for_ticks

PROCESSORS = {"plant", "force_dsp", "host", "servo_dsp"}


def test_a_wake_up_past_its_deadline_reports_how_late_it_was():
    pacer = Pacer(time.monotonic_ns())
    time.sleep(0.003)
    late = pacer.sleep_until(1_000_000)  # 1 ms after the start, already 2+ ms ago
    assert late >= 2_000_000
    rep = pacer.report()
    assert rep["wakeups"] == 1 and rep["lateness_s"]["max"] == pytest.approx(late * 1e-9)


def test_an_overrun_counts_as_a_missed_deadline_and_work_on_time_does_not():
    pacer = Pacer(time.monotonic_ns())
    assert pacer.finished(pacer.now() + 10**9) is False
    assert pacer.finished(pacer.now() - 1) is True
    assert pacer.report()["deadline_misses"] == 1


def test_lateness_history_stays_bounded_and_keeps_the_true_maximum():
    pacer = Pacer(time.monotonic_ns(), spin_ns=0, capacity=16)
    for i in range(100):
        pacer._record(i * 10 if i != 37 else 10**6)  # noqa: SLF001 - feed known lateness
    rep = pacer.report()
    assert rep["wakeups"] == 100
    assert rep["lateness_s"]["max"] == pytest.approx(1e-3)
    assert rep["lateness_s"]["p50"] <= rep["lateness_s"]["p99"] <= rep["lateness_s"]["max"]


def test_an_abort_ends_a_wait_for_a_deadline():
    pacer = Pacer(time.monotonic_ns(), aborted=lambda: True)
    with pytest.raises(SystemExit):
        pacer.sleep_until(60 * 10**9)


def test_the_force_dsp_takes_its_settings_from_the_hosts_command():
    cfg = load_config([CONFIG_DIR / "modes" / "mode3.toml"])
    other = load_config()
    applied = apply_force_dsp_setup(other, force_dsp_setup(cfg))
    assert {k: getattr(applied.force_dsp, k) for k in FORCE_DSP_SETTINGS} == {
        k: getattr(cfg.force_dsp, k) for k in FORCE_DSP_SETTINGS}
    assert other.force_dsp.filter == "none"  # the DSP's own copy is left alone
    with pytest.raises(ValueError, match="setup"):
        apply_force_dsp_setup(cfg, {"cmd": "reboot"})
    with pytest.raises(ValueError, match="lacks"):
        apply_force_dsp_setup(cfg, {"cmd": "setup", "rate_hz": 1000.0})


def _rig_segments() -> set[str]:
    # this process's rigs only (the launcher names its boards rig<pid>_...)
    return set(glob.glob(f"/dev/shm/rig{os.getpid()}_*"))


@pytest.mark.slow
def test_a_short_wall_clock_run_keeps_the_rig_working_and_reports_its_deadlines():
    # mode 2 at 4 kHz, 250 Hz servo, as the 60 s wall run; the complete task in 3 s
    cfg = load_config([CONFIG_DIR / "modes" / "mode2.toml"],
                      ["run.clock=wall", "task.speed=high",
                       "task.wall.high_speed_time_scale=0.25"])
    before = _rig_segments()
    messages, facts = run_wall(cfg)
    s = summarize(cfg, messages, facts)
    assert _rig_segments() == before
    assert set(s["lateness_s"]) == PROCESSORS and set(s["deadline_misses"]) == PROCESSORS
    for late in s["lateness_s"].values():
        assert 0 <= late["p50"] <= late["p99"] <= late["max"]
    assert all(isinstance(n, int) and n >= 0 for n in s["deadline_misses"].values())
    # each processor's stalls over the threshold, beside what the kernel and the machine
    # say of the run (how many depends on this machine's load: not a test's business)
    assert s["stall_threshold_s"] == cfg.wall.stall_threshold_s
    assert set(s["stalls"]) == PROCESSORS
    for p, st in s["stalls"].items():
        assert st["longest_s"] <= st["total_s"] and st["longest_s"] <= s["lateness_s"][p]["max"]
        assert (st["count"] == 0) == (st["total_s"] == 0)
        assert st["longest_s"] == 0 or st["longest_s"] > cfg.wall.stall_threshold_s
        assert st["run_queue_wait_s"] >= 0 and st["minor_faults"] >= 0
        # the real-time policy where this user may have it, the nice value otherwise
        want = f"fifo {cfg.wall.realtime_priority}" if fifo_allowed() else "normal, nice"
        assert st["policy"].startswith(want)
    assert all(0 <= v <= 1 for v in s["machine"].values() if v is not None)
    # every tick ran and its torque never left before the DSP's modelled compute time
    tick = {k: np.concatenate([m[k] for _, m in messages["/servo/tick"]])
            for k in ("k", "out_ns")}
    T, dt = round(cfg.servo.period_s * 1e9), round(cfg.servo.compute_time_s * 1e9)
    assert tick["k"].tolist() == list(range(len(facts["trajectory"])))
    assert np.all(tick["out_ns"] >= tick["k"] * T + dt)
    # the force DSP sampled on its own 4 kHz clock and published after each sample
    rec = {k: np.concatenate([m[k] for _, m in messages["/force_dsp/records"]])
           for k in ("sample_ns", "publish_ns")}
    assert np.all(rec["sample_ns"] % 250_000 == 0)
    assert np.all(rec["publish_ns"] > rec["sample_ns"])
    # and the loop still closed: forces flowed from the DSP through the host to the
    # servo, in order, and the arm reached the wall (how fresh and how well regulated
    # depends on how loaded this machine is: the benchmark's business, not a test's)
    used = np.concatenate([m["sample_ns"] for _, m in messages["/servo/tick"]])
    assert np.all(np.diff(used) >= 0) and used[-1] > T
    assert s["first_contact_s"] is not None
    assert s["rig_pss_mb"] > 0 and set(s["pss_mb"]) == PROCESSORS | {"launcher"}


@pytest.mark.slow
def test_a_hung_processor_is_named_by_the_watchdog_and_nothing_leaks(tmp_path):
    before = _rig_segments()
    stopped: list[int] = []

    def plant_pid(k: int, n: int) -> None:
        # the recording loop's first look (under the virtual clock its later looks wait for
        # the chain to pause, so the stop itself is the plant's own, at a rig time)
        if not stopped:
            stopped.extend(p.pid for p in mp.active_children() if p.name == "plant")

    cfg = load_config([CONFIG_DIR / "modes" / "mode5.toml"],
                      ["run.watchdog_s=1.5", 'inject.events=["plant:stop@0.8"]'])
    with pytest.raises(RigFaultError, match="plant stopped answering"):
        run_processes(cfg, tmp_path, progress=plant_pid)
    assert stopped
    assert _rig_segments() == before
    assert pss_mib(stopped[0]) is None  # the launcher ended it
    from rig.recorder import read_channels

    (fault,) = [m for _, m in read_channels(tmp_path / "run.mcap")["/rig/faults"]]
    assert fault["process"] == "plant" and "stopped answering" in fault["reason"]


def test_pss_of_a_live_process_is_read_and_of_a_missing_one_is_none():
    assert pss_mib() > 0
    assert pss_mib(2**22 + 12345) is None


@pytest.mark.slow
def test_ctrl_c_during_a_wall_clock_run_stops_it_cleanly_with_the_log_finished(tmp_path):
    import subprocess
    import sys

    from rig.recorder import read_channels

    proc = subprocess.Popen(
        [sys.executable, "-m", "rig.cli", "run", "--clock", "wall", "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        wait_for_ticks(proc, 100)  # into the run
        os.killpg(proc.pid, signal.SIGINT)  # what a terminal's Ctrl-C does
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "interrupted" in err
    assert not glob.glob(f"/dev/shm/rig{proc.pid}_*")
    msgs = read_channels(tmp_path / "run.mcap")  # finished, CRCs valid
    assert msgs["/servo/tick"]
    assert [m["reason"] for _, m in msgs["/rig/faults"]] == ["interrupted (SIGINT)"]
    # Ctrl-C is the operator's e-stop: the host relays it, the servo trips and says so
    assert any("emergency stop" in m["detail"] for _, m in msgs["/servo/events"])


