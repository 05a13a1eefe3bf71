"""Ten range finders fanning from straight down (ray 0) to nearly straight ahead.

Ray i points at angle 1.5 * i / 10 from the downward vertical towards +x, in world axes (not
turning with the head), reaches LIDAR_RANGE metres and sees the terrain only. A reading is the
fraction of the range at the first hit, 1.0 when nothing is hit.
"""

from __future__ import annotations

import math

import pymunk

from env_service.constants import CAT_TERRAIN, LIDAR_RANGE, LIDAR_SPREAD, N_LIDARS

LIDAR_FILTER = pymunk.ShapeFilter(mask=CAT_TERRAIN)
_OFFSETS = [(math.sin(LIDAR_SPREAD * i / N_LIDARS) * LIDAR_RANGE,
             -math.cos(LIDAR_SPREAD * i / N_LIDARS) * LIDAR_RANGE) for i in range(N_LIDARS)]


def cast(space: pymunk.Space, origin: tuple[float, float]) -> list[float]:
    x, y = origin
    query = space.segment_query_first
    out = []
    for dx, dy in _OFFSETS:
        hit = query((x, y), (x + dx, y + dy), 0.0, LIDAR_FILTER)
        out.append(1.0 if hit is None else hit.alpha)
    return out


def endpoints(origin: tuple[float, float], fractions) -> list[tuple[float, float]]:
    """World points where each ray stopped (for rendering)."""
    x, y = origin
    return [(x + dx * f, y + dy * f) for (dx, dy), f in zip(_OFFSETS, fractions)]
