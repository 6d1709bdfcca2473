"""Fault injection: what to break, where and when (`--inject PROCESS:ACTION@T`, or the
config's `inject.events`). A processor's main asks for its own injections and acts on
them when its rig time reaches T; the rig's supervision must then do the rest.

Actions (T in simulated seconds):

  kill           SIGKILL the process (a processor that dies)
  stop           SIGSTOP it (a processor that hangs: alive, silent)
  delay=SECONDS  stall it once for that long, in wall time (a slow consumer or producer)
  nan            corrupt its next output with NaN (a bad sample, reading or command)
  overrange      its next output far out of range (a force over the sensor's safety
                 limit; a torque command over the motor's peak)
  flood          fill its output ring: write a ring's worth of extra copies of its
                 newest record at once, so its consumer falls behind and loses records
  estop          (host only) command the servo DSP's emergency stop

kill, stop and delay act on the process itself and so behave alike in every processor;
what nan, overrange and flood corrupt is each processor's own output (docs/faults.md).
Injections need the processes: the inline clock refuses them.
"""

from __future__ import annotations

import math
import os
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from shared.config import RigConfig
from shared.records import FLAG_OVER_LIMIT

PROCESSES = ("plant", "force_dsp", "host", "servo_dsp")
ACTIONS = ("kill", "stop", "delay", "nan", "overrange", "flood", "estop")


class InjectError(ValueError):
    """A malformed injection, worded as one line."""


@dataclass(frozen=True)
class Injection:
    process: str
    action: str
    at_s: float
    seconds: float = 0.0  # delay only

    @property
    def at_ns(self) -> int:
        return int(round(self.at_s * 1e9))

    @property
    def what(self) -> str:
        """The action as written: kill, delay=0.5, ..."""
        return f"delay={self.seconds:g}" if self.action == "delay" else self.action

    def __str__(self) -> str:
        return f"{self.process}:{self.what}@{self.at_s:g}"

    def refused_under(self, clock: str) -> str | None:
        """Why this injection makes no sense under clock, or None. Under the wall clock
        the servo and the plant read the field and torque rings latest-only (registers),
        so a flood there changes nothing, and a flood of the analog lines would rewind
        the force DSP's time base (its rows must come in step order); the force ring is
        read record by record, so force_dsp:flood is a real overrun there."""
        if clock != "wall" or self.action != "flood" or self.process == "force_dsp":
            return None
        if self.process == "plant":
            return ("a flood of the analog lines needs the virtual clock: under the wall "
                    "clock the force DSP's rows must come in step order")
        return ("a flood does nothing under the wall clock: this ring's reader keeps only "
                "the newest record (use force_dsp:flood, or the virtual clock)")


def parse_injection(text: str, source: str = "--inject") -> Injection:
    """PROCESS:ACTION@T, e.g. force_dsp:kill@4.1 or host:delay=0.5@2. source names where
    the text came from in the error."""
    where = f"{source} {text!r}"
    head, at, when = text.strip().partition("@")
    process, colon, action = head.partition(":")
    if not at or not colon:
        raise InjectError(f"{where}: expected PROCESS:ACTION@T, e.g. force_dsp:kill@4.1")
    process, action = process.strip(), action.strip()
    if process not in PROCESSES:
        raise InjectError(f"{where}: unknown process {process!r}; valid: {', '.join(PROCESSES)}")
    name, eq, arg = action.partition("=")
    if name not in ACTIONS:
        raise InjectError(f"{where}: unknown action {name!r}; valid: kill, stop, "
                          "delay=SECONDS, nan, overrange, flood, estop (host)")
    if name == "estop" and process != "host":
        raise InjectError(f"{where}: estop is the host's command to the servo DSP; "
                          "use host:estop@T")
    seconds = 0.0
    if name == "delay":
        try:
            seconds = float(arg) if eq else math.nan
        except ValueError:
            seconds = math.nan
        if not (math.isfinite(seconds) and 0.0 < seconds <= 3600.0):
            raise InjectError(f"{where}: delay needs SECONDS in (0, 3600], got {arg!r}")
    elif eq:
        raise InjectError(f"{where}: {name} takes no value")
    try:
        at_s = float(when)
    except ValueError:
        raise InjectError(f"{where}: T must be a number of simulated seconds, got {when!r}"
                          ) from None
    if not (math.isfinite(at_s) and at_s >= 0.0):
        raise InjectError(f"{where}: T must be >= 0 simulated seconds, got {when!r}")
    return Injection(process, name, at_s, seconds)


def injections(cfg: RigConfig, process: str) -> list[Injection]:
    """process's injections from a validated config, earliest first."""
    found = [parse_injection(t) for t in cfg.inject.events]
    return sorted((i for i in found if i.process == process), key=lambda i: i.at_s)


class Injector:
    """One processor's injections, fired as its rig time passes them."""

    def __init__(self, cfg: RigConfig, process: str,
                 log: Callable[[str, int, dict], None] | None = None) -> None:
        self.pending = injections(cfg, process)
        self._next = self.pending[0].at_ns if self.pending else None
        self.log = log  # a telemetry sink: each injection is logged as it is carried out

    def fire(self, t_ns: int) -> tuple[str, ...]:
        """Carry out every injection due by rig time t_ns that acts on the process
        itself (kill, stop, delay); return the data actions due (nan, overrange, flood,
        estop), which the caller applies to its next output. Cheap when nothing is due."""
        if self._next is None or t_ns < self._next:
            return ()
        data: list[str] = []
        while self.pending and self.pending[0].at_ns <= t_ns:
            inj = self.pending.pop(0)
            if self.log is not None:
                self.log("/rig/injections", t_ns, {"t_ns": t_ns, "process": inj.process,
                                                   "action": inj.what})
            if inj.action == "kill":
                os.kill(os.getpid(), signal.SIGKILL)
            elif inj.action == "stop":
                os.kill(os.getpid(), signal.SIGSTOP)  # until the launcher ends it
            elif inj.action == "delay":
                time.sleep(inj.seconds)
            else:
                data.append(inj.action)
        self._next = self.pending[0].at_ns if self.pending else None
        return tuple(data)


def spoil(rows: np.ndarray, field: str, action: str, value: float) -> np.ndarray:
    """A copy of rows with field set to NaN (action "nan") or to value ("overrange")."""
    rows = rows.copy()
    rows[field][...] = np.nan if action == "nan" else value
    return rows


def flood(ring, rows: np.ndarray) -> int:  # noqa: ANN001 - a shared.dpram.Ring
    """Write one more than a ring's worth of copies of the newest of rows: a reader that
    has not read them all loses records (and is told how many). Returns how many."""
    n = ring.slots + 1
    ring.write(np.repeat(rows[-1:], n))
    return n


class InjectedOutput:
    """A processor's output ring where injected faults corrupt what it writes: the data
    actions due by each write's rig time (nan, overrange: the field's values, overrange
    also raising the over-limit flag the force DSP's check would; flood) are applied to
    that write. Other actions due (estop) are handed back to the caller."""

    def __init__(self, ring, injector: Injector, field: str,  # noqa: ANN001 - a Ring
                 overrange: float) -> None:
        self.ring = ring
        self.injector = injector
        self.field = field
        self.overrange = overrange
        self.pending: tuple[str, ...] = ()

    def write(self, t_ns: int, rows: np.ndarray) -> tuple[str, ...]:
        """Write rows (none: only fire what is due); returns the actions not applied
        here."""
        due = self.injector.fire(t_ns)
        if not due and not self.pending:  # the usual case: nothing injected
            if rows.size:
                self.ring.write(rows)  # sync: the ring's head moves after the slots are whole
            return due
        other = tuple(a for a in due if a not in ("nan", "overrange", "flood"))
        self.pending += tuple(a for a in due if a not in other)
        if not rows.size:
            return other
        for a in self.pending:
            if a in ("nan", "overrange"):
                rows = spoil(rows, self.field, a, self.overrange)
                if a == "overrange":
                    rows["flags"] |= FLAG_OVER_LIMIT
        self.ring.write(rows)  # sync: the ring's head moves after the slots are whole
        if "flood" in self.pending:
            flood(self.ring, rows)
        self.pending = ()
        return other
