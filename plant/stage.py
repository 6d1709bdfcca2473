"""The plant's work for one servo tick, as the inline scheduler and the plant process both
run it: take the servo's torque of tick k (it reaches the amplifiers dt after t_k),
integrate to t_k+1, and publish what the other boards see: the resolver reading at
t_k+1, the analog lines up to t_k+1, and the true-state telemetry."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from plant.core import Plant
from plant.resolver import reading
from shared.config import RigConfig
from shared.records import RESOLVER, to_ns
from shared.telemetry import PLANT_EVENTS, PLANT_TRUTH

Sink = Callable[[str, int, dict], None]


class PlantStage:
    def __init__(self, cfg: RigConfig, q0: np.ndarray, qd0: np.ndarray, sink: Sink) -> None:
        self.plant = Plant(cfg, cfg.run.seed, q0, qd0)
        self.sink = sink
        T = to_ns(cfg.servo.period_s)
        dt = to_ns(cfg.servo.compute_time_s)
        h = to_ns(self.plant.h)
        self.steps, self.before = T // h, dt // h
        self.tick_ns = self.steps * h
        self.vel_lsb = cfg.servo.velocity_lsb_rad_s
        self.tau_prev = np.zeros(2)
        self._touch = self._loss = 0

    def resolver(self, k: int) -> np.ndarray:
        """The resolver converter's reading now (tick k)."""
        p = self.plant
        row = np.empty(1, RESOLVER)
        reading(p.state, p.resolver.rad_per_count, self.vel_lsb, k, row)
        return row

    def analog(self) -> np.ndarray:
        """The analog-line rows the last integration produced."""
        return self.plant.front_end.last_lines

    def initial(self) -> tuple[np.ndarray, np.ndarray]:
        """(resolver at tick 0, analog lines at t = 0)."""
        return self.resolver(0), self.analog()

    def start(self, bus: dict) -> None:
        """Before tick 0: the resolver reading of tick 0 and the lines at t = 0 out (the
        plant's tick -1, shared.ports.FIRST_TICK)."""
        bus["motor.resolver"], bus["analog.lines"] = self.initial()

    def update(self, k: int, bus: dict) -> None:
        """Lock-step tick k on the ports' values: the servo's torque of tick k in; the
        resolver reading at t_k+1 and the lines to t_k+1 out (into the slots under
        "analog.slots", where the binding reserved the board's)."""
        bus["motor.resolver"], bus["analog.lines"] = self.step(
            k, bus["motor.torque"]["tau"][0], bus.get("analog.slots"))

    can_stop = False  # (stopped(): never)

    def stopped(self, k: int) -> bool:
        return False

    def step(self, k: int, tau: np.ndarray, lines: np.ndarray | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Integrate [t_k, t_k+1) under tau_k-1 then tau_k: (resolver at k+1, analog rows).
        lines: where the analog rows go (the board's slots, `steps` of them), if not new."""
        p = self.plant
        p.advance(self.tau_prev, self.steps, tau, self.before, lines)
        self.tau_prev = tau
        self._telemetry(k * self.tick_ns)
        return self.resolver(k + 1), self.analog()

    def run_ahead(self, n_steps: int, tau: np.ndarray) -> np.ndarray:
        """The wall clock's step: integrate n_steps from now under the newest torque
        command; the analog rows (the lines up to the chunk's end)."""
        p = self.plant
        t0 = p.steps * to_ns(p.h)
        p.advance(tau, n_steps)
        self._telemetry(t0)
        return self.analog()

    def _telemetry(self, t_ns: int) -> None:
        p = self.plant
        self.sink(PLANT_TRUTH.topic, t_ns, p.last_truth)
        mon = p.monitor
        if len(mon.touches) > self._touch or len(mon.losses) > self._loss:
            for t_ev in mon.touches[self._touch:]:
                self.sink(PLANT_EVENTS.topic, to_ns(t_ev), {"t_ns": to_ns(t_ev), "kind": "touch"})
            for t_ev in mon.losses[self._loss:]:
                self.sink(PLANT_EVENTS.topic, to_ns(t_ev), {"t_ns": to_ns(t_ev), "kind": "loss"})
            self._touch, self._loss = len(mon.touches), len(mon.losses)
