"""The plant process: binds PlantStage to the motor and analog boards under the virtual
clock. Per tick k: wait for the servo's torque of tick k, integrate to t_k+1, publish the
resolver reading and the analog lines, advance the watermark."""

from __future__ import annotations

from plant.stage import PlantStage
from shared.dpram import RingReader
from shared.process import Peer, RunSpec


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "plant")
    motor, analog = peer.boards["motor"], peer.boards["analog"]
    stage = PlantStage(spec.cfg, spec.q0, spec.qd0, peer.sink)
    torque = RingReader(motor.torque)
    resolver, rows = stage.initial()
    analog.lines.write(rows)
    motor.resolver.write(resolver)
    peer.publish(1, "servo_dsp", "force_dsp")  # resolver row 0 and the lines at t = 0
    for k in range(spec.n_ticks):
        peer.wait("servo_dsp", k)  # the torque of tick k is on the motor board
        cmd = torque.read()
        if cmd.size != 1 or int(cmd["k"][0]) != k or torque.lost:
            raise RuntimeError(f"plant: expected the torque of tick {k}, got {cmd['k']}")
        resolver, rows = stage.step(k, cmd["tau"][0].copy())
        analog.lines.write(rows)
        motor.resolver.write(resolver)
        peer.publish(k + 2, "servo_dsp", "force_dsp")
    del torque
    peer.finish()
