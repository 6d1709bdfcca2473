"""The launcher: lays out the boards, starts the four processors as OS processes by their
entry points, records their telemetry into the MCAP (it is the recorder), and always
unlinks every board, also when a processor dies (then it stops the others and says which).

Virtual clock: conservative lock-step by watermarks; the same stages as the inline clock,
so the same config and seed give the same telemetry."""

from __future__ import annotations

import multiprocessing as mp
import os
import secrets
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from force_dsp.main import main as force_dsp_main
from host.inline import check_timing, table_of
from host.main import main as host_main
from host.trajectory import generate
from plant.main import main as plant_main
from servo_dsp.main import main as servo_main
from shared.board import Board
from shared.boards import PROCESSORS, layouts
from shared.dpram import Doorbell, wait_until
from shared.process import RunSpec, peak_rss_mib

_CTX = mp.get_context("fork")


class RigFaultError(RuntimeError):
    """A processor died or stopped answering; the message names it."""


def run_virtual(cfg: dict, out_dir: Path | None,
                progress: Callable[[int, int], None] | None = None) -> tuple[dict, dict]:
    """Run the four-process rig under the virtual clock; returns (messages, facts) like
    host.inline.run_inline."""
    from shared.recorder import Recorder

    wall0 = time.perf_counter()
    check_timing(cfg)
    traj = generate(cfg)
    table = table_of(traj)
    n_ticks = len(traj)
    lay = layouts(n_ticks)
    token = f"rig{os.getpid()}_{secrets.token_hex(4)}"
    boards: dict[str, Board] = {}
    procs: dict[str, mp.Process] = {}
    messages: dict[str, list[tuple[int, dict]]] = {}
    rec = Recorder(out_dir / "run.mcap") if out_dir is not None else None
    try:
        for name, parts in lay.items():
            boards[name] = Board.create(f"{token}_{name}", parts)
        bells = {p: Doorbell(_CTX) for p in (*PROCESSORS, "recorder")}
        spec = RunSpec({n: b.segment.name for n, b in boards.items()}, cfg, n_ticks, n_ticks,
                       bells, traj.q[0].copy(), traj.qd[0].copy())
        targets = {"plant": (plant_main, (spec,)), "force_dsp": (force_dsp_main, (spec,)),
                   "host": (host_main, (spec, table)), "servo_dsp": (servo_main, (spec,))}
        # Load every compiled kernel here, before the fork: the processes inherit them
        # instead of each loading its own (about 0.6 s apiece).
        from host.inline import InlineRig

        InlineRig(cfg).prime()
        startup = time.perf_counter() - wall0
        t_run = time.perf_counter()
        for name, (fn, args) in targets.items():
            procs[name] = _CTX.Process(target=fn, args=args, name=name, daemon=True)
            procs[name].start()
        tel = boards["telemetry"]
        clock = boards["clock"]
        done: set[str] = set()
        rss: dict[str, float] = {}
        while len(done) < len(PROCESSORS):
            got_any = False
            for p in PROCESSORS:
                for topic, t_ns, msg in getattr(tel, p).receive():
                    got_any = True
                    if topic == "done":
                        done.add(p)
                        rss[p] = msg["peak_rss_mb"]
                        continue
                    messages.setdefault(topic, []).append((t_ns, msg))
                    if rec is not None:
                        rec.write(topic, t_ns, msg)
            for p, proc in procs.items():
                if p not in done and proc.exitcode not in (None, 0):
                    raise RigFaultError(f"{p} exited with status {proc.exitcode} during the run")
            if progress is not None:
                progress(int(clock.wm_servo_dsp.read()[0]), n_ticks)
            if not got_any:
                wait_until(lambda: False, 0.002, bell=bells["recorder"])
        for p, proc in procs.items():
            proc.join(10)
            if proc.exitcode != 0:
                raise RigFaultError(f"{p} exited with status {proc.exitcode}")
        loop = time.perf_counter() - t_run
    except BaseException:
        if "clock" in boards:
            boards["clock"].abort.write(np.int64(1))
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
    facts = {"loop_time_s": loop, "sim_time_s": n_ticks * cfg["servo"]["period_s"],
             "startup_s": startup, "wall_time_s": wall, "trajectory": traj,
             "saturated_steps": None, "impacts": None,
             "peak_rss_mb": {**rss, "launcher": peak_rss_mib()}}
    return messages, facts
