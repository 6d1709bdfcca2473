"""shared.process.ExitWatch: the servo's look at its launcher (once a beat) sees a kill
from the kill itself, and an exited or reaped launcher, and nothing while it lives."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from shared.process import ExitWatch, exiting_in_stat


def _until(pred, timeout_s: float = 5.0) -> bool:  # noqa: ANN001
    give_up = time.monotonic() + timeout_s
    while time.monotonic() < give_up:
        if pred():
            return True
        time.sleep(0.001)
    return pred()


def test_a_live_process_is_not_exiting_and_a_killed_one_is_until_reaped_and_after():
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        watch = ExitWatch(p.pid)
        time.sleep(0.2)
        assert not watch.exiting()
        os.kill(p.pid, signal.SIGKILL)
        assert _until(watch.exiting)  # pending kill, exiting, then a zombie
        p.wait(10)
        assert watch.exiting()  # reaped: the file reads nothing or fails
        watch.close()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(10)


def _stat(state: str = "S", flags: int = 0x400000, pending: int = 0,
          comm: str = "python3") -> bytes:
    """A /proc/PID/stat line: pid (comm) state, then fields 4-52, flags the 9th field and
    the pending signals the 31st."""
    rest = ["0"] * 49
    rest[5], rest[27] = str(flags), str(pending)  # fields 9 and 31 (after state)
    return f"4242 ({comm}) {state} {' '.join(rest)}\n".encode()


def test_the_stat_line_says_killed_from_the_pending_kill_the_exit_flag_or_the_state():
    assert not exiting_in_stat(_stat())
    assert not exiting_in_stat(_stat(pending=1 << (signal.SIGTERM - 1)))  # not a kill
    # SIGKILL pending: from the kill on, before the process has run its exit (a launcher
    # whose threads wait for a core is seen killed at once)
    assert exiting_in_stat(_stat(pending=1 << (signal.SIGKILL - 1)))
    assert exiting_in_stat(_stat(flags=0x400000 | 0x4))  # PF_EXITING: it is exiting
    assert exiting_in_stat(_stat(state="Z")) and exiting_in_stat(b"")  # a zombie; reaped
    # a command name with spaces and parentheses does not shift the fields
    assert not exiting_in_stat(_stat(comm="rig (x) y"))
    assert exiting_in_stat(_stat(comm="rig (x) y", pending=1 << (signal.SIGKILL - 1)))


def test_a_process_that_cannot_be_watched_is_left_to_the_death_signal():
    watch = ExitWatch(2**22 + 12345)  # no such process: no /proc entry to open
    assert not watch.exiting()
