"""The `rig` console script's entry point: it owns Ctrl-C while the CLI loads.

Loading the CLI imports numpy, numba and mcap, a second or more on a cold machine; a
Ctrl-C then would print a traceback of whatever import it hit. Nothing has started yet
(no processor, no board, no output), so the script leaves at once with 130 instead;
from the CLI's main on, Ctrl-C takes its usual path (the launcher's e-stop)."""

from __future__ import annotations

import os
import signal


def main() -> int:
    """Load the CLI with Ctrl-C meaning "leave now", then run it."""
    signal.signal(signal.SIGINT, lambda signum, frame: os._exit(128 + signal.SIGINT))
    from rig.cli import main as cli_main

    signal.signal(signal.SIGINT, signal.default_int_handler)
    return cli_main()
