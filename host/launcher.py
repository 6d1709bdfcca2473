"""The launcher: lays out the boards, starts the four processors as OS processes by their
entry points, runs the start-up handshake, records their telemetry into the MCAP (it is
the recorder), watches their heartbeats, and always unlinks every board, also when a
processor dies or hangs (then it stops the others and says which).

Virtual clock: conservative lock-step by watermarks; the same stages as the inline clock,
so the same config and seed give the same telemetry. Wall clock: the same processes paced
on absolute deadlines from one start instant; each reports its lateness and missed
deadlines when it finishes."""

from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from force_dsp.main import main as force_dsp_main
from host.inline import check_timing, run_ticks, table_of
from host.main import main as host_main
from host.trajectory import generate
from plant.main import main as plant_main
from servo_dsp.main import main as servo_main
from shared.board import Board
from shared.boards import PROCESSORS, layouts
from shared.dpram import Doorbell, wait_until
from shared.process import WAIT_S, RunSpec, peak_rss_mib, pss_mib
from shared.records import to_ns
from shared.telemetry import RIG_FAULTS

_CTX = mp.get_context("fork")


class RigFaultError(RuntimeError):
    """A processor died or stopped answering; the message names it."""

    def __init__(self, process: str, message: str) -> None:
        super().__init__(message)
        self.process = process


def run_processes(cfg: dict, out_dir: Path | None,
                  progress: Callable[[int, int], None] | None = None) -> tuple[dict, dict]:
    """Run the four-process rig under cfg's clock (virtual or wall); returns (messages,
    facts) like host.inline.run_inline."""
    from shared.recorder import Recorder

    wall0 = time.perf_counter()
    check_timing(cfg)
    traj = generate(cfg)
    table = table_of(traj)
    n_ticks = run_ticks(cfg, len(traj))
    lay = layouts(len(traj))
    token = f"rig{os.getpid()}_{secrets.token_hex(4)}"
    boards: dict[str, Board] = {}
    procs: dict[str, mp.Process] = {}
    messages: dict[str, list[tuple[int, dict]]] = {}
    rec = Recorder(out_dir / "run.mcap", config=cfg) if out_dir is not None else None
    try:
        for name, parts in lay.items():
            boards[name] = Board.create(f"{token}_{name}", parts)
        bells = {p: Doorbell(_CTX) for p in (*PROCESSORS, "recorder")}
        spec = RunSpec({n: b.segment.name for n, b in boards.items()}, cfg, len(traj), n_ticks,
                       bells, traj.q[0].copy(), traj.qd[0].copy())
        targets = {"plant": (plant_main, (spec,)), "force_dsp": (force_dsp_main, (spec,)),
                   "host": (host_main, (spec, table)), "servo_dsp": (servo_main, (spec,))}
        # Load every compiled kernel here, before the fork: the processes inherit them
        # instead of each loading its own (about 0.6 s apiece).
        from host.inline import InlineRig

        InlineRig(cfg).prime()
        for name, (fn, args) in targets.items():
            procs[name] = _CTX.Process(target=fn, args=args, name=name, daemon=True)
            procs[name].start()
        tel = boards["telemetry"]
        clock = boards["clock"]
        dog = _Watchdog(clock, procs, cfg["run"]["watchdog_s"])
        # The handshake: every processor attached, built and ready before time starts.
        while not all(int(getattr(clock, f"hb_{p}").read()[0]) > 0 for p in PROCESSORS):
            dog.check(set())
            wait_until(lambda: False, 0.005, bell=bells["recorder"])
        startup = time.perf_counter() - wall0
        t_run = time.perf_counter()
        delay = cfg["wall"]["start_delay_s"] if cfg["run"]["clock"] == "wall" else 0.0
        clock.start_ns.write(np.int64(time.monotonic_ns() + int(delay * 1e9)))
        for p in PROCESSORS:
            bells[p].ring()
        done: set[str] = set()
        last: dict[str, dict] = {}
        memory = _MemorySampler(procs)
        while len(done) < len(PROCESSORS):
            got_any = False
            for p in PROCESSORS:
                for topic, t_ns, msg in getattr(tel, p).receive():
                    got_any = True
                    if topic == "done":
                        done.add(p)
                        last[p] = msg
                        continue
                    messages.setdefault(topic, []).append((t_ns, msg))
                    if rec is not None:
                        rec.write(topic, t_ns, msg)
            dog.check(done)
            if not done:
                memory.sample(int(clock.wm_servo_dsp.read()[0]) / max(1, n_ticks))
            if progress is not None:
                progress(int(clock.wm_servo_dsp.read()[0]), n_ticks)
            if not got_any:
                wait_until(lambda: False, 0.002, bell=bells["recorder"])
        for p, proc in procs.items():
            proc.join(10)
            if proc.exitcode != 0:
                raise RigFaultError(p, f"{p} exited with status {proc.exitcode}")
        loop = time.perf_counter() - t_run
    except BaseException as e:
        if "clock" in boards:
            boards["clock"].abort.write(np.int64(1))
        if rec is not None and "clock" in boards:
            # the log says what ended the run, at the rig time the servo had reached
            t_ns = int(boards["clock"].wm_servo_dsp.read()[0]) * to_ns(cfg["servo"]["period_s"])
            who = e.process if isinstance(e, RigFaultError) else "launcher"
            why = (str(e) if isinstance(e, RigFaultError)
                   else "interrupted (SIGINT)" if isinstance(e, KeyboardInterrupt)
                   else f"{type(e).__name__}: {e}")
            rec.write(RIG_FAULTS.topic, t_ns, {"t_ns": t_ns, "process": who, "reason": why})
        for proc in procs.values():
            proc.join(2)
            if proc.is_alive():
                proc.kill()
                proc.join(2)
        raise
    finally:
        if rec is not None:
            rec.close()
        for b in boards.values():
            b.close()
            b.unlink()
    wall = time.perf_counter() - wall0 - startup
    timing = {p: m["timing"] for p, m in last.items() if m.get("timing")}
    facts = {"loop_time_s": loop, "sim_time_s": n_ticks * cfg["servo"]["period_s"],
             "startup_s": startup, "wall_time_s": wall, "trajectory": traj,
             "saturated_steps": None, "impacts": None,
             "peak_rss_mb": {**{p: m["peak_rss_mb"] for p, m in last.items()},
                             "launcher": peak_rss_mib()},
             "pss_mb": memory.peak}
    if timing:
        facts["lateness_s"] = {p: t["lateness_s"] for p, t in timing.items()}
        facts["deadline_misses"] = {p: t["deadline_misses"] for p, t in timing.items()}
        facts["lost_records"] = sum(t.get("lost_records", 0) for t in timing.values())
        facts["dropped_samples"] = sum(t.get("dropped_samples", 0) for t in timing.values())
    return messages, facts


class _MemorySampler:
    """The rig's memory as the sum of its processes' PSS, all read at one instant (a
    forked process shares most pages with its parent, so their RSS add up to far more
    than the rig uses). Keeps the sample with the largest total.

    Reading a process's PSS walks its page tables under its memory-map lock, which
    stalls it for a moment (measured: it raised the wall-clock DSP's p99 lateness from
    0.14 to 1.3 ms when read every 0.5 s), so it is read only at a few points of the run;
    the rig's memory grows with the run (the launcher keeps every message for the
    summary), so the last point is the peak."""

    AT = (0.5, 0.95)  # fractions of the run

    def __init__(self, procs: dict[str, mp.Process]) -> None:
        self.pids = {"launcher": os.getpid(), **{p: proc.pid for p, proc in procs.items()}}
        self.peak: dict[str, float | None] | None = None
        self._due = list(self.AT)

    def sample(self, done: float) -> None:
        if not self._due or done < self._due[0]:
            return
        while self._due and done >= self._due[0]:
            self._due.pop(0)
        now = {p: pss_mib(pid) for p, pid in self.pids.items()}
        if any(v is None for v in now.values()):
            return
        if self.peak is None or sum(now.values()) > sum(self.peak.values()):
            self.peak = now


class _Watchdog:
    """Names the processor that died (its exit status) or hung (its heartbeat stopped
    first: the others stop soon after, waiting for it). Every processor beats at least
    once a servo period while the run goes on."""

    def __init__(self, clock: Board, procs: dict[str, mp.Process], limit_s: float) -> None:
        self.limit_s = limit_s
        self.clock = clock
        self.procs = procs
        now = time.monotonic()
        self.seen = {p: (-1, now) for p in procs}

    def check(self, done: set[str]) -> None:
        for p, proc in self.procs.items():
            if p not in done and proc.exitcode not in (None, 0):
                raise RigFaultError(p, f"{p} exited with status {proc.exitcode} during the run")
        now = time.monotonic()
        for p in self.procs:
            beat = int(getattr(self.clock, f"hb_{p}").read()[0])
            if beat != self.seen[p][0]:
                self.seen[p] = (beat, now)
        waiting = [p for p in self.procs if p not in done]
        if waiting:
            p = min(waiting, key=lambda w: self.seen[w][1])
            quiet = now - self.seen[p][1]
            # building a processor's stage on a loaded machine may take longer than a
            # period's silence is allowed to: before its first beat it gets WAIT_S
            limit = self.limit_s if self.seen[p][0] > 0 else max(self.limit_s, WAIT_S)
            if quiet > limit:
                raise RigFaultError(p, f"{p} stopped answering (no heartbeat for {quiet:.1f} s)")
