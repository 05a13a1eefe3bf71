"""The Parkour terrain in a pymunk space, and who touches it.

:class:`TerrainShapes` turns a :class:`ParkourTerrain` into static shapes: each ground segment is
a quad reaching ``SOLID_DEPTH`` below its lower end (solid, so nothing tunnels through a thin edge),
each ceiling segment one reaching as far above, and each creeper a sensor box. Shapes are added
along the track as the agent advances (``cover``), never removed: a reset builds only the first
~20 m instead of 438 quads and up to 110 creepers, and a shape far ahead of every part and beyond
the lidar's reach cannot change the physics. The order in which shapes enter the space depends
only on the trajectory, so episodes stay deterministic.

:func:`track_contacts` counts, for every part that reports contact, its contacts with ground and
ceiling (creepers are sensors and never count, as in the original), and raises ``critical`` when a
critical part touches the ground (or, for walkers that keep critical parts, the ceiling too).
"""

from __future__ import annotations

import pymunk

from env_service.bodies.builder import Walker
from env_service.constants import COLLTYPE_PART_BASE
from env_service.parkour.constants import (
    CAT_AGENT,
    CAT_CEILING,
    CAT_CREEPER,
    CAT_GROUND,
    COLLTYPE_CEILING,
    COLLTYPE_CREEPER,
    COLLTYPE_GROUND,
    TERRAIN_FRICTION,
)
from env_service.parkour.terrain import ParkourTerrain

SOLID_DEPTH = 2.0  # metres of solid below each ground segment and above each ceiling segment
AHEAD = 8.0  # shapes exist at least this far ahead of the head (lidar reach 5.3 m)
CHUNK = 6.0  # and are added this many metres at a time
AGENT_GROUP = 1
PART_FILTER = pymunk.ShapeFilter(group=AGENT_GROUP, categories=CAT_AGENT, mask=CAT_GROUND | CAT_CEILING)
GROUND_FILTER = pymunk.ShapeFilter(categories=CAT_GROUND)
CEILING_FILTER = pymunk.ShapeFilter(categories=CAT_CEILING)
CREEPER_FILTER = pymunk.ShapeFilter(categories=CAT_CREEPER)


class TerrainShapes:
    """Static shapes of one episode's terrain, added on demand along x."""

    def __init__(self, space: pymunk.Space, terrain: ParkourTerrain):
        self.space = space
        self.terrain = terrain
        self.graspable_box: dict[pymunk.Shape, tuple[float, float, float, float]] = {}
        self._next_segment = 0
        self._creepers = sorted(terrain.creepers, key=lambda c: c.x0)
        self._next_creeper = 0
        self.covered_x = -1.0

    def cover(self, x: float) -> None:
        """Make sure every segment and creeper starting before ``x + AHEAD`` is in the space."""
        if x + AHEAD <= self.covered_x:
            return
        limit = x + AHEAD + CHUNK
        t = self.terrain
        xs, ground, ceiling = t.xs, t.ground, t.ceiling
        body = self.space.static_body
        shapes = []
        i = self._next_segment
        while i < len(xs) - 1 and xs[i] < limit:
            x0, x1 = xs[i], xs[i + 1]
            g0, g1, c0, c1 = ground[i], ground[i + 1], ceiling[i], ceiling[i + 1]
            bottom = min(g0, g1) - SOLID_DEPTH
            top = max(c0, c1) + SOLID_DEPTH
            g = pymunk.Poly(body, [(x0, g0), (x0, bottom), (x1, bottom), (x1, g1)])
            g.filter, g.collision_type = GROUND_FILTER, COLLTYPE_GROUND
            c = pymunk.Poly(body, [(x0, c0), (x1, c1), (x1, top), (x0, top)])
            c.filter, c.collision_type = CEILING_FILTER, COLLTYPE_CEILING
            g.friction = c.friction = TERRAIN_FRICTION
            self.graspable_box[c] = (x0, x1, min(c0, c1), max(c0, c1))
            shapes += (g, c)
            i += 1
        self._next_segment = i
        k = self._next_creeper
        while k < len(self._creepers) and self._creepers[k].x0 < limit:
            cr = self._creepers[k]
            box = pymunk.Poly(body, [(cr.x0, cr.y0), (cr.x1, cr.y0), (cr.x1, cr.y1), (cr.x0, cr.y1)])
            box.sensor = True
            box.filter, box.collision_type = CREEPER_FILTER, COLLTYPE_CREEPER
            self.graspable_box[box] = (cr.x0, cr.x1, cr.y0, cr.y1)
            shapes.append(box)
            k += 1
        self._next_creeper = k
        if shapes:
            self.space.add(*shapes)
        self.covered_x = limit


def part_is_critical(walker: Walker, index: int, on_ceiling: bool) -> bool:
    """Parkour's rule: climbers' critical parts may touch the ceiling; walkers have none unless
    their body keeps its critical parts in Parkour (then the ceiling counts too)."""
    spec = walker.spec
    part = spec.parts[index]
    if not part.critical:
        return False
    if spec.kind == "climber":
        return not on_ceiling
    return spec.critical_in_parkour


class ContactState:
    """What the env reads from the collision callbacks of one episode."""

    def __init__(self):
        self.critical = False


def track_contacts(space: pymunk.Space, walker: Walker) -> ContactState:
    """Use Parkour filters on every part and count part-terrain contacts into ``walker.contacts``."""
    state = ContactState()
    for body in walker.bodies.values():
        for shape in body.shapes:
            shape.filter = PART_FILTER
    contacts = walker.contacts
    for index, part in enumerate(walker.spec.parts):
        for terrain_type, on_ceiling in ((COLLTYPE_GROUND, False), (COLLTYPE_CEILING, True)):
            critical = part_is_critical(walker, index, on_ceiling)
            if not (critical or part.contact_sensor):
                continue
            space.on_collision(terrain_type, COLLTYPE_PART_BASE + index,
                               **_callbacks(state, contacts, index, critical, part.contact_sensor))
    return state


def _callbacks(state: ContactState, contacts: list[int], index: int, critical: bool, sensor: bool):
    def begin(arbiter, space, data):
        if critical:
            state.critical = True
        if sensor:
            contacts[index] += 1

    def separate(arbiter, space, data):
        if sensor:
            contacts[index] -= 1

    return {"begin": begin, "separate": separate}
