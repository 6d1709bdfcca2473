"""A run's output folder, claimed for one run at a time: locked while a run writes there
(a second run into it fails at once, in one line) and cleared of the last run's results
before this one starts, so a folder never holds one run's summary beside another's log.
summary.json is written only by a run that completed; run.mcap only once finished
(rig/recorder.py writes run.mcap.part until then)."""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

from rig.faults import SetupError

# What a run leaves in its folder; all of it goes before the next run starts.
RESULTS = ("summary.json", "run.mcap", "run.mcap.part", "servo_stop.json")
LOCK = ".rig.lock"
# The log's size, bytes per simulated second (the default run: 6.0 MB for 12 s; a 4 kHz
# mode a little more), and a margin: a folder with less room is refused before the run.
LOG_BYTES_PER_S = 1_000_000
MARGIN_BYTES = 4_000_000


class OutDir:
    """The claim on a folder: held (an exclusive fcntl lock on OUT/.rig.lock) until
    release(), or until this object goes (its owner returns) or the process ends: the
    kernel drops a dead holder's lock, so a killed run never leaves a folder locked."""

    def __init__(self, fd: int, path: Path) -> None:
        self._fd: int | None = fd
        self.path = path

    @classmethod
    def claim(cls, out: str | Path, who: str, sim_s: float = 0.0) -> OutDir:
        """Make, lock, check and clear the folder; SetupError (one line) if it cannot be
        made or written, is in use by another run, or has no room for this run's log."""
        out = Path(out)
        where = f"{who}: --out {out}"
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise SetupError(f"{where}: cannot create the folder: {e.strerror or e}") from None
        try:
            fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as e:
            raise SetupError(f"{where}: cannot write there: {e.strerror or e}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
            os.close(fd)
            by = f" (pid {holder})" if holder.isdigit() else ""
            raise SetupError(f"{where}: another run is writing there{by}; wait for it or "
                             "choose another folder") from None
        claim = cls(fd, out)
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            st = os.statvfs(out)
            free, need = st.f_bavail * st.f_frsize, int(sim_s * LOG_BYTES_PER_S) + MARGIN_BYTES
            if free < need:
                raise SetupError(f"{where}: {free / 1e6:.1f} MB free there; this run's log "
                                 f"needs about {need / 1e6:.0f} MB")
            for name in RESULTS:
                (out / name).unlink(missing_ok=True)
        except OSError as e:
            claim.release()
            raise SetupError(f"{where}: cannot write there: {e.strerror or e}") from None
        except BaseException:
            claim.release()
            raise
        return claim

    def release(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __del__(self) -> None:
        self.release()
