"""A board's memory map: named registers, rings and mailboxes laid out in one segment in
a fixed order, so every process that attaches by name finds each part at the same
offset. The launcher creates boards from their maps; the processes attach."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.dpram import Mailbox, Register, Ring, Segment


@dataclass(frozen=True)
class RegisterSpec:
    name: str
    dtype: np.dtype


@dataclass(frozen=True)
class RingSpec:
    name: str
    dtype: np.dtype
    slots: int


@dataclass(frozen=True)
class MailboxSpec:
    name: str
    capacity: int


Part = RegisterSpec | RingSpec | MailboxSpec


def _size(p: Part) -> int:
    if isinstance(p, RegisterSpec):
        return Register.size(p.dtype)
    if isinstance(p, RingSpec):
        return Ring.size(p.dtype, p.slots)
    return Mailbox.size(p.capacity)


class Board:
    """One segment and its parts, reachable as attributes (board.force_field, ...)."""

    def __init__(self, segment: Segment, parts: tuple[Part, ...]) -> None:
        self.segment = segment
        self.parts = parts
        offset = 0
        for p in parts:
            if isinstance(p, RegisterSpec):
                obj = Register(segment.buf, offset, p.dtype)
            elif isinstance(p, RingSpec):
                obj = Ring(segment.buf, offset, p.dtype, p.slots)
            else:
                obj = Mailbox(segment.buf, offset, p.capacity)
            setattr(self, p.name, obj)
            offset += _size(p)

    @staticmethod
    def size(parts: tuple[Part, ...]) -> int:
        return sum(_size(p) for p in parts)

    @staticmethod
    def offsets(parts: tuple[Part, ...]) -> dict[str, int]:
        """Each part's offset in the segment (where the constructor puts it)."""
        out, offset = {}, 0
        for p in parts:
            out[p.name] = offset
            offset += _size(p)
        return out

    @classmethod
    def create(cls, name: str, parts: tuple[Part, ...]) -> Board:
        seg = Segment.create(name, cls.size(parts))
        seg.buf[:] = bytes(len(seg.buf))  # all sequences start at 0
        return cls(seg, parts)

    @classmethod
    def attach(cls, name: str, parts: tuple[Part, ...]) -> Board:
        return cls(Segment.attach(name), parts)

    def close(self) -> None:
        """Drop this process's views and detach (the segment stays for the others)."""
        for p in self.parts:
            delattr(self, p.name)
        self.segment.close()

    def unlink(self) -> None:
        self.segment.unlink()
