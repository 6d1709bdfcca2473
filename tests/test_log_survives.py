"""A log that survives and exit codes that mean one thing: an unfinished MCAP reads up to
its last whole chunk; an output folder is locked while a run writes there and cleared of
the last run's results when the next starts; a reader that leaves stdout never turns a
failure into success; a /dev/shm too small for the boards is refused before the run.
Every process has a timeout."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rig.faults import SetupError
from rig.outdir import OutDir
from rig.recorder import Recorder, is_finished, part_path, read_channels, read_config
from shared.config import load_config
from shared.telemetry import RIG_FAULTS

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), "examples"])}


def _rig(*args: str, timeout: float = 180, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "rig.cli", *args], cwd=ROOT, env=ENV,
                          capture_output=True, text=True, timeout=timeout, **kw)


def _faults_log(path: Path, n: int) -> None:
    """A finished log of n fault events of about 2 kB each: several 1 MiB chunks."""
    with Recorder(path, config=load_config()) as rec:
        for i in range(n):
            rec.write(RIG_FAULTS.topic, i, {"t_ns": i, "process": "plant",
                                            "reason": f"{i:06d}" * 340})


def test_an_unfinished_log_reads_to_its_last_whole_chunk(tmp_path):
    whole = tmp_path / "run.mcap"
    _faults_log(whole, 3000)
    assert is_finished(whole) and not part_path(whole).exists()  # renamed once finished
    every = read_channels(whole)[RIG_FAULTS.topic]
    assert [t for t, _ in every] == list(range(3000))
    data = whole.read_bytes()
    for cut in (len(data) // 3, len(data) // 2, len(data) - 200):
        torn = tmp_path / f"cut{cut}.mcap.part"
        torn.write_bytes(data[:cut])  # what a killed writer leaves: a torn last chunk
        assert not is_finished(torn)
        got = read_channels(torn)[RIG_FAULTS.topic]
        assert 0 < len(got) < 3000 or cut == len(data) - 200
        assert got == every[:len(got)]  # a prefix, every message whole
        assert read_config(torn) == load_config().model_dump()
    empty = tmp_path / "empty.mcap.part"
    empty.write_bytes(data[:5])  # killed before the header was out
    assert read_channels(empty) == {} and read_config(empty) is None
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(ValueError, match="not an MCAP file"):
        read_channels(junk)


def test_a_slow_run_s_log_is_on_disk_a_chunk_per_chunk_time(tmp_path, monkeypatch):
    """A wall-clock run writes slowly: what came in CHUNK_S goes to disk as a chunk of its
    own, so a run killed before a chunk's worth of bytes has come still leaves its start."""
    import time

    import rig.recorder as recorder

    monkeypatch.setattr(recorder, "CHUNK_S", 0.05)
    path = tmp_path / "run.mcap"
    rec = Recorder(path, config=load_config())
    try:
        for i in range(3):  # a few hundred bytes: far below a chunk's worth
            time.sleep(0.06)
            rec.write(RIG_FAULTS.topic, i, {"t_ns": i, "process": "plant", "reason": "x"})
        deadline = time.monotonic() + 10
        got: list = []
        while time.monotonic() < deadline and len(got) < 3:
            time.sleep(0.02)  # the writer thread closes the chunks
            got = read_channels(part_path(path)).get(RIG_FAULTS.topic, [])
        assert [t for t, _ in got] == [0, 1, 2]  # on disk while the log is still open
        assert not is_finished(part_path(path))
    finally:
        rec.close()
    assert [t for t, _ in read_channels(path)[RIG_FAULTS.topic]] == [0, 1, 2]


def test_an_output_folder_is_locked_and_cleared_for_each_run(tmp_path):
    for name in ("summary.json", "run.mcap", "run.mcap.part", "servo_stop.json"):
        (tmp_path / name).write_text("from the last run")
    (tmp_path / "notes.txt").write_text("mine")
    held = OutDir.claim(tmp_path, "rig run")
    assert sorted(p.name for p in tmp_path.iterdir()) == [".rig.lock", "notes.txt"]
    with pytest.raises(SetupError, match="another run is writing there"):
        OutDir.claim(tmp_path, "rig run")
    # another process: one line, exit 2, and the folder untouched
    (tmp_path / "summary.json").write_text("the running run's")
    r = _rig("run", "--clock", "inline", "--out", str(tmp_path))
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == [
        f"error: rig run: --out {tmp_path}: another run is writing there (pid {os.getpid()}); "
        "wait for it or choose another folder"]
    assert (tmp_path / "summary.json").read_text() == "the running run's"
    held.release()
    OutDir.claim(tmp_path, "rig run").release()  # free again


def test_a_folder_without_room_for_the_log_is_refused_before_the_run(tmp_path, monkeypatch):
    class Full:
        f_bavail, f_frsize = 10, 4096

    monkeypatch.setattr("rig.outdir.os.statvfs", lambda path: Full())
    with pytest.raises(SetupError, match=r"0\.0 MB free there; this run's log needs"):
        OutDir.claim(tmp_path, "rig run", 12.0)


@pytest.mark.slow
def test_a_faulted_run_leaves_no_summary_of_an_earlier_run(tmp_path):
    r = _rig("run", "--clock", "inline", "--set", "run.duration_s=1", "--out", str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "summary.json").is_file()
    r = _rig("run", "--set", "run.duration_s=1", "--inject", "force_dsp:kill@0.5",
             "--out", str(tmp_path))
    assert r.returncode == 1, r.stderr
    assert not (tmp_path / "summary.json").exists()
    faults = read_channels(tmp_path / "run.mcap")["/rig/faults"]  # finished: a fault event
    assert [m["process"] for _, m in faults] == ["force_dsp"]


@pytest.mark.slow
def test_a_reader_that_leaves_never_hides_a_failure(tmp_path):
    # `rig run ... 2>&1 | true`: the reader is gone before the fault is reported
    p = subprocess.Popen([sys.executable, "-m", "rig.cli", "run", "--set", "run.duration_s=1",
                          "--inject", "force_dsp:kill@0.5", "--out", str(tmp_path / "a")],
                         cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    p.stdout.close()
    assert p.wait(180) == 1
    # `rig report RUN | head -1`: every figure is still written, and the status is 0
    r = _rig("run", "--clock", "inline", "--set", "run.duration_s=1", "--out",
             str(tmp_path / "b"))
    assert r.returncode == 0, r.stderr
    p = subprocess.Popen([sys.executable, "-m", "rig.cli", "report", str(tmp_path / "b")],
                         cwd=ROOT, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert p.stdout.readline().endswith(b".png\n")
    p.stdout.close()
    assert p.wait(180) == 0, p.stderr.read()
    assert (tmp_path / "b" / "report" / "index.html").is_file()
    assert len(list((tmp_path / "b" / "report").glob("*.png"))) == 6
    # stdout on a full device: the output is lost, which is not success
    with open("/dev/full", "w") as full:
        r = subprocess.run([sys.executable, "-m", "rig.cli", "run", "--clock", "inline",
                            "--json", "--set", "run.duration_s=1", "--out",
                            str(tmp_path / "c")], cwd=ROOT, env=ENV, stdout=full,
                           stderr=subprocess.PIPE, text=True, timeout=180)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "error: rig: cannot write to stdout: No space left on device"]


@pytest.mark.slow
def test_a_sweep_with_a_failing_point_fails_through_a_closed_pipe(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[sweep]\ndesign = "grid"\n[base]\nclock = "virtual"\n'
                    '"run.duration_s" = 1.0\n[axes]\n'
                    '"inject.events" = [[], ["force_dsp:kill@0.5"]]\n')
    p = subprocess.Popen([sys.executable, "-m", "rig.cli", "sweep", str(spec), "--out",
                          str(tmp_path / "out"), "--workers", "1"], cwd=ROOT, env=ENV,
                         stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    p.stdout.close()  # `| head -1` that has read its line
    assert p.wait(300) == 1


def _small_shm_works() -> bool:
    if os.geteuid() != 0 or shutil.which("unshare") is None:
        return False
    r = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=1m tmpfs "
                        "/dev/shm"], capture_output=True, timeout=30)
    return r.returncode == 0


@pytest.mark.slow
@pytest.mark.skipif(not _small_shm_works(), reason="needs root and a mount namespace")
def test_a_dev_shm_too_small_for_the_boards_is_refused_before_the_run(tmp_path):
    # a /dev/shm smaller than the boards (about 9 MiB, whatever the cycles: the table holds
    # one task cycle, so Docker's default 64 MB holds even a 1000-cycle run's)
    script = (f"mount -t tmpfs -o size=4m tmpfs /dev/shm && exec {sys.executable} -m "
              f"rig.cli run --cycles 200 --out {tmp_path}")
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 2, r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert line.startswith("error: /dev/shm has 4.0 MiB free; the boards of this run need")


def test_the_boards_space_check_reads_dev_shm(monkeypatch):
    from rig.launcher import _check_shm
    from shared.boards import layouts

    class Small:
        f_bavail, f_frsize = 256, 4096  # 1 MiB

    monkeypatch.setattr("rig.launcher.os.statvfs", lambda path: Small())
    with pytest.raises(SetupError, match=r"/dev/shm has 1\.0 MiB free; the boards of this "
                       r"run need \d+\.\d MiB"):
        _check_shm(layouts(3000))
