"""Compliant unilateral contact between the tool tip and the workpiece (docs/model.md,
"Surfaces and contact").

The thesis saw the tip go into the surface: tool, sensor and fixture are compliant. A
Hunt-Crossley penalty, f_n = k d^m (1 + c d'), is zero at touch-down and lift-off, so the
force is continuous and the integrator never sees a jump. The tangential force is a signed
multiple of f_n: friction against travel, or the grinding force of a finishing mode.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from plant.burrs import burr_offset
from shared.config import RigConfig
from shared.surface import Surface, surface_frame


class ContactParams(NamedTuple):
    """Contact law, flat for numba. tangential is the signed ratio f_t / f_n along the
    direction of slip: +xi (finishing mode 1), -xi (mode 2), -mu (friction)."""

    stiffness: float
    exponent: float
    damping: float
    slip_smoothing: float
    tangential: float
    runout: float
    runout_omega: float
    tangential_limit: float  # largest |f_t| the tool can produce (its stall force), N


def tangential_ratio(cfg: RigConfig) -> float:
    """f_t / f_n along travel, from the tool's finishing mode (docs/model.md sign conventions)."""
    tool = cfg.plant.tool
    mode = tool.finishing_mode
    if mode == 1:
        return tool.grinding_coefficient_mode1
    if mode == 2:
        return -tool.grinding_coefficient_mode2
    return -tool.friction_coefficient


def contact_params(cfg: RigConfig, tangential: float | None = None) -> ContactParams:
    """Build the contact law from a validated config (tangential overrides the tool's).
    Stiffness and damping are the surface's: the wall's in plant.contact (a sheet that
    bends), the steel cylinder's in plant.cylinder (docs/plant.md, "Contact model")."""
    c, tool = cfg.plant.contact, cfg.plant.tool
    own = cfg.plant.cylinder if c.surface == "cylinder" else c
    runout = tool.bearing_runout_m if tool.running else 0.0
    return ContactParams(
        own.stiffness, c.exponent, own.damping_s_per_m, c.slip_smoothing_m_s,
        tangential_ratio(cfg) if tangential is None else tangential,
        runout, 2.0 * math.pi * tool.bearing_freq_hz,
        tool.stall_force_N if tool.finishing_mode in (1, 2) and tangential is None
        else math.inf,
    )


@njit(cache=True, inline="always")
def contact_force(
    x: float, y: float, vx: float, vy: float, t: float,
    surf: Surface, cp: ContactParams,
    burr_pos: np.ndarray, burr_h: np.ndarray, burr_w: float, reach: float = math.inf,
) -> tuple:
    """(fx, fy, f_n, f_t, penetration): the reaction on the tool at tip state (x, y, v).

    Penetration includes the burrs under the tip and the bearing's runout, which is how
    both reach the true force and, through it, the sensor. reach, if given, bounds what
    burrs and runout can add: a tip further than that from the surface is clear, its
    force zero without them, and its penetration given as that bound (below zero)."""
    phi, nx, ny, tx, ty, arc = surface_frame(x, y, surf)
    if phi + reach < 0.0:
        return 0.0, 0.0, 0.0, 0.0, phi + reach
    wobble = cp.runout * math.sin(cp.runout_omega * t)
    pen = phi + burr_offset(arc, burr_pos, burr_h, burr_w) + wobble
    if pen <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, pen
    pen_rate = -(nx * vx + ny * vy) + cp.runout * cp.runout_omega * math.cos(cp.runout_omega * t)
    fn = cp.stiffness * pen**cp.exponent * (1.0 + cp.damping * pen_rate)
    if fn < 0.0:
        fn = 0.0
    vt = tx * vx + ty * vy
    ft = cp.tangential * fn * math.tanh(vt / cp.slip_smoothing)
    # The grinding force is driven by the tool's air motor, so it is bounded by what the
    # motor can give; friction (passive) has no such bound.
    ft = min(max(ft, -cp.tangential_limit), cp.tangential_limit)
    return fn * nx + ft * tx, fn * ny + ft * ty, fn, ft, pen
