"""The force DSP process: binds ForceDspStage to the analog and force boards under the
virtual clock. Per tick k: wait for the analog lines up to t_k+1, sample and process,
publish the records finished by t_k+1, advance the watermark."""

from __future__ import annotations

from force_dsp.stage import ForceDspStage
from shared.dpram import RingReader
from shared.process import Peer, RunSpec


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "force_dsp")
    analog, force = peer.boards["analog"], peer.boards["force"]
    stage = ForceDspStage(spec.cfg, spec.n_ticks, peer.sink)
    lines = RingReader(analog.lines)
    for k in range(spec.n_ticks):
        # the plant has integrated to t_k+1; it is computing once the torque of k is out
        peer.wait("plant", k + 1, lambda k=k: peer.watermark("servo_dsp") > k)
        rows = lines.read()
        if lines.lost:
            raise RuntimeError(f"force_dsp: lost {lines.lost} analog-line rows")
        stage.receive(rows)
        records = stage.step(k)
        if records.size:
            force.records.write(records)
        peer.publish(k + 1, "host", "servo_dsp")
    del lines
    peer.finish()
