"""The servo DSP's work for one tick, as the inline scheduler and the servo process both
run it: read the resolvers and the force field register at t_k, run the program, emit
the torque (it leaves dt later) and the tick's telemetry."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numba import njit

from servo_dsp.core import FAULT_NAMES, FAULT_RIG, ServoCore, TickInput
from shared.config import RigConfig
from shared.records import FORCE_FIELD, LAW_NAMES, TORQUE, to_ns
from shared.telemetry import SERVO_EVENTS, SERVO_LAW, SERVO_TICK, TickRow, law_rows, tick_rows

Sink = Callable[[str, int, dict], None]


@njit(cache=True)
def _read(resolver: np.ndarray, field: np.ndarray, v: np.ndarray) -> tuple:
    """q, qd and the force out of a RESOLVER row and a FORCE_FIELD row into v (7,);
    returns (the force's sample_ns, window, flags). Compiled, and scalars out: numpy's
    record field access and numba's boxing of a returned array each cost about a
    microsecond."""
    r, f = resolver[0], field[0]
    for j in range(2):
        v[j], v[2 + j] = r.q[j], r.qd[j]
    for j in range(3):
        v[4 + j] = f.force[j]
    return f.sample_ns, f.window, f.flags


@njit(cache=True)
def _torque(k: int, out_ns: int, tau: np.ndarray, row: np.ndarray) -> None:
    row[0].k, row[0].out_ns = k, out_ns
    row[0].tau[0], row[0].tau[1] = tau[0], tau[1]


class ServoStage:
    def __init__(self, cfg: RigConfig, table: dict, sink: Sink) -> None:
        self.core = ServoCore(cfg, table)
        self.table = table
        self.sink = sink
        self.ticks: list[TickRow] = []  # /servo/tick rows not yet sent
        self.batch_every = max(1, int(round(0.1 / cfg.servo.period_s)))
        self.n = table["phase"].size * table["cycles"]  # the run's ticks
        self.last_law = -1
        self.field = np.zeros(1, FORCE_FIELD)
        self.field["sample_ns"] = -1
        self.period_ns = to_ns(cfg.servo.period_s)
        # the law's own telemetry (/servo/law), if it declares any beyond the estimates
        self.law_names = self.core.law_names
        self.law_ticks: list[tuple] = []
        # the process sets this and calls flush_if_due() once its output is out: building
        # a batch's rows takes a few hundred microseconds the next processor should not wait
        self.defer_flush = False

    def start(self, bus: dict) -> None:
        """Before tick 0: nothing is out yet (the lock-step lifecycle, shared/ports.py)."""

    def update(self, k: int, bus: dict) -> None:
        """Lock-step tick k on the ports' values: the resolver reading of tick k and the
        field writes landed by t_k (their newest counts; none: the register is as it
        was) in, the torque out."""
        writes = bus.get("servo.field")
        bus["motor.torque"] = self.step(k, bus["motor.resolver"],
                                        writes[-1:] if writes is not None and writes.size
                                        else None, estop=bus.get("servo.estop", False))

    can_stop = True  # its safe stop ends the run

    def stopped(self, k: int) -> bool:
        """Whether tick k ends the run (a safe stop has held zero torque long enough)."""
        return self.core.stopped(k)

    def step(self, k: int, resolver: np.ndarray, field: np.ndarray | None,
             clock: Callable[[], int] | None = None, estop: bool = False) -> np.ndarray:
        """Tick k with the resolver reading of k (a RESOLVER row, shape (1,)) and the newest
        field write landed by t_k (a FORCE_FIELD row, shape (1,); None: the register has
        not changed). Returns the TORQUE row, shape (1,). With a clock (the wall clock's:
        it waits out dt and reads rig time), the output carries the measured time it
        leaves instead of t_k + dt. estop: the host's emergency-stop line is up."""
        if field is not None:
            self.field = field
        v = np.empty(7)
        sample_ns, window, flags = _read(resolver, self.field, v)
        tau, row, extra = self.core.tick(TickInput(k, v[0:2], v[2:4], v[4:7], sample_ns,
                                                   window, estop, int(flags)))
        if clock is not None:
            row = row._replace(out_ns=clock())  # when it left
        self.ticks.append(row)
        out_ns, law = row.out_ns, row.law
        if extra is not None:
            self.law_ticks.append((k, row.t_ns, *extra))
        if law != self.last_law:
            detail = LAW_NAMES[law]
            fault = row.fault
            if fault:
                detail += f" ({FAULT_NAMES[fault]})"
                self.sink(SERVO_EVENTS.topic, out_ns, {
                    "t_ns": out_ns, "kind": "fault",
                    "detail": f"safe stop, zero torque: {self.core.fault_detail}"})
            self.sink(SERVO_EVENTS.topic, out_ns,
                      {"t_ns": out_ns, "kind": "law", "detail": detail})
            self.last_law = law
        if not self.defer_flush:
            self.flush_if_due(k)
        torque = np.empty(1, TORQUE)
        _torque(k, out_ns, tau, torque)
        return torque

    def zero_torque(self, t_ns: int) -> np.ndarray:
        """The zero-torque command of the tick at rig time t_ns, leaving at t_ns."""
        row = np.zeros(1, TORQUE)
        row["k"], row["out_ns"] = t_ns // self.period_ns, t_ns
        return row

    def safe_stop(self, t_ns: int, why: str) -> None:
        """The rig is stopping under the servo (a peer died or hung): trip and log it (the
        caller has sent the zero torque). Already stopped by an interlock: that trip and
        its event stand."""
        core = self.core
        if core.tripped_at is not None:
            return
        core.trip(FAULT_RIG, t_ns // self.period_ns, why)
        self.flush()
        self.sink(SERVO_EVENTS.topic, t_ns, {"t_ns": t_ns, "kind": "fault",
                                             "detail": f"safe stop, zero torque: "
                                             f"{core.fault_detail}"})

    def counters(self) -> dict:
        """The servo's data-integrity and interlock counts, for summary.json."""
        c = self.core
        return {"saturated_ticks": c.saturated_ticks, "stale_field_reads": c.stale_field_reads}

    def flush_if_due(self, k: int) -> None:
        """Send the batch of /servo/tick rows if tick k completes one."""
        if (k + 1) % self.batch_every == 0 or k + 1 == self.n:
            self.flush()

    def flush(self) -> None:
        if self.ticks:
            rows = tick_rows(self.ticks)
            self.ticks = []
            self.sink(SERVO_TICK.topic, int(rows["t_ns"][0]), rows)
        if self.law_ticks:
            rows = law_rows(self.law_names, self.law_ticks)
            self.law_ticks = []
            self.sink(SERVO_LAW.topic, int(rows["t_ns"][0]), rows)
