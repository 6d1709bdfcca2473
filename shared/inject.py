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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PROCESSES = ("plant", "force_dsp", "host", "servo_dsp")
ACTIONS = ("kill", "stop", "delay", "nan", "overrange", "flood")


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

    def __str__(self) -> str:
        what = f"delay={self.seconds:g}" if self.action == "delay" else self.action
        return f"{self.process}:{what}@{self.at_s:g}"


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
                          "delay=SECONDS, nan, overrange, flood")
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


def injections(cfg: dict, process: str) -> list[Injection]:
    """process's injections from a validated config, earliest first."""
    found = [parse_injection(t) for t in cfg["inject"]["events"]]
    return sorted((i for i in found if i.process == process), key=lambda i: i.at_s)
