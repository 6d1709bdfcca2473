"""The servo's model of the workpiece: the believed surface, moved to where the first
impact found it. It supplies the outward normal and tangent at the tip for the
projections P_phi, Q_phi, and turns the plan's surface coordinates back into joint
motion (compiled: the modification runs every tick after an impact)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from servo_dsp.laws import normal_tangent
from shared.arm import forward_kinematics, jacobian_terms
from shared.config import RigConfig
from shared.surface import SurfaceCoords


@njit(cache=True)
def surface_to_joint(s: float, u: float, sd: float, ud: float, sdd: float, udd: float,
                     frame: np.ndarray, l1: float, l2: float, elbow_sign: float) -> tuple:
    """(q1, q2, qd1, qd2, qdd1, qdd2) of the tip at arc s and stand-off u (with their
    rates) on the surface frame = (kind, p0x, p0y, nx, ny, tx, ty, cx, cy, R). elbow_sign
    -1: up (q2 < 0)."""
    if frame[0] < 0.5:
        nx, ny, tx, ty = frame[3], frame[4], frame[5], frame[6]
        x = frame[1] + s * tx + u * nx
        y = frame[2] + s * ty + u * ny
        vx, vy = sd * tx + ud * nx, sd * ty + ud * ny
        ax, ay = sdd * tx + udd * nx, sdd * ty + udd * ny
    else:
        R = frame[9]
        r, ph, phd, phdd = R + u, s / R, sd / R, sdd / R
        erx, ery = math.cos(ph), math.sin(ph)
        etx, ety = -ery, erx
        x, y = frame[7] + r * erx, frame[8] + r * ery
        vx, vy = ud * erx + r * phd * etx, ud * ery + r * phd * ety
        ar, at = udd - r * phd * phd, r * phdd + 2.0 * ud * phd
        ax, ay = ar * erx + at * etx, ar * ery + at * ety
    c2 = (x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2)
    c2 = min(1.0, max(-1.0, c2))
    s2 = elbow_sign * math.sqrt(1.0 - c2 * c2)
    q2 = math.atan2(s2, c2)
    q1 = math.atan2(y, x) - math.atan2(l2 * s2, l1 + l2 * c2)
    j11, j12, j21, j22 = jacobian_terms(q1, q2, l1, l2)
    det = j11 * j22 - j12 * j21
    qd1 = (j22 * vx - j12 * vy) / det
    qd2 = (-j21 * vx + j11 * vy) / det
    w1, w12 = qd1 * qd1, (qd1 + qd2) ** 2
    # a = J qdd + Jdot qd
    bx = ax + l1 * math.cos(q1) * w1 + l2 * math.cos(q1 + q2) * w12
    by = ay + l1 * math.sin(q1) * w1 + l2 * math.sin(q1 + q2) * w12
    qdd1 = (j22 * bx - j12 * by) / det
    qdd2 = (-j21 * bx + j11 * by) / det
    return q1, q2, qd1, qd2, qdd1, qdd2


class ServoSurface:
    """Believed surface plus an offset delta along the outward normal (m)."""

    def __init__(self, cfg: RigConfig) -> None:
        a = cfg.plant.arm
        self.l1, self.l2 = a.l1, a.l2
        self.coords = c = SurfaceCoords(cfg)
        self.delta = 0.0
        if c.kind == "cylinder":
            self.geom = np.array([1.0, 0, 0, 0, 0, c.c[0], c.c[1]])
            self.frame = np.array([1.0, 0, 0, 0, 0, 0, 0, c.c[0], c.c[1], c.R])
        else:
            self.geom = np.array([0.0, c.n[0], c.n[1], c.t[0], c.t[1], 0, 0])
            self.frame = np.array([0.0, c.p0[0], c.p0[1], c.n[0], c.n[1], c.t[0], c.t[1],
                                   0, 0, 0])

    @property
    def cylinder(self) -> bool:
        return self.coords.kind == "cylinder"

    def normal_tangent(self, q: np.ndarray) -> tuple[float, float, float, float]:
        return normal_tangent(q, self.geom, self.l1, self.l2)

    def standoff(self, p: np.ndarray) -> float:
        """Signed distance of p from the believed surface, positive in free space."""
        if not self.cylinder:
            return float(self.coords.n @ (p - self.coords.p0))
        return float(np.linalg.norm(p - self.coords.c) - self.coords.R)

    def locate(self, q: np.ndarray) -> None:
        """The surface is where the tip is now."""
        self.delta = self.standoff(forward_kinematics(q, self.l1, self.l2))


def smoothstep5(x: float) -> tuple[float, float, float]:
    """The rest-to-rest quintic 10x^3 - 15x^4 + 6x^5 and its first two derivatives."""
    x = min(max(x, 0.0), 1.0)
    return (x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2,
            60 * x * (1 - x) * (1 - 2 * x))
