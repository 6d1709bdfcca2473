"""The host process: downloads the trajectory table into the servo board, then binds
HostStage to the force and servo boards under the virtual clock. Per tick k: wait for the
DSP's records up to t_k+1, forward them, publish the field writes landed by t_k+1."""

from __future__ import annotations

import numpy as np

from host.stage import HostStage
from shared.boards import table_to_rows
from shared.dpram import RingReader
from shared.process import Peer, RunSpec


def main(spec: RunSpec, table: dict) -> None:
    peer = Peer(spec, "host")
    force, servo = peer.boards["force"], peer.boards["servo"]
    servo.table.write(table_to_rows(table))  # the download, before time starts
    peer.clock.table_rows.write(np.int64(table["phase"].size))
    stage = HostStage(spec.cfg, peer.sink)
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
    del records
    peer.finish()
