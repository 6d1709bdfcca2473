"""The force DSP process: binds ForceDspStage to the analog and force boards.

Virtual clock, per tick k: wait for the analog lines up to t_k+1, sample and process,
publish the records finished by t_k+1, advance the watermark.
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
from shared.dpram import Mailbox, Ring, RingReader, wait_until
from shared.inject import InjectedOutput, Injector
from shared.pacing import Aborted
from shared.process import WAIT_S, Peer, RunSpec

# The wall clock's DSP waits this long between looks when the plant has not yet
# integrated up to a sample instant (the plant is late: counted in its own misses).
_PLANT_POLL_S = 5e-5
# How far back the wall clock's DSP can still sample (a late wake-up samples the past).
_WALL_HISTORY_S = 0.2


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "force_dsp")
    with peer.supervised():
        command = peer.reader("command.force_dsp")
        lines = peer.reader("analog.lines")
        records = peer.writer("force.records")
        cfg = apply_force_dsp_setup(spec.cfg, _setup_command(peer, command))
        stage = ForceDspStage(cfg, spec.n_ticks, peer.sink,
                              history_s=_WALL_HISTORY_S if peer.wall else 0.0)
        out = InjectedOutput(records, Injector(cfg, "force_dsp", peer.sink), "wrench",
                             2.0 * cfg["force_dsp"]["safety_limit_N"])
        start = peer.ready()
        timing = _run_wall(spec, peer, stage, out, lines, start) if peer.wall else \
            _run_virtual(spec, peer, stage, out, lines)
        peer.finish(timing)


def _setup_command(peer: Peer, box: Mailbox) -> dict:
    """The host's set-up command: rate, filter and bias come from the executive."""
    got: list = []
    if not wait_until(lambda: bool(got.extend(box.receive()) or got) or peer.aborted(),
                      WAIT_S, bell=peer.bell):
        raise TimeoutError("force_dsp: the host sent no set-up command")
    if not got:
        raise Aborted
    return got[0]


def _run_virtual(spec: RunSpec, peer: Peer, stage: ForceDspStage, out: InjectedOutput,
                 ring: Ring) -> None:
    lines = BoardLines(ring, spec.cfg["plant"]["integration"]["step_s"])
    stage.sample_in_place(lines)  # nothing rewrites them while this tick samples them
    for k in range(spec.n_ticks):
        peer.await_tick(k)  # the plant has integrated to t_k+1
        if lines.catch_up():
            raise RuntimeError(f"force_dsp: lost {lines.lost} analog-line rows by tick {k} "
                               "(ring overrun)")
        out.write((k + 1) * stage.T, stage.step(k))
        peer.hand_off(k)
        peer.beat()


def _run_wall(spec: RunSpec, peer: Peer, stage: ForceDspStage, out: InjectedOutput,
              ring: Ring, start: int) -> dict:
    lines = RingReader(ring)
    pacer = peer.pacer(start)
    schedule = stage.schedule
    host_bell = spec.bells["host"]
    T = round(spec.cfg["servo"]["period_s"] * 1e9)
    dropped = 0
    too_old = int(_WALL_HISTORY_S * 1e9) // 2
    for i, t_s in enumerate(schedule):
        t_s = int(t_s)
        pacer.sleep_until(t_s)
        if pacer.now() - t_s > too_old:  # an overrun the DSP cannot catch up: skip it
            dropped += 1
            pacer.missed()
            continue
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
        out.write(t_s, recs)  # sync: the ring's head moves after the slot is whole
        if recs.size:
            host_bell.ring()
        nxt = int(schedule[i + 1]) if i + 1 < schedule.size else t_s + T
        pacer.finished(nxt)
        peer.keep_alive(t_s)
    peer.publish(spec.n_ticks)  # every record of the run is out: the host drains and stops
    # lines overwritten before the DSP read them: it was far behind, and said so above
    return {**pacer.report(), "dropped_samples": dropped, "lost_records": lines.lost}
