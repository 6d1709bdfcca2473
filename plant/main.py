"""The plant process: binds PlantStage to the motor and analog boards.

Virtual clock, per tick k: wait for the servo's torque of tick k, integrate to t_k+1,
publish the resolver reading and the analog lines, advance the watermark.
Wall clock, per chunk j (wall.plant_chunk_s): at t_j publish the resolver reading of
now, take the newest torque command, integrate to t_j+1 and publish the analog lines up
to there, so the force DSP can sample any instant up to the next wake-up."""

from __future__ import annotations

import numpy as np

from plant.stage import PlantStage
from shared.dpram import RingReader
from shared.process import Peer, RunSpec
from shared.records import to_ns


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "plant")
    stage = PlantStage(spec.cfg, spec.q0, spec.qd0, peer.sink)
    start = peer.ready()
    if peer.wall:
        timing = _run_wall(spec, peer, stage, start)
    else:
        _run_virtual(spec, peer, stage)
        timing = None
    peer.finish(timing)


def _run_virtual(spec: RunSpec, peer: Peer, stage: PlantStage) -> None:
    motor, analog = peer.boards["motor"], peer.boards["analog"]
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
        peer.beat()


def _run_wall(spec: RunSpec, peer: Peer, stage: PlantStage, start: int) -> dict:
    motor, analog = peer.boards["motor"], peer.boards["analog"]
    cfg = spec.cfg
    h = to_ns(cfg["plant"]["integration"]["step_s"])
    T = to_ns(cfg["servo"]["period_s"])
    chunk_steps = max(1, to_ns(cfg["wall"]["plant_chunk_s"]) // h)
    end = spec.n_ticks * T
    torque = RingReader(motor.torque, latest_only=True)
    tau = np.zeros(2)
    resolver, rows = stage.initial()  # out before t = 0: the servo's first tick reads it
    analog.lines.write(rows)
    motor.resolver.write(resolver)
    pacer = peer.pacer(start)
    t = 0
    while t < end:
        pacer.sleep_until(t)
        motor.resolver.write(stage.resolver(t // T))  # the joints now
        cmd = torque.read()
        if cmd.size:
            tau = cmd["tau"][-1].copy()
        n = min(chunk_steps, (end - t) // h)
        analog.lines.write(stage.run_ahead(n, tau))
        t += n * h
        peer.publish(t // T)
        pacer.finished(t)  # a miss: the world fell behind real time
        peer.beat()
    return pacer.report()
