"""Trajectory modification at the first impact (docs/model.md, "The control laws"): the actual
surface location, taken from the tip's position when the impact is detected, replaces the
believed one; from then on the desired normal velocity is zero and the tangential part of
the plan is kept.

In the plan's surface coordinates (arc s, stand-off u along the outward normal), with
delta the stand-off of the tip from the believed surface at the impact:
- approach and contact rows: u' = delta - depth, with zero normal velocity and
  acceleration. While the transition law runs, depth = servo.transition_depth_m (the
  held position is a little inside the located surface, so the law presses while the
  tip settles). At stable contact the surface is located again from the pressed tip and
  depth becomes 0: the constrained law then sees no normal position error (its joint-space
  projection Q_phi would otherwise turn one into a normal force bias);
- leave rows: the planned lift-off shifted by the same amount, u' = delta + u - u_B;
- return rows: the joint-space return plus a joint offset that fades out with a quintic,
  so the arm comes home to C exactly and the path stays C^2.
"""

from __future__ import annotations

import numpy as np

from servo_dsp.geometry import ServoSurface, smoothstep5, surface_to_joint
from shared.records import APPROACH, CONTACT, LEAVE, RETURN

# One row of the (possibly modified) desired trajectory, joint space, as the laws take
# it: (q1, q2, qd1, qd2, qdd1, qdd2), floats.
Desired = tuple[float, float, float, float, float, float]


class Modifier:
    """Holds the plan (one task cycle's rows: the modification is per cycle) and, once an
    impact has located the surface, rewrites its rows."""

    def __init__(self, table: dict, surface: ServoSurface, elbow: str, depth: float) -> None:
        self.table = table
        # per-row lookups as Python lists (same float64 values, no numpy scalar per tick)
        self._phase = table["phase"].tolist()
        self._surf = table["surf"].tolist()
        self._plan = [tuple(row) for row in np.hstack((table["q"], table["qd"],
                                                        table["qdd"])).tolist()]
        self.transition_depth = depth
        self.depth = depth
        self.surface = surface
        self.elbow_sign = -1.0 if elbow == "up" else 1.0
        self.active = False
        phase = table["phase"]
        # Start and length of every run of RETURN rows, and the u at the start of LEAVE.
        self._return_runs: dict[int, tuple[int, int]] = {}
        self._u_leave: dict[int, float] = {}
        k = 0
        n = phase.size
        while k < n:
            j = k
            while j < n and phase[j] == phase[k]:
                j += 1
            if phase[k] == RETURN:
                for i in range(k, j):
                    self._return_runs[i] = (k, j - k)
            if phase[k] == LEAVE:
                for i in range(k, j):
                    self._u_leave[i] = float(table["surf"][k, 3])
            k = j
        self._dq: tuple[float, float] | None = None

    def activate(self, q: np.ndarray) -> None:
        """The first impact of this cycle, with the arm at q."""
        self.surface.locate(q)
        self.active = True
        self.depth = self.transition_depth
        self._dq = None

    def settle(self, q: np.ndarray) -> None:
        """Stable contact, with the arm at q: the pressed tip marks the surface."""
        self.surface.locate(q)
        self.depth = 0.0
        self._dq = None

    def reset(self) -> None:
        """A new cycle plans against the believed surface again."""
        self.active = False
        self.surface.delta = 0.0
        self._dq = None

    def desired(self, k: int) -> Desired:
        """Row k of the plan (a tick's row in its cycle), modified if an impact has
        located the surface."""
        t = self.table
        plan = self._plan[k]
        if not self.active:
            return plan
        phase = self._phase[k]
        s, sd, sdd, u, ud, udd = self._surf[k]
        delta = self.surface.delta
        if phase in (APPROACH, CONTACT):
            return self._cartesian(s, delta - self.depth, sd, 0.0, sdd, 0.0)
        if phase == LEAVE:
            u_mod = delta - self.depth + u - self._u_leave[k]
            return self._cartesian(s, u_mod, sd, ud, sdd, udd)
        if phase == RETURN:
            start, length = self._return_runs[k]
            if self._dq is None:
                q1, q2 = self.desired_at_leave_end(start - 1)
                self._dq = (q1 - self._plan[start][0], q2 - self._plan[start][1])
            x, xd, xdd = smoothstep5((k - start) / length)
            T = length * t["period"]
            w, wd, wdd = 1.0 - x, -xd / T, -xdd / T**2
            dq1, dq2 = self._dq
            return (plan[0] + w * dq1, plan[1] + w * dq2, plan[2] + wd * dq1,
                    plan[3] + wd * dq2, plan[4] + wdd * dq1, plan[5] + wdd * dq2)
        return plan

    def prime(self) -> None:
        """Compile/load the surface-to-joint kernel (see ServoCore.prime) on the first
        planned contact row; a task without one never calls it."""
        rows = np.flatnonzero(self.table["phase"] == CONTACT)
        if rows.size:
            s, sd, sdd, u, ud, udd = self.table["surf"][rows[0]]
            self._cartesian(s, u, sd, ud, sdd, udd)

    def desired_at_leave_end(self, k: int) -> tuple[float, float]:
        s, sd, sdd, u, ud, udd = self._surf[k]
        u_mod = self.surface.delta - self.depth + u - self._u_leave[k]
        return self._cartesian(s, u_mod, sd, ud, sdd, udd)[:2]

    def _cartesian(self, s: float, u: float, sd: float, ud: float, sdd: float, udd: float
                   ) -> Desired:
        sf = self.surface
        return surface_to_joint(s, u, sd, ud, sdd, udd, sf.frame, sf.l1, sf.l2,
                                self.elbow_sign)
