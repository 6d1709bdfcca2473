"""Burrs on the workpiece: Gaussian bumps at seeded positions along the surface, felt as
force bumps while the tip slides over them (one of the rig's physical noise sources)."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from shared.config import RigConfig


@njit(cache=True, inline="always")
def burr_offset(arc: float, positions: np.ndarray, heights: np.ndarray, width: float) -> float:
    """How far the burrs stand out of the nominal surface at arc coordinate arc."""
    h = 0.0
    # positions are sorted: only the few within 4 widths of the tip matter
    i = np.searchsorted(positions, arc - 4.0 * width)
    while i < positions.shape[0] and positions[i] < arc + 4.0 * width:
        u = (arc - positions[i]) / width
        h += heights[i] * math.exp(-u * u)
        i += 1
    return h


def burrs(cfg: RigConfig, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    """Seeded burr positions (arc coordinate, centred on the task's contact zone) and heights."""
    sf = cfg.plant.surface_finish
    span, spacing = sf.burr_span_m, sf.burr_spacing_m
    count = int(round(span / spacing)) if sf.burr_height_m > 0 else 0
    positions = np.sort(rng.uniform(-span / 2, span / 2, count))
    heights = sf.burr_height_m * rng.uniform(0.5, 1.0, count)
    return positions, heights, sf.burr_width_m
