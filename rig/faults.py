"""What ends a run early, as the runners report it to the CLI (exit status 1, one line)."""

from __future__ import annotations


class RigFaultError(RuntimeError):
    """A processor died, stopped answering or tripped a safe stop; the message names it."""

    def __init__(self, process: str, message: str, partial: tuple[dict, dict] | None = None
                 ) -> None:
        super().__init__(message)
        self.process = process
        # (messages by topic, facts) up to the fault, where the runner kept them: a bench
        # reports what the run showed before its safe stop
        self.partial = partial
        # the Python API's Run of that partial telemetry (rig.api sets it; None without one)
        self.run = None


class SetupError(RuntimeError):
    """This machine or this output folder cannot host the run (exit status 2, one line):
    /dev/shm too small for the boards, an output folder unwritable, full or in use."""


class Interrupted(KeyboardInterrupt):
    """The operator stopped the run: SIGINT (Ctrl-C), SIGTERM or SIGHUP, all taken the
    same way (the e-stop, a finished log); the exit status is 128 + signum."""

    def __init__(self, signum: int = 2) -> None:
        super().__init__(signum)
        self.signum = signum

    @property
    def signal_name(self) -> str:
        import signal

        return signal.Signals(self.signum).name
