"""The launcher's death, as issue 16 asks it to be measured: `timeout -s KILL 3 rig run`,
`kill -9` of the launcher's process group 3 s in, and `timeout --preserve-status 3.5 rig
run` (SIGTERM), N times each under the virtual and the wall clock.

    python3 -m scripts.kill_battery [N] [--cases tkill,group,term] [--clocks virtual,wall]

Per run: the rig's exit status; any process of the rig left 2 s after (found by the
output folder in every /proc/PID/cmdline: the processors are forked, so they carry the
launcher's command line); segments added to /dev/shm; a traceback on stdout or stderr;
the log (finished, or the `.part` read to its last whole chunk, and its servo tick
batches); and from the kill's instant (strace's stamp of `timeout`'s kill(), or this
side's clock just before `kill -9` of the group) to the zero torque of the servo's own
record (OUT/servo_stop.json, CLOCK_MONOTONIC). Needs strace and the `rig` command; one
JSON line a run, then a summary per case."""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from rig.recorder import is_finished, part_path, read_channels

ARGS = {"virtual": ["--cycles", "10"], "wall": ["--clock", "wall", "--set", "run.duration_s=8"]}
# CLOCK_REALTIME (strace's stamps) minus CLOCK_MONOTONIC (the servo's record)
_REAL_MINUS_MONO = time.time_ns() - time.monotonic_ns()


def rig_processes(out: Path) -> list[int]:
    """Pids whose command line names this run's output folder."""
    pids = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if str(out).encode() in (p / "cmdline").read_bytes():
                    pids.append(int(p.name))
            except OSError:
                pass
    return pids


def _kill_stamp(trace: Path) -> int | None:
    for line in trace.read_text().splitlines():
        m = re.match(r"([\d.]+) kill\(\d+, SIGKILL", line)
        if m:
            return int(float(m.group(1)) * 1e9) - _REAL_MINUS_MONO
    return None


def one(root: Path, clock: str, case: str, i: int) -> dict:
    """One run of one case; returns its findings."""
    out = root / f"{clock}-{case}-{i}"
    cmd = ["rig", "run", *ARGS[clock], "--out", str(out)]
    trace = root / f"{clock}-{case}-{i}.strace"
    full = {"tkill": ["strace", "-e", "trace=kill", "-ttt", "-o", str(trace),
                      "timeout", "-s", "KILL", "3", *cmd],
            "term": ["timeout", "--preserve-status", "3.5", *cmd],
            "group": cmd}[case]
    shm0 = set(os.listdir("/dev/shm"))
    p = subprocess.Popen(full, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         start_new_session=True)
    kill_ns = None
    if case == "group":
        time.sleep(3.0)
        kill_ns = time.monotonic_ns()
        os.killpg(p.pid, signal.SIGKILL)
    so, se = p.communicate(timeout=60)
    time.sleep(2.0)
    r: dict = {"clock": clock, "case": case, "i": i, "rc": p.returncode,
               "left": rig_processes(out), "shm_new": sorted(set(os.listdir("/dev/shm")) - shm0),
               "traceback": b"Traceback" in so + se, "zero_ms": None}
    if case == "tkill":
        kill_ns = _kill_stamp(trace)
    stop = out / "servo_stop.json"
    if stop.exists() and kill_ns is not None:
        zero = json.loads(stop.read_text()).get("zero_torque_ns")
        r["zero_ms"] = (zero - kill_ns) / 1e6 if zero else None
    log = out / "run.mcap"
    log = log if log.exists() else part_path(log)
    try:
        channels = read_channels(log)
        r.update(log=log.name, finished=is_finished(log),
                 tick_batches=len(channels.get("/servo/tick", [])))
    except (OSError, ValueError) as e:
        r.update(log=f"unreadable: {e}", finished=False, tick_batches=0)
    shutil.rmtree(out, ignore_errors=True)
    return r


def summary(rows: list[dict]) -> list[str]:
    by: dict[tuple, list[dict]] = defaultdict(list)
    for r in rows:
        by[(r["clock"], r["case"])].append(r)
    lines = []
    for (clock, case), rs in by.items():
        z = [r["zero_ms"] for r in rs if r["zero_ms"] is not None]
        zero = f"kill to zero torque {min(z):.2f}-{max(z):.2f} ms, " if z else ""
        lines.append(
            f"{clock} {case}: {len(rs)} runs, exit {sorted({r['rc'] for r in rs})}, "
            f"{zero}processes left in {sum(bool(r['left']) for r in rs)}, "
            f"segments left in {sum(bool(r['shm_new']) for r in rs)}, "
            f"tracebacks {sum(r['traceback'] for r in rs)}, "
            f"finished logs {sum(r['finished'] for r in rs)}, "
            f"servo tick batches {min(r['tick_batches'] for r in rs)}-"
            f"{max(r['tick_batches'] for r in rs)}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("n", nargs="?", type=int, default=10)
    ap.add_argument("--cases", default="tkill,group,term")
    ap.add_argument("--clocks", default="virtual,wall")
    a = ap.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory(prefix="kill_battery") as tmp:
        for i in range(a.n):
            for clock in a.clocks.split(","):
                for case in a.cases.split(","):
                    rows.append(one(Path(tmp), clock, case, i))
                    print(json.dumps(rows[-1]), flush=True)
    print("\n".join(summary(rows)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
