"""One lifecycle for every processor (after ros2_control's hardware interface), and one
driver per multi-process clock that runs any processor through it.

A processor (each board's main.py) is its stage, the computation it shares with the inline
clock (start / update / stopped on a dict of the ports' values, rig/inline.py steps
those), and its binding to the boards:

    configure(peer)     before the handshake: ask for its handles (shared/ports.py), take
                        what comes before time starts (the table, the set-up command),
                        build its stage
    started(start_ns)   the handshake is done: time starts at start_ns
    read(k, bus)        lock-step: tick k's inputs from the boards into bus
    write(k, bus)       lock-step: tick k's outputs from bus onto the boards (k = -1: the
                        initial state the stage's start() left)
    after(k)            lock-step: work after the hand-off, off the chain's critical path
    wall_start, wall_end  wall clock: before the first piece of work, after the last
    due() / work(t)     wall clock: the rig time of its next piece of work (None: it is
                        done), and that work, which returns the deadline it had to meet
                        (None: none, e.g. a sample skipped)
    on_abort()          the launcher aborted the run (the servo's zero torque)
    on_orphan(seen_ns)  the launcher died (the servo's zero torque and its own record)
    report()            its last word: (timing extras, counters, fault)

`run` binds a processor to the boards and drives it under the run's clock: `lockstep`
(the virtual clock) or `wall`. Each loop is written once, here."""

from __future__ import annotations

from shared.ports import FIRST_TICK
from shared.process import Peer, RunSpec


class Processor:
    """The lifecycle's defaults; a board's binding overrides what it does."""

    name = ""
    # wall clock: whether the lateness of its wake-up counts (a sample instant, a plant
    # chunk), or only that of its output (the servo's torque, the host's write)
    wall_wake_counts = True

    def __init__(self, spec: RunSpec) -> None:
        self.spec = spec
        self.stage = None  # built by configure
        self.peer: Peer | None = None  # bound by run
        self.done = False  # wall clock: it has nothing more to do
        self.now = lambda: 0  # rig time now (ns), for a stop under an abort

    def configure(self, peer: Peer) -> None:
        raise NotImplementedError

    def started(self, start_ns: int) -> None:
        pass

    def read(self, k: int, bus: dict) -> None:
        pass

    def write(self, k: int, bus: dict) -> None:
        pass

    def after(self, k: int) -> None:
        pass

    def wall_start(self, peer: Peer, start_ns: int) -> None:
        pass

    def due(self) -> int | None:
        raise NotImplementedError

    def work(self, t_ns: int) -> int | None:
        raise NotImplementedError

    def wall_end(self, peer: Peer) -> None:
        pass

    def on_abort(self) -> None:
        pass

    def on_orphan(self, seen_ns: int) -> None:
        pass

    def report(self) -> tuple[dict, dict | None, str | None]:
        return {}, None, None


def run(spec: RunSpec, proc: Processor) -> None:
    """A processor's process: bind it to the boards, configure it, hand-shake, drive it
    under the run's clock, hand the recorder its last word. Every way it ends reaches the
    log (Peer.supervised)."""
    peer = Peer(spec, proc.name)
    proc.peer = peer
    peer.on_orphan.append(proc.on_orphan)
    with peer.supervised(on_abort=proc.on_abort):
        proc.configure(peer)
        start = peer.ready()
        proc.started(start)
        timing = wall(peer, proc, start) if peer.wall else lockstep(peer, proc)
        extra, counters, fault = proc.report()
        peer.finish({**timing, **extra} if timing is not None else None, counters, fault)


def lockstep(peer: Peer, proc: Processor) -> None:
    """The virtual clock's driver: each tick, wait for its inputs (the ports' table's
    waits), read, update, write, hand off (its watermark, the rings the table derives)."""
    stage = proc.stage
    bus: dict = {}
    stage.start(bus)
    proc.write(-1, bus)
    if FIRST_TICK[proc.name] < 0:
        peer.hand_off(-1)  # its initial state is its tick -1
    can_stop = stage.can_stop
    for k in range(peer.spec.n_ticks):
        peer.await_tick(k)
        proc.read(k, bus)
        stage.update(k, bus)
        proc.write(k, bus)
        if can_stop and stage.stopped(k):
            return
        peer.hand_off(k)
        proc.after(k)
        peer.beat()


def wall(peer: Peer, proc: Processor, start_ns: int) -> dict:
    """The wall clock's driver: sleep until the processor's next piece of work is due
    (absolute deadlines from the handshake's start instant), do it, count its lateness
    against the deadline it returns; publish progress and beat. Its deadline figures."""
    pacer = peer.pacer(start_ns)
    proc.pacer = pacer
    proc.wall_start(peer, start_ns)
    counts = proc.wall_wake_counts
    while (t := proc.due()) is not None:
        pacer.sleep_until(t, record=counts)
        deadline = proc.work(t)
        if deadline is None:
            continue
        pacer.finished(deadline)
        if proc.done:
            break
        peer.keep_alive(deadline)
    proc.wall_end(peer)
    return pacer.report()
