"""The host's forwarding work for one servo tick, as the inline scheduler and the host
process both run it: take the force records the DSP published by t_k+1, poll, filter and
forward them, and publish every force-field write that has landed by t_k+1 (later ones
wait: the host's watermark says "the servo DPRAM is final up to t_k+1")."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from host.forwarding import ForwarderCore, landed
from shared.config import RigConfig
from shared.held import Held
from shared.records import FORCE_FIELD, to_ns
from shared.telemetry import FORCE_FIELD as FIELD_CH

Sink = Callable[[str, int, dict], None]


class HostStage:
    def __init__(self, cfg: RigConfig, sink: Sink) -> None:
        self.core = ForwarderCore(cfg)
        self.T = to_ns(cfg.servo.period_s)
        self.held = Held(FORCE_FIELD, landed)  # field writes landing after t_k+1
        self.sink = sink

    def prime(self) -> None:
        """Load the host's compiled kernels before the run (see ServoCore.prime)."""
        self.core.prime()
        landed(np.zeros(1, FORCE_FIELD), 0)

    def start(self, bus: dict) -> None:
        """Before tick 0: no field write is out yet."""

    def update(self, k: int, bus: dict) -> None:
        """Lock-step tick k on the ports' values: the DSP's records published by t_k+1 in,
        the field writes landed by t_k+1 out."""
        bus["servo.field"] = self.step(k, bus["force.records"])

    can_stop = False  # (stopped(): never)

    def stopped(self, k: int) -> bool:
        return False

    def step(self, k: int, records: np.ndarray) -> np.ndarray:
        """Forward records; the field writes landed by t_k+1 (in order)."""
        if records.size:
            self.held.add(self.forward(records))
        return self.held.release((k + 1) * self.T)

    def forward(self, records: np.ndarray, clock: Callable[[], int] | None = None
                ) -> np.ndarray:
        """The field writes for records, logged. With a clock (the wall clock's: it waits
        out the modelled forwarding time and reads rig time), they carry the measured
        time they land instead of the modelled one."""
        writes = self.core.forward(records)
        if writes.size:
            if clock is not None:
                writes["write_ns"] = clock()
            self.sink(FIELD_CH.topic, int(writes["write_ns"][0]), writes)
        return writes
