"""The command line's stdout and stderr when their reader leaves (`rig report RUN | head
-1`, `... 2>&1 | true`) or their device fills (`> /dev/full`): the first failed write
sends the rest of that stream to /dev/null and the command carries on, so the work is
done and the exit status still says how it went. Without this a BrokenPipeError stops
the command where it printed and used to turn its failure into exit 0."""

from __future__ import annotations

import contextlib
import errno
import os
import sys
from collections.abc import Iterator
from typing import TextIO


class GuardedStream:
    """A text stream whose write and flush never raise OSError: the first error is kept
    (error) and the stream's file descriptor is pointed at /dev/null, so the buffered
    rest, and the interpreter's last flush, go nowhere quietly."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.error: OSError | None = None

    def _guard(self, fn, *args):  # noqa: ANN001, ANN202 - write or flush of the stream
        try:
            return fn(*args)
        except OSError as e:
            if self.error is None:
                self.error = e
            self._to_devnull()
            with contextlib.suppress(OSError, ValueError):
                return fn(*args)
            return None

    def _to_devnull(self) -> None:
        with contextlib.suppress(OSError, ValueError):
            fd = self._stream.fileno()
            null = os.open(os.devnull, os.O_WRONLY)
            os.dup2(null, fd)
            os.close(null)

    def write(self, text: str) -> int:
        n = self._guard(self._stream.write, text)
        return len(text) if n is None else n

    def flush(self) -> None:
        self._guard(self._stream.flush)

    def __getattr__(self, name: str) -> object:
        return getattr(self._stream, name)

    @property
    def lost_output(self) -> bool:
        """Output was lost for a reason other than a reader that chose to leave (EPIPE):
        a full or failing device, which the command's status must not hide."""
        return self.error is not None and self.error.errno != errno.EPIPE


@contextlib.contextmanager
def guarded() -> Iterator[tuple[GuardedStream, GuardedStream]]:
    """sys.stdout and sys.stderr guarded while the command runs; restored after, both
    flushed."""
    out, err = GuardedStream(sys.stdout), GuardedStream(sys.stderr)
    sys.stdout, sys.stderr = out, err
    try:
        yield out, err
    finally:
        out.flush()
        err.flush()
        sys.stdout, sys.stderr = out._stream, err._stream
