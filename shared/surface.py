"""The workpieces (docs/model.md): unilateral constraint surfaces phi(x) <= 0 in free
space, with phi the signed distance into the material.

Conventions (ours): n is the unit outward normal, from the workpiece into free space. The
reference tangent t points along +y on the wall (the direction the wall task travels from
A to B; t is n turned -90 degrees) and counter-clockwise on the cylinder (n turned +90).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from shared.arm import jacobian
from shared.config import RigConfig

WALL = 0
CYLINDER = 1


class Surface(NamedTuple):
    """One surface, flat for numba: kind WALL uses alpha and d; CYLINDER the centre and R."""

    kind: int
    alpha: float
    d: float
    cx: float
    cy: float
    radius: float
    cos_alpha: float
    sin_alpha: float


def wall(alpha: float, d: float) -> Surface:
    """The straight wall x + y tan(alpha) = d."""
    return Surface(WALL, alpha, d, 0.0, 0.0, 0.0, math.cos(alpha), math.sin(alpha))


def cylinder(cx: float, cy: float, radius: float) -> Surface:
    """A cylinder of the given centre and radius, the robot outside it."""
    return Surface(CYLINDER, 0.0, 0.0, cx, cy, radius, 1.0, 0.0)


# Where "no workpiece" puts the wall: far beyond the arm's reach.
_OUT_OF_REACH_M = 1.0e3


def true_surface(cfg: RigConfig) -> Surface:
    """The surface the plant's tip really meets (the wall at d - zeta)."""
    p = cfg.plant
    if p.contact.surface == "none":
        return wall(0.0, _OUT_OF_REACH_M)
    if p.contact.surface == "wall":
        w = p.wall
        return wall(w.alpha_rad, w.d_believed_m - w.zeta_m)
    c = p.cylinder
    return cylinder(c.center_m[0], c.center_m[1], c.radius_m)


@njit(cache=True)
def surface_frame(x: float, y: float, s: Surface) -> tuple:
    """(phi, nx, ny, tx, ty, arc) at the point (x, y): signed distance (> 0 inside the
    material), outward normal, tangent, and the arc-length coordinate along the surface."""
    if s.kind == WALL:
        ca, sa = s.cos_alpha, s.sin_alpha
        phi = x * ca + y * sa - s.d * ca
        nx, ny = -ca, -sa
        tx, ty = -sa, ca
        return phi, nx, ny, tx, ty, x * tx + y * ty
    dx, dy = x - s.cx, y - s.cy
    r = math.hypot(dx, dy)
    if r < 1e-12:
        r = 1e-12
    nx, ny = dx / r, dy / r
    return s.radius - r, nx, ny, -ny, nx, s.radius * math.atan2(dy, dx)


def frame(p: np.ndarray, s: Surface) -> tuple[float, np.ndarray, np.ndarray]:
    """(phi, n, t) at point p, as arrays."""
    phi, nx, ny, tx, ty, _ = surface_frame(float(p[0]), float(p[1]), s)
    return phi, np.array([nx, ny]), np.array([tx, ty])


def projections(
    q: np.ndarray, n: np.ndarray, l1: float, l2: float
) -> tuple[np.ndarray, np.ndarray]:
    """(P_phi, Q_phi): joint space onto the constraint normal v = J^T n, and onto its
    complement (the directions that slide along the surface)."""
    v = jacobian(q, l1, l2).T @ n
    P = np.outer(v, v) / float(v @ v)
    return P, np.eye(2) - P


class SurfaceCoords:
    """Believed-surface coordinates: arc s along t and stand-off u along the outward n."""

    def __init__(self, cfg: RigConfig) -> None:
        p = cfg.plant
        self.kind = p.contact.surface
        if self.kind == "cylinder":
            self.c = np.array(p.cylinder.center_m)
            self.R = p.cylinder.radius_m
        else:
            w = p.wall
            al, d = w.alpha_rad, w.d_believed_m
            self.n = -np.array([math.cos(al), math.sin(al)])
            self.t = np.array([-math.sin(al), math.cos(al)])
            self.p0 = d * math.cos(al) * np.array([math.cos(al), math.sin(al)])

    def to_xy(self, s: np.ndarray, u: np.ndarray, sd: np.ndarray, ud: np.ndarray,
              sdd: np.ndarray, udd: np.ndarray) -> tuple:
        """Tip position, velocity, acceleration from (s, u) and their derivatives."""
        if self.kind != "cylinder":
            p = self.p0 + s[:, None] * self.t + u[:, None] * self.n
            v = sd[:, None] * self.t + ud[:, None] * self.n
            a = sdd[:, None] * self.t + udd[:, None] * self.n
            return p, v, a
        r, rd, rdd = self.R + u, ud, udd
        ph, phd, phdd = s / self.R, sd / self.R, sdd / self.R
        er = np.column_stack((np.cos(ph), np.sin(ph)))
        et = np.column_stack((-np.sin(ph), np.cos(ph)))
        p = self.c + r[:, None] * er
        v = rd[:, None] * er + (r * phd)[:, None] * et
        a = ((rdd - r * phd**2)[:, None] * er + (r * phdd + 2 * rd * phd)[:, None] * et)
        return p, v, a
