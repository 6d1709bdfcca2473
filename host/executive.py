"""The host's run-time executive while the run goes on: it watches the two DSPs'
heartbeats and drives the servo DSP's emergency-stop line, as the real host's monitor
did over the VME bus.

A DSP whose heartbeat stands still for run.dsp_watchdog_s (it beats while it waits for a
peer, so only a processor that has really stopped goes quiet) and that the kernel shows
hung (shared/process.py SilenceJudge: stopped for that long, asleep without beating,
spinning, or gone; not merely runnable and starved of a core) gets the servo e-stopped
(a hung force DSP leaves the servo's force field stale; a hung servo cannot be helped
from here) and is named to the launcher through the clock board's silent_dsp register.
The operator's e-stop (Ctrl-C on the launcher: clock.estop_request) and an injected
host:estop reach the servo the same way."""

from __future__ import annotations

import time

import numpy as np

from shared.boards import PROCESSORS
from shared.process import Peer, SilenceJudge

WATCHED = ("force_dsp", "servo_dsp")


class Executive:
    def __init__(self, peer: Peer) -> None:
        """Its handles, asked for at start-up."""
        self.estop_line = peer.writer("servo.estop")
        self.estop_request = peer.reader("clock.estop_request")
        self.silent_line = peer.writer("clock.silent_dsp")
        self.limit_s = peer.spec.cfg.run.dsp_watchdog_s
        self._hb = {p: peer.reader(f"clock.hb_{p}") for p in WATCHED}
        self._pid = {p: peer.reader(f"clock.pid_{p}") for p in WATCHED}
        self.judge = SilenceJudge(self.limit_s)
        self.why: str | None = None
        self.estopped = False
        self.silent: str | None = None
        self.start(0)

    def start(self, start_ns: int) -> None:
        """Time starts at start_ns (the DSPs sleep until then: wall.start_delay_s)."""
        self.start_ns = start_ns
        now = time.monotonic()
        self._seen = {p: (self._hb[p].get(), now) for p in WATCHED}
        self._looked = now

    def estop(self) -> None:
        """Raise the servo's emergency-stop line (it trips at its next tick)."""
        if not self.estopped:
            self.estop_line.write(np.int64(1))  # sync: the servo reads it at each tick
            self.estopped = True

    def check(self) -> None:
        """Once a tick, and while waiting for a peer."""
        if self.estop_request.get():
            self.estop()
        if self.silent is not None:
            return
        now = time.monotonic()
        if now - self._looked > self.limit_s / 2 or time.monotonic_ns() < self.start_ns:
            # the host itself was away (descheduled, or an injected delay), or time has not
            # started: what it did not watch it cannot call silent; count again from now
            self._seen = {p: (self._hb[p].get(), now) for p in WATCHED}
            for p in WATCHED:
                self.judge.beat(self._pid[p].get())
        self._looked = now
        for p in WATCHED:
            beat = self._hb[p].get()
            if beat != self._seen[p][0]:
                self._seen[p] = (beat, now)
                self.judge.beat(self._pid[p].get())
            elif (why := self.judge.verdict(self._pid[p].get(), now - self._seen[p][1], now)):
                self.silent, self.why = p, why
                self.estop()
                # sync: the launcher's watchdog reads it and names p
                self.silent_line.write(np.int64(PROCESSORS.index(p) + 1))
                return
