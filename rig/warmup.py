"""A cold kernel cache compiled in two processes at once: the plant's kernels in one, the
three boards' (servo, force DSP, host) in the other. numba compiles one kernel at a time
in a process, so a cold cache costs a run its whole compile in series (24 s on this
2-core machine); split in two it took 16.5 s, after which a run only loads the caches
(2.3 s). numba writes each cache file whole and renames it into place, so two processes
that both compile a shared helper leave one good copy.

A run (rig.api.run, so `rig run`) and the test session (tests/conftest.py) call
warm_if_cold before anything compiles: it warms up only where no kernel has a cache (a
fresh install or clone, or an edit that dropped them all); `python3 -m rig.warmup` does it
by hand."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Callable

PARTS = ("plant", "boards")


def compile_part(part: str) -> None:
    """Compile (or load) one part's kernels in this process: the plant's first step, or
    the servo's, the force DSP's and the host's primes."""
    if part not in PARTS:
        raise ValueError(f"no part {part!r} (one of {', '.join(PARTS)})")
    import numpy as np

    from rig.inline import InlineRig
    from shared.config import load_config

    rig = InlineRig(load_config())
    rig.sink = lambda *_: None
    if part == "plant":
        rig.plant.step(0, np.zeros(2))
    else:
        rig.servo.core.prime()
        rig.dsp.prime()
        rig.host.prime()


def warm(timeout_s: float = 600.0,
         progress: Callable[[], None] | None = None) -> None:
    """Compile every part at once, one process each; RuntimeError if one fails.
    progress: called about every 0.25 s while they compile (a progress line's update)."""
    procs = {p: subprocess.Popen([sys.executable, "-m", "rig.warmup", p]) for p in PARTS}
    give_up = time.monotonic() + timeout_s
    try:
        while any(proc.poll() is None for proc in procs.values()):
            if time.monotonic() > give_up:
                raise RuntimeError(f"rig.warmup: not done in {timeout_s:g} s")
            if progress is not None:
                progress()
            time.sleep(0.25)
        failed = [p for p, proc in procs.items() if proc.returncode != 0]
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    if failed:
        raise RuntimeError(f"rig.warmup: compiling {', '.join(failed)} failed")


def warm_if_cold() -> None:
    """A run's first compile, when no kernel has a cache (a first run after an install or
    an edit): both parts at once, the progress told to the run's progress line
    (shared.jitcache.compiled_elsewhere). Best effort: if a part fails, the run compiles
    what is left itself, and says why it fails if it does."""
    from shared.jitcache import cached_files, cold, compiled_elsewhere, uncompiled

    if not cold():
        return
    of, start = uncompiled(), cached_files()
    compiled_elsewhere(0, of)
    try:
        warm(progress=lambda: compiled_elsewhere(min(of, cached_files() - start), of))
    except RuntimeError:
        pass


if __name__ == "__main__":
    if len(sys.argv) > 1:
        compile_part(sys.argv[1])
    else:
        from shared.jitcache import drop_stale

        drop_stale()  # caches of edited sources would be loaded, not rebuilt
        warm()
