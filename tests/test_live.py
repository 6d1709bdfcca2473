"""The live view (rig/live.py): a WebSocket client on 127.0.0.1 subscribes to
/servo/tick as Foxglove would (the Foxglove WebSocket protocol) and receives the run's
messages, which decode with the schema the server advertised (a protobuf
FileDescriptorSet, decoded here by the protobuf library, not by the rig) into exactly
the ticks the run logged. Timeouts everywhere: the client's, the run thread's."""

from __future__ import annotations

import base64
import json
import os
import socket
import struct
import sys
import threading
import time

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from websockets.sync.client import connect

import rig
import rig.scheduling as scheduling
from rig.cli import main
from rig.live import LiveView

SUBPROTOCOL = "foxglove.sdk.v1"


def _advertised(ws, topics: set[str]) -> dict[str, dict]:
    channels: dict[str, dict] = {}
    give_up = time.monotonic() + 10
    while not topics <= set(channels):
        assert time.monotonic() < give_up, channels
        msg = ws.recv(timeout=10)
        if isinstance(msg, str):
            msg = json.loads(msg)
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
    return channels


def _message_class(channel: dict):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


@pytest.mark.slow
@pytest.mark.parametrize("clock", ["inline", "virtual"])
def test_a_client_receives_servo_ticks_that_decode_with_the_advertised_schema(clock):
    with LiveView(0) as view, connect(view.url, subprotocols=[SUBPROTOCOL], open_timeout=10,
                                      close_timeout=5) as ws:
        channels = _advertised(ws, {"/servo/tick", "/servo/events"})
        tick = channels["/servo/tick"]
        assert tick["encoding"] == "protobuf" and tick["schemaEncoding"] == "protobuf"
        assert channels["/servo/events"]["schemaEncoding"] == "jsonschema"
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": 7, "channelId": tick["id"]}]}))
        give_up = time.monotonic() + 10
        while not view.watched("/servo/tick"):
            assert time.monotonic() < give_up, "the subscription never arrived"
            time.sleep(0.01)
        done: dict = {}
        worker = threading.Thread(target=lambda: done.update(
            run=rig.run(clock=clock, set={"run.duration_s": 2.0}, live=view)))
        worker.start()
        got = []
        try:
            while True:  # until the run has ended and nothing more comes
                try:
                    data = ws.recv(timeout=5 if worker.is_alive() else 1)
                except TimeoutError:
                    if not worker.is_alive():
                        break
                    continue
                if isinstance(data, bytes) and data[0] == 0x01:  # message data
                    sub, t_ns = struct.unpack_from("<IQ", data, 1)
                    assert sub == 7
                    got.append((t_ns, data[13:]))
        finally:
            worker.join(60)
    assert not worker.is_alive() and "run" in done
    run = done["run"]
    logged = run.messages["/servo/tick"]
    assert [t for t, _ in got] == [t for t, _ in logged]  # every batch, at its rig time
    cls = _message_class(tick)
    decoded = [cls.FromString(payload) for _, payload in got]
    frame = run.frame("/servo/tick")
    assert [k for m in decoded for k in m.k] == list(frame["k"])
    assert [x for m in decoded for x in m.f_n] == list(frame["f_n"])
    assert [t for m in decoded for t in m.t_ns] == [t for _, m in logged for t in m["t_ns"]]


def test_live_port_errors_are_one_line(capsys):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert main(["run", "--clock", "inline", "--live", str(port)]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"cannot serve on 127.0.0.1:{port}" in err[0], err
    assert main(["run", "--live", "http"]) == 2
    assert "a port is 0..65535" in capsys.readouterr().err


def test_live_without_the_extra_names_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "foxglove", None)  # `import foxglove` fails
    with pytest.raises(rig.UsageError, match=r"live extra.*\[live\]"):
        rig.run(clock="inline", live=0)


@pytest.mark.skipif(not scheduling.can_leave_idle_policy(),
                    reason="this user may not leave SCHED_IDLE again")
def test_the_servers_threads_step_aside_with_the_launchers():
    """While a rig runs on a quiet machine the launcher's threads run SCHED_IDLE
    (rig/scheduling.py); the live view's server threads join them, so serving a client
    never takes a core from a processor, and come back after."""
    with LiveView(0) as view:
        tids = view.threads()
        assert tids and all(os.sched_getscheduler(t) == os.SCHED_OTHER for t in tids)
        with scheduling.Background(native=tids) as bg:
            assert bg.active
            assert all(os.sched_getscheduler(t) == os.SCHED_IDLE for t in tids)
        assert all(os.sched_getscheduler(t) == os.SCHED_OTHER for t in tids)
