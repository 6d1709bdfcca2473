"""Stale compiled kernels: numba's cache (cache=True) checks a kernel's own source file only,
and a kernel's cached machine code holds the code of every compiled function it calls, from
whatever module (numba issue #1833). Edit plant/sensor.py and plant/core.py's `_chunk`
would keep running the old sensor, silently. So the rig fingerprints all its kernel sources
(every .py of its packages that imports numba: path, size, mtime) and, when the fingerprint
differs from the one the caches were made under, removes every cached kernel of those
packages: one full recompile (tens of seconds) after an edit, never a stale result.

Called before any kernel runs (the CLI's entry point, the test session's start): numba
loads a cache on a kernel's first call, not on import."""

from __future__ import annotations

import hashlib
from pathlib import Path

PACKAGES = ("plant", "force_dsp", "host", "servo_dsp", "shared", "rig")
_ROOT = Path(__file__).resolve().parent.parent  # where the rig's packages are
_STAMP = "kernel-sources.sha1"  # in shared/__pycache__, beside shared's caches


def fingerprint(root: Path = _ROOT, packages: tuple[str, ...] = PACKAGES) -> str:
    """A digest of the kernel sources as they are now."""
    h = hashlib.sha1()
    for pkg in packages:
        for src in sorted((root / pkg).glob("*.py")):
            if src.name == "jitcache.py" and pkg == "shared":
                continue  # this file names numba's imports, it has no kernels
            st = src.stat()
            text = src.read_bytes()
            if b"from numba" in text or b"import numba" in text:
                h.update(f"{pkg}/{src.name} {st.st_size} {st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def drop_stale(root: Path = _ROOT, packages: tuple[str, ...] = PACKAGES) -> int:
    """Remove the packages' cached kernels if their sources changed since the caches were
    made; returns how many files went. Where the tree cannot be written (an installed
    copy), leaves it: nothing there is edited either."""
    now = fingerprint(root, packages)
    stamp = root / packages[-1] / "__pycache__" / _STAMP
    try:
        if stamp.read_text() == now:
            return 0
    except OSError:
        pass  # no stamp yet: caches of unknown sources, or none
    gone = 0
    try:
        for pkg in packages:
            for f in (root / pkg / "__pycache__").glob("*.nb[ic]"):
                f.unlink(missing_ok=True)
                gone += 1
        stamp.parent.mkdir(exist_ok=True)
        stamp.write_text(now)
    except OSError:
        pass
    return gone
