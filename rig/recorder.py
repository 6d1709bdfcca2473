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

import contextlib
import json
import os
import queue
import struct
import threading
import time
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import orjson
from mcap.writer import CompressionType, Writer

from rig import protolog
from rig.faults import SetupError
from shared.config import RigConfig
from shared.telemetry import CHANNELS

_OPTS = orjson.OPT_SERIALIZE_NUMPY
CONFIG_METADATA = "rig.config"

# Messages go to the writer thread in bundles of about one chunk (the writer's chunk size):
# waking it for every message cost the inline run some 80 ms in 0.65 s (416 wake-ups, each
# a GIL hand-over to a thread on a halted virtual CPU), a bundle costs one.
CHUNK_BYTES = 1024 * 1024
# ...and at least every CHUNK_S of the recorder's own time, each bundle then closed as a
# chunk: a wall-clock run writes about 0.35 MB a second, so a killed one's .part log
# would otherwise hold nothing of its first three seconds; now it loses at most this.
CHUNK_S = 0.5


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

    Messages are serialised in the caller's thread and handed, a chunk's worth at a time
    (or what came in CHUNK_S, then closed as a chunk of its own), to a writer thread,
    which owns the MCAP writer: chunk compression (LZ4 releases the GIL) overlaps the
    rig's work on the second core. close() hands over the rest, drains
    the queue and finishes the file.

    live: a rig.live.LiveView that gets every message too, as the same bytes (then path
    may be None: a run served live but kept in memory)."""

    def __init__(self, path: str | Path | None, config: RigConfig | None = None,
                 live: Any = None) -> None:
        self._live = live
        self.closed = False
        self.path = Path(path) if path is not None else None
        if self.path is None:
            self._thread = None
            return
        # written as PATH.part and renamed once finished: a log named run.mcap is whole;
        # one left as .part (the launcher was killed) reads up to its last whole chunk
        self.part = part_path(self.path)
        try:
            self._f = self.part.open("wb")
        except OSError as e:
            raise LogWriteError(f"cannot write {self.part}: {e.strerror or e}") from None
        self._w = Writer(self._f, chunk_size=CHUNK_BYTES, compression=CompressionType.LZ4)
        self._q: queue.Queue = queue.Queue(maxsize=16)
        self._bundle: list[dict] = []  # messages not yet handed to the writer thread
        self._bundle_bytes = 0
        self._handed_at = time.monotonic()
        self._error: BaseException | None = None
        self._w.start(profile="", library="dpram-rig")
        if config is not None:
            self._w.add_metadata(CONFIG_METADATA, {"json": json.dumps(config.model_dump())})
        self._ids: dict[str, int] = {}
        self._seq: dict[str, int] = {}
        for c in channel_schemas().values():
            sid = self._w.register_schema(name=c.schema_name, encoding=c.schema_encoding,
                                          data=c.schema)
            self._ids[c.topic] = self._w.register_channel(
                topic=c.topic, message_encoding=c.message_encoding, schema_id=sid)
            self._seq[c.topic] = 0
        self._f.flush()  # the header and the config on disk first: a killed run's log has them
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
            items, whole = bundle
            if self._error is None:
                try:
                    for item in items:
                        self._w.add_message(**item)
                    if whole:  # its time is up: the chunk goes to disk as it is
                        self._w.flush()
                except BaseException as e:  # noqa: BLE001 - reported by close()
                    self._error = e

    def _hand_over(self, whole: bool = False) -> None:
        if self._bundle:
            self._q.put((self._bundle, whole))
            self._bundle, self._bundle_bytes = [], 0
        self._handed_at = time.monotonic()

    def write(self, topic: str, time_ns: int, message: dict) -> None:
        data = encode(topic, message)
        if self._live is not None:
            self._live.log(topic, time_ns, data)
        if self._thread is None:
            return
        if self._error is not None:
            raise _write_error(self.part, self._error)
        self._bundle.append({"channel_id": self._ids[topic], "log_time": int(time_ns),
                             "publish_time": int(time_ns), "sequence": self._seq[topic],
                             "data": data})
        self._seq[topic] += 1
        self._bundle_bytes += len(data)
        if self._bundle_bytes >= CHUNK_BYTES:
            self._hand_over()
        elif time.monotonic() - self._handed_at >= CHUNK_S:
            self._hand_over(whole=True)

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
                self._f.flush()
        except OSError as e:
            self._error = e
        finally:
            with contextlib.suppress(OSError):
                self._f.close()
        if self._error is not None:
            raise _write_error(self.part, self._error)
        os.replace(self.part, self.path)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LogWriteError(SetupError):
    """The log could not be written (an unwritable or full disk): the environment's
    fault, not the rig's (exit status 2)."""


def _write_error(part: Path, e: BaseException) -> Exception:
    """The writer's failure as the CLI reports it: the disk's (LogWriteError) or the
    rig's own (a bug: RuntimeError)."""
    if isinstance(e, OSError):
        err: Exception = LogWriteError(f"cannot write {part}: {e.strerror or e}")
    else:
        err = RuntimeError(f"MCAP writer failed: {type(e).__name__}: {e}")
    err.__cause__ = e
    return err


def part_path(path: str | Path) -> Path:
    """Where the log at path is written until it is finished (run.mcap.part)."""
    path = Path(path)
    return path.with_name(path.name + ".part")


_MAGIC = b"\x89MCAP0\r\n"


class RunLogError(ValueError):
    """A run's log cannot be found or read, worded as one line naming the path."""


def read_run(run: str | Path) -> tuple[Path, dict, dict | None]:
    """(the log's path, its messages by topic, its config) for RUN: a run folder (its
    run.mcap, or the run.mcap.part a killed run left) or an .mcap file."""
    path = Path(run)
    mcap = path / "run.mcap" if path.is_dir() else path
    if not mcap.is_file() and part_path(mcap).is_file():  # the log of a killed run
        mcap = part_path(mcap)
    if not mcap.is_file():
        raise RunLogError(f"{run}: no run.mcap there (give a run folder, as `rig run "
                          "--out DIR` writes, or an .mcap file)")
    try:
        messages, cfg = read_channels(mcap), read_config(mcap)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the user's to fix
        raise RunLogError(f"{mcap}: not a readable run log ({type(e).__name__}: {e})"
                          ) from None
    if cfg is not None and not isinstance(cfg, dict):
        raise RunLogError(f"{mcap}: its config record is not a config (a JSON object)")
    _check_payloads(mcap, messages)
    return mcap, messages, cfg


def _check_payloads(mcap: Path, messages: dict) -> None:
    """Refuse a log whose rig topics carry other messages (another program's log under
    the same names): every message must hold the fields its channel declares."""
    declared = {ch.topic: set(ch.fields) for ch in CHANNELS}
    for topic, msgs in messages.items():
        want = declared.get(topic)
        if want is None:
            continue
        for _, msg in msgs:
            missing = want - set(msg) if isinstance(msg, dict) else want
            if missing:
                raise RunLogError(f"{mcap}: {topic} holds messages that are not the rig's "
                                  f"(without {', '.join(sorted(missing)[:4])}"
                                  f"{', ...' if len(missing) > 4 else ''})")


def is_finished(path: str | Path) -> bool:
    """Whether the MCAP at path was finished (it ends with the footer's magic): an
    unfinished one, its writer killed, holds whole chunks up to some point and then a
    torn one, and has no summary section to seek by."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            if f.tell() < 2 * len(_MAGIC):
                return False
            f.seek(-len(_MAGIC), os.SEEK_END)
            return f.read(len(_MAGIC)) == _MAGIC
    except OSError:
        return False


def _records(f: BinaryIO, finished: bool, streamed: bool = False) -> Iterator[tuple]:
    """(schema, channel, message) of every message in file order, CRCs validated. An
    unfinished log is read record by record to its last whole chunk (a chunk is
    yielded only once all of it is read and its CRC checked) and no further. streamed:
    a finished log is read so too (one chunk in memory at a time: mcap's seeking reader
    held 950 MiB reading a 600 MB log), and a fault in it raises."""
    from mcap.exceptions import McapError
    from mcap.reader import StreamReader, make_reader
    from mcap.records import Channel, Message, Schema

    if finished and not streamed:
        yield from make_reader(f, validate_crcs=True).iter_messages(log_time_order=False)
        return
    head = f.read(len(_MAGIC))
    if not _MAGIC.startswith(head):
        raise ValueError("not an MCAP file (no MCAP magic at its start)")
    if len(head) < len(_MAGIC):  # killed before its header was out: an empty log
        return
    f.seek(0)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    try:
        for rec in StreamReader(f, validate_crcs=True).records:
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels[rec.channel_id]
                yield schemas.get(ch.schema_id), ch, rec
    except (McapError, EOFError, ValueError, KeyError, struct.error):
        if finished:
            raise
        return  # the torn tail: everything before it was whole


def read_channels(path: str | Path) -> dict[str, list[tuple[int, dict]]]:
    """All messages of a run's MCAP by topic, CRCs validated: {topic: [(log_time, msg)]}.
    An unfinished log (is_finished) gives what it holds up to its last whole chunk."""
    out: dict[str, list[tuple[int, dict]]] = {}
    for topic, log_time, msg in iter_channels(path):
        out.setdefault(topic, []).append((log_time, msg))
    return out


def iter_channels(path: str | Path, topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[str, int, dict]]:
    """(topic, log_time, msg) of the log's messages in file order (of `topics` only, if
    given), as read_channels gives them, one at a time: reading a long log back holds
    one chunk, not every message."""
    layouts: dict[int, protolog.Layout] = {}
    finished = is_finished(path)
    wanted = None if topics is None else set(topics)
    with open(path, "rb") as f:
        for schema, channel, message in _records(f, finished, streamed=True):
            if wanted is not None and channel.topic not in wanted:
                continue
            if channel.message_encoding == "protobuf":
                lay = layouts.get(schema.id)
                if lay is None:
                    lay = layouts[schema.id] = protolog.layout_of_schema(schema.data,
                                                                         schema.name)
                # as lists, as the JSON channels give them
                msg = {k: v.tolist() for k, v in protolog.decode(lay, message.data).items()}
            else:
                msg = orjson.loads(message.data)
            yield channel.topic, message.log_time, msg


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
    from mcap.exceptions import McapError
    from mcap.reader import StreamReader, make_reader
    from mcap.records import Metadata

    with open(path, "rb") as f:
        if is_finished(path):
            records = make_reader(f, validate_crcs=True).iter_metadata()
        else:  # written right after the header: there unless the log is empty
            records = StreamReader(f, validate_crcs=True).records
        try:
            for record in records:
                if isinstance(record, Metadata) and record.name == CONFIG_METADATA:
                    return json.loads(record.metadata["json"])
        except (McapError, EOFError, ValueError, struct.error):
            pass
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
