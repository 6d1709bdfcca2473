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
