"""The servo's model of the workpiece: the believed surface, moved to where the first
impact found it. It supplies the outward normal and tangent at the tip for the
projections P_phi, Q_phi, and turns the plan's surface coordinates back into tip motion."""

from __future__ import annotations

import numpy as np

from shared.arm import forward_kinematics
from shared.surface import SurfaceCoords


class ServoSurface:
    """Believed surface plus an offset delta along the outward normal (m)."""

    def __init__(self, cfg: dict) -> None:
        a = cfg["plant"]["arm"]
        self.l1, self.l2 = a["l1"], a["l2"]
        self.coords = SurfaceCoords(cfg)
        self.delta = 0.0

    @property
    def cylinder(self) -> bool:
        return self.coords.kind == "cylinder"

    def normal(self, q: np.ndarray) -> np.ndarray:
        if not self.cylinder:
            return self.coords.n
        d = forward_kinematics(q, self.l1, self.l2) - self.coords.c
        return d / np.linalg.norm(d)

    def tangent(self, q: np.ndarray) -> np.ndarray:
        if not self.cylinder:
            return self.coords.t
        n = self.normal(q)
        return np.array([-n[1], n[0]])

    def standoff(self, p: np.ndarray) -> float:
        """Signed distance of p from the believed surface, positive in free space."""
        if not self.cylinder:
            return float(self.coords.n @ (p - self.coords.p0))
        return float(np.linalg.norm(p - self.coords.c) - self.coords.R)

    def locate(self, q: np.ndarray) -> None:
        """The first impact: the surface is where the tip is now."""
        self.delta = self.standoff(forward_kinematics(q, self.l1, self.l2))

    def to_xy(self, s: float, u: float, sd: float, ud: float, sdd: float, udd: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, v, a = self.coords.to_xy(*(np.array([x]) for x in (s, u, sd, ud, sdd, udd)))
        return p[0], v[0], a[0]


def smoothstep5(x: float) -> tuple[float, float, float]:
    """The rest-to-rest quintic 10x^3 - 15x^4 + 6x^5 and its first two derivatives."""
    x = min(max(x, 0.0), 1.0)
    return (x**3 * (10 - 15 * x + 6 * x * x), 30 * x * x * (1 - x) ** 2,
            60 * x * (1 - x) * (1 - 2 * x))


