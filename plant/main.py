"""The plant process: binds PlantStage to the motor and analog boards.

Virtual clock, per tick k: wait for the servo's torque of tick k, integrate to t_k+1,
publish the resolver reading and the analog lines, advance the watermark.
Wall clock, per chunk j (wall.plant_chunk_s): at t_j publish the resolver reading of
now, take the newest torque command, integrate to t_j+1 and publish the analog lines up
to there, so the force DSP can sample any instant up to the next wake-up.

Injected faults (shared/inject.py) corrupt what the plant's lines carry: nan a resolver
reading, overrange the sensor's bridges driven past the ADC's range, flood the analog
ring."""

from __future__ import annotations

import struct

import numpy as np

from plant.stage import PlantStage
from shared.dpram import Reservation, Ring, RingReader
from shared.inject import Injector, flood
from shared.process import Peer, RunSpec
from shared.records import TORQUE, to_ns

# A torque command's fields (shared.records.TORQUE), unpacked straight from its bytes: the
# one-record hand-off makes no array (numpy's machinery, run cold each tick, cost more
# than the copy)
_TORQUE = struct.Struct("<qq2d")
assert _TORQUE.size == TORQUE.itemsize and TORQUE.names == ("k", "out_ns", "tau") \
    and [TORQUE.fields[f][1] for f in TORQUE.names] == [0, 8, 16]  # the same layout


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "plant")
    stage = PlantStage(spec.cfg, spec.q0, spec.qd0, peer.sink)
    overrange_v = 2.0 * spec.cfg["plant"]["sensor"]["adc_range_v"]
    with peer.supervised():
        lines = _Lines(peer, Injector(spec.cfg, "plant", peer.sink), overrange_v)
        torque = peer.reader("motor.torque")
        start = peer.ready()
        timing = _run_wall(spec, peer, stage, lines, torque, start) if peer.wall else \
            _run_virtual(spec, peer, stage, lines, torque)
        peer.finish(timing)


class _Lines:
    """The plant's outputs to the boards, where injected faults corrupt them."""

    def __init__(self, peer: Peer, injector: Injector, overrange_v: float) -> None:
        self.resolver_ring = peer.writer("motor.resolver")
        self.lines = peer.writer("analog.lines")
        self.injector = injector
        self.overrange_v = overrange_v
        self.pending: tuple[str, ...] = ()

    def fire(self, t_ns: int) -> None:
        self.pending += self.injector.fire(t_ns)

    def resolver(self, row: np.ndarray) -> None:
        if "nan" in self.pending:
            row = row.copy()
            row["q"] = np.nan
            self.pending = tuple(a for a in self.pending if a != "nan")
        self.resolver_ring.write(row)

    def reserve(self, n: int) -> Reservation | None:
        """The analog board's next n slots, for the integration to fill in place (None at
        the ring's wrap: the rows are then written as a copy)."""
        return self.lines.reserve(n)

    def analog_rows(self, rows: np.ndarray, reserved: Reservation | None = None) -> None:
        """Publish rows: the reserved slots they were integrated into, or a copy."""
        if "overrange" in self.pending:
            if reserved is None:
                rows = rows.copy()
            rows["v"][:, :6] = self.overrange_v
            self.pending = tuple(a for a in self.pending if a != "overrange")
        if reserved is not None:
            reserved.commit()
        else:
            self.lines.write(rows)
        if "flood" in self.pending and rows.size:
            flood(self.lines, rows)
            self.pending = tuple(a for a in self.pending if a != "flood")


def _run_virtual(spec: RunSpec, peer: Peer, stage: PlantStage, out: _Lines, ring: Ring
                 ) -> None:
    torque = RingReader(ring)
    resolver, rows = stage.initial()
    out.analog_rows(rows)
    out.resolver(resolver)
    peer.hand_off(-1)  # resolver row 0 and the lines at t = 0
    T = to_ns(spec.cfg["servo"]["period_s"])
    cmd = memoryview(bytearray(_TORQUE.size))  # each tick's command, copied in
    for k in range(spec.n_ticks):
        peer.await_tick(k)  # the torque of tick k
        whole = torque.read_one(cmd)
        if torque.lost:
            raise RuntimeError(f"plant: lost {torque.lost} torque commands by tick {k} "
                               "(ring overrun)")
        if not whole:
            raise RuntimeError(f"plant: expected the torque of tick {k} alone, found "
                               f"{torque.new()} new commands")
        k_cmd, _, tau1, tau2 = _TORQUE.unpack_from(cmd)
        if k_cmd != k:
            raise RuntimeError(f"plant: expected the torque of tick {k}, got tick {k_cmd}")
        out.fire((k + 1) * T)
        slots = out.reserve(stage.steps)  # the lines go straight into the board's slots
        resolver, rows = stage.step(k, np.array((tau1, tau2)),
                                    None if slots is None else slots.rows)
        out.analog_rows(rows, slots)
        out.resolver(resolver)
        peer.hand_off(k)
        peer.beat()


def _run_wall(spec: RunSpec, peer: Peer, stage: PlantStage, out: _Lines, ring: Ring,
              start: int) -> dict:
    cfg = spec.cfg
    h = to_ns(cfg["plant"]["integration"]["step_s"])
    T = to_ns(cfg["servo"]["period_s"])
    chunk_steps = max(1, to_ns(cfg["wall"]["plant_chunk_s"]) // h)
    end = spec.n_ticks * T
    torque = RingReader(ring, latest_only=True)
    tau = np.zeros(2)
    resolver, rows = stage.initial()  # out before t = 0: the servo's first tick reads it
    out.analog_rows(rows)
    out.resolver(resolver)
    pacer = peer.pacer(start)
    t = 0
    while t < end:
        pacer.sleep_until(t)
        out.fire(t)
        out.resolver(stage.resolver(t // T))  # the joints now
        cmd = torque.read()
        if cmd.size:
            tau = cmd["tau"][-1].copy()
        n = min(chunk_steps, (end - t) // h)
        out.analog_rows(stage.run_ahead(n, tau))
        t += n * h
        peer.publish(t // T)
        pacer.finished(t)  # a miss: the world fell behind real time
        peer.beat()
    return pacer.report()
