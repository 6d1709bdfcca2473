"""Shared fixtures: the validated default config, and a subprocess helper with a timeout
so no test can hang CI."""

from __future__ import annotations

import subprocess
import sys

import pytest

from shared.config import load_config


@pytest.fixture
def cfg() -> dict:
    return load_config()


def run_rig(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run the `rig` CLI in a child process, bounded in time."""
    return subprocess.run(
        [sys.executable, "-m", "host.cli", *args],
        capture_output=True, text=True, timeout=timeout,
    )
