"""The inline clock: every processor's core stepped in one process by a sequential
scheduler with the watermark semantics of the multi-process virtual clock. It is the
determinism oracle and the speed reference for the multi-process runs.

One iteration per servo tick k, at t_k = k T_s, in data-flow order (shared.ports.CHAIN,
derived from the ports' table; each stage's update() takes and leaves the ports' values):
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

import math
import time
from collections.abc import Callable
from pathlib import Path

from force_dsp.stage import ForceDspStage
from host.stage import HostStage
from host.trajectory import generate
from plant.stage import PlantStage
from rig.faults import RigFaultError
from servo_dsp.core import law_class
from servo_dsp.stage import ServoStage
from shared.config import ConfigError, RigConfig
from shared.force_filter import FORCE_DSP, HOST, make_filter
from shared.ports import CHAIN, port
from shared.records import to_ns
from shared.telemetry import RIG_FAULTS, Batcher

Sink = Callable[[str, int, dict], None]

# High-rate channels are logged in messages of this much rig time.
LOG_BATCH_S = 0.1


def check_timing(cfg: RigConfig) -> None:
    """Refuse, before any process starts, a schedule that cannot run: every period must
    land on plant steps and host polls, each processor must finish its work inside its
    period, and the boards must hold what one servo tick moves."""
    h = to_ns(cfg.plant.integration.step_s)
    T = to_ns(cfg.servo.period_s)
    dt = to_ns(cfg.servo.compute_time_s)
    poll = to_ns(cfg.host.poll_period_s)
    if T % h or dt % h:
        raise ConfigError(f"servo.period_s ({T * 1e-9:g} s) and servo.compute_time_s "
                          f"({dt * 1e-9:g} s) must be whole multiples of "
                          f"plant.integration.step_s ({h * 1e-9:g} s)")
    if dt >= T:
        raise ConfigError(f"servo.compute_time_s ({dt * 1e-9:g} s) must be shorter than "
                          f"servo.period_s ({T * 1e-9:g} s)")
    if T % poll:
        raise ConfigError(f"servo.period_s ({T * 1e-9:g} s) must be a whole multiple of "
                          f"host.poll_period_s ({poll * 1e-9:g} s)")
    _check_force_dsp(cfg)
    _check_plugins(cfg)
    clock = cfg.run.clock
    slots = port("analog.lines").size
    if clock == "virtual" and T // h + 1 > slots:
        # the plant writes a whole tick of analog lines before the DSP reads any
        raise ConfigError(f"plant.integration.step_s ({h * 1e-9:g} s): {T // h} plant steps "
                          f"per servo period overflow the {slots}-row analog-line ring of the "
                          f"virtual clock; use a step of at least "
                          f"{math.ceil(T / (slots - 1)) * 1e-9:g} s or --clock inline")
    chunk = to_ns(cfg.wall.plant_chunk_s)
    if clock == "wall" and chunk % h:
        raise ConfigError(f"wall.plant_chunk_s ({chunk * 1e-9:g} s) must be a whole multiple "
                          f"of plant.integration.step_s ({h * 1e-9:g} s)")


def _check_plugins(cfg: RigConfig) -> None:
    """The control law and the force filters the config names import, implement their
    interfaces and take its parameters (each processor loads its own again at start-up;
    this says so before any starts)."""
    law_class(cfg)
    for where in (FORCE_DSP, HOST):
        make_filter(cfg, where)


def _check_force_dsp(cfg: RigConfig) -> None:
    """The force DSP is interrupt driven, once per sample: each sample's processing must
    end before the next; and its bias (and first block) must be taken before the tip can
    touch anything, or the servo has no force reading when it does."""
    d = cfg.force_dsp
    ts = cfg.servo.period_s if d.sync_with_servo else 1.0 / d.rate_hz
    rate = ("servo.period_s, force_dsp.sync_with_servo" if d.sync_with_servo
            else f"force_dsp.rate_hz = {d.rate_hz:g}")
    if d.compute_time_s >= ts:
        raise ConfigError(f"force_dsp.compute_time_s ({d.compute_time_s:g} s) must be "
                          f"shorter than the force sampling period ({ts:g} s, {rate})")
    task, surface = cfg.task, cfg.plant.contact.surface
    if task.kind not in ("wall", "cylinder") or surface == "none":
        return
    g = task.cylinder if surface == "cylinder" else task.wall
    scale = 1.0 if task.speed == "low" else g.high_speed_time_scale
    approach = g.segment_times_s[0] * scale  # C -> D, then D -> A meets the surface
    block = d.block_length if d.filter == "block" else 1
    first = (d.bias_samples + block) * ts + d.phase_s
    if first > approach:
        raise ConfigError(
            f"force_dsp: its first force record comes {first:g} s after the start "
            f"(force_dsp.bias_samples {d.bias_samples} + a block of {block}, every "
            f"{ts:g} s), after the approach to the surface begins at {approach:g} s; "
            "sample faster or take fewer bias samples")


def run_ticks(cfg: RigConfig, table_ticks: int) -> int:
    """How many servo ticks the run lasts: the whole downloaded table, or the first
    run.duration_s of it (benchmarks that only need the impact stop early)."""
    d = cfg.run.duration_s
    if d <= 0:
        return table_ticks
    return max(1, min(table_ticks, int(round(d / cfg.servo.period_s))))


def table_of(traj) -> dict:  # noqa: ANN001
    """The downloaded trajectory as the servo DPRAM's table: one task cycle's rows, and
    how many cycles the run repeats them."""
    return {"q": traj.q, "qd": traj.qd, "qdd": traj.qdd, "phase": traj.phase,
            "contact_force": traj.contact_force, "surf": traj.surf,
            "period": traj.period, "cycles": traj.cycles}


class InlineRig:
    """One run of the whole rig in this process: the four processors' stages, stepped in
    data-flow order each tick."""

    def __init__(self, cfg: RigConfig, sink: Sink | None = None) -> None:
        check_timing(cfg)
        self.cfg = cfg
        self.traj = generate(cfg)
        self.table = table_of(self.traj)
        self.sink: Sink = sink if sink is not None else (lambda *_: None)

        def out(topic: str, t_ns: int, msg: dict) -> None:
            self.sink(topic, t_ns, msg)

        n = run_ticks(cfg, len(self.traj))
        self.n_ticks = n
        self.plant = PlantStage(cfg, self.traj.q[0], self.traj.qd[0], out)
        self.dsp = ForceDspStage(cfg, n, out)
        self.host = HostStage(cfg, out)
        self.servo = ServoStage(cfg, self.table, out)

    def prime(self, copy_first: bool = True) -> None:
        """Load every compiled kernel the run calls (numba loads its cached machine code on
        a kernel's first call, about 0.6 s in all) on a throw-away copy, so the run's
        wall time measures the run. The copy shares no state with this rig. copy_first
        False: on this rig itself, one built only to prime (the copy took 70 ms)."""
        import copy

        spare = copy.deepcopy(self) if copy_first else self
        spare.sink = lambda *_: None
        spare.servo.core.prime()
        spare.dsp.prime()
        spare.host.prime()
        spare.run(None, ticks=2)

    def run(self, progress: Callable[[int, int], None] | None = None,
            ticks: int | None = None) -> dict:
        """Run every tick of the table (or the first `ticks`); returns run facts."""
        n_ticks = self.n_ticks if ticks is None else ticks
        wall0 = time.perf_counter()
        # the processors in the order a tick runs them (derived from the ports' table);
        # the boards are a dict of the ports' values, each written before it is read
        by_name = {"plant": self.plant, "force_dsp": self.dsp, "host": self.host,
                   "servo_dsp": self.servo}
        chain = [by_name[p] for p in CHAIN]
        bus: dict = {}
        for proc in chain:
            proc.start(bus)
        updates = [proc.update for proc in chain]
        # those that can end the run (the servo's safe stop), checked after their update
        stops = [proc.stopped if proc.can_stop else None for proc in chain]
        steps = list(zip(updates, stops, strict=True))
        for k in range(n_ticks):
            for update, stopped in steps:
                update(k, bus)
                if stopped is not None and stopped(k):
                    break
            else:
                if progress is not None:
                    progress(k + 1, n_ticks)
                continue
            n_ticks = k + 1
            break
        self.servo.flush()
        T = self.cfg.servo.period_s
        p = self.plant.plant
        core = self.servo.core
        return {"loop_time_s": time.perf_counter() - wall0, "sim_time_s": n_ticks * T,
                "saturated_steps": p.saturated_steps, "impacts": core.impacts,
                "counters": self.servo.counters(), "fault": core.fault_detail or None}


def run_inline(cfg: RigConfig, out_dir: Path | None,
               progress: Callable[[int, int], None] | None = None, live: object = None,
               summarizer: object = None) -> tuple[dict, dict]:
    """Run inline, log to out_dir/run.mcap if given; returns (messages by topic, facts).
    summarizer: a rig.summary.Summarizer fed every message; then no message is kept
    ({}). With a log it is fed from the log once the run is over, a message at a time:
    in this one process its work would otherwise add to the run's wall time (about 20 ms
    a default cycle), as the multi-process launcher's recording loop does not."""
    from rig.recorder import Recorder, iter_channels

    if cfg.inject.events:
        raise ConfigError("inject.events: fault injection needs the four processes; use "
                          "--clock virtual or --clock wall")
    wall0 = time.perf_counter()
    messages: dict[str, list[tuple[int, dict]]] = {}
    # live: a rig.live.LiveView served every message too
    rec = (Recorder(out_dir / "run.mcap" if out_dir is not None else None, config=cfg,
                    live=live) if out_dir is not None or live is not None else None)
    from_log = summarizer is not None and out_dir is not None
    try:
        def emit(topic: str, t_ns: int, msg: dict) -> None:
            if summarizer is None:
                messages.setdefault(topic, []).append((t_ns, msg))
            elif not from_log:
                summarizer.add(topic, t_ns, msg)
            if rec is not None:
                rec.write(topic, t_ns, msg)

        sink = Batcher(emit, to_ns(LOG_BATCH_S))
        rig = InlineRig(cfg)
        rig.prime()
        rig.sink = sink
        startup = time.perf_counter() - wall0
        facts = rig.run(progress)
        sink.flush()
        # the launcher's words for a safe stop, in the log and the error alike
        stop = f"servo_dsp safe stop: {facts['fault']}" if facts["fault"] else None
        if stop:
            # the last tick's time, as the processes' servo watermark gives it
            t_ns = to_ns(facts["sim_time_s"]) - to_ns(cfg.servo.period_s)
            emit(RIG_FAULTS.topic, t_ns, {"t_ns": t_ns, "process": "servo_dsp",
                                          "reason": stop})
    finally:
        if rec is not None:
            rec.close()
    if stop:
        facts["wall_time_s"] = time.perf_counter() - wall0
        raise RigFaultError("servo_dsp", stop, partial=(messages, facts))
    # start-up: planning, building the cores and loading their compiled kernels; wall
    # time: the run itself, from the first tick to the finished log
    facts["startup_s"] = startup
    from shared.process import peak_rss_mib

    facts["peak_rss_mb"] = {"inline": peak_rss_mib()}
    facts["wall_time_s"] = time.perf_counter() - wall0 - startup
    facts["trajectory"] = rig.traj
    if from_log:
        from rig.summary import TOPICS

        for topic, t_ns, msg in iter_channels(out_dir / "run.mcap", TOPICS):
            summarizer.add(topic, t_ns, msg)
    return messages, facts
