"""The plant process: binds PlantStage to the motor and analog boards (the lifecycle and
its drivers: shared/lifecycle.py).

Virtual clock, per tick k: the servo's torque of tick k in, integrate to t_k+1 (the
analog lines straight into the board's slots), the resolver reading and the lines out.
Wall clock, per chunk j (wall.plant_chunk_s): at t_j publish the resolver reading of
now, take the newest torque command, integrate to t_j+1 and publish the analog lines up
to there, so the force DSP can sample any instant up to the next wake-up.

Injected faults (shared/inject.py) corrupt what the plant's lines carry: nan a resolver
reading, overrange the sensor's bridges driven past the ADC's range, flood the analog
ring."""

from __future__ import annotations

import numpy as np

from plant.stage import PlantStage
from shared.dpram import Reservation, RingReader
from shared.inject import Injector, flood
from shared.lifecycle import Processor, run
from shared.process import Peer, RunSpec
from shared.records import TORQUE, to_ns


def main(spec: RunSpec) -> None:
    run(spec, Plant(spec))


class Plant(Processor):
    name = "plant"

    def configure(self, peer: Peer) -> None:
        cfg = self.spec.cfg
        self.stage = PlantStage(cfg, self.spec.q0, self.spec.qd0, peer.sink)
        self.out = _Lines(peer, Injector(cfg, "plant", peer.sink),
                          2.0 * cfg.plant.sensor.adc_range_v)
        self.torque_ring = peer.reader("motor.torque")
        self.T = to_ns(cfg.servo.period_s)
        # two buffers for the torque command: the stage keeps the previous tick's (it
        # acts until dt after t_k), the next command is copied into the other
        self._cmds = [np.zeros(1, TORQUE) for _ in range(2)]
        self._bytes = [memoryview(c).cast("B") for c in self._cmds]
        self._ks = [memoryview(c["k"]) for c in self._cmds]
        self._slots: Reservation | None = None
        self.torque = RingReader(self.torque_ring, latest_only=peer.wall)

    def read(self, k: int, bus: dict) -> None:
        """The torque of tick k (exactly that one), and the board's slots for the lines."""
        i = k & 1
        torque = self.torque
        whole = torque.read_one(self._bytes[i])
        if torque.lost:
            raise RuntimeError(f"plant: lost {torque.lost} torque commands by tick {k} "
                               "(ring overrun)")
        if not whole:
            raise RuntimeError(f"plant: expected the torque of tick {k} alone, found "
                               f"{torque.new()} new commands")
        if self._ks[i][0] != k:
            raise RuntimeError(f"plant: expected the torque of tick {k}, got tick "
                               f"{self._ks[i][0]}")
        bus["motor.torque"] = self._cmds[i]
        self.out.fire((k + 1) * self.T)
        self._slots = self.out.reserve(self.stage.steps)  # the lines go straight there
        bus["analog.slots"] = None if self._slots is None else self._slots.rows

    def write(self, k: int, bus: dict) -> None:
        self.out.analog_rows(bus["analog.lines"], self._slots)
        self.out.resolver(bus["motor.resolver"])
        self._slots = None

    def wall_start(self, peer: Peer, start_ns: int) -> None:
        cfg = self.spec.cfg
        self.h = to_ns(cfg.plant.integration.step_s)
        self.chunk_steps = max(1, to_ns(cfg.wall.plant_chunk_s) // self.h)
        self.end = self.spec.n_ticks * self.T
        self.tau = np.zeros(2)
        self.t = 0
        resolver, rows = self.stage.initial()  # out before t = 0: the servo's first tick
        self.out.analog_rows(rows)
        self.out.resolver(resolver)

    def due(self) -> int | None:
        return self.t if self.t < self.end else None

    def work(self, t: int) -> int:
        """At t: the joints now, the newest torque, the lines to the chunk's end."""
        out, stage = self.out, self.stage
        out.fire(t)
        out.resolver(stage.resolver(t // self.T))
        cmd = self.torque.read()
        if cmd.size:
            self.tau = cmd["tau"][-1].copy()
        n = min(self.chunk_steps, (self.end - t) // self.h)
        out.analog_rows(stage.run_ahead(n, self.tau))
        self.t = t + n * self.h
        return self.t  # a miss: the world fell behind real time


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
