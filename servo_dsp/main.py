"""The servo DSP process: reads the downloaded table, then binds ServoStage to the motor
and servo boards.

Virtual clock, per tick k: wait for the resolver reading of k and for the servo board to
be final up to t_k, run the tick, publish the torque.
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
from shared.pacing import Aborted
from shared.process import WAIT_S, Peer, RunSpec
from shared.records import to_ns

# The servo's own record of a stop it made with the launcher gone (in the run's folder).
STOP_RECORD = "servo_stop.json"

# Under the wall clock a plant that falls behind real time hands the servo stale joints,
# and the loop can run away; a safe stop then says so in these words.
OVERLOADED = "the plant fell behind real time: it stopped, or this machine is overloaded"


def main(spec: RunSpec) -> None:
    peer = Peer(spec, "servo_dsp")
    built: list[ServoStage] = []  # the stage, once there is one to stop
    now = [lambda: 0]  # rig time now, for a safe stop under an abort
    peer.on_orphan.append(lambda seen_ns: _stop_orphaned(peer, built, now[0](), seen_ns))
    with peer.supervised(on_abort=lambda: built and _stop_under_abort(peer, built[0],
                                                                      now[0]())):
        table_rows = peer.reader("clock.table_rows")
        if not wait_until(lambda: peer.aborted() or int(table_rows.read()[0]) > 0,
                          WAIT_S, bell=peer.bell):
            raise TimeoutError("servo_dsp: no trajectory table was downloaded")
        if peer.aborted():
            raise Aborted
        table = rows_to_table(RingReader(peer.reader("servo.table")).read(),
                              spec.cfg["servo"]["period_s"])
        stage = ServoStage(spec.cfg, table, peer.sink)
        stage.defer_flush = True  # batches built after each tick's output is out
        built.append(stage)
        injector = Injector(spec.cfg, "servo_dsp", peer.sink)
        start = peer.ready()
        run = _run_wall if peer.wall else _run_virtual
        timing = run(spec, peer, stage, injector, now, start)
        stage.flush()
        peer.finish(timing, stage.counters(), stage.core.fault_detail or None)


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


def _run_virtual(spec: RunSpec, peer: Peer, stage: ServoStage, injector: Injector,
                 now: list, start: int) -> None:
    torque_ring = peer.writer("motor.torque")
    resolver = RingReader(peer.reader("motor.resolver"))
    # the force field is a register to the servo: it uses the newest write landed by t_k
    # (one record copied, however many the host wrote that tick)
    field = RingReader(peer.reader("servo.field"), latest_only=True)
    estop = peer.reader("servo.estop")
    T = stage.period_ns
    now[0] = lambda: stage.core.period_ns * peer.watermark("servo_dsp")  # lock-step time
    row = np.zeros(1, resolver.ring.dtype)  # each tick's reading, copied in
    row_bytes, row_k = memoryview(row).cast("B"), memoryview(row["k"])
    # two buffers for the field register: the stage keeps the last write it was given
    # (the register's value until a newer one lands), the next write goes into the other
    fields = [np.zeros(1, field.ring.dtype) for _ in range(2)]
    field_bytes = [memoryview(f).cast("B") for f in fields]
    spare = 0
    for k in range(spec.n_ticks):
        # the resolver reading of tick k, the field writes landed by t_k
        peer.await_tick(k)
        whole = resolver.read_one(row_bytes)  # into row: one reading, no array made
        # the newest field write, if any, into the buffer the stage does not hold
        new_field = field.read_one(field_bytes[spare])
        if resolver.lost or field.lost:
            raise RuntimeError(f"servo_dsp: lost {resolver.lost} resolver readings and "
                               f"{field.lost} force-field writes by tick {k} (ring overrun)")
        if not whole or row_k[0] != k:
            raise RuntimeError(f"servo_dsp: inputs of tick {k} out of step")
        actions = injector.fire(k * T)
        _inject(actions, stage)
        torque = stage.step(k, row, fields[spare] if new_field else None,
                            estop=bool(estop.get()))
        if new_field:
            spare ^= 1  # the stage holds that one now
        torque_ring.write(torque)
        if "flood" in actions:
            flood(torque_ring, torque)
        if stage.core.stopped(k):
            return
        peer.hand_off(k)
        stage.flush_if_due(k)
        peer.sink.emit_due()  # tick k's telemetry reaches the recorder by the end of tick k
        peer.beat()


def _run_wall(spec: RunSpec, peer: Peer, stage: ServoStage, injector: Injector, now: list,
              start: int) -> dict:
    torque_ring = peer.writer("motor.torque")
    resolver = RingReader(peer.reader("motor.resolver"), latest_only=True)
    field = RingReader(peer.reader("servo.field"), latest_only=True)
    estop = peer.reader("servo.estop")
    pacer = peer.pacer(start)
    now[0] = pacer.now
    T = to_ns(spec.cfg["servo"]["period_s"])
    dt = to_ns(spec.cfg["servo"]["compute_time_s"])
    row = None
    stale = 0
    for k in range(spec.n_ticks):
        pacer.sleep_until(k * T, record=False)
        rows = resolver.read()  # the registers as they are now
        if rows.size:
            row = rows[-1:]
        if row is None:
            raise RuntimeError("servo_dsp: no resolver reading at the first tick")
        if int(row["k"][0]) < k - 1:  # older than a period: the plant fell behind
            stale += 1  # (counted here, not in the core: the lock-step clocks cannot lag)
        writes = field.read()
        actions = injector.fire(k * T)
        _inject(actions, stage)
        torque = stage.step(k, row, writes[-1:] if writes.size else None,
                            clock=lambda k=k: pacer.due(k * T + dt),
                            estop=bool(estop.get()))
        torque_ring.write(torque)  # sync: the ring's head moves after the slot is whole
        stage.flush_if_due(k)
        peer.sink.emit_due()
        if "flood" in actions:
            flood(torque_ring, torque)
        if stage.core.tripped_at == k and stale:  # say what the real cause may be
            stage.core.fault_detail += (f" ({stale} resolver readings were over a period old "
                                        f"by then: {OVERLOADED})")
        pacer.finished((k + 1) * T)
        if stage.core.stopped(k):
            break
        peer.publish(k + 1)
        peer.beat()
    return {**pacer.report(), "stale_resolver_reads": stale}
