"""The interface of a servo control law: what the servo DSP gives a law each tick and what
it takes back. The thesis's complete-task controller (servo_dsp.complete_task) is one
implementation, loaded like any other from the config key servo.law by its import path
("module.path:Name"); docs/plugins.md is the guide.

Per tick T_s the servo reads the resolvers and the force field, projects the force on its
surface model, checks its safety conditions and then calls ``law.step(LawInput)``; the
torque of the returned LawOutput leaves dt later. A law that raises, returns a torque that
is not a finite float64 array of shape (2,), or returns anything but a LawOutput trips the
servo's safe stop: fault "control law error", zero torque from then on, and the fault's
detail names the law's import path and what it did.

Declared inputs and outputs (Drake's style): LawInput lists every input by name, LawOutput
every output; a law declares the names of its telemetry scalars in ``telemetry`` (those
named like a /servo/tick column, TICK_COLUMNS, fill that column; the others are logged on
/servo/law) and its parameters in ``Params`` (a dataclass, filled from the config table
servo.law_params).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from servo_dsp.geometry import ServoSurface
from shared.config import RigConfig
from shared.records import CONSTRAINED, MOTION, TRANSITION

# The /servo/tick columns a law reports by naming them in its telemetry: the desired
# position and velocity it tracked (the plan's row if it does not say), its velocity
# error e_v (0 if not) and the thesis's estimates beta_hat, xi_hat and the force error
# integral e_vfn (0 if not). Its other telemetry goes to /servo/law.
TICK_COLUMNS = ("q1_d", "q2_d", "qd1_d", "qd2_d", "ev1", "ev2", "beta1", "beta2", "beta3",
                "xi_hat", "e_vfn")
# What LawOutput.law may say: the kind of law that made the torque (the summary's phases
# and /servo/events follow it).
LAW_KINDS = (MOTION, TRANSITION, CONSTRAINED)


@dataclass(frozen=True)
class LawSetup:
    """What a law is built from, before time starts."""

    path: str                     # the import path servo.law named
    cfg: RigConfig        # the run's resolved config (read, do not change)
    params: Any                   # the law's Params from servo.law_params (None: none)
    # The downloaded trajectory: one task cycle of N rows, as read-only arrays (the run
    # repeats it `cycles` times; LawInput.row is the row of a tick): q, qd, qdd (N, 2) rad,
    # rad/s, rad/s^2; phase (N,) FREE..RETURN (shared.records); contact_force (N,) N;
    # surf (N, 6) the plan's surface coordinates s, sd, sdd, u, ud, udd; period (s);
    # cycles (int).
    table: Mapping[str, Any]
    surface: ServoSurface         # the servo's believed surface model (this law's copy)

    @property
    def period_s(self) -> float:
        """The control period T_s."""
        return float(self.cfg.servo.period_s)


class LawInput(NamedTuple):
    """The declared inputs of one tick (read-only: copy an array before keeping it)."""

    k: int                  # tick
    t: float                # t_k = k T_s, s
    q: np.ndarray           # (2,) resolver angles, rad (quantised)
    qd: np.ndarray          # (2,) resolver-to-digital velocity, rad/s
    q_d: np.ndarray         # (2,) the plan's row (`row`): position, rad
    qd_d: np.ndarray        # (2,) velocity, rad/s
    qdd_d: np.ndarray       # (2,) acceleration, rad/s^2
    phase: int              # the plan's phase at the row: FREE, APPROACH, CONTACT, LEAVE, RETURN
    cycle: int              # the task cycle of tick k
    f_n: float              # force read, along the surface model's outward normal n, N
    f_t: float              # force read, along its tangent t, N
    f_nd: float             # the plan's desired normal force at the row, N
    normal: tuple[float, float]   # n at the tip (world x, y)
    tangent: tuple[float, float]  # t at the tip (world x, y)
    force: np.ndarray       # (3,) the force field as read: Fx, Fy, Fz, tool frame, N
    force_sample_ns: int    # sample time of the newest sample behind it (-1: none yet)
    row: int = 0            # the plan's row of tick k: k - cycle * rows (the last past the end)


class LawOutput(NamedTuple):
    """The declared outputs of one tick."""

    tau: np.ndarray                     # (2,) float64 joint torques, N m: required
    law: int = MOTION                   # MOTION, TRANSITION or CONSTRAINED (LAW_KINDS)
    telemetry: tuple[float, ...] = ()   # one number per name in the law's `telemetry`


class ServoLaw(ABC):
    """A servo control law: keeps its own state, returns one torque per tick.

    Subclass it, implement step, and name the class in servo.law. The servo builds it
    once, in its own process, before time starts (``cls(setup)``); then calls
    ``new_cycle`` when the plan starts a task cycle (cycle 0 included) and ``step``
    once per tick, both only until the servo stops."""

    # The law's parameters: a dataclass whose fields (with types and defaults) are the
    # keys servo.law_params may set; None: the law takes none.
    Params: ClassVar[type | None] = None
    # Names of the scalars each LawOutput.telemetry reports, in order (logged per tick;
    # names in TICK_COLUMNS fill those /servo/tick columns).
    telemetry: ClassVar[tuple[str, ...]] = ()

    def __init__(self, setup: LawSetup) -> None:
        self.setup = setup

    def new_cycle(self, cycle: int) -> None:  # noqa: B027 - an optional hook
        """The plan starts task cycle `cycle`: reset whatever is per cycle."""

    @abstractmethod
    def step(self, inp: LawInput) -> LawOutput:
        """The torque for tick inp.k, from the tick's inputs and the law's state."""

    def prime(self) -> None:  # noqa: B027 - an optional hook
        """Load or compile whatever the law calls (numba kernels), before time starts,
        without changing its state; the run's first ticks then pay no compile time."""
