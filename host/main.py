"""The host process: downloads the trajectory table into the servo board, then binds
HostStage to the force and servo boards.

Virtual clock, per tick k: wait for the DSP's records up to t_k+1, forward them, publish
the field writes landed by t_k+1.
Wall clock: the host polls the force DPRAM every host.poll_period_s. Rather than wake
10,000 times a second to find nothing, it sleeps on the doorbell the DSP rings with each
record and then waits for the poll instant that would have found it: the same forwarding
times as a free-running poll loop, without its cost to the two cores."""

from __future__ import annotations

import numpy as np

from host.stage import HostStage
from shared.boards import table_to_rows
from shared.commands import force_dsp_setup
from shared.dpram import RingReader
from shared.process import Peer, RunSpec
from shared.records import to_ns


def main(spec: RunSpec, table: dict) -> None:
    peer = Peer(spec, "host")
    servo = peer.boards["servo"]
    servo.table.write(table_to_rows(table))  # the download, before time starts
    peer.clock.table_rows.write(np.int64(table["phase"].size))
    peer.boards["command"].force_dsp.send(force_dsp_setup(spec.cfg))  # how to sample
    spec.bells["force_dsp"].ring()
    stage = HostStage(spec.cfg, peer.sink)
    start = peer.ready()
    timing = _run_wall(spec, peer, stage, start) if peer.wall else _run_virtual(spec, peer,
                                                                               stage)
    peer.finish(timing)


def _run_virtual(spec: RunSpec, peer: Peer, stage: HostStage) -> None:
    force, servo = peer.boards["force"], peer.boards["servo"]
    records = RingReader(force.records)
    peer.publish(0, "servo_dsp")
    for k in range(spec.n_ticks):
        # the DSP's records to t_k+1; it is computing once the plant is at t_k+1
        peer.wait("force_dsp", k, lambda k=k: peer.watermark("plant") > k + 1)
        recs = records.read()
        if records.lost:
            raise RuntimeError(f"host: lost {records.lost} force records")
        writes = stage.step(k, recs)
        if writes.size:
            servo.field.write(writes)
        peer.publish(k + 1, "servo_dsp", "plant")
        peer.beat()


def _run_wall(spec: RunSpec, peer: Peer, stage: HostStage, start: int) -> dict:
    force, servo = peer.boards["force"], peer.boards["servo"]
    records = RingReader(force.records)
    pacer = peer.pacer(start)
    poll = stage.core.poll_ns
    forward = stage.core.forward_ns
    T = to_ns(spec.cfg["servo"]["period_s"])
    end = spec.n_ticks * T
    while True:
        now = pacer.now()
        recs = records.read()  # a lost record here is counted, not fatal: real time
        if recs.size:
            t_poll = -(-int(recs["publish_ns"][-1]) // poll) * poll  # the poll that finds them
            pacer.sleep_until(t_poll, record=False)
            writes = stage.forward(recs, clock=lambda t=t_poll: pacer.due(t + forward))
            if writes.size:
                servo.field.write(writes)  # sync: the ring's head moves after the slot is whole
            pacer.finished(t_poll + poll)
        elif now >= end:
            break
        else:
            peer.bell.wait(min(0.002, max(1e-4, (end - now) * 1e-9)))
        peer.keep_alive(now)
    return {**pacer.report(), "lost_records": records.lost}
