"""Stale compiled kernels: numba's cache (cache=True) checks a kernel's own source file only,
and a kernel's cached machine code holds the code of every compiled function it calls, from
whatever module (numba issue #1833). Edit plant/sensor.py and plant/core.py's `_chunk`
would keep running the old sensor, silently. So the rig fingerprints all its kernel sources
(every .py of its packages that imports numba: path, size, mtime) and, when the fingerprint
differs from the one the caches were made under, removes every cached kernel of those
packages: one full recompile (tens of seconds) after an edit, never a stale result.

Called before any kernel runs (the CLI's entry point, the test session's start): numba
loads a cache on a kernel's first call, not on import.

A first run (after an install, or after an edit dropped the caches) compiles the kernels
it calls before its first tick: watch_compiles() tells a progress line how many of the
kernels not yet cached have been compiled, so the run says what it is doing; a run that
finds no kernel cached compiles them first in two processes (rig/warmup.py), which it
tells the same way (compiled_elsewhere)."""

from __future__ import annotations

import ast
import hashlib
import os
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

PACKAGES = ("plant", "force_dsp", "host", "servo_dsp", "shared", "rig")
_ROOT = Path(__file__).resolve().parent.parent  # where the rig's packages are
_STAMP = "kernel-sources.sha1"  # in shared/__pycache__, beside shared's caches


def _kernel_sources(root: Path, packages: tuple[str, ...]) -> Iterator[tuple[str, Path]]:
    """(package, source file) of every .py of the packages that imports numba."""
    for pkg in packages:
        for src in sorted((root / pkg).glob("*.py")):
            if src.name == "jitcache.py" and pkg == "shared":
                continue  # this file names numba's imports, it has no kernels
            text = src.read_bytes()
            if b"from numba" in text or b"import numba" in text:
                yield pkg, src


def fingerprint(root: Path = _ROOT, packages: tuple[str, ...] = PACKAGES) -> str:
    """A digest of the kernel sources as they are now."""
    h = hashlib.sha1()
    for pkg, src in _kernel_sources(root, packages):
        st = src.stat()
        h.update(f"{pkg}/{src.name} {st.st_size} {st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _is_kernel(fn: ast.FunctionDef) -> bool:
    """A module-level @njit(cache=True) function numba compiles on its own: not one it
    inlines into its callers (inline="always"), which has no machine code of its own."""
    for dec in fn.decorator_list:
        call = dec if isinstance(dec, ast.Call) else None
        name = (call.func if call else dec)
        if getattr(name, "id", getattr(name, "attr", None)) != "njit":
            continue
        kw = {k.arg: k.value for k in call.keywords} if call else {}
        inline = kw.get("inline")
        return not (isinstance(inline, ast.Constant) and inline.value == "always")
    return False


def _cached(root: Path, packages: tuple[str, ...]) -> Iterator[bool]:
    """For each of the packages' kernels, whether it has cached machine code: a numba
    index file (module.function-line.pyXY.nbi in the package's __pycache__, the line being
    the decorator's)."""
    tag = f"py{sys.version_info[0]}{sys.version_info[1]}"
    for pkg, src in _kernel_sources(root, packages):
        cache = root / pkg / "__pycache__"
        for node in ast.parse(src.read_text()).body:
            if isinstance(node, ast.FunctionDef) and _is_kernel(node):
                line = node.decorator_list[0].lineno
                yield (cache / f"{src.stem}.{node.name}-{line}.{tag}.nbi").exists()


def uncompiled(root: Path = _ROOT, packages: tuple[str, ...] = PACKAGES) -> int:
    """How many of the packages' kernels have no cached machine code. A run compiles those
    it calls, so at most this many."""
    return sum(not c for c in _cached(root, packages))


def cold(root: Path = _ROOT, packages: tuple[str, ...] = PACKAGES) -> bool:
    """Whether no kernel has cached machine code (a fresh install, or an edit dropped them
    all) and numba can write the caches here (not an installed, read-only copy)."""
    writable = os.access(root / packages[0], os.W_OK)
    return writable and not any(_cached(root, packages))


def cached_files(root: Path = _ROOT, packages: tuple[str, ...] = PACKAGES) -> int:
    """How many kernel index files the packages' caches hold (a directory listing: cheap
    enough to poll while other processes compile)."""
    return sum(1 for pkg in packages for _ in (root / pkg / "__pycache__").glob("*.nbi"))


_WATCHERS: list[Callable[[int, int], None]] = []  # the on_compiled of each watch_compiles


def compiled_elsewhere(done: int, of: int) -> None:
    """Kernels compiled by other processes for this one (rig/warmup.py): told to every
    watch_compiles, as its own compiles are."""
    for on_compiled in list(_WATCHERS):
        on_compiled(done, of)


@contextmanager
def watch_compiles(on_compiled: Callable[[int, int], None], root: Path = _ROOT,
                   packages: tuple[str, ...] = PACKAGES) -> Iterator[None]:
    """While inside, on_compiled(done, of) after numba compiles each of the packages'
    kernels (each counted once, whatever its specialisations): done of the `of` kernels
    that had no cached machine code when the first one started. Nothing is counted for a
    kernel loaded from its cache, so a run with warm caches never calls on_compiled.
    numba's compile events come from this process only: the launcher loads every kernel
    before it forks the processors (rig.inline.InlineRig.prime)."""
    from numba.core import event

    done: set[str] = set()
    of = [0]

    class _Listener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            if not of[0]:
                of[0] = uncompiled(root, packages)  # once, at the first compile

        def on_end(self, ev: event.Event) -> None:
            fn = ev.data["dispatcher"].py_func
            if fn.__module__.split(".")[0] in packages:
                done.add(f"{fn.__module__}.{fn.__qualname__}")
                of[0] = max(of[0], len(done))
                on_compiled(len(done), of[0])

    listener = _Listener()
    event.register("numba:compile", listener)
    _WATCHERS.append(on_compiled)
    try:
        yield
    finally:
        _WATCHERS.remove(on_compiled)
        event.unregister("numba:compile", listener)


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
