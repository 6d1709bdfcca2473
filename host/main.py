"""The host process: downloads the trajectory table into the servo board, then binds
HostStage to the force and servo boards (the lifecycle and its drivers:
shared/lifecycle.py).

Virtual clock, per tick k: the DSP's records up to t_k+1 in, forward them, the field
writes landed by t_k+1 out.
Wall clock: the host polls the force DPRAM every host.poll_period_s. Rather than wake
10,000 times a second to find nothing, it sleeps on the doorbell the DSP rings with each
record and then waits for the poll instant that would have found it: the same forwarding
times as a free-running poll loop, without its cost to the two cores.

The executive (host.executive) watches the DSPs and drives the servo's e-stop line once a
tick and while the host waits. Injected faults (shared/inject.py) corrupt the field
writes: nan a write's force, overrange a force far over the sensor's safety limit, flood
the field ring; host:estop commands the servo's emergency stop."""

from __future__ import annotations

import time

import numpy as np

from host.executive import Executive
from host.stage import HostStage
from shared.boards import table_to_rows
from shared.commands import force_dsp_setup
from shared.dpram import Ring, RingReader
from shared.inject import InjectedOutput, Injector
from shared.lifecycle import Processor, run
from shared.pacing import Aborted
from shared.process import WAIT_S, Peer, RunSpec
from shared.records import FORCE_FIELD

_NO_WRITES = np.zeros(0, FORCE_FIELD)


def main(spec: RunSpec, table: dict) -> None:
    run(spec, Host(spec, table))


class Host(Processor):
    name = "host"
    wall_wake_counts = False  # its writes' landing times count, not its wake-ups

    def __init__(self, spec: RunSpec, table: dict) -> None:
        super().__init__(spec)
        self.table = table

    def configure(self, peer: Peer) -> None:
        spec, table = self.spec, self.table
        peer.writer("servo.table").write(table_to_rows(table))  # the download, before time
        peer.writer("clock.table_rows").write(np.int64(table["phase"].size))  # starts
        peer.writer("command.force_dsp").send(force_dsp_setup(spec.cfg))  # how to sample
        spec.bells["force_dsp"].ring()
        self.stage = HostStage(spec.cfg, peer.sink)
        self.records = RingReader(peer.reader("force.records"))
        self.executive = Executive(peer)
        self.out = _Field(peer.writer("servo.field"), Injector(spec.cfg, "host", peer.sink),
                          self.executive, 2.0 * spec.cfg.force_dsp.safety_limit_N)
        self.T = self.stage.T

    def started(self, start_ns: int) -> None:
        self.executive.start(start_ns)
        self.peer.on_wait = self.executive.check

    def read(self, k: int, bus: dict) -> None:
        """The DSP's records to t_k+1, in place (the DSP writes again only after my
        hand-off)."""
        records = self.records
        bus["force.records"] = records.read_in_place()
        if records.lost:
            raise RuntimeError(f"host: lost {records.lost} force records by tick {k} "
                               "(ring overrun)")

    def write(self, k: int, bus: dict) -> None:
        if k >= 0:  # the executive looks round after the hand-off, off the critical path
            self.out.write((k + 1) * self.T, bus["servo.field"], look=False)

    def after(self, k: int) -> None:
        self.executive.check()

    def wall_start(self, peer: Peer, start_ns: int) -> None:
        self.poll = self.stage.core.poll_ns
        self.forward = self.stage.core.forward_ns
        self.end = self.spec.n_ticks * self.T
        self.heard = time.monotonic()  # when a record last came (nothing waits unbounded)
        self.pending = _NO_WRITES

    def due(self) -> int | None:
        """The poll instant that finds the next records the DSP published: until some
        come, sleep on the doorbell the DSP rings (looking round between them); None once
        the DSP's last record is out and read."""
        peer, pacer = self.peer, self.pacer
        records = self.records
        while True:
            now = pacer.now()
            recs = records.read()  # a lost record here is counted, not fatal: real time
            if recs.size:
                self.pending = recs
                return -(-int(recs["publish_ns"][-1]) // self.poll) * self.poll
            if now >= self.end and peer.watermark("force_dsp") >= self.spec.n_ticks:
                return None  # the DSP's last record is out and read
            if peer.aborted():
                raise Aborted
            if time.monotonic() - self.heard > WAIT_S:
                raise TimeoutError(f"host: no force record for {WAIT_S:g} s")
            peer.bell.wait(min(0.002, max(1e-4, (self.end - now) * 1e-9)))
            self.out.write(now, _NO_WRITES)  # injections and the executive, between records
            peer.keep_alive(now)

    def work(self, t_poll: int) -> int:
        """Forward what the poll at t_poll found; the deadline is the next poll."""
        pacer = self.pacer
        writes = self.stage.forward(self.pending,
                                    clock=lambda t=t_poll: pacer.due(t + self.forward))
        self.out.write(t_poll, writes)
        self.heard = time.monotonic()
        return t_poll + self.poll

    def report(self) -> tuple[dict, dict | None, str | None]:
        if not self.peer.wall:
            return {}, None, None
        # every record the DSP wrote is read, lost (and counted) or still in the ring
        r = self.records
        return ({"lost_records": r.lost, "records_read": r.read_count,
                 "records_left": r.ring.written - r.next}, None, None)


class _Field:
    """The servo DPRAM's force field as the host writes it: injected faults corrupt
    writes, and the executive looks round at every write."""

    def __init__(self, ring: Ring, injector: Injector, executive: Executive,
                 overrange_n: float) -> None:
        self.out = InjectedOutput(ring, injector, "force", overrange_n)
        self.executive = executive

    def write(self, t_ns: int, writes: np.ndarray, look: bool = True) -> None:
        """look: let the executive look round first (the lock-step host does that after
        its hand-off instead, off the chain's critical path)."""
        if look:
            self.executive.check()
        if "estop" in self.out.write(t_ns, writes):
            self.executive.estop()
