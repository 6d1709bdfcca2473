"""When the launcher itself dies or is signalled: the processors watch it (shared/process.py
watch_launcher), so a SIGKILL of the launcher or of its whole process group, under either
clock, leaves no process and no segment, the servo's own record of its zero torque, and
a log readable up to its last whole chunk; SIGTERM and SIGHUP take Ctrl-C's path; Ctrl-Z
stops the processors with the launcher and a continued rig finishes. Every process is
bounded by a timeout and killed on the way out."""

from __future__ import annotations

import glob
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rig.recorder import is_finished, read_channels, read_config
from servo_dsp.main import OVERLOADED, STOP_RECORD
from tests.conftest import wait_for_ticks

ROOT = Path(__file__).resolve().parent.parent


def _start(out: Path, *flags: str) -> subprocess.Popen:
    """`rig run` in a process group of its own within this session, as a shell starts a
    job (a group with no parent in its session is orphaned: the kernel drops its SIGTSTP)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), "examples"])}
    return subprocess.Popen([sys.executable, "-m", "rig.cli", "run", "--out", str(out),
                             *flags], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, process_group=0)


def _children(pid: int) -> list[int]:
    kids = []
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            with open(stat) as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.split("/")[2]))
    return kids


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] not in ("Z", "X")
    except OSError:
        return False


def _state(pid: int) -> str:
    with open(f"/proc/{pid}/stat") as f:
        return f.read().rsplit(")", 1)[1].split()[0]


def _holds_ticks(part: Path) -> bool:
    """Whether the unfinished log's whole chunks hold any /servo/tick message yet."""
    try:
        return bool(part.exists() and read_channels(part).get("/servo/tick"))
    except Exception:  # noqa: BLE001 - a file being written may not parse yet
        return False


def _wait_for_ticks(proc: subprocess.Popen, ticks: int) -> list[int]:
    """Until the rig of launcher proc has run `ticks` servo ticks; returns its processors."""
    wait_for_ticks(proc, ticks)
    kids = _children(proc.pid)
    assert len(kids) == 4, kids
    return kids


def _end(proc: subprocess.Popen, kids: list[int] = ()) -> None:
    for pid in (proc.pid, *kids):
        if _alive(pid):
            os.kill(pid, signal.SIGKILL)
    proc.wait(10)


CLOCKS = {"virtual": ("--cycles", "20"), "wall": ("--clock", "wall")}


@pytest.mark.slow
@pytest.mark.parametrize("clock", sorted(CLOCKS))
@pytest.mark.parametrize("whom", ["launcher", "group"])
def test_a_killed_launcher_leaves_a_safe_stop_no_process_no_segment_and_a_log(
        tmp_path, clock, whom):
    for rep in range(2):  # a few repetitions: a race shows up in some runs only
        out = tmp_path / f"run{rep}"
        proc = _start(out, *CLOCKS[clock])
        kids: list[int] = []
        try:
            kids = _wait_for_ticks(proc, 500 + 100 * rep)
            # far enough in for the log's whole chunks to hold servo ticks (the recorder
            # holds some MB of telemetry before its first chunk is on disk, and which
            # channels the first chunks hold depends on the order it drains the mailboxes)
            give_up = time.monotonic() + 60
            while time.monotonic() < give_up and not _holds_ticks(out / "run.mcap.part"):
                time.sleep(0.05)
            # what `timeout -s KILL` and `kill -9 -PGID` do (the processors have groups
            # of their own, so the group kill reaches the launcher alone)
            if whom == "group":
                os.killpg(proc.pid, signal.SIGKILL)
            else:
                os.kill(proc.pid, signal.SIGKILL)
            proc.wait(10)
            if proc.returncode != -signal.SIGKILL:  # it ended on its own first
                err = proc.stderr.read()
                if OVERLOADED in err:
                    pytest.skip(f"this machine could not keep real time: {err.strip()}")
                raise AssertionError(f"the rig ended before the kill: {err}")
            give_up = time.monotonic() + 2.0
            while any(_alive(k) for k in kids) and time.monotonic() < give_up:
                time.sleep(0.01)
            assert not [k for k in kids if _alive(k)], "a processor outlived the launcher"
        finally:
            _end(proc, kids)
        assert not glob.glob(f"/dev/shm/rig{proc.pid}_*")
        # the servo's own record: it learned of the death and then commanded zero torque
        record = json.loads((out / STOP_RECORD).read_text())
        assert record["reason"] == f"the launcher (pid {proc.pid}) died"
        assert record["zero_torque_ns"] >= record["seen_ns"] > 0
        assert record["t_ns"] > 0
        # the log was never finished, and reads up to its last whole chunk
        assert not (out / "run.mcap").exists() and not (out / "summary.json").exists()
        part = out / "run.mcap.part"
        assert not is_finished(part)
        ticks = read_channels(part)["/servo/tick"]
        assert ticks and read_config(part)["run"]["clock"] == clock


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGHUP])
def test_sigterm_and_sighup_take_the_ctrl_c_path(tmp_path, sig):
    proc = _start(tmp_path, "--cycles", "20")
    kids: list[int] = []
    try:
        kids = _wait_for_ticks(proc, 100)
        os.killpg(proc.pid, sig)  # `timeout`, systemd, a closed terminal
        _, err = proc.communicate(timeout=60)
    finally:
        _end(proc, kids)
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, err
    assert err.strip().splitlines()[-1] == f"interrupted ({name})" and "Traceback" not in err
    assert not glob.glob(f"/dev/shm/rig{proc.pid}_*")
    log = tmp_path / "run.mcap"
    assert is_finished(log) and not (tmp_path / "run.mcap.part").exists()
    assert not (tmp_path / "summary.json").exists()  # written by a completed run only
    msgs = read_channels(log)
    assert [m["reason"] for _, m in msgs["/rig/faults"]] == [f"interrupted ({name})"]
    assert any("emergency stop" in m["detail"] for _, m in msgs["/servo/events"])


@pytest.mark.slow
def test_ctrl_z_stops_the_processors_with_the_launcher_and_a_continued_run_completes(
        tmp_path):
    proc = _start(tmp_path, "--cycles", "3")
    kids: list[int] = []
    try:
        kids = _wait_for_ticks(proc, 100)
        os.kill(proc.pid, signal.SIGTSTP)  # what the shell's Ctrl-Z sends
        give_up = time.monotonic() + 10
        while time.monotonic() < give_up and not all(
                _state(p) == "T" for p in (proc.pid, *kids)):
            time.sleep(0.01)
        assert all(_state(p) == "T" for p in (proc.pid, *kids))
        time.sleep(1.5)  # longer than the DSP watchdog's 1 s: stopped by the shell is not hung
        os.kill(proc.pid, signal.SIGCONT)  # `fg`
        _, err = proc.communicate(timeout=120)
    finally:
        _end(proc, kids)
    assert proc.returncode == 0, err
    assert is_finished(tmp_path / "run.mcap") and (tmp_path / "summary.json").is_file()
