"""The force DSP process: binds ForceDspStage to the analog and force boards (the lifecycle
and its drivers: shared/lifecycle.py).

Virtual clock, per tick k: the analog lines up to t_k+1 in (sampled in place on the
board), sample and process, the records finished by t_k+1 out.
Wall clock, per sample instant t_s of its own schedule (its interrupt): sample the lines
at t_s, process, publish the record the moment it is done and ring the host.

Injected faults (shared/inject.py) corrupt the records it publishes: nan a record's
forces, overrange a force far over the sensor's safety limit (flagged, as the DSP's check
would), flood the force ring."""

from __future__ import annotations

import time

import numpy as np

from force_dsp.stage import ForceDspStage
from shared.analog import BoardLines
from shared.commands import apply_force_dsp_setup
from shared.dpram import Mailbox, RingReader, wait_until
from shared.inject import InjectedOutput, Injector
from shared.lifecycle import Processor, run
from shared.pacing import Aborted
from shared.process import WAIT_S, Peer, RunSpec

# The wall clock's DSP waits this long between looks when the plant has not yet
# integrated up to a sample instant (the plant is late: counted in its own misses).
_PLANT_POLL_S = 5e-5
# How far back the wall clock's DSP can still sample (a late wake-up samples the past).
_WALL_HISTORY_S = 0.2


def main(spec: RunSpec) -> None:
    run(spec, ForceDsp(spec))


class ForceDsp(Processor):
    name = "force_dsp"

    def configure(self, peer: Peer) -> None:
        spec = self.spec
        command = peer.reader("command.force_dsp")
        self.lines_ring = peer.reader("analog.lines")
        records = peer.writer("force.records")
        cfg = apply_force_dsp_setup(spec.cfg, _setup_command(peer, command))
        self.stage = ForceDspStage(cfg, spec.n_ticks, peer.sink,
                                   history_s=_WALL_HISTORY_S if peer.wall else 0.0)
        self.out = InjectedOutput(records, Injector(cfg, "force_dsp", peer.sink), "wrench",
                                  2.0 * cfg.force_dsp.safety_limit_N)
        self.T = round(cfg.servo.period_s * 1e9)
        if not peer.wall:
            self.lines = BoardLines(self.lines_ring, cfg.plant.integration.step_s)
            # nothing rewrites them while a tick samples them
            self.stage.sample_in_place(self.lines)

    def read(self, k: int, bus: dict) -> None:
        """The lines to t_k+1 (the plant has integrated that far), checked by their stamps."""
        if self.lines.catch_up():
            raise RuntimeError(f"force_dsp: lost {self.lines.lost} analog-line rows by tick "
                               f"{k} (ring overrun)")

    def write(self, k: int, bus: dict) -> None:
        if k >= 0:
            self.out.write((k + 1) * self.T, bus["force.records"])

    def wall_start(self, peer: Peer, start_ns: int) -> None:
        self.reader = RingReader(self.lines_ring)
        self.host_bell = self.spec.bells["host"]
        self.dropped = 0
        self.too_old = int(_WALL_HISTORY_S * 1e9) // 2
        self.i = 0

    def due(self) -> int | None:
        """Its next sample instant (its interrupt)."""
        schedule = self.stage.schedule
        return int(schedule[self.i]) if self.i < schedule.size else None

    def work(self, t_s: int) -> int | None:
        """Sample the lines at t_s, process, publish the record the moment it is done and
        ring the host; the deadline is the next sample instant."""
        peer, pacer, stage = self.peer, self.pacer, self.stage
        schedule = stage.schedule
        self.i += 1
        if pacer.now() - t_s > self.too_old:  # an overrun the DSP cannot catch up: skip it
            self.dropped += 1
            pacer.missed()
            return None
        lines = self.reader
        stage.receive(lines.read())
        give_up = time.monotonic() + WAIT_S
        while not stage.covers(t_s):
            if time.monotonic() > give_up:
                raise TimeoutError(f"force_dsp: the analog lines never reached {t_s} ns")
            if peer.aborted():
                raise Aborted
            peer.beat()  # alive, waiting for a late plant: the plant is the one to name
            time.sleep(_PLANT_POLL_S)
            stage.receive(lines.read())
        recs = stage.sample(np.array([t_s], np.int64), clock=pacer.now)
        self.out.write(t_s, recs)  # sync: the ring's head moves after the slot is whole
        if recs.size:
            self.host_bell.ring()
        return int(schedule[self.i]) if self.i < schedule.size else t_s + self.T

    def wall_end(self, peer: Peer) -> None:
        peer.publish(self.spec.n_ticks)  # every record of the run is out: the host drains

    def report(self) -> tuple[dict, dict | None, str | None]:
        if not self.peer.wall:
            return {}, None, None
        # lines overwritten before the DSP read them: it was far behind, and said so
        return {"dropped_samples": self.dropped, "lost_records": self.reader.lost}, None, None


def _setup_command(peer: Peer, box: Mailbox) -> dict:
    """The host's set-up command: rate, filter and bias come from the executive."""
    got: list = []
    if not wait_until(lambda: bool(got.extend(box.receive()) or got) or peer.aborted(),
                      WAIT_S, bell=peer.bell):
        raise TimeoutError("force_dsp: the host sent no set-up command")
    if not got:
        raise Aborted
    return got[0]
