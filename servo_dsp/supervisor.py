"""Event-based switching between the control laws (docs/model.md, "The control laws", 4).

Transition control: unconstrained motion until the first impact (the normal force the
servo reads crosses impact_threshold_N), then the transition law until stable contact,
then the constrained law until the plan leaves the surface at B, then unconstrained
again. "Stable contact" is ours: the force read has stayed above stable_contact_N for
stable_contact_s without a break (a rebound resets the count), i.e. the tip has stopped
bouncing and is pressing.

Direct switch (the thesis's baseline), read two ways (servo.direct_switch): "planned", the
constrained law exactly on the planned contact segment A-B, the unconstrained law
elsewhere, contact events ignored; "impact", straight from the unconstrained law to the
constrained one at the first impact (the same force threshold), with no transition law
and no trajectory modification, until the plan leaves the surface at B.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from shared.config import RigConfig
from shared.records import APPROACH, CONSTRAINED, CONTACT, LEAVE, MOTION, RETURN, TRANSITION


class Decision(NamedTuple):
    law: int
    impact: bool = False  # this tick detected the cycle's first impact
    settled: bool = False  # this tick declared stable contact


# the decisions of ticks without an event, made once (a tick of Python is tens of us)
_PLAIN = {law: Decision(law) for law in (MOTION, TRANSITION, CONSTRAINED)}


class Supervisor:
    """One decision per tick from the plan's phase and the force the servo read."""

    def __init__(self, cfg: RigConfig) -> None:
        s = cfg.servo
        self.direct = s.control == "direct"
        self.direct_at_impact = s.direct_switch == "impact"
        self.impact_N = s.impact_threshold_N
        self.stable_N = s.stable_contact_N
        self.stable_ticks = max(1, int(math.ceil(s.stable_contact_s / s.period_s - 1e-9)))
        self.law = MOTION
        self.cycle = -1
        self._above = 0

    def step(self, phase: int, cycle: int, f_n: float) -> Decision:
        if cycle != self.cycle:  # each cycle starts in free space
            self.cycle = cycle
            self.law = MOTION
            self._above = 0
        if self.direct and not self.direct_at_impact:
            self.law = CONSTRAINED if phase == CONTACT else MOTION
            return _PLAIN[self.law]
        if self.direct:
            if phase in (LEAVE, RETURN):
                self.law = MOTION
            elif self.law == MOTION and phase in (APPROACH, CONTACT) and f_n > self.impact_N:
                self.law = CONSTRAINED
            return _PLAIN[self.law]
        if phase in (LEAVE, RETURN):
            self.law = MOTION
            return _PLAIN[MOTION]
        if self.law == MOTION and phase in (APPROACH, CONTACT) and f_n > self.impact_N:
            self.law = TRANSITION
            self._above = 0
            self._count(f_n)
            return Decision(self.law, impact=True)
        if self.law == TRANSITION and self._count(f_n) >= self.stable_ticks:
            self.law = CONSTRAINED
            return Decision(self.law, settled=True)
        return _PLAIN[self.law]

    def _count(self, f_n: float) -> int:
        self._above = self._above + 1 if f_n > self.stable_N else 0
        return self._above
