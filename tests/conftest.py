"""Shared fixtures: the validated default config, and a subprocess helper with a timeout
so no test can hang CI."""

from __future__ import annotations

import glob
import os
import subprocess
import sys
import time

import pytest

from shared.config import RigConfig, load_config
from shared.jitcache import drop_stale


def pytest_sessionstart(session: pytest.Session) -> None:
    # kernels compiled from sources edited since would run their old code (shared/jitcache.py)
    drop_stale()
    from rig.warmup import warm_if_cold

    warm_if_cold()  # a fresh clone, or an edit: compile in two processes at once


@pytest.fixture
def cfg() -> RigConfig:
    return load_config()


def run_rig(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run the `rig` CLI in a child process, bounded in time."""
    return subprocess.run(
        [sys.executable, "-m", "rig.cli", *args],
        capture_output=True, text=True, timeout=timeout,
    )


def run_wall(cfg: RigConfig, out_dir=None, progress=None):  # noqa: ANN001
    """run_processes under the wall clock; skips the test (with the rig's own words) when
    the run safe-stopped because this machine could not keep real time: the plant fell
    behind and the loop ran away on stale joints. That is the interlocks working on an
    overloaded machine, not the mechanism under test failing."""
    from rig.launcher import RigFaultError, run_processes
    from servo_dsp.main import OVERLOADED

    try:
        return run_processes(cfg, out_dir, progress)
    except RigFaultError as e:
        if OVERLOADED in str(e):
            pytest.skip(f"this machine could not keep real time: {e}")
        raise


def wait_for_ticks(proc: subprocess.Popen, ticks: int, timeout_s: float = 90.0) -> None:
    """Until the rig that launcher proc started has run `ticks` servo ticks (its clock
    board's servo watermark, read from outside as any DPRAM reader would). A rig that
    ended first fails the test, or skips it when it was a wall-clock run this machine
    could not keep in real time (the interlocks working, not what is under test)."""
    from servo_dsp.main import OVERLOADED
    from shared.board import Board
    from shared.boards import layouts

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            err = proc.stderr.read() if proc.stderr else ""
            if OVERLOADED in err:
                pytest.skip(f"this machine could not keep real time: {err.strip()}")
            raise AssertionError(f"the rig ended before tick {ticks}: {err}")
        names = glob.glob(f"/dev/shm/rig{proc.pid}_*_clock")
        if names:
            try:
                clock = Board.attach(os.path.basename(names[0]), layouts(1)["clock"])
            except FileNotFoundError:
                continue
            try:
                while time.monotonic() < deadline and proc.poll() is None:
                    if int(clock.wm_servo_dsp.read()[0]) >= ticks:
                        return
                    time.sleep(0.01)
            finally:
                clock.close()
        time.sleep(0.02)
    raise AssertionError(f"the rig of {proc.pid} did not reach tick {ticks} in {timeout_s} s")


def fifo_allowed() -> bool:
    """Whether this user may run a process under SCHED_FIFO (tried in a child, which the
    wall clock's processors do when wall.realtime_priority > 0)."""
    code = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", code], timeout=30,
                          capture_output=True).returncode == 0
