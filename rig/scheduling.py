"""The launcher's own threads out of the processors' way while a rig runs.

The launcher records: it decodes the telemetry mailboxes and its writer thread compresses
MCAP chunks (a 1 MiB chunk was several milliseconds of zstd in one go; with LZ4 about 1.4
ms). At the normal policy that work takes a core the lock-step chain needs: Linux's EEVDF
scheduler lets a thread that got a core run out its slice, so a processor whose input has
just come sits behind it for up to a few milliseconds, and the whole chain waits
(`scripts.tick_trace` showed these stalls, and perf sched put the writer thread on the
core). SCHED_IDLE threads only get a core nothing else wants, and any processor that wakes
preempts them; the telemetry mailboxes hold the backlog meanwhile, and a producer that
finds its mailbox full waits for room, which frees a core.

Meanwhile the processors are pinned to alternate cores in the order of the tick's chain:
a producer and the consumer polling for it never share a core, and each core's caches
serve two processors, not four (2.4 % off the default virtual run).

The death watch keeps the normal policy: it must raise the abort the moment a processor
dies.

Only on an otherwise idle machine: an idle-class thread gets almost nothing while other
programs keep the cores busy, and then the mailboxes fill and the rig waits for its own
recorder. Measured with two busy loops running beside the default run: 35.8 s with the
launcher idle-class against 16.3 s at the normal policy. So the launcher measures what
other programs took of the cores during its start-up (OtherLoad) and steps aside only when
that was little, and it looks again every LOOK_S while the rig runs and comes back to the
normal policy for the rest of the run if others have started to take the cores.

The same looks set the lock-step waits' policy (`clock.contended`, read at every wait,
shared/process.py Peer.wait): on a machine others load, a wait sleeps on its doorbell at
once instead of polling for a producer that computes. Polling needs two cores, one for
the producer and one for the poller; where other programs keep a core busy the poller
takes the core the producer needs, and the chain goes at the pace of the scheduler's
slices (default run with two busy loops beside it: 9-16 s polling, 1.4-1.5 s sleeping,
docs/rig.md). A sleeper that is rung has slept, so it wakes ahead of a busy loop.

Linux lets a thread leave SCHED_IDLE only with CAP_SYS_NICE or an RLIMIT_NICE that allows
its nice value, so where that is missing nothing is changed (a later run in this process,
and the processors it forks, would inherit the idle policy otherwise)."""

from __future__ import annotations

import contextlib
import os
import resource
import threading
import time
from collections.abc import Iterable

from shared.dpram import Register

# Others may take this share of the machine's cores during start-up and the launcher
# still steps aside (the rig's own start-up, forking and loading, is not counted).
QUIET_SHARE = 0.15
# How often the launcher looks again at what others take of the cores during a run.
LOOK_S = 0.5


def can_leave_idle_policy() -> bool:
    """Whether this process may go back from SCHED_IDLE to SCHED_OTHER afterwards."""
    if not hasattr(os, "SCHED_IDLE"):
        return False
    if os.geteuid() == 0:
        return True
    soft, _ = resource.getrlimit(resource.RLIMIT_NICE)
    nice = os.getpriority(os.PRIO_PROCESS, 0)
    return soft == resource.RLIM_INFINITY or 20 - nice <= soft


class OtherLoad:
    """How much of the machine's CPU time other programs took since it was made: all the
    cores' busy time (/proc/stat) less this process's and the given processes' own
    (/proc/PID/stat), as a share of the cores' time. None where /proc does not say.

    running: the rig's processes that already run when it is made (the looks during a
    run): only what they take from then on is the rig's, not their whole CPU time so far,
    which after a second of the run outweighed anything others took and hid them."""

    def __init__(self, running: Iterable[int | None] = ()) -> None:
        self._t0 = self._machine()
        self._own0 = self._own(running)

    @staticmethod
    def _machine() -> tuple[int, int] | None:
        try:
            with open("/proc/stat") as f:
                cpu = [int(x) for x in f.readline().split()[1:]]
        except (OSError, ValueError):
            return None
        # busy: user, nice, system, irq, softirq; not idle or iowait, and not steal (the
        # hypervisor running other machines: no program here takes a core from the rig,
        # and the idle-class recorder still gets every idle one)
        idle = cpu[3] + (cpu[4] if len(cpu) > 4 else 0)
        steal = cpu[7] if len(cpu) > 7 else 0
        return sum(cpu[:8]) - idle - steal, sum(cpu[:8])

    @staticmethod
    def _own(pids: Iterable[int | None]) -> int:
        total = 0
        for pid in ("self", *pids):
            if pid is None:
                continue
            try:
                with open(f"/proc/{pid}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
                total += int(fields[11]) + int(fields[12])  # utime, stime (ticks)
            except (OSError, ValueError, IndexError):
                pass
        return total

    def share(self, children: Iterable[int | None] = ()) -> float | None:
        """Others' share of the cores since this was made; children: the rig's processes,
        those started meanwhile (their whole CPU time is ours, not others') and those given
        as running when it was made."""
        t1 = self._machine()
        if self._t0 is None or t1 is None or t1[1] <= self._t0[1]:
            return None
        busy = (t1[0] - self._t0[0]) - (self._own(children) - self._own0)
        return max(0.0, busy / (t1[1] - self._t0[1]))


def quiet(share: float | None) -> bool:
    """Whether others left the machine idle enough for the launcher to step aside."""
    return share is not None and share < QUIET_SHARE


class Background:
    """SCHED_IDLE for the calling thread and the given ones while a `with` block runs, then
    SCHED_OTHER again. `active` says whether it was done (not where it could not be
    undone, or when asked not to); back_to_normal() ends it early."""

    def __init__(self, *threads: threading.Thread | None, enabled: bool = True,
                 children: Iterable[int | None] = (), chain: Iterable[int] = (),
                 native: Iterable[int] = (), contended: Register | None = None) -> None:
        # native: ids of threads Python did not start (the live view's server)
        self.tids = [threading.get_native_id()] + [t.native_id for t in threads
                                                   if t is not None and t.native_id is not None]
        self.tids += list(native)
        self.enabled = enabled
        self.children = list(children)
        self.chain = list(chain)
        self.contended = contended  # where the lock-step waits read their policy
        self._changed: list[int] = []
        self._pinned: list[int] = []

    @property
    def active(self) -> bool:
        return bool(self._changed)

    def __enter__(self) -> Background:
        if self.enabled and can_leave_idle_policy():
            for tid in self.tids:
                try:
                    os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
                    self._changed.append(tid)
                except OSError:  # the thread ended, or a sandbox forbids it
                    pass
        if self._changed:
            self._pin()
        self._load = OtherLoad(self.children)
        self._look_at = time.monotonic() + LOOK_S
        return self

    def tick(self) -> None:
        """Once a pass of the caller's loop: every LOOK_S, whether other programs took
        more than QUIET_SHARE of the cores since the last look. If they did, back to the
        normal policy for the rest of the run; either way the lock-step waits are told
        (`contended`: sleep at once, or poll while the producer computes)."""
        if time.monotonic() < self._look_at:
            return
        busy = not quiet(self._load.share(self.children))
        if self.contended is not None:
            self.contended.put(int(busy))
        if busy and self._changed:
            self.back_to_normal()
        self._load = OtherLoad(self.children)
        self._look_at = time.monotonic() + LOOK_S

    def _pin(self) -> None:
        """The processors of the chain (pids in hand-off order) on alternate cores, so a
        producer and the consumer polling for it never share one, and each core's cache
        serves two processors, not four."""
        try:
            cpus = sorted(os.sched_getaffinity(0))
        except OSError:
            return
        if len(cpus) < 2:
            return
        ways = len(self.chain) if len(cpus) >= len(self.chain) else 2
        for i, pid in enumerate(self.chain):
            try:
                os.sched_setaffinity(pid, {cpus[i % ways]})
                self._pinned.append(pid)
            except OSError:
                pass
        self._cpus = set(cpus)

    def back_to_normal(self) -> None:
        for tid in self._changed:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        self._changed = []
        for pid in self._pinned:  # free to move again: others want the cores now
            with contextlib.suppress(OSError):
                os.sched_setaffinity(pid, self._cpus)
        self._pinned = []

    def __exit__(self, *exc: object) -> None:
        self.back_to_normal()
