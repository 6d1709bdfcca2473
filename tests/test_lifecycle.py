"""shared/lifecycle.py: the one driver of each multi-process clock runs any processor
through the same lifecycle, in the order the lock-step hand-offs and the wall clock's
deadlines need; every board's processor implements it."""

from __future__ import annotations

import pytest

from shared import lifecycle
from shared.lifecycle import Processor


class _Peer:
    """What a driver asks of its Peer, noted in order."""

    def __init__(self, n_ticks: int) -> None:
        self.log: list = []
        self.spec = type("Spec", (), {"n_ticks": n_ticks})()

    def await_tick(self, k: int) -> None:
        self.log.append(("await", k))

    def hand_off(self, k: int) -> None:
        self.log.append(("hand_off", k))

    def beat(self) -> None:
        self.log.append(("beat",))

    def pacer(self, start_ns: int) -> _Pacer:
        return _Pacer(self.log)

    def keep_alive(self, t_ns: int) -> None:
        self.log.append(("alive", t_ns))


class _Pacer:
    def __init__(self, log: list) -> None:
        self.log = log

    def sleep_until(self, t_ns: int, record: bool = True) -> None:
        self.log.append(("sleep", t_ns, record))

    def finished(self, deadline: int) -> None:
        self.log.append(("finished", deadline))

    def report(self) -> dict:
        return {"lateness_s": 0.0}


class _Stage:
    can_stop = True

    def __init__(self, log: list, stop_at: int) -> None:
        self.log, self.stop_at = log, stop_at

    def start(self, bus: dict) -> None:
        bus["out"] = "initial"

    def update(self, k: int, bus: dict) -> None:
        bus["out"] = f"out {k} of {bus['in']}"
        self.log.append(("update", k))

    def stopped(self, k: int) -> bool:
        return k == self.stop_at


class _Toy(Processor):
    name = "plant"  # its initial state is its tick -1 (shared.ports.FIRST_TICK)

    def __init__(self, log: list, stop_at: int = -1) -> None:
        super().__init__(None)
        self.stage = _Stage(log, stop_at)
        self.log = log
        self.deadlines = iter([(10, 20), (20, None), (30, 40), (40, 50)])
        self._next = None

    def read(self, k: int, bus: dict) -> None:
        bus["in"] = f"in {k}"
        self.log.append(("read", k))

    def write(self, k: int, bus: dict) -> None:
        self.log.append(("write", k, bus["out"]))

    def after(self, k: int) -> None:
        self.log.append(("after", k))

    def due(self) -> int | None:
        self._next = next(self.deadlines, None)
        return None if self._next is None else self._next[0]

    def work(self, t_ns: int) -> int | None:
        self.log.append(("work", t_ns))
        self.done = t_ns == 40
        return self._next[1]

    def wall_end(self, peer: object) -> None:
        self.log.append(("end",))


def test_the_lock_step_driver_waits_reads_updates_writes_and_hands_off_each_tick():
    peer = _Peer(n_ticks=2)
    toy = _Toy(peer.log)
    lifecycle.lockstep(peer, toy)
    assert peer.log == [
        ("write", -1, "initial"), ("hand_off", -1),
        ("await", 0), ("read", 0), ("update", 0), ("write", 0, "out 0 of in 0"),
        ("hand_off", 0), ("after", 0), ("beat",),
        ("await", 1), ("read", 1), ("update", 1), ("write", 1, "out 1 of in 1"),
        ("hand_off", 1), ("after", 1), ("beat",)]


def test_a_stage_that_stops_the_run_ends_the_loop_before_its_hand_off():
    peer = _Peer(n_ticks=5)
    toy = _Toy(peer.log, stop_at=1)
    lifecycle.lockstep(peer, toy)
    assert peer.log[-3:] == [("read", 1), ("update", 1), ("write", 1, "out 1 of in 1")]
    assert ("hand_off", 1) not in peer.log


def test_the_wall_driver_sleeps_until_each_piece_of_work_and_counts_its_deadline():
    peer = _Peer(n_ticks=0)
    toy = _Toy(peer.log)
    toy.wall_wake_counts = False
    assert lifecycle.wall(peer, toy, 0) == {"lateness_s": 0.0}
    assert peer.log == [
        ("sleep", 10, False), ("work", 10), ("finished", 20), ("alive", 20),
        ("sleep", 20, False), ("work", 20),  # no deadline: nothing to count
        ("sleep", 30, False), ("work", 30), ("finished", 40), ("alive", 40),
        ("sleep", 40, False), ("work", 40), ("finished", 50),  # done: no more
        ("end",)]


@pytest.mark.parametrize("module, cls", [("plant.main", "Plant"),
                                         ("force_dsp.main", "ForceDsp"),
                                         ("host.main", "Host"),
                                         ("servo_dsp.main", "Servo")])
def test_every_board_runs_as_a_processor_of_the_lifecycle(module, cls):
    """Each main hands the lifecycle's run() a Processor that binds both clocks."""
    import importlib

    from shared.ports import PROCESSORS

    proc = getattr(importlib.import_module(module), cls)
    assert issubclass(proc, Processor) and proc.name in PROCESSORS
    for method in ("configure", "read", "write", "due", "work"):
        assert getattr(proc, method) is not getattr(Processor, method), (cls, method)
