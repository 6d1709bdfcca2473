"""The wall clock's timing policy: a processor's periodic work paced on absolute deadlines
of CLOCK_MONOTONIC (one clock for every process on the machine), never "sleep(period)",
so a late wake-up does not push every later period back. Each wake-up's lateness and
each overrun (work of one period not done by the next deadline) is counted, as the real
DSPs' watchdogs would.

Rig time t is nanoseconds since the start instant the launcher writes once every process
is attached and ready."""

from __future__ import annotations

import ctypes
import time

import numpy as np

# Sleep this close to a deadline, then spin: the kernel's wake-up after a sleep is tens
# of microseconds late even with a tight timer slack, and a short spin costs little.
SPIN_NS = 20_000
# Longest single sleep, so an abort is seen promptly: the servo, asleep between ticks,
# must see the launcher's abort and send its zero torque within two periods of a fault.
_NAP_S = 0.001
_PR_SET_TIMERSLACK = 29
# A wake-up later than this is part of a stall (wall.stall_threshold_s sets it per run).
STALL_NS = 1_000_000


def tighten_timer_slack(ns: int = 1_000) -> bool:
    """Ask Linux to wake this process within ns of a timer (the default slack of 50 us
    would be a fifth of the force DSP's 4 kHz period). False where it is not available."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


class Aborted(SystemExit):
    """The launcher raised the abort flag (a peer died, hung or tripped a safe stop, or
    the operator pressed Ctrl-C): stop now. Exit status 3, an orderly stop, not a fault."""

    def __init__(self) -> None:
        super().__init__(3)


class Pacer:
    """One process's deadlines: sleep_until() a deadline, then finished() when that
    period's work is done (a miss if the next deadline has already passed)."""

    def __init__(self, start_ns: int, spin_ns: int = SPIN_NS, capacity: int = 1 << 18,
                 aborted=lambda: False, stall_ns: int = STALL_NS) -> None:  # noqa: ANN001
        self.start_ns = start_ns
        self.spin_ns = spin_ns
        self.max_late = 0
        self._late = np.zeros(capacity, np.int64)
        self._n = 0
        self.wakeups = 0
        self.misses = 0
        self._aborted = aborted
        self.stalls = Stalls(stall_ns)

    def now(self) -> int:
        """Rig time, ns."""
        return time.monotonic_ns() - self.start_ns

    def sleep_until(self, t_ns: int, record: bool = True) -> int:
        """Block until rig time t_ns; returns how late this wake-up was (ns, >= 0), and
        counts it in the lateness figures if record. Raises Aborted if the launcher
        aborts while waiting."""
        target = self.start_ns + t_ns
        while True:
            left = target - time.monotonic_ns()
            if left <= self.spin_ns:
                break
            if self._aborted():
                raise Aborted
            time.sleep(min(_NAP_S, (left - self.spin_ns) * 1e-9))
        while time.monotonic_ns() < target:  # the last few microseconds
            pass
        late = time.monotonic_ns() - target
        if record:
            self._record(late)
        return late

    def due(self, t_ns: int) -> int:
        """An output due at rig time t_ns: wait for it if early, and count how late it
        is; returns the rig time it leaves."""
        self.sleep_until(t_ns)
        return self.now()

    def _record(self, late: int) -> None:
        self.max_late = max(self.max_late, late)
        if late > self.stalls.threshold_ns or self.stalls.peak_ns:
            self.stalls.add(late)
        if self._n == self._late.size:  # keep a bounded, evenly thinned history
            self._late[: self._n // 2] = self._late[: self._n : 2]
            self._n //= 2
        self._late[self._n] = late
        self._n += 1
        self.wakeups += 1

    def finished(self, next_deadline_ns: int) -> bool:
        """This period's work is done; True (and counted) if it overran next_deadline_ns."""
        if self.now() > next_deadline_ns:
            self.misses += 1
            return True
        return False

    def missed(self) -> None:
        """A period skipped outright (too late to be worth doing) is a missed deadline."""
        self.misses += 1

    def report(self) -> dict:
        """{"lateness_s": {p50, p99, max}, "deadline_misses": n, "wakeups": n,
        "stalls": Stalls.report()}."""
        late = self._late[: self._n] * 1e-9
        stats = ({"p50": float(np.percentile(late, 50)), "p99": float(np.percentile(late, 99)),
                  "max": self.max_late * 1e-9} if late.size else None)
        return {"lateness_s": stats, "deadline_misses": self.misses, "wakeups": self.wakeups,
                "stalls": self.stalls.report()}


class Stalls:
    """The stretches in which a processor got no core when it was due: a run of
    consecutive wake-ups later than threshold_ns is one stall, as long as the latest of
    them (the first wake-up after a stall is the latest; those that catch up after it
    are late by less). Counted as the wake-ups come, so no history is needed
    (the lateness history is thinned on long runs)."""

    def __init__(self, threshold_ns: int = 0) -> None:
        self.threshold_ns = threshold_ns
        self.count = 0
        self.longest_ns = 0
        self.total_ns = 0
        self.peak_ns = 0  # the open stall's latest wake-up so far; 0: none open

    def add(self, late_ns: int) -> None:
        """One wake-up's lateness (Pacer calls it only in or into a stall)."""
        if late_ns > self.threshold_ns:
            self.peak_ns = max(self.peak_ns, late_ns)
        elif self.peak_ns:
            self._close()

    def _close(self) -> None:
        self.count += 1
        self.longest_ns = max(self.longest_ns, self.peak_ns)
        self.total_ns += self.peak_ns
        self.peak_ns = 0

    def report(self) -> dict:
        """{count, longest_s, total_s} (an open stall counted as it stands)."""
        if self.peak_ns:
            self._close()
        return {"count": self.count, "longest_s": self.longest_ns * 1e-9,
                "total_s": self.total_ns * 1e-9}
