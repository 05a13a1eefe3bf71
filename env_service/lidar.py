"""Ten range finders fanning from straight down (ray 0) to nearly straight ahead.

Ray i points at angle 1.5 * i / 10 from the downward vertical towards +x, in world axes (not
turning with the head), reaches LIDAR_RANGE metres and sees the terrain only. ``cast`` also takes
other ray vectors and a shape filter (Parkour's fans use it). A reading is the
fraction of the range at the first hit, 1.0 when nothing is hit.

Speed: pymunk's Space.segment_query_first builds Python result objects per ray (~3.7 us each);
with pymunk 7.4 we call Chipmunk's cpSpaceSegmentQueryFirst through pymunk's cffi handle and only
read the hit fraction (~0.8 us each; Chipmunk reports alpha = 1 when nothing is hit). Any other
pymunk falls back to the public query.
"""

from __future__ import annotations

import math

import pymunk

from env_service.constants import CAT_TERRAIN, LIDAR_RANGE, LIDAR_SPREAD, N_LIDARS

LIDAR_FILTER = pymunk.ShapeFilter(mask=CAT_TERRAIN)
_OFFSETS = [(math.sin(LIDAR_SPREAD * i / N_LIDARS) * LIDAR_RANGE,
             -math.cos(LIDAR_SPREAD * i / N_LIDARS) * LIDAR_RANGE) for i in range(N_LIDARS)]

try:
    if not pymunk.version.startswith("7.4."):
        raise ImportError(pymunk.version)
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _lib

    _INFO = _ffi.new("cpSegmentQueryInfo *")
    _QUERY_FIRST = _lib.cpSpaceSegmentQueryFirst
except (ImportError, AttributeError):  # pragma: no cover - other pymunk versions
    _QUERY_FIRST = None


def _cast_public(space: pymunk.Space, origin, offsets=_OFFSETS, shape_filter=LIDAR_FILTER) -> list[float]:
    x, y = origin
    query = space.segment_query_first
    out = []
    for dx, dy in offsets:
        hit = query((x, y), (x + dx, y + dy), 0.0, shape_filter)
        out.append(1.0 if hit is None else hit.alpha)
    return out


def _cast_direct(space: pymunk.Space, origin, offsets=_OFFSETS, shape_filter=LIDAR_FILTER) -> list[float]:
    x, y = origin
    start = (x, y)
    cspace, info, query, filt = space._space, _INFO, _QUERY_FIRST, shape_filter
    out = []
    for dx, dy in offsets:
        query(cspace, start, (x + dx, y + dy), 0.0, filt, info)
        out.append(info.alpha)
    return out


cast = _cast_public if _QUERY_FIRST is None else _cast_direct


def endpoints(origin, fractions) -> list[tuple[float, float]]:
    """World points where each ray stopped (for rendering)."""
    x, y = origin
    return [(x + dx * f, y + dy * f) for (dx, dy), f in zip(_OFFSETS, fractions)]
