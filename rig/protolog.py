"""The log's batched channels as protobuf, which Foxglove decodes like JSON: the
log may use any encoding Foxglove decodes, and JSON was too slow (docs/metrics.md, "Speed").

Measured: formatting every number of the batches as JSON text was about 9 % of an inline
run's wall time and 12 % of a virtual one's (the recorder's backlog at the end); a batch
is a few arrays of up to a thousand numbers, and protobuf's packed repeated fields are
those arrays' bytes with a short header each. So a batched channel's message is one
protobuf message, every field `repeated` (packed): integers sfixed64, numbers double
(float for a channel of float32 numbers), written here straight from the numpy arrays
and read back the same way. The schema is a FileDescriptorSet built with the protobuf
library; the events (strings) and a channel whose fields a run may extend stay JSON."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.telemetry import Channel

PACKAGE = "rig"
_WIRE = {"sfixed64": np.dtype("<i8"), "double": np.dtype("<f8"), "float": np.dtype("<f4")}
_LEN = 2  # wire type of a length-delimited field (a packed repeated one)


@dataclass(frozen=True)
class Layout:
    """A protobuf channel's message: its full name and (field name, field number,
    protobuf type, numpy dtype of the packed values), in field-number order."""

    name: str
    fields: tuple[tuple[str, int, str, np.dtype], ...]


def layout(ch: Channel) -> Layout | None:
    """The protobuf message of a batched channel, or None if the channel stays JSON."""
    if not ch.batched or ch.more is not None or "string" in ch.fields.values():
        return None
    fields = []
    for i, (name, kind) in enumerate(ch.fields.items()):
        k = _wire_kind(ch, name, kind)
        fields.append((name, i + 1, k, _WIRE[k]))
    words = ch.topic.strip("/").replace("/", "_").split("_")
    return Layout(f"{PACKAGE}.{''.join(w.capitalize() for w in words)}", tuple(fields))


def _wire_kind(ch: Channel, name: str, kind: str) -> str:
    """A field's protobuf type: integers sfixed64; numbers float where the channel's rows
    hold them as float32 (the plant's truth), double otherwise."""
    if kind == "integer":
        return "sfixed64"
    row_field = (ch.columns or {}).get(name, (name, None))[0]
    rows = ch.rows
    if rows is not None and row_field in rows.names and \
            rows.fields[row_field][0].base == np.float32:
        return "float"
    return "double"


def schema(lay: Layout) -> bytes:
    """The serialised FileDescriptorSet of lay's message (MCAP schema encoding
    "protobuf": what Foxglove reads)."""
    from google.protobuf import descriptor_pb2 as d

    f = d.FileDescriptorProto(name=f"{lay.name.replace('.', '/')}.proto", package=PACKAGE,
                              syntax="proto3")
    msg = f.message_type.add(name=lay.name.split(".")[-1])
    types = {"sfixed64": d.FieldDescriptorProto.TYPE_SFIXED64,
             "double": d.FieldDescriptorProto.TYPE_DOUBLE,
             "float": d.FieldDescriptorProto.TYPE_FLOAT}
    for name, number, kind, _ in lay.fields:
        msg.field.add(name=name, number=number, type=types[kind], json_name=name,
                      label=d.FieldDescriptorProto.LABEL_REPEATED)
    return d.FileDescriptorSet(file=[f]).SerializeToString()


def layout_of_schema(data: bytes, name: str) -> Layout:
    """The Layout of message `name` in a serialised FileDescriptorSet (a log's schema)."""
    from google.protobuf import descriptor_pb2 as d

    kinds = {d.FieldDescriptorProto.TYPE_SFIXED64: "sfixed64",
             d.FieldDescriptorProto.TYPE_DOUBLE: "double",
             d.FieldDescriptorProto.TYPE_FLOAT: "float"}
    short = name.split(".")[-1]
    for f in d.FileDescriptorSet.FromString(data).file:
        for m in f.message_type:
            if m.name == short:
                return Layout(name, tuple((x.name, x.number, kinds[x.type], _WIRE[kinds[x.type]])
                                          for x in sorted(m.field, key=lambda x: x.number)))
    raise ValueError(f"the schema has no message {name}")


def _varint(n: int) -> bytes:
    out = bytearray()
    while n > 0x7F:
        out.append((n & 0x7F) | 0x80)
        n >>= 7
    out.append(n)
    return bytes(out)


_KEYS: dict[int, bytes] = {}


def encode(lay: Layout, message: dict) -> bytes:
    """A batch {field: array} as lay's message (every field present, packed; an empty
    array is left out, as protobuf does)."""
    if len(message) != len(lay.fields):
        extra = sorted(set(message) - {f[0] for f in lay.fields})
        raise ValueError(f"{lay.name}: fields {extra or 'missing'} are not in the schema")
    parts = []
    for name, number, _, dtype in lay.fields:
        raw = np.ascontiguousarray(message[name], dtype=dtype).tobytes()
        if raw:
            key = _KEYS.get(number)
            if key is None:
                key = _KEYS[number] = _varint(number << 3 | _LEN)
            parts += (key, _varint(len(raw)), raw)
    return b"".join(parts)


def decode(lay: Layout, data: bytes) -> dict[str, np.ndarray]:
    """lay's message as {field: array} (a field the message left out: an empty array)."""
    by_number = {number: (name, dtype) for name, number, _, dtype in lay.fields}
    out = {name: np.empty(0, dtype) for name, _, _, dtype in lay.fields}
    view = memoryview(data)
    i, n = 0, len(data)
    while i < n:
        key, i = _read_varint(view, i)
        if key & 7 != _LEN:
            raise ValueError(f"{lay.name}: field {key >> 3} is not packed (wire type {key & 7})")
        size, i = _read_varint(view, i)
        field = by_number.get(key >> 3)
        if field is not None:
            name, dtype = field
            out[name] = np.frombuffer(view[i:i + size], dtype).copy()
        i += size
    return out


def _read_varint(view: memoryview, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = view[i]
        i += 1
        value |= (b & 0x7F) << shift
        if not b & 0x80:
            return value, i
        shift += 7
