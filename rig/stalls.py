"""Where a wall-clock run's stalls come from: what the machine gave the rig while it ran.

A processor's stalls (shared/pacing.py Stalls: runs of wake-ups later than
wall.stall_threshold_s) say that it got no core when it was due, not why. The kernel says
why, in figures read at the start instant and again once every processor has finished:
- the machine: the hypervisor's stolen time (/proc/stat's steal column: the VM's cores
  were not running at all; 0 on bare metal), what other programs took of the cores
  (rig.scheduling.OtherLoad), what the launcher itself took (the recorder's decoding and
  the MCAP writer's compression) and what the four processors took, each as a share of
  the cores' time;
- each processor: how long it waited on a run queue, ready but without a core
  (/proc/PID/schedstat), how often the scheduler took its core from it (involuntary
  context switches) and its page faults (a major one reads the disk).

The wall bench calls a contact whose run held a stall longer than a servo period
unreliable (`flag` gives its stalls), and says so beside every comparison it enters
(rig/bench.py)."""

from __future__ import annotations

import os
from collections.abc import Mapping

from rig.scheduling import OtherLoad


def cpu_times(path: str = "/proc/stat") -> tuple[int, int] | None:
    """(all the cores' time, the stolen part of it), in clock ticks since boot; None where
    the file does not say."""
    try:
        with open(path) as f:
            cpu = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    steal = cpu[7] if len(cpu) > 7 else 0
    return sum(cpu[:8]), steal  # guest time is counted in user time already


def stolen_share(before: tuple[int, int] | None, after: tuple[int, int] | None
                 ) -> float | None:
    """The hypervisor's share of the cores' time between two cpu_times()."""
    if before is None or after is None or after[0] <= before[0]:
        return None
    return max(0.0, (after[1] - before[1]) / (after[0] - before[0]))


def process_times(pid: int | str, proc: str = "/proc") -> dict[str, int] | None:
    """A process's counters since it started: run-queue wait (ns), involuntary context
    switches, minor and major page faults, CPU (clock ticks). None if it is gone."""
    try:
        with open(f"{proc}/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        with open(f"{proc}/{pid}/status") as f:
            status = dict(line.split(":", 1) for line in f if ":" in line)
        wait_ns = 0
        try:
            with open(f"{proc}/{pid}/schedstat") as f:
                wait_ns = int(f.read().split()[1])
        except (OSError, IndexError, ValueError):  # a kernel without schedstats
            wait_ns = 0
        return {"wait_ns": wait_ns,
                "involuntary": int(status.get("nonvoluntary_ctxt_switches", "0")),
                "minflt": int(fields[7]), "majflt": int(fields[9]),
                "cpu_ticks": int(fields[11]) + int(fields[12])}
    except (OSError, ValueError, IndexError):
        return None


def policy(pid: int) -> str | None:
    """How the kernel schedules a process: "fifo P" (SCHED_FIFO at priority P, the wall
    clock's processors where the user may, wall.realtime_priority) or "normal, nice N";
    None if it is gone."""
    try:
        if os.sched_getscheduler(pid) == os.SCHED_FIFO:
            return f"fifo {os.sched_getparam(pid).sched_priority}"
        return f"normal, nice {os.getpriority(os.PRIO_PROCESS, pid)}"
    except (OSError, AttributeError):
        return None


class Watch:
    """The machine and the processors from the start instant (made) to the end of the
    run (end())."""

    def __init__(self, pids: Mapping[str, int]) -> None:
        self.pids = dict(pids)
        self._load = OtherLoad(self.pids.values())  # they run already
        self._cpu = cpu_times()
        self._self = process_times("self")
        self._procs = {p: process_times(pid) for p, pid in self.pids.items()}
        self._policy = {p: policy(pid) for p, pid in self.pids.items()}

    def end(self) -> tuple[dict, dict[str, dict]]:
        """({stolen_share, others_share, recorder_share, rig_share}, {processor:
        {run_queue_wait_s, involuntary_switches, minor_faults, major_faults, policy}}) over
        the run (policy as at the start instant); a figure /proc did not give is None."""
        cpu = cpu_times()
        me = process_times("self")
        now = {p: process_times(pid) for p, pid in self.pids.items()}
        machine = {"stolen_share": stolen_share(self._cpu, cpu),
                   "others_share": self._load.share(self.pids.values()),
                   "recorder_share": None, "rig_share": None}
        if cpu is not None and self._cpu is not None and cpu[0] > self._cpu[0]:
            span = cpu[0] - self._cpu[0]
            if me and self._self:
                machine["recorder_share"] = (me["cpu_ticks"] - self._self["cpu_ticks"]) / span
            if all(now.values()) and all(self._procs.values()):
                machine["rig_share"] = sum(now[p]["cpu_ticks"] - self._procs[p]["cpu_ticks"]
                                           for p in now) / span
        kernel = {}
        for p in self.pids:
            a, b = self._procs.get(p), now[p]
            kernel[p] = None if a is None or b is None else {
                "run_queue_wait_s": (b["wait_ns"] - a["wait_ns"]) * 1e-9,
                "involuntary_switches": b["involuntary"] - a["involuntary"],
                "minor_faults": b["minflt"] - a["minflt"],
                "major_faults": b["majflt"] - a["majflt"], "policy": self._policy.get(p)}
        return machine, kernel


def per_processor(timing: Mapping[str, dict], kernel: Mapping[str, dict | None]
                  ) -> dict[str, dict]:
    """summary.json's stalls: each processor's {count, longest_s, total_s} (its pacer's)
    and what the kernel says of it over the run."""
    out = {}
    for p in (*kernel, *(q for q in timing if q not in kernel)):  # the launcher's order
        t = timing.get(p) or {}
        if t.get("stalls") is not None:
            out[p] = {**t["stalls"], **(kernel.get(p) or {})}
    return out


def flag(summary: Mapping) -> dict | None:
    """A wall-clock run's stalls over its threshold, for the bench: {stalls: n (all
    processors), longest_s, stolen_share, others_share}; None for a run without a stall
    (or not under the wall clock)."""
    stalls = summary.get("stalls") or {}
    n = sum(s["count"] for s in stalls.values())
    if n == 0:
        return None
    machine = summary.get("machine") or {}
    return {"stalls": n, "longest_s": max(s["longest_s"] for s in stalls.values()),
            "stolen_share": machine.get("stolen_share"),
            "others_share": machine.get("others_share")}

