"""The MCAP recorder: every telemetry channel into one file that opens in Foxglove and
reads back with the mcap Python reader (CRCs validated). The batched channels' messages
are protobuf (rig/protolog.py: their arrays' bytes, packed; JSON text cost 9-12 % of a
run), the events JSON (orjson); chunks are LZ4-compressed (a run's 8.7 MB in 12 ms, against
zstd's 41 ms, for a 6.3 MB file against 5.0 MB). Log and publish times are rig time, so a
virtual run and an inline run of the same config write identical messages.

The resolved config of the run (every default, file, flag and --set applied) is stored as
an MCAP metadata record named "rig.config" (its "json" entry), so a log alone is enough to
rebuild the run's surfaces and arm: `rig report` reads it back with read_config. Logs
written before that record existed have none; read_config returns None for them."""

from __future__ import annotations

import json
import queue
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import orjson
from mcap.writer import CompressionType, Writer

from rig import protolog
from shared.telemetry import CHANNELS

_OPTS = orjson.OPT_SERIALIZE_NUMPY
CONFIG_METADATA = "rig.config"

# Messages go to the writer thread in bundles of about one chunk (the writer's chunk size):
# waking it for every message cost the inline run some 80 ms in 0.65 s (416 wake-ups, each
# a GIL hand-over to a thread on a halted virtual CPU), a bundle costs one.
CHUNK_BYTES = 1024 * 1024


def _default(obj: object) -> object:
    """Strided numpy views (record fields) are copied to contiguous arrays."""
    if isinstance(obj, np.ndarray):
        return np.ascontiguousarray(obj)
    if isinstance(obj, np.generic):
        return obj.item()
    raise TypeError(f"cannot log a {type(obj).__name__}")


_LAYOUTS = {ch.topic: protolog.layout(ch) for ch in CHANNELS}


def encode_json(message: dict) -> bytes:
    """A message as JSON (the log's encoding for the events; every channel's, before the
    batched ones moved to protobuf)."""
    return orjson.dumps(message, default=_default, option=_OPTS)


def encode(topic: str, message: dict) -> bytes:
    """A telemetry message as the log stores it: protobuf for a batched channel
    (rig/protolog.py), JSON for the rest."""
    lay = _LAYOUTS.get(topic)
    if lay is not None:
        return protolog.encode(lay, message)
    return encode_json(message)


@dataclass(frozen=True)
class ChannelSchema:
    """One channel as the log (and the live view) advertises it: its message encoding and
    its schema, which Foxglove decodes the messages with."""

    topic: str
    message_encoding: str  # "protobuf" (the batched streams) or "json" (the events)
    schema_name: str
    schema_encoding: str  # "protobuf" (a FileDescriptorSet) or "jsonschema"
    schema: bytes


def channel_schemas() -> dict[str, ChannelSchema]:
    """Every telemetry channel's schema, by topic, as the recorder registers it."""
    out = {}
    for ch in CHANNELS:
        lay = _LAYOUTS[ch.topic]
        if lay is not None:
            out[ch.topic] = ChannelSchema(ch.topic, "protobuf", lay.name, "protobuf",
                                          protolog.schema(lay))
        else:
            out[ch.topic] = ChannelSchema(ch.topic, "json", ch.topic, "jsonschema",
                                          json.dumps(ch.schema()).encode())
    return out


class Recorder:
    """Open with a path (and the run's config, stored as metadata), write(topic, time_ns,
    message), close() (also on error).

    Messages are serialised in the caller's thread and handed, a chunk's worth at a time,
    to a writer thread, which owns the MCAP writer: chunk compression (LZ4 releases the
    GIL) overlaps the rig's work on the second core. close() hands over the rest, drains
    the queue and finishes the file.

    live: a rig.live.LiveView that gets every message too, as the same bytes (then path
    may be None: a run served live but kept in memory)."""

    def __init__(self, path: str | Path | None, config: dict | None = None,
                 live: Any = None) -> None:
        self._live = live
        self.closed = False
        self.path = Path(path) if path is not None else None
        if self.path is None:
            self._thread = None
            return
        self._f = self.path.open("wb")
        self._w = Writer(self._f, chunk_size=CHUNK_BYTES, compression=CompressionType.LZ4)
        self._q: queue.Queue = queue.Queue(maxsize=16)
        self._bundle: list[dict] = []  # messages not yet handed to the writer thread
        self._bundle_bytes = 0
        self._error: BaseException | None = None
        self._w.start(profile="", library="dpram-rig")
        if config is not None:
            self._w.add_metadata(CONFIG_METADATA, {"json": json.dumps(config)})
        self._ids: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        for c in channel_schemas().values():
            sid = self._w.register_schema(name=c.schema_name, encoding=c.schema_encoding,
                                          data=c.schema)
            self._ids[c.topic] = self._w.register_channel(
                topic=c.topic, message_encoding=c.message_encoding, schema_id=sid)
            self._seq[c.topic] = 0
        self._thread = threading.Thread(target=self._drain, name="mcap-writer", daemon=True)
        self._thread.start()

    @property
    def writer(self) -> threading.Thread | None:
        """The thread that writes and compresses the chunks (None: no file)."""
        return self._thread

    def _drain(self) -> None:
        while True:
            bundle = self._q.get()
            if bundle is None:
                return
            if self._error is None:
                try:
                    for item in bundle:
                        self._w.add_message(**item)
                except BaseException as e:  # noqa: BLE001 - reported by close()
                    self._error = e

    def _hand_over(self) -> None:
        if self._bundle:
            self._q.put(self._bundle)
            self._bundle, self._bundle_bytes = [], 0

    def write(self, topic: str, time_ns: int, message: dict) -> None:
        data = encode(topic, message)
        if self._live is not None:
            self._live.log(topic, time_ns, data)
        if self._thread is None:
            return
        if self._error is not None:
            raise RuntimeError(f"MCAP writer failed: {self._error}") from self._error
        self._bundle.append({"channel_id": self._ids[topic], "log_time": int(time_ns),
                             "publish_time": int(time_ns), "sequence": self._seq[topic],
                             "data": data})
        self._seq[topic] += 1
        self._bundle_bytes += len(data)
        if self._bundle_bytes >= CHUNK_BYTES:
            self._hand_over()

    def close(self) -> None:
        """Drain the queue, finish the file (summary, CRCs) and close it; idempotent."""
        if self.closed:
            return
        self.closed = True
        if self._thread is None:
            return
        self._hand_over()
        self._q.put(None)
        self._thread.join()
        try:
            if self._error is None:
                self._w.finish()
        finally:
            self._f.close()
        if self._error is not None:
            raise RuntimeError(f"MCAP writer failed: {self._error}") from self._error

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_channels(path: str | Path) -> dict[str, list[tuple[int, dict]]]:
    """All messages of a run's MCAP by topic, CRCs validated: {topic: [(log_time, msg)]}."""
    from mcap.reader import make_reader

    out: dict[str, list[tuple[int, dict]]] = {}
    layouts: dict[int, protolog.Layout] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "protobuf":
                lay = layouts.get(schema.id)
                if lay is None:
                    lay = layouts[schema.id] = protolog.layout_of_schema(schema.data,
                                                                         schema.name)
                # as lists, as the JSON channels give them
                msg = {k: v.tolist() for k, v in protolog.decode(lay, message.data).items()}
            else:
                msg = orjson.loads(message.data)
            out.setdefault(channel.topic, []).append((message.log_time, msg))
    return out


def read_schemas(path: str | Path) -> dict[str, ChannelSchema]:
    """The channels a run's MCAP registered, by topic, with their schemas (from the
    file's summary section; an unfinished log without one is scanned)."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        if summary is not None:
            schemas, channels = summary.schemas, summary.channels.values()
        else:
            schemas, chans = {}, {}
            for schema, channel, _ in reader.iter_messages(log_time_order=False):
                if schema is not None:
                    schemas[schema.id] = schema
                chans[channel.id] = channel
            channels = chans.values()
    out = {}
    for ch in channels:
        sc = schemas.get(ch.schema_id)
        out[ch.topic] = ChannelSchema(ch.topic, ch.message_encoding,
                                      sc.name if sc else "", sc.encoding if sc else "",
                                      bytes(sc.data) if sc else b"")
    return out


def read_config(path: str | Path) -> dict | None:
    """The resolved config a run's MCAP was written with, or None if the log predates the
    config record."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        for record in make_reader(f, validate_crcs=True).iter_metadata():
            if record.name == CONFIG_METADATA:
                return json.loads(record.metadata["json"])
    return None


def channels_equal(a: dict, b: dict) -> list[str]:
    """Topics whose messages differ between two runs' messages-by-topic."""
    opt = orjson.OPT_SERIALIZE_NUMPY
    bad = []
    for topic in sorted(set(a) | set(b)):
        ma = [(t, orjson.dumps(m, option=opt)) for t, m in a.get(topic, [])]
        mb = [(t, orjson.dumps(m, option=opt)) for t, m in b.get(topic, [])]
        if ma != mb:
            bad.append(topic)
    return bad
