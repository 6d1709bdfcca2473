"""The inline clock: every processor's core stepped in one process by a sequential
scheduler with the watermark semantics of the multi-process virtual clock. It is the
determinism oracle and the speed reference for the multi-process runs.

One iteration per servo tick k, at t_k = k T_s, in data-flow order:
1. servo: reads the resolvers at t_k and the force field as written by t_k, computes
   tau_k (it takes effect at t_k + dt);
2. plant: integrates [t_k, t_k + dt) under tau_{k-1} and [t_k + dt, t_k+1) under tau_k
   (its watermark becomes t_k+1);
3. force DSP: takes every sample due in [t_k, t_k+1) from the sensor's analog lines;
4. host: forwards every record published by t_k+1 (its polls up to t_k+1), each field
   write landing forward_time after its poll.
Like the real boards, nothing reads what has not been written yet.

This module composes the cores, as the launcher composes the processes; the processor
packages themselves never import one another.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from force_dsp.adc import Adc
from force_dsp.core import ForceDspCore, sample_times_ns
from host.forwarding import ForwarderCore
from host.trajectory import generate
from plant.core import Plant
from servo_dsp.core import FAULT_NAMES, ServoCore, TickInput
from servo_dsp.supervisor import LAW_NAMES
from shared.config import ConfigError
from shared.records import FORCE_FIELD, FORCE_RECORD, to_ns
from shared.telemetry import (
    FORCE_FIELD as FIELD_CH,
)
from shared.telemetry import (
    FORCE_SAMPLES,
    PLANT_EVENTS,
    PLANT_TRUTH,
    SERVO_EVENTS,
    SERVO_TICK,
    Batcher,
    TickBatch,
    force_field_message,
    force_records_message,
    plant_truth_message,
)

Sink = Callable[[str, int, dict], None]

# High-rate channels are logged in messages of this much rig time.
LOG_BATCH_S = 0.1


def check_timing(cfg: dict) -> None:
    """The schedule needs every period to land on plant steps and host polls."""
    h = to_ns(cfg["plant"]["integration"]["step_s"])
    T = to_ns(cfg["servo"]["period_s"])
    dt = to_ns(cfg["servo"]["compute_time_s"])
    poll = to_ns(cfg["host"]["poll_period_s"])
    if T % h or dt % h:
        raise ConfigError("servo.period_s and servo.compute_time_s must be whole multiples "
                          "of plant.integration.step_s")
    if dt >= T:
        raise ConfigError("servo.compute_time_s must be shorter than servo.period_s")
    if T % poll:
        raise ConfigError("servo.period_s must be a whole multiple of host.poll_period_s")


def table_of(traj) -> dict:  # noqa: ANN001
    """The downloaded trajectory as the servo DPRAM's table."""
    return {"q": traj.q, "qd": traj.qd, "qdd": traj.qdd, "phase": traj.phase,
            "cycle": traj.cycle, "contact_force": traj.contact_force, "surf": traj.surf,
            "period": traj.period}


class InlineRig:
    """One run of the whole rig in this process."""

    def __init__(self, cfg: dict) -> None:
        check_timing(cfg)
        self.cfg = cfg
        self.traj = generate(cfg)
        self.table = table_of(self.traj)
        seed = cfg["run"]["seed"]
        self.plant = Plant(cfg, seed, self.traj.q[0], self.traj.qd[0])
        self.adc = Adc.from_config(cfg)
        self.dsp = ForceDspCore(cfg)
        self.host = ForwarderCore(cfg)
        self.servo = ServoCore(cfg, self.table)
        self.vel_lsb = cfg["servo"]["velocity_lsb_rad_s"]

    def prime(self) -> None:
        """Load every compiled kernel the run calls (numba loads its cached machine code on
        a kernel's first call, about 0.6 s in all) on throw-away copies, so the run's
        wall time measures the run. The copies share no state with this rig."""
        import copy

        spare = copy.deepcopy(self)
        spare.servo.prime()
        spare.run(lambda *_: None, None, ticks=2)

    def run(self, sink: Sink, progress: Callable[[int, int], None] | None = None,
            ticks: int | None = None) -> dict:
        """Run every tick of the table (or the first `ticks`); returns run facts."""
        cfg = self.cfg
        T = to_ns(cfg["servo"]["period_s"])
        dt = to_ns(cfg["servo"]["compute_time_s"])
        n_ticks = len(self.traj) if ticks is None else ticks
        plant, servo = self.plant, self.servo
        tau_prev = np.zeros(2)
        field = np.zeros(1, FORCE_FIELD)
        field["sample_ns"] = -1
        pending_records = np.zeros(0, FORCE_RECORD)
        pending_writes = np.zeros(0, FORCE_FIELD)
        ticks = TickBatch()
        n_touch = n_loss = 0
        last_law = -1
        wall0 = time.perf_counter()
        batch_every = max(1, int(round(0.1 / cfg["servo"]["period_s"])))
        h_ns = to_ns(plant.h)
        steps_per_tick, steps_before_output = T // h_ns, dt // h_ns
        schedule = sample_times_ns(cfg, 0, n_ticks * T)  # the force DSP's clock, whole run
        for k in range(n_ticks):
            t_k = k * T
            # 1. servo tick k: the field register as of t_k
            if pending_writes.size:
                n_due = int(np.searchsorted(pending_writes["write_ns"], t_k, "right"))
                if n_due:
                    field = pending_writes[n_due - 1:n_due]
                    pending_writes = pending_writes[n_due:]
            q = plant.resolver.read(plant.q)
            qd = np.rint(plant.qd / self.vel_lsb) * self.vel_lsb if self.vel_lsb > 0 else plant.qd
            f = field[0]
            tau, tel = servo.tick(TickInput(k, q, qd, f["force"].copy(), int(f["sample_ns"]),
                                            int(f["window"])))
            ticks.add(t_k, tel, float(self.table["contact_force"][min(k, n_ticks - 1)]))
            if tel["law"] != last_law:
                detail = LAW_NAMES[tel["law"]]
                if tel["fault"]:
                    detail += f" ({FAULT_NAMES[tel['fault']]})"
                sink(SERVO_EVENTS.topic, tel["out_ns"],
                     {"t_ns": tel["out_ns"], "kind": "law", "detail": detail})
                last_law = tel["law"]
            # 2. plant to t_k+1
            recs = plant.advance(tau_prev, steps_per_tick, tau, steps_before_output)
            tau_prev = tau
            sink(PLANT_TRUTH.topic, t_k, plant_truth_message(recs))
            mon = plant.monitor
            for t_ev in mon.touches[n_touch:]:
                sink(PLANT_EVENTS.topic, to_ns(t_ev), {"t_ns": to_ns(t_ev), "kind": "touch"})
            for t_ev in mon.losses[n_loss:]:
                sink(PLANT_EVENTS.topic, to_ns(t_ev), {"t_ns": to_ns(t_ev), "kind": "loss"})
            n_touch, n_loss = len(mon.touches), len(mon.losses)
            # 3. force DSP samples in [t_k, t_k+1)
            i0, i1 = np.searchsorted(schedule, (t_k, t_k + T))
            times = schedule[i0:i1]
            if times.size:
                volts = plant.front_end.sample_many(times * 1e-9)
                counts, sat = self.adc.convert_many(volts)
                temps = plant.front_end.temperature_many(times * 1e-9)
                recs = self.dsp.process(times, counts, sat, temps)
                if recs.size:
                    sink(FORCE_SAMPLES.topic, int(recs["sample_ns"][0]),
                         force_records_message(recs))
                    pending_records = (recs if pending_records.size == 0
                                       else np.concatenate((pending_records, recs)))
            # 4. host forwards what was published by t_k+1
            if pending_records.size:
                # publish times are in order: forward the published prefix
                n_ready = int(np.searchsorted(pending_records["publish_ns"], t_k + T, "right"))
                if n_ready:
                    writes = self.host.forward(pending_records[:n_ready])
                    pending_records = pending_records[n_ready:]
                    if writes.size:
                        sink(FIELD_CH.topic, int(writes["write_ns"][0]),
                             force_field_message(writes))
                        pending_writes = (writes if pending_writes.size == 0
                                          else np.concatenate((pending_writes, writes)))
            if (k + 1) % batch_every == 0 or k + 1 == n_ticks:
                msg = ticks.take()
                sink(SERVO_TICK.topic, int(msg["t_ns"][0]), msg)
            if progress is not None:
                progress(k + 1, n_ticks)
        return {"loop_time_s": time.perf_counter() - wall0, "sim_time_s": n_ticks * T * 1e-9,
                "saturated_steps": plant.saturated_steps, "impacts": servo.impacts}


def run_inline(cfg: dict, out_dir: Path | None, progress: Callable[[int, int], None] | None = None
               ) -> tuple[dict, dict]:
    """Run inline, log to out_dir/run.mcap if given; returns (messages by topic, facts)."""
    from shared.recorder import Recorder

    wall0 = time.perf_counter()
    messages: dict[str, list[tuple[int, dict]]] = {}
    rec = Recorder(out_dir / "run.mcap") if out_dir is not None else None
    try:
        def emit(topic: str, t_ns: int, msg: dict) -> None:
            messages.setdefault(topic, []).append((t_ns, msg))
            if rec is not None:
                rec.write(topic, t_ns, msg)

        sink = Batcher(emit, to_ns(LOG_BATCH_S))
        rig = InlineRig(cfg)
        rig.prime()
        startup = time.perf_counter() - wall0
        facts = rig.run(sink, progress)
        sink.flush()
    finally:
        if rec is not None:
            rec.close()
    # start-up: planning, building the cores and loading their compiled kernels; wall
    # time: the run itself, from the first tick to the finished log
    facts["startup_s"] = startup
    facts["wall_time_s"] = time.perf_counter() - wall0 - startup
    facts["trajectory"] = rig.traj
    return messages, facts
