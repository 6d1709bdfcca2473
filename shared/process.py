"""What every processor's process main shares: attaching to the boards, its telemetry
sink, the start-up handshake, its heartbeat, and waiting on a watermark with a timeout
(nothing may hang)."""

from __future__ import annotations

import contextlib
import gc
import os
import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from shared.config import RigConfig
from shared.dpram import Doorbell, fence, remove
from shared.pacing import Aborted, Pacer, tighten_timer_slack
from shared.ports import PROCESSORS, Handles, PortError, after, consumers, port, waits, wakes
from shared.telemetry import Batcher

WAIT_S = 60.0  # longest any process waits for a peer before it gives up
# After an abort a processor hands the recorder what it still holds for at most this long
# (the launcher drains the mailboxes meanwhile); then it exits regardless.
FLUSH_S = 1.0
# A finished processor waits this long at most for the launcher to read its memory and
# release it (the launcher may be gone).
RELEASE_S = 5.0
# A wait polls (a computing producer) or yields (while the chain runs elsewhere) for at
# most this long, then sleeps on its doorbell (a tick's work is well under a millisecond;
# one that takes longer has stalled or stopped).
_POLL_S = 0.005
# A poll that has lasted this long may share its core with the producer (or the producer
# lost its core): from then on each look yields the core. Not before: under EEVDF (Linux
# 6.6 on) every sched_yield() pushes the yielder's virtual deadline out by a slice, so a
# poller that yields all the time soon loses its core to any runnable thread, even an
# idle-class one, for a whole slice (about a millisecond), and misses the hand-off.
_SHARE_S = 0.0003
# A processor waiting for room in its telemetry mailbox beats this often; one that
# watches the launcher's exit (the servo) far oftener: when the launcher dies its mailbox
# fills, and the servo waits there, and must still see the death within a period.
_ROOM_LOOK_S = 0.05
_EXIT_LOOK_S = 0.001
# When the launcher is gone the processors that do not watch it (all but the servo) wait
# this long before they unlink the boards and exit: the servo's zero torque goes first.
_ORPHAN_YIELD_S = 0.02


def peak_rss_mib() -> float:
    """This process's peak resident set, MiB: VmHWM of /proc/self/status (getrusage's
    ru_maxrss survives exec, so a process started from a large one would report its
    parent's peak)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# Under the wall clock the processors ask for this nice value: above the launcher, which
# records (decoding telemetry, compressing MCAP chunks) and must not delay a deadline.
WALL_NICE = -10


def _raise_priority(realtime: int = 0) -> bool:
    """Ask for SCHED_FIFO at priority realtime (0: do not) and, failing that or besides,
    for WALL_NICE; False where this user may have neither (then the scheduler shares the
    cores evenly with the recorder and every other program, and the stall figures show
    it). Under SCHED_FIFO a due processor takes a core from any normal program at once;
    it cannot hold it: every wait of the wall clock sleeps (it spins wall.spin_s at most),
    and the kernel keeps 5 % of each second for the normal policy anyway."""
    fifo = False
    if realtime > 0 and hasattr(os, "SCHED_FIFO"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(realtime))
            fifo = True
        except OSError:
            pass
    try:
        os.setpriority(os.PRIO_PROCESS, 0, WALL_NICE)
        return True
    except (OSError, AttributeError):
        return fifo


def pss_mib(pid: int | str = "self") -> float | None:
    """A process's proportional set size, MiB: pages shared with the other forked
    processes count a share each, so the PSS of processes sampled at one instant add up
    to what they really use (/proc/PID/smaps_rollup; None where the kernel does not give
    it or the process is gone)."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                if line.startswith("Pss:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return None


_CLK_TCK = os.sysconf("SC_CLK_TCK")


def process_state(pid: int) -> tuple[str, float] | None:
    """(state, CPU seconds used) of a process as the kernel sees it (/proc/PID/stat: R
    runnable, S asleep, D in the kernel, T stopped, Z dead); None if it is gone."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
    except OSError:
        return None
    fields = data[data.rindex(b")") + 2:].split()
    return fields[0].decode(), (int(fields[11]) + int(fields[12])) / _CLK_TCK


class SilenceJudge:
    """Whether a processor whose heartbeat has stood still for more than limit_s is hung,
    judged by what the kernel says it is doing, not by the wall alone: on a busy machine
    a process can be runnable and get no core for a second.

    Hung: gone; stopped (SIGSTOP) for limit_s or more; asleep without beating (every wait
    of the rig beats, so that is a deadlock or a stall); or spinning: runnable and using
    at least SPIN_SHARE of a core meanwhile without a beat. Not hung: runnable but
    starved (it used less), or in the kernel (D: paging, I/O). Looks at the process at
    most every look_s (a tenth of the limit), so it costs nothing while beats come."""

    SPIN_SHARE = 0.25

    def __init__(self, limit_s: float) -> None:
        self.limit_s = limit_s
        self.look_s = limit_s / 10
        self._seen: dict[int, dict] = {}

    def beat(self, pid: int) -> None:
        """Its heartbeat moved: forget what was seen of its silence."""
        self._seen.pop(pid, None)

    def verdict(self, pid: int, quiet_s: float, now: float) -> str | None:
        """None while it is not hung (or not yet looked at); else why it is."""
        if quiet_s < self.look_s:
            return None
        seen = self._seen.setdefault(pid, {"at": -1e9, "first": None, "stopped": None,
                                           "state": None})
        if now - seen["at"] >= self.look_s:
            seen["at"] = now
            st = process_state(pid)
            if st is None or st[0] in "ZX":
                seen["state"] = "dead"
            else:
                seen["state"] = st[0]
                if seen["first"] is None:
                    seen["first"] = (now, st[1])
                seen["cpu"] = st[1]
                stopped = st[0] in "Tt"
                seen["stopped"] = (seen["stopped"] or now) if stopped else None
        if quiet_s <= self.limit_s:
            return None
        state = seen["state"]
        if state == "dead":
            return "it is gone"
        if state in ("T", "t"):
            return ("stopped by a signal" if now - seen["stopped"] >= self.limit_s
                    else None)
        if state == "R":
            t0, cpu0 = seen["first"]
            window = now - t0
            if window >= self.limit_s / 2 and seen["cpu"] - cpu0 >= self.SPIN_SHARE * window:
                return "spinning without a heartbeat"
            return None  # runnable, but the machine gives it no core: starved, not hung
        if state == "D":
            return None
        return "asleep without a heartbeat"


@dataclass
class RunSpec:
    """Everything a process main needs, handed over at start (picklable)."""

    names: dict[str, str]
    cfg: RigConfig
    table_rows: int
    n_ticks: int
    bells: dict[str, Doorbell]
    q0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    qd0: np.ndarray = field(default_factory=lambda: np.zeros(2))
    launcher_pid: int = 0  # the parent each processor watches (0: the one that forked it)
    out_dir: str | None = None  # where the servo leaves its own record if orphaned


_PR_SET_PDEATHSIG = 1
# The signal the kernel sends a processor when its launcher dies (PR_SET_PDEATHSIG): one
# nothing else sends, so its arrival alone says so.
LAUNCHER_GONE = signal.SIGUSR2


def watch_launcher(launcher_pid: int, gone: Callable[[], None]) -> None:
    """Make this process (a processor, just forked) stop safely when its launcher dies,
    however it dies, and not otherwise.

    - It leaves the launcher's process group for one of its own, so a signal to that
      group (Ctrl-C, SIGHUP from a closed terminal, `timeout`, `kill -9 -PGID`) reaches
      the launcher alone, which stops the processors in order; it ignores SIGINT and
      SIGTTOU (a background group may write to the terminal).
    - The kernel sends it LAUNCHER_GONE when the launcher's thread that started it exits
      (PR_SET_PDEATHSIG), which it does only by dying: that thread runs the rig until
      every processor has exited. The handler runs gone(). A SIGHUP finding the parent
      no longer the launcher (the kernel's hang-up of an orphaned, stopped process
      group) does the same; one while the launcher lives is the launcher's to act on.
      SIGTERM ends a processor as it always did (the launcher names it).
    Chosen over a pipe whose EOF tells: the kernel does the watching, so no tick pays for
    a look and no thread shares the GIL. The launcher may already be gone by the time
    prctl() runs: that is checked after it."""
    import ctypes

    with contextlib.suppress(OSError):
        os.setpgid(0, 0)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTTOU, signal.SIG_IGN)
    launcher = launcher_pid or os.getppid()

    def on_hangup(signum: int, frame: object) -> None:
        if os.getppid() != launcher:
            gone()

    signal.signal(LAUNCHER_GONE, lambda signum, frame: gone())
    signal.signal(signal.SIGHUP, on_hangup)
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(LAUNCHER_GONE), 0, 0, 0)
    if os.getppid() != launcher:
        gone()


# The kernel's flag on a task that has begun to exit (include/linux/sched.h), in the
# flags field of /proc/PID/stat: set once the task acts on a kill, before its memory is
# torn down. Before that, from the kill() itself, SIGKILL is in the pending set of every
# thread of the process (the "signal" field), even while the launcher waits for a core
# (its threads step aside to the idle class while a rig runs, rig/scheduling.py).
_PF_EXITING = 0x4
_SIGKILL_PENDING = 1 << (signal.SIGKILL - 1)


def exiting_in_stat(stat: bytes) -> bool:
    """Whether a /proc/PID/stat line says its process is killed, exiting or gone."""
    if not stat:
        return True
    # the command name (field 2) may hold spaces and parentheses; after its last ")"
    # come the state, ..., the flags (the 7th), ..., the pending signals (the 29th)
    f = stat[stat.rindex(b")") + 2:].split(maxsplit=29)
    return (f[0] in (b"Z", b"X") or bool(int(f[6]) & _PF_EXITING)
            or bool(int(f[28]) & _SIGKILL_PENDING))


class ExitWatch:
    """Whether a process (the launcher) has been killed or has begun to exit, by one
    read of its /proc/PID/stat, about 3 us. The death signal (watch_launcher) comes only
    once the dying process has run its exit and the kernel has torn its memory down: up
    to 100 ms or more when the launcher's threads wait for a core, past the servo's two
    periods; the pending SIGKILL is there from the kill, so the servo looks at every
    beat (a process that cannot be watched so, without /proc, is left to the signal)."""

    def __init__(self, pid: int) -> None:
        try:
            self._fd: int | None = os.open(f"/proc/{pid}/stat", os.O_RDONLY)
        except OSError:
            self._fd = None

    def exiting(self) -> bool:
        if self._fd is None:
            return False
        try:
            stat = os.pread(self._fd, 1024, 0)
        except OSError:  # reaped: the file is gone with it
            return True
        return exiting_in_stat(stat)

    def close(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


class Peer:
    """One process's view of the boards: the handles the ports' table gives it
    (shared/ports.py; `writer`, `reader`), its telemetry sink, and its part of the
    lock-step hand-offs as the table derives them (`await_tick`, `hand_off`)."""

    def __init__(self, spec: RunSpec, me: str) -> None:
        self.spec = spec
        self.me = me
        self._launcher_exit: ExitWatch | None = None  # watch_launcher_exit
        # called, in order, when the launcher is gone (the servo's zero torque)
        self.on_orphan: list[Callable[[int], None]] = []
        # Ctrl-C and the like reach the launcher alone, which stops the processors through
        # the abort flag, so the log is finished in order; its death stops them here
        watch_launcher(spec.launcher_pid, self._launcher_gone)
        self.ports = Handles(me, spec.names, spec.table_rows)
        self.bell = spec.bells[me]
        box = self.writer(f"telemetry.{me}")

        def emit(topic: str, t_ns: int, msg: dict) -> None:
            item = [topic, int(t_ns), msg]
            if box.send(item, wait_s=0.0):  # (no wait_s would write over unread bytes)
                return
            # the recorder is behind: wait for room, beating (waiting is not hanging)
            give_up = time.monotonic() + self._send_wait_s
            look = _ROOM_LOOK_S if self._launcher_exit is None else _EXIT_LOOK_S
            while not box.send(item, wait_s=min(look, self._send_wait_s)):
                if time.monotonic() > give_up:
                    raise TimeoutError(f"{me}: the recorder stopped reading telemetry")
                self.beat()

        self._send_wait_s = WAIT_S  # FLUSH_S once the rig is stopping

        # packed after each hand-off, as rows (the recorder splits the columns)
        self.sink = Batcher(emit, int(0.1e9), deferred=True, rows=True)
        self._box = box
        # called while this process waits for a peer (the host's executive watches the
        # DSPs' heartbeats from there)
        self.on_wait: Callable[[], None] | None = None
        self._hb = self.writer(f"clock.hb_{me}")
        self.writer(f"clock.pid_{me}").put(os.getpid())  # for the watchdogs' judge
        self._abort = self.reader("clock.abort")
        self._contended = self.reader("clock.contended")
        self._start = self.reader("clock.start_ns")
        self._release = self.reader("clock.release")
        # every watermark the table lets me read, and mine; the doorbells I ring
        self._wm = {p: self.reader(f"clock.wm_{p}") for p in PROCESSORS
                    if p != me and me in port(f"clock.wm_{p}").readers}
        self._wm[me] = self.writer(f"clock.wm_{me}")
        self._mine_asleep = self.writer(f"clock.asleep_{me}")
        self._waits = [(w.producer, w.need, None if w.busy is None else
                        tuple((self._wm[v], o) for v, o in w.busy)) for w in waits(me)]
        self._wake_names = wakes(me)
        self._asleep = {r: self.reader(f"clock.asleep_{r}") for r in self._wake_names}
        self.beats = 0
        self._alive_at = 0
        self.wall = spec.cfg.run.clock == "wall"
        self._trace = HandOffTrace.from_env(me, spec.n_ticks)

    def writer(self, name: str):  # noqa: ANN201 - a shared.dpram Register, Ring or Mailbox
        """My write handle of board part `name` ("board.part"); PortError (at start-up,
        where every processor asks for its handles) if the table does not make me its
        writer."""
        return self.ports.writer(name)

    def reader(self, name: str):  # noqa: ANN201
        """My read handle of board part `name`; PortError if I am not among its readers."""
        return self.ports.reader(name)

    def ready(self) -> int:
        """The start-up handshake: say I am attached and built (my first heartbeat), then
        wait for the launcher's start instant, which it writes once every processor is
        ready. Returns it (CLOCK_MONOTONIC ns; rig time 0 under the wall clock)."""
        if self.wall:
            tighten_timer_slack()
            _raise_priority(self.spec.cfg.wall.realtime_priority)
        # Everything built so far lives to the end: keep the cyclic collector from walking
        # it again (a full collection of numpy + numba's objects pauses for milliseconds).
        # What the launcher built came frozen (rig.launcher forks with it frozen), so this
        # collection walks only what this process made.
        gc.collect()
        gc.freeze()
        self.beat()
        self.spec.bells["recorder"].ring()
        start = self._start
        abort = self._abort
        deadline = time.monotonic() + WAIT_S
        while start.get() == 0:  # sync: the launcher writes it once, last
            if abort.get() != 0:
                raise Aborted
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.me}: the launcher never started the run")
            self.bell.wait(0.01)
        return start.get()

    def beat(self) -> None:
        """One more heartbeat: the launcher's watchdog sees the counter advance. A beat
        comes once a tick and every little while a process waits (for a peer, for room in
        its mailbox), so it is also where a processor that watches the launcher's exit
        looks at it (watch_launcher_exit): a servo stuck waiting on a rig whose launcher
        is dying still sees it."""
        self.beats += 1
        self._hb.put(self.beats)
        if self._launcher_exit is not None and self._launcher_exit.exiting():
            self._launcher_gone()

    def keep_alive(self, t_ns: int) -> None:
        """Wall clock, called from a loop that runs faster than the servo: publish my
        progress (rig time in servo ticks) and beat, at most once a servo period."""
        if t_ns >= self._alive_at:
            period = round(self.spec.cfg.servo.period_s * 1e9)
            self.publish(t_ns // period)
            self.beat()
            self._alive_at = t_ns + period

    def pacer(self, start_ns: int) -> Pacer:
        """My deadlines under the wall clock, from the handshake's start instant."""
        abort, watch = self._abort, self._launcher_exit

        def aborted() -> bool:
            # the pacer asks at every nap (a millisecond at most): a servo asleep until its
            # next tick sees its launcher's death too (watch_launcher_exit)
            if watch is not None and watch.exiting():
                self._launcher_gone()
            return abort.get() != 0

        wall = self.spec.cfg.wall
        return Pacer(start_ns, int(round(wall.spin_s * 1e9)), aborted=aborted,
                     stall_ns=int(round(wall.stall_threshold_s * 1e9)))

    def watermark(self, who: str) -> int:
        """who's watermark (one the table lets me read, or mine)."""
        try:
            return self._wm[who].get()
        except KeyError:
            raise PortError(f"{self.me} may not read clock.wm_{who} "
                            "(shared/ports.py)") from None

    def hand_off(self, k: int) -> None:
        """Lock-step: my output of tick k is out (k = -1: the initial state of a
        processor whose FIRST_TICK is -1): publish my watermark and ring whom the table's
        wiring says (shared.ports.wakes); that initial hand-off rings every consumer."""
        self.publish(after(self.me, k), *self._wake_names)
        if k < 0:
            for r in consumers(self.me):
                if r not in self._wake_names:
                    self.spec.bells[r].ring()

    def await_tick(self, k: int) -> None:
        """Lock-step: until every input of my tick k is out (the table's waits, in order;
        polling while the processor that hands over to me computes)."""
        for who, need, busy in self._waits:
            if busy is None:
                self.wait(who, k + need - 1)
            elif len(busy) == 1:
                (wm, o), = busy
                self.wait(who, k + need - 1, lambda wm=wm, t=k + o: wm.get() >= t)
            else:
                self.wait(who, k + need - 1,
                          lambda b=busy: all(wm.get() >= k + o for wm, o in b))

    def publish(self, value: int, *wake: str) -> None:
        """Advance my watermark, then ring those of the processes that may now run (my
        consumers) or that should start watching (the next in the chain after them) which
        are asleep on their doorbells. Ringing one that is awake would cost a system
        call here and a spurious wake-up there; waking one costs this process its core
        for a moment (the kernel runs the woken one), so only sleepers are rung."""
        if self._trace is not None:  # stamped before the store: a consumer sees it after
            self._trace.published(value)
        self._wm[self.me].put(value)  # sync: output is whole
        fence()  # sync: the flags are read after the watermark store is visible, so a
        # waiter that raised its flag too late for this look sees the new watermark in
        # its own last look (which is fenced the same way)
        for w in wake:
            if self._asleep[w].get():
                self.spec.bells[w].ring()
        self.sink.emit_due()  # while my consumers compute

    def wait(self, who: str, above: int, producer_busy=None) -> None:  # noqa: ANN001
        """Until who's watermark exceeds `above` (or the launcher aborts).

        The tick is a chain, so one processor computes at a time. While the one I wait
        for is computing (producer_busy() is true) I poll, on the core it does not use,
        and see its output within microseconds. Before that, while the chain runs through
        the others, I stay runnable and yield my core at every look (sched_yield): the
        one processor pinned beside me gets the core whenever it has work, and I am on it
        the moment my producer starts, with no wake-up to wait for (a doorbell's wake-up
        cost more than the whole hand-off on this machine's virtual CPUs). A wait that
        has lasted 5 ms sleeps on my doorbell, which its predecessor rings when it hands
        over. Where the launcher finds other programs loading the cores (clock.contended,
        rig/scheduling.py) I neither poll nor yield but sleep at once: there is no core
        the producer does not need, and a yielder would give its slice to a busy loop.

        A waiting process keeps beating: the heartbeat says "alive", so the watchdog names
        the one processor that really stopped, not the peers stuck waiting for it."""
        wm = self._wm[who]
        if wm.get() > above:
            if self._trace is not None:
                self._trace.waited(0)
            return
        if self._trace is not None:
            self._trace.waiting()
        # yield while the chain runs; where others load the cores, polling would take the
        # producer's core (rig/scheduling.py), so sleep at once
        yielding = not self._contended.get()
        if not yielding:
            producer_busy = None
        abort = self._abort
        mine = self._mine_asleep
        now = time.monotonic()
        deadline = now + WAIT_S
        stop_polling = now + _POLL_S
        share_from = now + _SHARE_S
        share = False
        polls = 0
        while wm.get() <= above:
            polls += 1
            if polls % 64 == 0:
                if abort.get() != 0:
                    raise Aborted
                now = time.monotonic()
                if now > deadline:
                    raise TimeoutError(f"{self.me}: {who} did not reach {above + 1} "
                                       f"in {WAIT_S} s")
                self.beat()
                if now > stop_polling:  # it is not computing after all (stopped, or slow)
                    producer_busy = None
                    yielding = False
                share = now > share_from
                if self.on_wait is not None:
                    self.on_wait()
            if producer_busy is not None and producer_busy():
                if share:
                    os.sched_yield()  # should the scheduler share my core with it
                continue
            if yielding:  # the chain runs elsewhere: let my core's other processor work
                os.sched_yield()
                continue
            mine.put(1)  # sync: say I sleep, then take a last look
            fence()  # sync: my flag is visible before that look (see publish)
            if wm.get() <= above and not (producer_busy is not None and producer_busy()):
                rung = self.bell.wait(0.001)
                if self._trace is not None:
                    self._trace.slept(rung)
            mine.put(0)
            if abort.get() != 0:
                raise Aborted
            self.beat()
            if self.on_wait is not None:
                self.on_wait()
        if self._trace is not None:
            self._trace.waited(polls)

    def aborted(self) -> bool:
        return self._abort.get() != 0

    def watch_launcher_exit(self) -> None:
        """Look at the launcher itself at every beat (the servo) and act on its death as
        soon as it begins to exit (ExitWatch), not when its death signal comes."""
        self._launcher_exit = ExitWatch(self.spec.launcher_pid or os.getppid())

    def _launcher_gone(self) -> None:
        """The launcher died (killed, or its group was): nobody records, supervises or
        unlinks any more. Run the on_orphan hooks (the servo commands zero torque and
        writes its own record), unlink every board still named (the first processor out
        removes them; the others keep their mappings until they exit, a few ms later)
        and exit at once: telemetry has no reader now, and nothing may outlive the rig."""
        seen_ns = time.monotonic_ns()
        for hook in self.on_orphan:
            with contextlib.suppress(BaseException):
                hook(seen_ns)
        if self._launcher_exit is None:
            # the kernel tells every processor at once, and four of them tearing down on
            # two cores can keep the servo off a core for a slice (a 12 ms case among 26
            # kills): those that do not watch the launcher (all but the servo, whose zero
            # torque is the one thing to do now) let it go first
            time.sleep(_ORPHAN_YIELD_S)
        for name in self.spec.names.values():
            with contextlib.suppress(BaseException):
                remove(name)
        os._exit(3)

    @contextlib.contextmanager
    def supervised(self, on_abort: Callable[[], None] | None = None) -> Iterator[None]:
        """Run a processor's program so that every way it ends reaches the log. On the
        launcher's abort: on_abort() (the servo's safe stop), hand over the telemetry
        still held, exit 3. On an error: tell the recorder what went wrong in one line,
        then fail (exit 1), so the launcher can name it."""
        try:
            yield
        except Aborted:
            self._send_wait_s = FLUSH_S  # the launcher drains for STOP_S, then kills
            try:
                if on_abort is not None:
                    on_abort()
                self.sink.flush()
            except (TimeoutError, Aborted):
                pass
            self._hand_over(["aborted", 0, {}])
            raise
        except Exception as e:
            self._send_wait_s = FLUSH_S
            with contextlib.suppress(Exception):
                self.sink.flush()
            self._hand_over(["error", 0, {"reason": _one_line(e)}])
            if os.environ.get("RIG_TRACEBACK"):
                raise
            # the launcher names me and says why in one line; the traceback is noise to
            # the user (RIG_TRACEBACK=1 shows it)
            raise SystemExit(1) from None

    def _hand_over(self, msg: list) -> None:
        """A last message to the recorder, bounded by FLUSH_S (it may be gone)."""
        with contextlib.suppress(Exception):
            self._box.send(msg, wait_s=FLUSH_S)
            self.spec.bells["recorder"].ring()

    def finish(self, timing: dict | None = None, counters: dict | None = None,
               fault: str | None = None) -> None:
        """Flush my telemetry and hand the recorder my last word: peak memory, my data
        integrity counters, a safe stop's reason if I tripped one and, under the wall
        clock, my deadline figures (Pacer.report)."""
        if self._trace is not None:
            self._trace.save()
        self.sink.flush()
        if not self._box.send(["done", 0, {"peak_rss_mb": peak_rss_mib(), "timing": timing,
                                           "counters": counters or {}, "fault": fault}],
                              wait_s=WAIT_S):
            raise TimeoutError(f"{self.me}: the recorder stopped reading telemetry")
        self.spec.bells["recorder"].ring()
        # the launcher reads every process's memory at the one instant they all still
        # live with all they have built, the end of the run, and then releases us
        release, abort = self._release, self._abort
        deadline = time.monotonic() + RELEASE_S
        while release.get() == 0 and abort.get() == 0 and time.monotonic() < deadline:
            self.bell.wait(0.01)  # sync: the launcher rings every bell as it releases
        self.ports.close()


class HandOffTrace:
    """Where a lock-step tick goes, measured: with RIG_TRACE=DIR each processor stamps
    (CLOCK_MONOTONIC, one clock for all of them) when each of its watermarks went out,
    when the wait before it began and returned, how much CPU that wait took, how often it
    polled and slept; DIR/PROCESS.npy at the end. scripts/tick_trace.py lines the four up
    into work and hand-offs. Off (None) unless asked for: a few stamps a tick are cheap,
    but not free."""

    FIELDS = ("value", "wait_ns", "ready_ns", "publish_ns", "wait_cpu_ns", "polls", "sleeps",
              "timeouts")

    def __init__(self, path: str, rows: int) -> None:
        self.path = path
        self.rows = np.zeros((rows, len(self.FIELDS)), np.int64)
        self.n = 0
        self._fresh = True  # no wait yet since the last watermark went out
        self._wait = self._ready = self._cpu0 = self._cpu = self._polls = self._sleeps = 0
        self._timeouts = 0

    @classmethod
    def from_env(cls, me: str, n_ticks: int) -> HandOffTrace | None:
        folder = os.environ.get("RIG_TRACE")
        return cls(os.path.join(folder, f"{me}.npy"), n_ticks + 8) if folder else None

    def waiting(self) -> None:
        """A wait that must look more than once begins (the first since a publish counts)."""
        if self._fresh:
            self._wait, self._cpu0, self._fresh = time.monotonic_ns(), time.thread_time_ns(), False

    def slept(self, rung: bool) -> None:
        self._sleeps += 1
        self._timeouts += not rung

    def waited(self, looks: int) -> None:
        self.waiting()
        self._ready = time.monotonic_ns()
        self._cpu = time.thread_time_ns() - self._cpu0
        self._polls += looks

    def published(self, value: int) -> None:
        if self.n < self.rows.shape[0]:
            ready = self._ready if not self._fresh else time.monotonic_ns()
            wait = self._wait if not self._fresh else ready
            self.rows[self.n] = (value, wait, ready, time.monotonic_ns(),
                                 0 if self._fresh else self._cpu, self._polls, self._sleeps,
                                 self._timeouts)
            self.n += 1
        self._fresh = True
        self._polls = self._sleeps = self._timeouts = 0

    def save(self) -> None:
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        np.save(self.path, self.rows[:self.n])


def _one_line(e: BaseException) -> str:
    text = " ".join(str(e).split())
    return f"{type(e).__name__}: {text}" if text else type(e).__name__
