"""Declarative description of an embodiment: rigid parts, the joints between them, their motors.

A body is a tree of parts rooted at the first part. Every other part hangs from exactly one
joint whose `parent` appears earlier in `BodySpec.parts`. Geometry is in metres, in each part's
own frame; a joint's angle is `child.angle - parent.angle` (0 when the two frames are aligned),
the same convention as a Box2D revolute joint without reference angle.

Observation layout that a spec implies (see `BodySpec.obs_size`): 4 head values, then for each
motorised joint in order [angle + obs_angle_offset, speed / motor.speed] followed by the contact
flag of `contact_part` when the joint names one, then the lidar fractions. Action i drives the
i-th motorised joint.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from env_service.constants import N_LIDARS

Polygon = tuple[tuple[float, float], ...]
Color = tuple[int, int, int]


@dataclass(frozen=True)
class PartSpec:
    """One rigid body made of one or more convex polygons."""

    name: str
    polygons: tuple[Polygon, ...]
    density: float
    # Box2D-style coefficient; the builder converts it so that contact with the ground mixes
    # like Box2D (sqrt of the product) although pymunk multiplies coefficients.
    friction: float = 0.2
    critical: bool = False  # touching the terrain ends the episode with FALL_REWARD
    contact_sensor: bool = False  # the part's terrain contact is tracked for observations
    color: Color = (160, 100, 140)


@dataclass(frozen=True)
class MotorSpec:
    """Torque-limited velocity motor, Box2D style: speed * sign(a), max torque torque * |a|."""

    speed: float
    torque: float


@dataclass(frozen=True)
class JointSpec:
    """Revolute joint; `limits=None` means the joint turns freely."""

    name: str
    parent: str
    child: str
    parent_anchor: tuple[float, float]
    child_anchor: tuple[float, float]
    init_angle: float = 0.0
    limits: tuple[float, float] | None = None
    motor: MotorSpec | None = None
    obs_angle_offset: float = 0.0
    contact_part: str | None = None  # reported right after this joint's angle and speed


@dataclass(frozen=True)
class BodySpec:
    """A complete embodiment."""

    name: str
    parts: tuple[PartSpec, ...]
    joints: tuple[JointSpec, ...]
    head: str  # origin of lidars, source of the 4 head observations, x for the reward
    head_angle_penalty: bool = True
    torque_penalty_divisor: float = 1.0  # e.g. number of limb pairs for many-legged bodies
    description: str = ""

    @property
    def motors(self) -> tuple[JointSpec, ...]:
        return tuple(j for j in self.joints if j.motor is not None)

    @property
    def action_size(self) -> int:
        return len(self.motors)

    @property
    def obs_size(self) -> int:
        per_motor = sum(2 + (j.contact_part is not None) for j in self.motors)
        return 4 + per_motor + N_LIDARS

    def part(self, name: str) -> PartSpec:
        for p in self.parts:
            if p.name == name:
                return p
        raise KeyError(name)

    def validate(self) -> None:
        """Raise ValueError when the description is not a well-formed tree."""
        names = [p.name for p in self.parts]
        if len(set(names)) != len(names):
            raise ValueError(f"{self.name}: duplicate part names")
        if self.head not in names:
            raise ValueError(f"{self.name}: head {self.head!r} is not a part")
        for p in self.parts:
            if not p.polygons or any(len(poly) < 3 for poly in p.polygons):
                raise ValueError(f"{self.name}: part {p.name!r} needs polygons of >= 3 points")
            if not (p.density > 0 and math.isfinite(p.density)):
                raise ValueError(f"{self.name}: part {p.name!r} needs a positive density")
        seen = {names[0]}
        for j in self.joints:
            if j.parent not in seen:
                raise ValueError(
                    f"{self.name}: joint {j.name!r} parent {j.parent!r} not placed yet")
            if j.child in seen or j.child not in names:
                raise ValueError(
                    f"{self.name}: joint {j.name!r} child {j.child!r} invalid or reused")
            if j.limits is not None and not j.limits[0] <= j.init_angle <= j.limits[1]:
                raise ValueError(f"{self.name}: joint {j.name!r} starts outside its limits")
            if j.contact_part is not None and not self.part(j.contact_part).contact_sensor:
                raise ValueError(f"{self.name}: joint {j.name!r} reports a part without sensor")
            seen.add(j.child)
        if seen != set(names):
            raise ValueError(f"{self.name}: parts not connected: {sorted(set(names) - seen)}")
        if not any(p.critical for p in self.parts):
            raise ValueError(f"{self.name}: at least one part must be critical")


def box(width: float, height: float, cx: float = 0.0, cy: float = 0.0) -> Polygon:
    """Axis-aligned rectangle centred on (cx, cy), counter-clockwise."""
    w, h = width / 2, height / 2
    return ((cx - w, cy - h), (cx + w, cy - h), (cx + w, cy + h), (cx - w, cy + h))

