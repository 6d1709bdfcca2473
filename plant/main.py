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
        # the torque of tick k; the servo is computing once the host is final to t_k
        peer.wait("servo_dsp", k, lambda k=k: peer.watermark("host") >= k)
        cmd = torque.read()
        if cmd.size != 1 or int(cmd["k"][0]) != k or torque.lost:
            raise RuntimeError(f"plant: expected the torque of tick {k}, got {cmd['k']}")
        resolver, rows = stage.step(k, cmd["tau"][0].copy())
        analog.lines.write(rows)
        motor.resolver.write(resolver)
        peer.publish(k + 2, "force_dsp", "host")
    del torque
    peer.finish()
