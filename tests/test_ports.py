"""The ports' table (shared/ports.py): a processor gets handles only for what the table
gives it and is refused the rest at start-up; the lock-step wiring the processes use is
the one the table derives; docs/rig.md shows the table as it is."""

from __future__ import annotations

import glob
import os
import secrets
from pathlib import Path

import numpy as np
import pytest

from shared import ports
from shared.board import Board
from shared.ports import CHAIN, LAUNCHER, PORTS, PROCESSORS, Handles, PortError

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture
def boards():
    """Every board of a one-row table, under a name of this test's own; unlinked after."""
    token = f"rigtest{os.getpid()}_{secrets.token_hex(3)}"
    made = {name: Board.create(f"{token}_{name}", parts)
            for name, parts in ports.layouts(1).items()}
    try:
        yield {name: b.segment.name for name, b in made.items()}
    finally:
        for b in made.values():
            b.close()
            b.unlink()
    assert not glob.glob(f"/dev/shm/{token}_*")


def test_a_processor_is_refused_a_part_it_does_not_write_or_read(boards):
    plant = Handles("plant", boards, 1)
    try:
        with pytest.raises(PortError, match="plant may not write servo.estop: its one "
                                            "writer is host"):
            plant.writer("servo.estop")
        with pytest.raises(PortError, match="plant may not read force.records"):
            plant.reader("force.records")
        with pytest.raises(PortError, match="plant may not write motor.torque"):
            plant.writer("motor.torque")  # it reads the torque, the servo writes it
        with pytest.raises(PortError, match="no board part 'motor.speed'"):
            plant.reader("motor.speed")
    finally:
        plant.close()


def test_read_handles_refuse_writes_and_see_what_the_writer_wrote(boards):
    host, servo = Handles("host", boards, 1), Handles("servo_dsp", boards, 1)
    try:
        line = servo.reader("servo.estop")
        with pytest.raises(PortError, match="servo_dsp: write on a read handle of servo.estop"):
            line.write(np.int64(1))
        with pytest.raises(PortError):
            line.put(1)
        host.writer("servo.estop").put(7)
        assert line.get() == 7
        dsp = Handles("force_dsp", boards, 1)
        try:
            box = dsp.reader("command.force_dsp")
            with pytest.raises(PortError, match="send on a read handle"):
                box.send({"rate": 1})
            out = host.writer("command.force_dsp")
            with pytest.raises(PortError, match="receive on a read handle"):
                out.receive()
            out.send({"rate": 2})
            assert box.receive() == [{"rate": 2}]
            ring = dsp.reader("analog.lines")
            with pytest.raises(PortError):
                ring.write(np.zeros(1, ring.dtype))
            with pytest.raises(PortError):
                ring.reserve(1)
        finally:
            dsp.close()
    finally:
        host.close()
        servo.close()


@pytest.mark.slow
@pytest.mark.timeout(120)
def test_a_processor_asking_for_a_part_it_does_not_own_stops_the_run_at_start_up(
        monkeypatch, tmp_path):
    """The whole mechanism: a plant whose program asks for the host's e-stop line fails
    before time starts, the launcher names it with the one-line reason, and no board is
    left behind."""
    import rig.launcher
    from rig.faults import RigFaultError
    from shared.config import load_config
    from shared.process import Peer

    def greedy_plant(spec) -> None:  # noqa: ANN001
        peer = Peer(spec, "plant")
        with peer.supervised():
            peer.writer("servo.estop")
            peer.ready()  # not reached

    monkeypatch.setattr(rig.launcher, "plant_main", greedy_plant)
    cfg = load_config((), ["run.duration_s=0.2"])
    with pytest.raises(RigFaultError) as e:
        rig.launcher.run_processes(cfg, tmp_path)
    assert e.value.process == "plant"
    assert "PortError: plant may not write servo.estop: its one writer is host" in str(e.value)
    assert "\n" not in str(e.value)
    assert not glob.glob(f"/dev/shm/rig{os.getpid()}_*")  # this launcher's boards are gone


def test_every_part_has_one_writer_that_is_not_its_reader_and_every_actor_is_known():
    actors = {*PROCESSORS, LAUNCHER}
    for p in PORTS:
        assert p.writer in actors, p.name
        assert set(p.readers) <= actors, p.name
        assert p.writer not in p.readers, p.name
    assert len({p.name for p in PORTS}) == len(PORTS)


def test_the_lock_step_wiring_follows_from_the_hand_offs():
    # the chain: every same-tick hand-off runs forward along it
    for p in PORTS:
        if p.lag == 0:
            for r in p.readers:
                assert CHAIN.index(p.writer) < CHAIN.index(r), p.name
    # each wait's producer is a writer of a hand-off the waiter reads; polling only for
    # the processor just before it in the chain
    for me in PROCESSORS:
        producers = {p.writer for p in PORTS if p.lag is not None and me in p.readers}
        ws = ports.waits(me)
        assert {w.producer for w in ws} == producers
        for w in ws:
            assert (w.busy is not None) == (w.producer == CHAIN[CHAIN.index(me) - 1])
    # the clock board's watermarks and asleep flags are read by exactly those whose waits,
    # polls and rings need them (and the launcher shows the servo's as the progress)
    for who in PROCESSORS:
        need = {me for me in PROCESSORS for w in ports.waits(me)
                if w.producer == who or who in dict(w.busy or ())}
        extra = {LAUNCHER} if who == "servo_dsp" else set()
        assert set(ports.port(f"clock.wm_{who}").readers) == need | extra, who
        ringers = {me for me in PROCESSORS if who in ports.wakes(me)}
        assert set(ports.port(f"clock.asleep_{who}").readers) == ringers, who


def test_the_chain_refuses_a_table_that_is_not_one(monkeypatch):
    """Two processors that could run first (no same-tick hand-off orders them) are no
    lock-step chain."""
    loose = tuple(p for p in PORTS if p.name != "analog.lines")
    monkeypatch.setattr(ports, "PORTS", loose)
    with pytest.raises(AssertionError, match="do not chain the processors"):
        ports._chain()  # noqa: SLF001


def test_docs_show_the_table_as_shared_ports_prints_it():
    text = (REPO / "docs" / "rig.md").read_text()
    start = "<!-- ports: python3 -m shared.ports -->\n"
    assert start in text and "<!-- /ports -->" in text
    shown = text.split(start, 1)[1].split("<!-- /ports -->", 1)[0]
    assert shown == ports.markdown(), "docs/rig.md: paste the output of python3 -m shared.ports"
