"""The launcher: lays out the boards, starts the four processors as OS processes by their
entry points, runs the start-up handshake, records their telemetry into the MCAP (it is
the recorder), watches their heartbeats, and always unlinks every board, also when a
processor dies or hangs (then it stops the others and says which).

Virtual clock: conservative lock-step by watermarks; the same stages as the inline clock,
so the same config and seed give the same telemetry. Wall clock: the same processes paced
on absolute deadlines from one start instant; each reports its lateness and missed
deadlines when it finishes."""

from __future__ import annotations

import contextlib
import gc
import multiprocessing as mp
import os
import secrets
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from force_dsp.main import main as force_dsp_main
from host.main import main as host_main
from host.trajectory import generate
from plant.main import main as plant_main
from rig.faults import Interrupted, RigFaultError, SetupError
from rig.inline import check_timing, run_ticks, table_of
from rig.scheduling import Background, OtherLoad, quiet
from rig.stalls import Watch, per_processor
from servo_dsp.main import main as servo_main
from shared.board import Board
from shared.boards import PROCESSORS, layouts
from shared.config import RigConfig
from shared.dpram import SHM_DIR, Doorbell, remove_dead, wait_until
from shared.ports import LAUNCHER, Handles
from shared.process import WAIT_S, RunSpec, SilenceJudge, peak_rss_mib, pss_mib
from shared.records import to_ns
from shared.telemetry import RIG_FAULTS, as_message

_CTX = mp.get_context("fork")


# Once the run is aborted the processors get this long to hand over their telemetry and
# exit (they see the abort flag within a servo period); any still there is killed.
STOP_S = 2.0
# How long Ctrl-C waits for the servo's e-stop to show in the log before stopping the rig.
ESTOP_WAIT_S = 1.0


def run_processes(cfg: RigConfig, out_dir: Path | None,
                  progress: Callable[[int, int], None] | None = None,
                  live: object = None, summarizer: object = None) -> tuple[dict, dict]:
    """Run the four-process rig under cfg's clock (virtual or wall); returns (messages,
    facts) like rig.inline.run_inline (summarizer: a rig.summary.Summarizer fed every
    message as it comes, and then no message is kept: {}).

    Supervision, and its bounds (docs/faults.md): a processor that dies is noticed by the
    death watch as soon as the kernel has torn it down (a few ms); one that hangs, when its
    heartbeat has stood still for run.watchdog_s (or run.dsp_watchdog_s for a DSP, through
    the host's executive); a safe stop, when the servo says so. Then the abort flag goes
    up, the servo (if alive) sends zero torque at once, the rest stop within STOP_S (or are
    killed), the log is finished with a /rig/faults event naming the processor, and every
    board is unlinked. Ctrl-C (SIGINT) only raises a flag that the recording loop acts on
    (the operator's e-stop, then the stop), so it never cuts a message or the log short."""
    from rig.recorder import Recorder

    wall0 = time.perf_counter()
    others = OtherLoad()  # what other programs take of the cores while the rig starts
    check_timing(cfg)
    traj = generate(cfg)
    table = table_of(traj)
    n_ticks = run_ticks(cfg, len(traj))
    lay = layouts(traj.rows)  # the table holds one task cycle
    remove_dead()  # a rig whose every process was killed at once left its boards
    _check_shm(lay)
    token = f"rig{os.getpid()}_{secrets.token_hex(4)}"
    boards: dict[str, Board] = {}
    lines: _Lines | None = None  # the launcher's handles, once the boards exist
    procs: dict[str, mp.Process] = {}
    # live: a rig.live.LiveView served every message too
    rec = (Recorder(out_dir / "run.mcap" if out_dir is not None else None, config=cfg,
                    live=live) if out_dir is not None or live is not None else None)
    log = _Log(rec, summarizer)
    bells: dict[str, Doorbell] = {}
    deaths: _DeathWatch | None = None
    pss: dict[str, float] | None = None
    sigint = _Sigint()
    try:
        # Load every compiled kernel here, before the fork: the processes inherit them
        # instead of each loading its own (about 0.6 s apiece). Before the boards, too:
        # until the processors run (and watch this launcher) a kill of this process
        # leaves its boards to the next launcher's remove_dead.
        from rig.inline import InlineRig

        InlineRig(cfg).prime(copy_first=False)  # a rig built to be thrown away
        # the collection before the fork (below) here, before the boards: it takes a
        # tenth of a second or more, and until the processors run a kill of this process
        # leaves the boards behind
        gc.collect()
        for name, parts in lay.items():
            try:
                boards[name] = Board.create(f"{token}_{name}", parts)
            except OSError as e:  # /dev/shm filled up since the check
                raise SetupError(f"{SHM_DIR}: no room for the {name} board "
                                 f"({Board.size(parts) / 2**20:.1f} MiB): "
                                 f"{e.strerror or e}") from None
        lines = _Lines(Handles(LAUNCHER, {n: b.segment.name for n, b in boards.items()},
                               traj.rows, {n: b.segment for n, b in boards.items()}))
        bells = {p: Doorbell(_CTX) for p in (*PROCESSORS, "recorder")}
        spec = RunSpec({n: b.segment.name for n, b in boards.items()}, cfg, traj.rows, n_ticks,
                       bells, traj.q[0].copy(), traj.qd[0].copy(), os.getpid(),
                       None if out_dir is None else str(out_dir))
        targets = {"plant": (plant_main, (spec,)), "force_dsp": (force_dsp_main, (spec,)),
                   "host": (host_main, (spec, table)), "servo_dsp": (servo_main, (spec,))}
        # Fork with every object the processes inherit frozen: the cyclic collector in a
        # child then never walks them, and its writes to their headers no longer copy
        # every page of the launcher's heap into each child (366 -> 233 MiB of PSS for
        # the default run). Unfrozen here once they are started: a launcher that runs
        # many rigs (the benches) still collects its cycles. (Collected above.)
        gc.freeze()
        try:
            for name, (fn, args) in targets.items():
                procs[name] = _CTX.Process(target=fn, args=args, name=name, daemon=True)
                procs[name].start()
                with contextlib.suppress(OSError):  # its own group, as it sets itself
                    os.setpgid(procs[name].pid, procs[name].pid)
        finally:
            gc.unfreeze()
        sigint.install([p.pid for p in procs.values()])
        clock = lines
        log.boxes = [(p, lines.telemetry[p]) for p in PROCESSORS]
        dog = _Watchdog(clock, procs, cfg.run.watchdog_s, cfg.run.dsp_watchdog_s,
                        log)
        deaths = _DeathWatch(procs, clock, bells, _ABORT_LOCK)
        # The handshake: every processor attached, built and ready before time starts.
        while not all(int(getattr(clock, f"hb_{p}").read()[0]) > 0 for p in PROCESSORS):
            log.pump()
            dog.check()
            sigint.check(dog)
            wait_until(lambda: False, 0.005, bell=bells["recorder"])
        startup = time.perf_counter() - wall0
        t_run = time.perf_counter()
        pids = [p.pid for p in procs.values()]
        alone = quiet(others.share(pids))
        clock.contended.put(int(not alone))  # the lock-step waits' policy (scheduling.py)
        delay = cfg.wall.start_delay_s if cfg.run.clock == "wall" else 0.0
        # what the machine gives the rig from the start instant on (rig/stalls.py)
        watch = (Watch({p: proc.pid for p, proc in procs.items()})
                 if cfg.run.clock == "wall" else None)
        clock.start_ns.write(np.int64(time.monotonic_ns() + int(delay * 1e9)))
        dog.restart(time.monotonic() + delay)  # they sleep until the start instant
        for p in PROCESSORS:
            bells[p].ring()
        try:
            # recording and supervising only where the processors leave a core idle
            with Background(rec.writer if rec is not None else None, enabled=alone,
                            children=pids, chain=pids, contended=clock.contended,
                            native=live.threads() if live is not None else ()) as bg:
                while len(log.done) < len(PROCESSORS):
                    bg.tick()
                    got_any = log.pump()
                    dog.check()
                    sigint.check(dog)
                    if progress is not None:
                        progress(clock.wm_servo_dsp.get(), n_ticks)
                    if not got_any:
                        wait_until(lambda: False, 0.002, bell=bells["recorder"])
        except KeyboardInterrupt:
            # the operator's e-stop: the host relays it to the servo, which trips and
            # logs its safe stop; then the rig is stopped like any other
            clock.estop_request.write(np.int64(1))
            give_up = time.monotonic() + ESTOP_WAIT_S
            while "servo_dsp" not in log.done and procs["servo_dsp"].exitcode is None \
                    and time.monotonic() < give_up:
                try:
                    got = log.pump()
                except RigFaultError:  # the servo's safe stop, as asked
                    break
                if not got:
                    wait_until(lambda: False, 0.002, bell=bells["recorder"])
            raise
        machine, kernel = watch.end() if watch is not None else (None, {})
        # every processor has said done: nothing more comes, so the log is finished here,
        # which ends the run's wall time (as inline: first tick to finished log; the PSS
        # read and the processors' exit below are the launcher's report and tear-down)
        if rec is not None:
            rec.close()
        wall = time.perf_counter() - t_run
        pss = _rig_pss(procs)  # every processor has finished and waits for its release
        clock.release.write(np.int64(1))  # sync: they exit on it
        for p in PROCESSORS:
            bells[p].ring()
        for p, proc in procs.items():
            proc.join(10)
            if proc.exitcode != 0:
                raise RigFaultError(p, f"{p} exited with status {proc.exitcode}")
        loop = time.perf_counter() - t_run
    except BaseException as e:
        if lines is not None:
            clock = lines
            with _ABORT_LOCK:  # the death watch may be writing these registers too
                if int(clock.abort.read()[0]) == 0:
                    if isinstance(e, RigFaultError) and e.process in PROCESSORS:
                        clock.faulted.write(np.int64(PROCESSORS.index(e.process) + 1))
                    clock.abort.write(np.int64(1))  # sync: every processor stops on it
            for bell in bells.values():
                bell.ring()
            _stop(procs, log)
            # the log says what ended the run, at the rig time the servo had reached
            t_ns = int(clock.wm_servo_dsp.read()[0]) * to_ns(cfg.servo.period_s)
            who = e.process if isinstance(e, RigFaultError) else "launcher"
            why = (str(e) if isinstance(e, RigFaultError)
                   else f"interrupted ({_signal_name(e)})" if isinstance(e, KeyboardInterrupt)
                   else f"{type(e).__name__}: {e}")
            log.write(RIG_FAULTS.topic, t_ns, {"t_ns": t_ns, "process": who, "reason": why})
            if e is log.safe_stop:
                # what the run showed up to a processor's own safe stop, as inline hands it
                # over: every processor flushed its telemetry before it exited (_stop)
                # (the servo's tick of its stop is logged, not handed off)
                ticks = int(clock.wm_servo_dsp.read()[0]) + (e.process == "servo_dsp")
                e.partial = (log.messages, {
                    "sim_time_s": ticks * cfg.servo.period_s,
                    "wall_time_s": time.perf_counter() - wall0, "trajectory": traj,
                    "fault": str(e), "counters": _counters(log.done)})
        else:
            _stop(procs, log)
        raise
    finally:
        sigint.restore()
        if deaths is not None:
            deaths.close()
        if lines is not None:
            log.boxes = []
            lines.close()
        for b in boards.values():  # first: nothing below may leave a segment behind
            b.close()
            b.unlink()
        if rec is not None:
            rec.close()
    last = log.done
    timing = {p: m["timing"] for p, m in last.items() if m.get("timing")}
    counters = _counters(last)
    facts = {"loop_time_s": loop, "sim_time_s": n_ticks * cfg.servo.period_s,
             "startup_s": startup, "wall_time_s": wall, "trajectory": traj,
             "saturated_steps": None, "impacts": None,
             "peak_rss_mb": {**{p: m["peak_rss_mb"] for p, m in last.items()},
                             "launcher": peak_rss_mib()},
             "pss_mb": pss, "counters": counters, "timing": timing}
    if timing:
        facts["lateness_s"] = {p: t["lateness_s"] for p, t in timing.items()}
        facts["stalls"] = per_processor(timing, kernel)
        facts["machine"] = machine
        facts["deadline_misses"] = {p: t["deadline_misses"] for p, t in timing.items()}
        facts["lost_records"] = sum(t.get("lost_records", 0) for t in timing.values())
        facts["dropped_samples"] = sum(t.get("dropped_samples", 0) for t in timing.values())
        facts["stale_resolver_reads"] = sum(t.get("stale_resolver_reads", 0)
                                            for t in timing.values())
    return log.messages, facts


_ABORT_LOCK = threading.Lock()


def _counters(done: dict[str, dict]) -> dict[str, int]:
    """The processors' data integrity counters, summed over their last words."""
    counters: dict[str, int] = {}
    for m in done.values():
        for key, n in (m.get("counters") or {}).items():
            counters[key] = counters.get(key, 0) + n
    return counters


class _Lines:
    """The launcher's handles, as the ports' table (shared/ports.py) gives them: it writes
    the run's control lines (start_ns, abort, contended, faulted, estop_request, release)
    and reads the heartbeats, the servo's watermark (the progress), the executive's
    silent_dsp and every telemetry mailbox. (It creates and unlinks the boards themselves.)"""

    def __init__(self, h: Handles) -> None:
        for part in ("start_ns", "abort", "contended", "faulted", "estop_request", "release"):
            setattr(self, part, h.writer(f"clock.{part}"))
        self.silent_dsp = h.reader("clock.silent_dsp")
        self.wm_servo_dsp = h.reader("clock.wm_servo_dsp")
        for p in PROCESSORS:
            setattr(self, f"hb_{p}", h.reader(f"clock.hb_{p}"))
        self.telemetry = {p: h.reader(f"telemetry.{p}") for p in PROCESSORS}
        self._handles = h

    def close(self) -> None:
        """Drop the handles, so closing the boards unmaps them."""
        self._handles.close()
        self.__dict__.clear()


class _Sigint:
    """Ctrl-C, SIGTERM (`timeout`, systemd, `docker stop`) and SIGHUP (a closed terminal)
    as a flag: the handler only notes it, and the recording loop raises Interrupted
    where it is safe (between messages), so a message, the MCAP or the stop itself is
    never cut in half; a second signal while stopping changes nothing.

    The processors have process groups of their own (shared/process.py watch_launcher),
    so the shell's job control no longer reaches them: Ctrl-Z (SIGTSTP) stops them here
    before the launcher stops itself, and the launcher continues them when it is
    continued, then counts their silence afresh (a stopped rig is not a hung one)."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.hit: int | None = None
        self.resumed = False
        self._old: dict[int, object] = {}
        self._pids: list[int] = []

    def install(self, pids: list[int]) -> None:
        if threading.current_thread() is threading.main_thread():
            self._pids = pids
            for sig in self.SIGNALS:
                self._old[sig] = signal.signal(sig, self._note)
            self._old[signal.SIGTSTP] = signal.signal(signal.SIGTSTP, self._suspend)

    def _note(self, signum: int, frame: object) -> None:
        if self.hit is None:
            self.hit = signum

    def _suspend(self, signum: int, frame: object) -> None:
        for pid in self._pids:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGSTOP)
        signal.signal(signal.SIGTSTP, signal.SIG_DFL)
        os.kill(os.getpid(), signal.SIGTSTP)  # stopped here until the shell continues us
        signal.signal(signal.SIGTSTP, self._suspend)
        for pid in self._pids:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGCONT)
        self.resumed = True

    def check(self, dog: _Watchdog | None = None) -> None:
        if self.resumed:
            self.resumed = False
            if dog is not None:
                dog.restart(time.monotonic())
        if self.hit is not None:
            signum, self.hit = self.hit, None
            raise Interrupted(signum)

    def restore(self) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}


def _signal_name(e: BaseException) -> str:
    return e.signal_name if isinstance(e, Interrupted) else "SIGINT"


def _check_shm(lay: dict[str, tuple]) -> None:
    """Refuse to start, in one line, where /dev/shm cannot hold the boards (Docker's
    default is 64 MB; a full one fails the same way): the run would die of a SIGBUS at
    its first write to a page the tmpfs cannot give."""
    need = sum(Board.size(parts) for parts in lay.values())
    try:
        st = os.statvfs(SHM_DIR)
    except OSError as e:
        raise SetupError(f"{SHM_DIR}: cannot use it for the boards: {e.strerror or e}"
                         ) from None
    free = st.f_bavail * st.f_frsize
    if free < need:
        raise SetupError(f"{SHM_DIR} has {free / 2**20:.1f} MiB free; the boards of this run "
                         f"need {need / 2**20:.1f} MiB (give the container a bigger "
                         f"/dev/shm)")


class _Log:
    """The recorder's side of the telemetry mailboxes: every message into the MCAP and
    into the summarizer (or, without one, into memory for the summary), and each
    processor's last word: "done" (with a safe stop's reason, if any), "error" (why it
    failed) or "aborted"."""

    def __init__(self, rec, summarizer) -> None:  # noqa: ANN001 - Recorder, Summarizer
        self.rec = rec
        self.summarizer = summarizer
        self.boxes: list = []
        self.messages: dict[str, list[tuple[int, dict]]] = {}
        self.done: dict[str, dict] = {}
        self.errors: dict[str, str] = {}
        self.safe_stop: RigFaultError | None = None  # a processor's own safe stop, raised

    def write(self, topic: str, t_ns: int, msg: dict) -> None:
        if self.summarizer is not None:
            self.summarizer.add(topic, t_ns, msg)
        else:
            self.messages.setdefault(topic, []).append((t_ns, msg))
        if self.rec is not None and not self.rec.closed:  # closed: a fault after the end
            self.rec.write(topic, t_ns, msg)

    def pump(self) -> bool:
        """Receive what the processors have sent; True if anything came."""
        got = False
        for p, box in self.boxes:
            for topic, t_ns, msg in box.receive():
                got = True
                if topic == "done":
                    self.done[p] = msg
                    if msg.get("fault"):
                        stop = RigFaultError(p, f"{p} safe stop: {msg['fault']}")
                        self.safe_stop = self.safe_stop or stop
                        raise stop
                elif topic == "error":
                    self.errors[p] = msg["reason"]
                elif topic != "aborted":
                    self.write(topic, t_ns, as_message(topic, msg))
        return got


def _stop(procs: dict[str, mp.Process], log: _Log) -> None:
    """After the abort: keep recording while the processors hand over and exit, for at
    most STOP_S; then kill whatever is left (a stopped process, too)."""
    give_up = time.monotonic() + STOP_S
    pumping = True
    while any(p.exitcode is None for p in procs.values()) and time.monotonic() < give_up:
        try:
            got = log.pump() if pumping else False
        except RigFaultError:  # a safe stop's "done" while stopping: already stopping
            got = True
        except Exception:  # noqa: BLE001 - the recorder failed: let them exit unrecorded
            pumping = False
            got = False
        if not got:
            time.sleep(0.002)
    for proc in procs.values():
        if proc.exitcode is None:
            proc.kill()
    for proc in procs.values():
        proc.join(1)
    try:
        log.pump()  # the last words of those that exited meanwhile
    except Exception:  # noqa: BLE001, S110
        pass


def _rig_pss(procs: dict[str, mp.Process]) -> dict[str, float] | None:
    """The rig's memory as each process's PSS, all read at one instant: the end of the
    run, every processor finished but not yet released (shared/process.py Peer.finish),
    when the launcher holds every message and each processor all it built: the peak. A
    forked process shares most pages with its parent, so their RSS add up to far more
    than the rig uses; their PSS add up to what it uses.

    Reading a process's PSS walks its page tables under its memory-map lock, about 3 ms
    a process, and stalls it meanwhile (it raised the wall-clock DSP's p99 lateness from
    0.14 to 1.3 ms when read every 0.5 s): at the end it costs the run nothing else. Read
    during the run instead, it waited for the recording loop, which runs at the idle
    policy and so only got a core when a processor found its telemetry mailbox full and
    stopped the chain. None if a process was gone."""
    now = {"launcher": pss_mib(os.getpid()), **{p: pss_mib(proc.pid) for p, proc in
                                                 procs.items()}}
    return None if any(v is None for v in now.values()) else now


class _DeathWatch:
    """A thread that blocks on the processors' exit sentinels and raises the abort flag
    the moment one dies, so the servo's zero torque does not wait for the recording loop
    (which may be busy compressing a chunk). The main loop then names the dead one.
    It writes the registers the main thread writes on a fault (faulted, abort); a seqlock
    register takes one writer at a time, so both write under _ABORT_LOCK, and only the
    first to find the abort flag down writes them."""

    def __init__(self, procs: dict[str, mp.Process], clock: _Lines,
                 bells: dict[str, Doorbell], lock: threading.Lock) -> None:
        import sys

        self.procs, self.clock, self.bells, self.lock = procs, clock, bells, lock
        self._stop_r, self._stop_w = os.pipe()
        # the main thread must hand over the GIL promptly when a death wakes this one
        self._interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._interval, 5e-4))
        self._thread = threading.Thread(target=self._watch, name="death-watch", daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        from multiprocessing.connection import wait

        alive = {proc.sentinel: name for name, proc in self.procs.items()}
        while alive:
            ready = wait([*alive, self._stop_r])
            if self._stop_r in ready:
                return
            for sentinel in ready:
                name = alive.pop(sentinel)
                if not self._failed(self.procs[name].pid):
                    continue
                with self.lock:  # a seqlock register takes one writer at a time
                    if int(self.clock.abort.read()[0]):
                        return  # the main thread is stopping the rig already
                    self.clock.faulted.write(np.int64(PROCESSORS.index(name) + 1))
                    self.clock.abort.write(np.int64(1))  # sync: every processor stops on it
                for bell in self.bells.values():
                    bell.ring()
                return

    @staticmethod
    def _failed(pid: int) -> bool:
        """Whether the process that just ended failed (killed, or a non-zero status). Its
        status is peeked (WNOWAIT), not collected: the main thread's join reaps it, and
        two threads reaping one child race (the loser sees no status at all)."""
        try:
            info = os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
        except ChildProcessError:  # already reaped by the main thread: it saw the status
            return False
        if info is None:
            return False
        return info.si_code != os.CLD_EXITED or info.si_status != 0

    def close(self) -> None:
        import sys

        os.write(self._stop_w, b"x")
        self._thread.join(2)
        os.close(self._stop_r)
        os.close(self._stop_w)
        sys.setswitchinterval(self._interval)


class _Watchdog:
    """Names the processor that died (its exit status, and its own last word if it
    managed one), or hung: its heartbeat stood still for limit_s (a waiting processor
    keeps beating, so only the one that stopped goes quiet), or the host's executive
    found a DSP silent for dsp_limit_s."""

    def __init__(self, clock: _Lines, procs: dict[str, mp.Process], limit_s: float,
                 dsp_limit_s: float, log: _Log) -> None:
        self.limit_s = limit_s
        self.dsp_limit_s = dsp_limit_s
        self.clock = clock
        self.procs = procs
        self.log = log
        now = time.monotonic()
        self.seen = {p: (-1, now) for p in procs}
        self.judge = SilenceJudge(limit_s)

    def _last_word(self, p: str) -> str:
        """": why", from the error a dead processor sent before it exited. It may have
        sent it after the recording loop's last look (it sends, then exits): look again,
        its mailbox is still there."""
        if p not in self.log.errors:
            with contextlib.suppress(Exception):
                self.log.pump()
        why = self.log.errors.get(p)
        return f": {why}" if why else ""

    def restart(self, at: float) -> None:
        """Count every processor's silence from `at` (time.monotonic), the start instant."""
        self.seen = {p: (beat, at) for p, (beat, _) in self.seen.items()}
        self.judge = SilenceJudge(self.limit_s)

    def check(self) -> None:
        done = self.log.done
        faulted = int(self.clock.faulted.read()[0])  # the death watch saw one die first
        if faulted and self.procs[PROCESSORS[faulted - 1]].exitcode not in (None, 0):
            p = PROCESSORS[faulted - 1]
            raise RigFaultError(p, f"{p} exited with status {self.procs[p].exitcode} during "
                                "the run" + self._last_word(p))
        for p, proc in self.procs.items():
            # exit 3 is an orderly stop on the abort: a consequence, never the cause
            if p not in done and proc.exitcode not in (None, 0, 3):
                raise RigFaultError(p, f"{p} exited with status {proc.exitcode} during the run"
                                    + self._last_word(p))
        silent = int(self.clock.silent_dsp.read()[0])
        if silent:
            p = PROCESSORS[silent - 1]
            raise RigFaultError(p, f"{p} stopped answering (the host's executive saw no "
                                f"heartbeat for {self.dsp_limit_s:g} s)")
        now = time.monotonic()
        for p in self.procs:
            beat = int(getattr(self.clock, f"hb_{p}").read()[0])
            if beat != self.seen[p][0]:
                self.seen[p] = (beat, now)
                self.judge.beat(self.procs[p].pid)
        waiting = [p for p in self.procs if p not in done]
        if waiting:
            p = min(waiting, key=lambda w: self.seen[w][1])
            quiet = now - self.seen[p][1]
            # building a processor's stage on a loaded machine may take longer than a
            # period's silence is allowed to: before its first beat it gets WAIT_S
            limit = self.limit_s if self.seen[p][0] > 0 else max(self.limit_s, WAIT_S)
            # and the kernel shows it hung (stopped, asleep or spinning), not starved
            why = (self.judge.verdict(self.procs[p].pid, quiet - (limit - self.limit_s), now)
                   if quiet > limit - self.limit_s else None)
            if why:
                raise RigFaultError(p, f"{p} stopped answering (no heartbeat for "
                                    f"{quiet:.1f} s: {why})")
