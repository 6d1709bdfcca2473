"""The host process: downloads the trajectory table into the servo board, then binds
HostStage to the force and servo boards.

Virtual clock, per tick k: wait for the DSP's records up to t_k+1, forward them, publish
the field writes landed by t_k+1.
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
from shared.pacing import Aborted
from shared.process import WAIT_S, Peer, RunSpec
from shared.records import FORCE_FIELD, to_ns

_NO_WRITES = np.zeros(0, FORCE_FIELD)


def main(spec: RunSpec, table: dict) -> None:
    peer = Peer(spec, "host")
    with peer.supervised():
        peer.writer("servo.table").write(table_to_rows(table))  # the download, before time
        peer.writer("clock.table_rows").write(np.int64(table["phase"].size))  # starts
        peer.writer("command.force_dsp").send(force_dsp_setup(spec.cfg))  # how to sample
        spec.bells["force_dsp"].ring()
        stage = HostStage(spec.cfg, peer.sink)
        records = peer.reader("force.records")
        executive = Executive(peer)
        field = peer.writer("servo.field")
        start = peer.ready()
        executive.start(start)
        peer.on_wait = executive.check
        out = _Field(field, Injector(spec.cfg, "host", peer.sink), executive,
                     2.0 * spec.cfg["force_dsp"]["safety_limit_N"])
        timing = _run_wall(spec, peer, stage, out, records, start) if peer.wall else \
            _run_virtual(spec, peer, stage, out, records)
        peer.finish(timing)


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


def _run_virtual(spec: RunSpec, peer: Peer, stage: HostStage, out: _Field, ring: Ring
                 ) -> None:
    records = RingReader(ring)
    for k in range(spec.n_ticks):
        peer.await_tick(k)  # the DSP's records to t_k+1
        recs = records.read_in_place()  # the DSP writes again only after my hand-off
        if records.lost:
            raise RuntimeError(f"host: lost {records.lost} force records by tick {k} "
                               "(ring overrun)")
        out.write((k + 1) * stage.T, stage.step(k, recs), look=False)
        peer.hand_off(k)
        out.executive.check()
        peer.beat()


def _run_wall(spec: RunSpec, peer: Peer, stage: HostStage, out: _Field, ring: Ring,
              start: int) -> dict:
    records = RingReader(ring)
    pacer = peer.pacer(start)
    poll = stage.core.poll_ns
    forward = stage.core.forward_ns
    T = to_ns(spec.cfg["servo"]["period_s"])
    end = spec.n_ticks * T
    heard = time.monotonic()  # when a record last came (nothing may wait unbounded)
    while True:
        now = pacer.now()
        recs = records.read()  # a lost record here is counted, not fatal: real time
        if recs.size:
            t_poll = -(-int(recs["publish_ns"][-1]) // poll) * poll  # the poll that finds them
            pacer.sleep_until(t_poll, record=False)
            writes = stage.forward(recs, clock=lambda t=t_poll: pacer.due(t + forward))
            out.write(t_poll, writes)
            pacer.finished(t_poll + poll)
            heard = time.monotonic()
        elif now >= end and peer.watermark("force_dsp") >= spec.n_ticks:
            break  # the DSP's last record is out and read
        else:
            if peer.aborted():
                raise Aborted
            if time.monotonic() - heard > WAIT_S:
                raise TimeoutError(f"host: no force record for {WAIT_S:g} s")
            peer.bell.wait(min(0.002, max(1e-4, (end - now) * 1e-9)))
            out.write(now, _NO_WRITES)  # injections and the executive, between records
        peer.keep_alive(now)
    # every record the DSP wrote is read, lost (and counted) or still in the ring
    return {**pacer.report(), "lost_records": records.lost, "records_read": records.read_count,
            "records_left": records.ring.written - records.next}
