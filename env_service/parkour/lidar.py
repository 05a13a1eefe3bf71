"""Parkour's ten range finders: a fan of rays from the head, and what each ray hit first.

Ray i points at ``spread * i / 10 + offset`` radians from straight down towards +x, in world axes,
and reaches LIDAR_RANGE (the fans per body kind are in ``constants.LIDAR_FANS``). A reading is the
fraction of the range at the first hit (1.0 for none) and a type flag: -1 water, +1 creeper,
0 ground, ceiling or nothing. Unlike the original, whose flags kept the previous step's value when
a ray hit nothing, the flags are recomputed every step.

Ground and ceiling are pymunk shapes, queried through Chipmunk's cpSpaceSegmentQueryFirst (as the
Stump Tracks lidar does). Creepers and water are axis-aligned boxes and are intersected here
analytically: a ray that starts inside a box does not see that box, which is what Box2D does and
what a pymunk query (a hit at fraction 0) would not.
"""

from __future__ import annotations

import bisect
import math

import pymunk

from env_service.lidar import cast as cast_terrain
from env_service.parkour.constants import CAT_CEILING, CAT_GROUND, LIDAR_FANS, LIDAR_RANGE, N_LIDARS
from env_service.parkour.terrain import ParkourTerrain

TERRAIN_FILTER = pymunk.ShapeFilter(mask=CAT_GROUND | CAT_CEILING)
WATER, CREEPER, SOLID = -1.0, 1.0, 0.0


def fan_offsets(fan: str) -> list[tuple[float, float]]:
    """The ray vectors (dx, dy) of a fan, at full range."""
    try:
        spread, offset = LIDAR_FANS[fan]
    except KeyError:
        raise ValueError(f"unknown lidar fan {fan!r}; known: {', '.join(LIDAR_FANS)}") from None
    return [(math.sin(spread * i / N_LIDARS + offset) * LIDAR_RANGE,
             -math.cos(spread * i / N_LIDARS + offset) * LIDAR_RANGE) for i in range(N_LIDARS)]


def _box_entry(ox, oy, dx, dy, x0, x1, y0, y1) -> float:
    """Fraction along (ox, oy) + t (dx, dy), t in [0, 1], where the ray enters the box; 2.0 if never.

    A ray starting inside (or on the boundary of) the box never enters it.
    """
    if x0 <= ox <= x1 and y0 <= oy <= y1:
        return 2.0
    t_in, t_out = 0.0, 1.0
    for o, d, lo, hi in ((ox, dx, x0, x1), (oy, dy, y0, y1)):
        if d == 0.0:
            if o < lo or o > hi:
                return 2.0
            continue
        a, b = (lo - o) / d, (hi - o) / d
        if a > b:
            a, b = b, a
        if a > t_in:
            t_in = a
        if b < t_out:
            t_out = b
        if t_in > t_out:
            return 2.0
    return t_in


class ParkourLidar:
    """Casts one fan against one episode's terrain; ``cast`` returns (fractions, type flags)."""

    def __init__(self, terrain: ParkourTerrain, fan: str):
        self.offsets = fan_offsets(fan)
        creepers = sorted(terrain.creepers, key=lambda c: c.x0)
        self._creepers = [(c.x0, c.x1, c.y0, c.y1) for c in creepers]
        self._creeper_x0 = [c.x0 for c in creepers]
        self._max_width = max((c.x1 - c.x0 for c in creepers), default=0.0)
        xs = terrain.xs
        self._water = (xs[0], xs[-1], terrain.ground_limit, terrain.water_y)
        low_x = min(dx for dx, _ in self.offsets)
        high_x = max(dx for dx, _ in self.offsets)
        low_y = min(dy for _, dy in self.offsets)
        high_y = max(dy for _, dy in self.offsets)
        self._reach = (min(0.0, low_x), max(0.0, high_x), min(0.0, low_y), max(0.0, high_y))

    def _nearby_creepers(self, x: float, y: float):
        lx, hx, ly, hy = self._reach
        start = bisect.bisect_left(self._creeper_x0, x + lx - self._max_width)
        stop = bisect.bisect_right(self._creeper_x0, x + hx)
        y_lo, y_hi = y + ly, y + hy
        return [c for c in self._creepers[start:stop] if c[3] >= y_lo and c[2] <= y_hi]

    def cast(self, space: pymunk.Space, origin) -> tuple[list[float], list[float]]:
        x, y = origin
        fractions = cast_terrain(space, (x, y), self.offsets, TERRAIN_FILTER)
        types = [SOLID] * len(fractions)
        creepers = self._nearby_creepers(x, y)
        wx0, wx1, wy0, wy1 = self._water
        water_visible = y > wy1 and y + self._reach[2] < wy1
        if not creepers and not water_visible:
            return fractions, types
        for i, (dx, dy) in enumerate(self.offsets):
            best = fractions[i]
            for c in creepers:
                t = _box_entry(x, y, dx, dy, *c)
                if t < best:
                    best, types[i] = t, CREEPER
            if water_visible:
                t = _box_entry(x, y, dx, dy, wx0, wx1, wy0, wy1)
                if t < best:
                    best, types[i] = t, WATER
            fractions[i] = best
        return fractions, types

    def endpoints(self, origin, fractions) -> list[tuple[float, float]]:
        x, y = origin
        return [(x + dx * f, y + dy * f) for (dx, dy), f in zip(self.offsets, fractions)]
