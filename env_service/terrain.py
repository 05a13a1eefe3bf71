"""Stump Tracks terrain: flat ground, a start pad, then a row of stumps drawn from the task.

Stump i has width TERRAIN_STEP and height max(0.05, N(mu_s, 0.1)) * TERRAIN_STEP, as the original
draws it: a negative mu_s (the "mostly trivial" space) is not clipped before sampling, so almost
every stump of such a task sits at the 0.05 floor. The
first stump's left edge is the end of the start pad; each next stump starts max(0.01, delta_s)
metres after the previous one's right edge, as long as it ends before the finish line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymunk

from env_service.constants import (
    CAT_TERRAIN,
    COLLTYPE_TERRAIN,
    FINISH_X,
    GROUND_FRICTION,
    STARTPAD_END_X,
    TERRAIN_HEIGHT,
    TERRAIN_STEP,
    TRACK_END_X,
)

MIN_STUMP_HEIGHT = 0.05  # in TERRAIN_STEP units
STUMP_HEIGHT_STD = 0.1
MIN_GAP = 0.01  # metres
GROUND_LEFT_X = -5 * TERRAIN_STEP  # a little ground behind the start, so x < 0 is reachable
TERRAIN_FILTER = pymunk.ShapeFilter(categories=CAT_TERRAIN)


@dataclass(frozen=True)
class Stump:
    x: float  # left edge, metres
    width: float
    height: float  # above the ground surface, metres


def generate_stumps(task: dict[str, float], rng: np.random.Generator) -> list[Stump]:
    mean = task["stump_height"]
    gap = max(MIN_GAP, task["obstacle_spacing"])
    stumps = []
    x = STARTPAD_END_X
    while x + TERRAIN_STEP <= FINISH_X:
        h = max(MIN_STUMP_HEIGHT, rng.normal(mean, STUMP_HEIGHT_STD)) * TERRAIN_STEP
        stumps.append(Stump(x, TERRAIN_STEP, float(h)))
        x += TERRAIN_STEP + gap
    return stumps


def ground_polygon() -> list[tuple[float, float]]:
    return [(GROUND_LEFT_X, 0.0), (TRACK_END_X, 0.0), (TRACK_END_X, TERRAIN_HEIGHT),
            (GROUND_LEFT_X, TERRAIN_HEIGHT)]


def stump_polygon(s: Stump) -> list[tuple[float, float]]:
    y0 = TERRAIN_HEIGHT
    return [(s.x, y0), (s.x + s.width, y0), (s.x + s.width, y0 + s.height), (s.x, y0 + s.height)]


def add_terrain(space: pymunk.Space, stumps: list[Stump]) -> list[pymunk.Poly]:
    """Add the ground and stumps as static shapes; return them (ground first)."""
    shapes = [pymunk.Poly(space.static_body, ground_polygon())]
    shapes += [pymunk.Poly(space.static_body, stump_polygon(s)) for s in stumps]
    for shape in shapes:
        shape.friction = GROUND_FRICTION
        shape.elasticity = 0.0
        shape.filter = TERRAIN_FILTER
        shape.collision_type = COLLTYPE_TERRAIN
    space.add(*shapes)
    return shapes
