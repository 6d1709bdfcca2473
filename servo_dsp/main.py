"""The servo DSP process: reads the downloaded table, then binds ServoStage to the motor
and servo boards (the lifecycle and its drivers: shared/lifecycle.py).

Virtual clock, per tick k: the resolver reading of k and the field writes landed by t_k
in (the servo board final up to t_k), run the tick, the torque out.
Wall clock, per tick k at t_k = k T_s: read the newest resolver reading and force-field
write, run the tick, and let the torque leave at t_k + dt (the DSP's modelled compute
time) or as soon after as this machine manages; a torque out after t_k+1 is a missed
deadline.

Safety: the host's emergency-stop line is read at every tick; an interlock trip (core)
holds zero torque for servo.safe_stop_hold_s, then the servo ends the run with its
reason. When the launcher aborts the rig under it (a peer died or hung), the servo sends
a zero-torque command at once and logs the safe stop."""

from __future__ import annotations

import numpy as np

from servo_dsp.stage import ServoStage
from shared.boards import PROCESSORS, rows_to_table
from shared.dpram import RingReader, wait_until
from shared.inject import Injector, flood
from shared.lifecycle import Processor, run
from shared.pacing import Aborted
from shared.process import WAIT_S, Peer, RunSpec
from shared.records import to_ns

# The servo's own record of a stop it made with the launcher gone (in the run's folder).
STOP_RECORD = "servo_stop.json"

# Under the wall clock a plant that falls behind real time hands the servo stale joints,
# and the loop can run away; a safe stop then says so in these words.
OVERLOADED = "the plant fell behind real time: it stopped, or this machine is overloaded"


def main(spec: RunSpec) -> None:
    run(spec, Servo(spec))


class Servo(Processor):
    name = "servo_dsp"
    wall_wake_counts = False  # its torque's output time counts, not its wake-up

    def configure(self, peer: Peer) -> None:
        spec = self.spec
        self.torque_ring = peer.writer("motor.torque")
        # the servo alone commands torque: it looks at the launcher at every beat (once a
        # tick, and while it waits), so the launcher's death is a zero torque within a
        # period, not when the kernel's death signal comes
        peer.watch_launcher_exit()
        table_rows = peer.reader("clock.table_rows")
        if not wait_until(lambda: peer.aborted() or int(table_rows.read()[0]) > 0,
                          WAIT_S, bell=peer.bell):
            raise TimeoutError("servo_dsp: no trajectory table was downloaded")
        if peer.aborted():
            raise Aborted
        table = rows_to_table(RingReader(peer.reader("servo.table")).read(),
                              spec.cfg.servo.period_s, spec.cfg.task.cycles)
        self.resolver_ring = peer.reader("motor.resolver")
        self.field_ring = peer.reader("servo.field")
        self.estop = peer.reader("servo.estop")
        self.faulted = peer.reader("clock.faulted")
        self.injector = Injector(spec.cfg, "servo_dsp", peer.sink)
        stage = ServoStage(spec.cfg, table, peer.sink)
        stage.defer_flush = True  # batches built after each tick's output is out
        self.T = stage.period_ns
        if not peer.wall:
            self._lockstep_buffers(stage)
        self.stage = stage  # from now on there is a stage to stop

    def _lockstep_buffers(self, stage: ServoStage) -> None:
        self.resolver = RingReader(self.resolver_ring)
        # the force field is a register to the servo: it uses the newest write landed by
        # t_k (one record copied, however many the host wrote that tick)
        self.field = RingReader(self.field_ring, latest_only=True)
        self.row = np.zeros(1, self.resolver_ring.dtype)  # each tick's reading, copied in
        self.row_bytes, self.row_k = memoryview(self.row).cast("B"), memoryview(self.row["k"])
        # two buffers for the field register: the stage keeps the last write it was given
        # (the register's value until a newer one lands), the next write goes into the
        # other
        self.fields = [np.zeros(1, self.field_ring.dtype) for _ in range(2)]
        self.field_bytes = [memoryview(f).cast("B") for f in self.fields]
        self.spare = 0
        self.new_field = False
        self.now = lambda: stage.core.period_ns * self.peer.watermark("servo_dsp")

    def read(self, k: int, bus: dict) -> None:
        """The resolver reading of tick k, the newest field write landed by t_k, the
        e-stop line; injected faults due at t_k."""
        resolver, field = self.resolver, self.field
        whole = resolver.read_one(self.row_bytes)  # into row: one reading, no array made
        # the newest field write, if any, into the buffer the stage does not hold
        self.new_field = field.read_one(self.field_bytes[self.spare])
        if resolver.lost or field.lost:
            raise RuntimeError(f"servo_dsp: lost {resolver.lost} resolver readings and "
                               f"{field.lost} force-field writes by tick {k} (ring overrun)")
        if not whole or self.row_k[0] != k:
            raise RuntimeError(f"servo_dsp: inputs of tick {k} out of step")
        self.actions = self.injector.fire(k * self.T)
        _inject(self.actions, self.stage)
        bus["motor.resolver"] = self.row
        bus["servo.field"] = self.fields[self.spare] if self.new_field else None
        bus["servo.estop"] = bool(self.estop.get())

    def write(self, k: int, bus: dict) -> None:
        if k < 0:
            return
        if self.new_field:
            self.spare ^= 1  # the stage holds that one now
        torque = bus["motor.torque"]
        self.torque_ring.write(torque)
        if "flood" in self.actions:
            flood(self.torque_ring, torque)

    def after(self, k: int) -> None:
        self.stage.flush_if_due(k)
        self.peer.sink.emit_due()  # tick k's telemetry reaches the recorder by its end

    def wall_start(self, peer: Peer, start_ns: int) -> None:
        self.resolver = RingReader(self.resolver_ring, latest_only=True)
        self.field = RingReader(self.field_ring, latest_only=True)
        self.now = self.pacer.now
        self.dt = to_ns(self.spec.cfg.servo.compute_time_s)
        self.reading = None
        self.stale = 0
        self.k = 0

    def due(self) -> int | None:
        return self.k * self.T if self.k < self.spec.n_ticks else None

    def work(self, t: int) -> int:
        """Tick k at t_k = k T_s on the registers as they are now; its torque leaves at
        t_k + dt or as soon after as this machine manages, before t_k+1 or it is late."""
        k, stage, pacer, T = self.k, self.stage, self.pacer, self.T
        rows = self.resolver.read()  # the registers as they are now
        if rows.size:
            self.reading = rows[-1:]
        if self.reading is None:
            raise RuntimeError("servo_dsp: no resolver reading at the first tick")
        if int(self.reading["k"][0]) < k - 1:  # older than a period: the plant fell behind
            self.stale += 1  # (counted here, not in the core: the lock-step clocks cannot lag)
        writes = self.field.read()
        actions = self.injector.fire(k * T)
        _inject(actions, stage)
        torque = stage.step(k, self.reading, writes[-1:] if writes.size else None,
                            clock=lambda: pacer.due(k * T + self.dt),
                            estop=bool(self.estop.get()))
        self.torque_ring.write(torque)  # sync: the ring's head moves after the slot is whole
        stage.flush_if_due(k)
        self.peer.sink.emit_due()
        if "flood" in actions:
            flood(self.torque_ring, torque)
        if stage.core.tripped_at == k and self.stale:  # say what the real cause may be
            stage.core.fault_detail += (f" ({self.stale} resolver readings were over a period "
                                        f"old by then: {OVERLOADED})")
        self.done = stage.core.stopped(k)
        self.k = k + 1
        return (k + 1) * T

    def on_abort(self) -> None:
        if self.stage is not None:
            _stop_under_abort(self.peer, self.stage, self.now())

    def on_orphan(self, seen_ns: int) -> None:
        _stop_orphaned(self.peer, [self.stage] if self.stage is not None else [],
                       self.now(), seen_ns)

    def report(self) -> tuple[dict, dict | None, str | None]:
        stage = self.stage
        stage.flush()
        extra = {"stale_resolver_reads": self.stale} if self.peer.wall else {}
        return extra, stage.counters(), stage.core.fault_detail or None


def _stop_under_abort(peer: Peer, stage: ServoStage, t_ns: int) -> None:
    t_ns = max(0, t_ns)  # the wall clock before its start instant: the stop is at t = 0
    # the zero torque first: logging it may wait for the recorder
    peer.writer("motor.torque").write(stage.zero_torque(t_ns))
    by = int(peer.reader("clock.faulted").read()[0])
    why = f"the rig stopped ({PROCESSORS[by - 1]} faulted)" if by else "the rig stopped"
    stage.safe_stop(t_ns, why)


def _stop_orphaned(peer: Peer, built: list, t_ns: int, seen_ns: int) -> None:
    """The launcher is gone (shared/process.py watch_launcher): zero torque at once, then
    the servo's own record of it, as OUT/servo_stop.json (nobody reads its telemetry any
    more): when it learned of the death and when the zero torque was on the motor board
    (CLOCK_MONOTONIC ns), and the rig time it had reached."""
    import json
    import os
    import time

    t_ns = max(0, int(t_ns))  # the wall clock's time before its start instant is t = 0
    zero_ns = None
    if built:  # before the stage exists the servo has commanded no torque
        peer.writer("motor.torque").write(built[0].zero_torque(t_ns))
        zero_ns = time.monotonic_ns()
    if peer.spec.out_dir:
        record = {"reason": f"the launcher (pid {peer.spec.launcher_pid}) died",
                  "seen_ns": seen_ns, "zero_torque_ns": zero_ns, "t_ns": t_ns}
        with open(os.path.join(peer.spec.out_dir, STOP_RECORD), "w") as f:
            f.write(json.dumps(record) + "\n")


def _tamper(stage: ServoStage, action: str) -> None:
    """An injected fault in the servo's arithmetic: from now on the law's torque is NaN
    or far over the amplifiers' peak (the output checks must catch it)."""
    big = 10.0 * np.asarray(stage.core.torque_limit)
    stage.core.tamper = ((lambda tau: tau * np.nan) if action == "nan"
                         else (lambda tau: np.where(tau < 0.0, -big, big)))


def _inject(actions: tuple[str, ...], stage: ServoStage) -> None:
    for a in actions:
        if a != "flood":
            _tamper(stage, a)


