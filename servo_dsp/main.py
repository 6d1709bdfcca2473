"""The servo DSP process: reads the downloaded table, then binds ServoStage to the motor
and servo boards under the virtual clock. Per tick k: wait for the resolver reading of k
and for the servo board to be final up to t_k, run the tick, publish the torque."""

from __future__ import annotations

from servo_dsp.stage import ServoStage
from shared.boards import rows_to_table
from shared.dpram import RingReader, wait_until
from shared.process import WAIT_S, Peer, RunSpec


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "servo_dsp")
    motor, servo = peer.boards["motor"], peer.boards["servo"]
    if not wait_until(lambda: int(peer.clock.table_rows.read()[0]) > 0, WAIT_S, bell=peer.bell):
        raise TimeoutError("servo_dsp: no trajectory table was downloaded")
    table = rows_to_table(RingReader(servo.table).read(), spec.cfg["servo"]["period_s"])
    stage = ServoStage(spec.cfg, table, peer.sink)
    resolver = RingReader(motor.resolver)
    field = RingReader(servo.field)
    for k in range(spec.n_ticks):
        peer.wait("plant", k)  # the resolver reading of tick k (published before the host's)
        # the field writes landed by t_k; the host is computing once the DSP is at t_k
        peer.wait("host", k - 1, lambda k=k: peer.watermark("force_dsp") >= k)
        row = resolver.read()
        writes = field.read()
        if resolver.lost or field.lost or row.size != 1 or int(row["k"][0]) != k:
            raise RuntimeError(f"servo_dsp: inputs of tick {k} out of step")
        torque = stage.step(k, row, writes[-1:] if writes.size else None)
        motor.torque.write(torque)
        peer.publish(k + 1, "plant", "force_dsp")
    stage.flush()
    del resolver, field
    peer.finish()
