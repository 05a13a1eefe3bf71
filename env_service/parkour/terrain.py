"""Parkour terrain as data: ground and ceiling from the CPPN, creepers, and the water level.

``generate(task, rng)`` returns a :class:`ParkourTerrain` (no physics). The layout follows the
original (PARKOUR.md §3-§6):

* 220 points x_i = i * TERRAIN_STEP (accumulated by repeated addition, as the original does);
  the first 20 are a flat start pad at TERRAIN_HEIGHT with the ceiling 200/delta above it; the
  next 200 are the CPPN's output divided by delta and shifted so that both curves continue the
  pad; the ceiling is raised to at least the ground (plus clip/delta) on the CPPN part only.
* Creepers: walking the 219 segments, one creeper is hung whenever the distance since the last one
  reaches the spacing (the first at x = 0); so one every 1 + ceil(spacing / STEP) segments. Each is
  max(0.2, width) wide, max(0.2, N(height, 0.1)) tall (drawn from ``rng`` in segment order) and
  hangs from the higher of the ceiling points at its two ends. Creepers exist for every task, even
  height = width = 0 (then 0.2 m squares), as in the original.
* Water fills from -1000/delta up to max(0.01, level) of the way to the highest ceiling point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from env_service.constants import TERRAIN_HEIGHT, TERRAIN_STEP
from env_service.parkour import cppn
from env_service.parkour.constants import (
    CEILING_CLIP_OFFSET,
    CEILING_OFFSET,
    CREEPER_HEIGHT_STD,
    CREEPER_MIN_SIZE,
    MIN_SPACING,
    MIN_WATER_LEVEL,
    STARTPAD_POINTS,
    TERRAIN_LIMIT,
    TRACK_POINTS,
)


@dataclass(frozen=True)
class Creeper:
    """An axis-aligned rectangle hanging from the ceiling: x in [x0, x1], y in [y0, y1]."""

    x0: float
    x1: float
    y0: float
    y1: float


@dataclass(frozen=True)
class ParkourTerrain:
    xs: tuple[float, ...]  # 220 points
    ground: tuple[float, ...]
    ceiling: tuple[float, ...]
    creepers: tuple[Creeper, ...]
    water_y: float
    scale: float  # delta, the smoothing divisor

    @property
    def ground_limit(self) -> float:
        return -TERRAIN_LIMIT / self.scale

    @property
    def ceiling_limit(self) -> float:
        return TERRAIN_LIMIT / self.scale

    @property
    def start_ceiling(self) -> float:
        """The ceiling over the spawn: TERRAIN_HEIGHT + 200/delta on a CPPN track."""
        return self.ceiling[0]


def track_xs() -> tuple[float, ...]:
    xs, x = [], 0.0
    limit = TRACK_POINTS * TERRAIN_STEP
    while x < limit:
        xs.append(x)
        x += TERRAIN_STEP
    return tuple(xs)


_XS = track_xs()
assert len(_XS) == TRACK_POINTS


@lru_cache(maxsize=256)
def profile(theta: tuple[float, float, float], scale: float,
            clip_offset: float = CEILING_CLIP_OFFSET) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(ground, ceiling) heights at the 220 track points for CPPN input ``theta`` and divisor ``scale``."""
    y = cppn.forward(theta).astype(np.float64) / scale
    ground = y[:, 0] + (TERRAIN_HEIGHT - y[0, 0])
    ceiling = y[:, 1] + (TERRAIN_HEIGHT + CEILING_OFFSET / scale - y[0, 1])
    ceiling = np.maximum(ceiling, ground + clip_offset / scale)
    pad_ceiling = TERRAIN_HEIGHT + CEILING_OFFSET / scale
    g = [TERRAIN_HEIGHT] * STARTPAD_POINTS + ground.tolist()
    c = [pad_ceiling] * STARTPAD_POINTS + ceiling.tolist()
    return tuple(g), tuple(c)


def place_creepers(xs, ceiling, width: float, mean_height: float, spacing: float,
                   rng: np.random.Generator) -> tuple[Creeper, ...]:
    """Creepers along the track (rule in the module docstring); heights drawn from ``rng``."""
    spacing = max(MIN_SPACING, spacing)
    width = max(CREEPER_MIN_SIZE, width)
    span = max(1, math.floor(width / TERRAIN_STEP))
    last = len(xs) - 1
    out = []
    since_last = spacing
    for i in range(last):
        if since_last >= spacing:
            height = max(CREEPER_MIN_SIZE, float(rng.normal(mean_height, CREEPER_HEIGHT_STD)))
            top = max(ceiling[i], ceiling[min(i + span, last)])
            out.append(Creeper(xs[i], xs[i] + width, top - height, top))
            since_last = 0.0
        else:
            since_last += xs[i] - xs[i - 1]
    return tuple(out)


def check_heights(heights) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """Validate a hand-made (ground, ceiling) track: 220 finite heights each, ceiling >= ground."""
    try:
        ground, ceiling = (tuple(float(v) for v in h) for h in heights)
    except (TypeError, ValueError):
        raise ValueError("heights must be two sequences of numbers (ground, ceiling)") from None
    if len(ground) != TRACK_POINTS or len(ceiling) != TRACK_POINTS:
        raise ValueError(f"heights need {TRACK_POINTS} ground and {TRACK_POINTS} ceiling values, "
                         f"got {len(ground)} and {len(ceiling)}")
    if not all(map(math.isfinite, ground + ceiling)):
        raise ValueError("heights must be finite")
    if any(c < g for g, c in zip(ground, ceiling)):
        raise ValueError("the ceiling must not go below the ground")
    return ground, ceiling


def flat_heights(gap: float = CEILING_OFFSET / 10.0) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """A flat track at the start pad's height with the ceiling ``gap`` above (for tests and demos)."""
    return (TERRAIN_HEIGHT,) * TRACK_POINTS, (TERRAIN_HEIGHT + gap,) * TRACK_POINTS


def water_surface(ceiling, level: float, scale: float) -> float:
    low = -TERRAIN_LIMIT / scale
    return low + max(MIN_WATER_LEVEL, level) * (max(ceiling) - low)


def generate(task: dict[str, float], rng: np.random.Generator, heights=None) -> ParkourTerrain:
    """The terrain of a validated task (``env_service.parkour.tasks.validate_task``).

    ``heights`` = (ground, ceiling), 220 values each, replaces the CPPN's track (a hook for tests
    and hand-made tracks); creepers and water are then placed on it as usual.
    """
    scale = task["terrain_cppn_scale"]
    if heights is None:
        theta = (task["cppn_input_0"], task["cppn_input_1"], task["cppn_input_2"])
        ground, ceiling = profile(theta, scale)
    else:
        ground, ceiling = check_heights(heights)
    creepers = place_creepers(_XS, ceiling, task["creepers_width"], task["creepers_height"],
                              task["creepers_spacing"], rng)
    return ParkourTerrain(_XS, ground, ceiling, creepers, water_surface(ceiling, task["water_level"], scale), scale)
