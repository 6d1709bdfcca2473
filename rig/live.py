"""The live view: a run's channels served over the Foxglove WebSocket protocol on
127.0.0.1 while it runs (`rig run --live [PORT]`, `rig.run(live=...)`), to be watched in
Foxglove ("Open connection", Foxglove WebSocket, ws://127.0.0.1:PORT).

Each channel is advertised with the schema and encoding it has in run.mcap
(rig.recorder.channel_schemas) and carries the same bytes the recorder writes, stamped
with the same rig time, so a live view and the log decode alike. The server is the
maintained foxglove-sdk package (its server runs on its own native threads; a message is
handed to it as bytes, and it drops the oldest of a slow client's backlog rather than
hold up the rig), which comes with the `live` extra."""

from __future__ import annotations

from typing import Any

from rig.api import UsageError

LIVE_EXTRA = "python3 -m pip install -e '.[live]'"
DEFAULT_PORT = 8765
HOST = "127.0.0.1"  # loopback only: the view is for this machine


class LiveView:
    """A Foxglove WebSocket server with every telemetry channel advertised; log() hands
    it one encoded message. port 0 takes a free port (then see .port). One view can serve
    several runs in turn; close() stops it."""

    def __init__(self, port: int = DEFAULT_PORT) -> None:
        try:
            import foxglove
        except ImportError as e:
            raise UsageError(f"rig run: --live needs foxglove-sdk, which comes with the live "
                             f"extra ({e}); install it with {LIVE_EXTRA}") from None
        from rig.recorder import channel_schemas

        if not (isinstance(port, int) and 0 <= port <= 65535) or isinstance(port, bool):
            raise UsageError(f"rig run: --live {port}: a port is 0..65535")
        self._ctx = foxglove.Context()
        try:
            self._server = foxglove.start_server(name="dpram-rig", host=HOST, port=port,
                                                 context=self._ctx)
        except Exception as e:  # noqa: BLE001 - the SDK's own error type: a busy port, ...
            raise UsageError(f"rig run: --live {port}: cannot serve on {HOST}:{port}: "
                             f"{e}") from None
        self.port: int = self._server.port
        self._channels: dict[str, Any] = {}
        for c in channel_schemas().values():
            schema = foxglove.Schema(name=c.schema_name, encoding=c.schema_encoding,
                                     data=c.schema)
            self._channels[c.topic] = foxglove.Channel(
                c.topic, schema=schema, message_encoding=c.message_encoding,
                context=self._ctx)
        self.closed = False

    @property
    def url(self) -> str:
        """Where Foxglove connects to."""
        return f"ws://{HOST}:{self.port}"

    def threads(self) -> list[int]:
        """The native ids of the threads the server runs on (the SDK's tokio runtime's
        workers): the launcher puts them at the idle policy with its own while a rig runs
        (rig/scheduling.py), so serving a client never takes a core from a processor."""
        import os

        ids = []
        for tid in os.listdir("/proc/self/task"):
            try:
                with open(f"/proc/self/task/{tid}/comm") as f:
                    if f.read().strip().startswith("tokio-rt-worker"):
                        ids.append(int(tid))
            except OSError:  # the thread ended meanwhile
                pass
        return ids

    def watched(self, topic: str) -> bool:
        """Whether a client has subscribed to the topic."""
        return self._channels[topic].has_sinks()

    def log(self, topic: str, time_ns: int, data: bytes) -> None:
        """One message as the recorder encoded it, at its rig time."""
        ch = self._channels[topic]
        if ch.has_sinks():  # nobody subscribed: not even the copy
            ch.log(data, log_time=int(time_ns))

    def close(self) -> None:
        """Stop the server (idempotent)."""
        if not self.closed:
            self.closed = True
            for ch in self._channels.values():
                ch.close()
            self._server.stop()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
