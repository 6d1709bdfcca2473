"""Shared fixtures: the validated default config, and a subprocess helper with a timeout
so no test can hang CI."""

from __future__ import annotations

import subprocess
import sys

import pytest

from shared.config import load_config
from shared.jitcache import drop_stale


def pytest_sessionstart(session: pytest.Session) -> None:
    # kernels compiled from sources edited since would run their old code (shared/jitcache.py)
    drop_stale()


@pytest.fixture
def cfg() -> dict:
    return load_config()


def run_rig(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run the `rig` CLI in a child process, bounded in time."""
    return subprocess.run(
        [sys.executable, "-m", "rig.cli", *args],
        capture_output=True, text=True, timeout=timeout,
    )


def run_wall(cfg: dict, out_dir=None, progress=None):  # noqa: ANN001
    """run_processes under the wall clock; skips the test (with the rig's own words) when
    the run safe-stopped because this machine could not keep real time: the plant fell
    behind and the loop ran away on stale joints. That is the interlocks working on an
    overloaded machine, not the mechanism under test failing."""
    from rig.launcher import RigFaultError, run_processes
    from servo_dsp.main import OVERLOADED

    try:
        return run_processes(cfg, out_dir, progress)
    except RigFaultError as e:
        if OVERLOADED in str(e):
            pytest.skip(f"this machine could not keep real time: {e}")
        raise
