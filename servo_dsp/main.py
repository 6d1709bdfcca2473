"""The servo DSP process: reads the downloaded table, then binds ServoStage to the motor
and servo boards.

Virtual clock, per tick k: wait for the resolver reading of k and for the servo board to
be final up to t_k, run the tick, publish the torque.
Wall clock, per tick k at t_k = k T_s: read the newest resolver reading and force-field
write, run the tick, and let the torque leave at t_k + dt (the DSP's modelled compute
time) or as soon after as this machine manages; a torque out after t_k+1 is a missed
deadline."""

from __future__ import annotations

from servo_dsp.stage import ServoStage
from shared.boards import rows_to_table
from shared.dpram import RingReader, wait_until
from shared.process import WAIT_S, Peer, RunSpec
from shared.records import to_ns


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "servo_dsp")
    servo = peer.boards["servo"]
    if not wait_until(lambda: int(peer.clock.table_rows.read()[0]) > 0, WAIT_S, bell=peer.bell):
        raise TimeoutError("servo_dsp: no trajectory table was downloaded")
    table = rows_to_table(RingReader(servo.table).read(), spec.cfg["servo"]["period_s"])
    stage = ServoStage(spec.cfg, table, peer.sink)
    start = peer.ready()
    timing = _run_wall(spec, peer, stage, start) if peer.wall else _run_virtual(spec, peer,
                                                                               stage)
    stage.flush()
    peer.finish(timing)


def _run_virtual(spec: RunSpec, peer: Peer, stage: ServoStage) -> None:
    motor, servo = peer.boards["motor"], peer.boards["servo"]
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
        peer.beat()


def _run_wall(spec: RunSpec, peer: Peer, stage: ServoStage, start: int) -> dict:
    motor, servo = peer.boards["motor"], peer.boards["servo"]
    resolver = RingReader(motor.resolver, latest_only=True)
    field = RingReader(servo.field, latest_only=True)
    pacer = peer.pacer(start)
    T = to_ns(spec.cfg["servo"]["period_s"])
    dt = to_ns(spec.cfg["servo"]["compute_time_s"])
    row = None
    for k in range(spec.n_ticks):
        pacer.sleep_until(k * T, record=False)
        rows = resolver.read()  # the registers as they are now
        if rows.size:
            row = rows[-1:]
        if row is None:
            raise RuntimeError("servo_dsp: no resolver reading at the first tick")
        writes = field.read()
        torque = stage.step(k, row, writes[-1:] if writes.size else None,
                            clock=lambda k=k: pacer.due(k * T + dt))
        motor.torque.write(torque)  # sync: the ring's head moves after the slot is whole
        pacer.finished((k + 1) * T)
        peer.publish(k + 1)
        peer.beat()
    return pacer.report()
