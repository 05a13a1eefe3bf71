"""Turns a BodySpec into pymunk bodies, shapes and constraints, and drives them at run time.

`build_walker(space, spec, x, ground_y)` adds one embodiment to a fresh space, standing with its
lowest point on `ground_y` and its root part at horizontal position `x`, every joint at its
`init_angle` (so the joints are satisfied from the first step). The returned `Walker` applies
actions to the motors, reads joint states and tracks terrain contacts; its `solver` makes each
step of the space a Box2D step (box2d.py: pivots and limits are repaired at the position level,
limits are inequality constraints that a joint may overshoot within a step), for every body.

Box2D emulation declared in the spec (spec.py), for bodies that reproduce the original's:

* `PartSpec.spawn_pose` places parts where the original creates them, joint anchors apart (or a
  joint past its limit), with the root at `BodySpec.spawn_height` above `ground_y` (or
  `root_height=`). The first step's position solver closes the joints as Box2D's does, and stops
  limbs that this drives into the terrain at their time of impact (box2d.py).
* `JointSpec.reference_angle`: limits and observed angle count from that relative angle.
* `BodySpec.contact_margin` rounds the body's polygons by that radius for collisions (Box2D's
  polygon skin: bodies rest about 1.5 cm off the ground and touch within 2 cm); masses and
  inertias stay those of the bare polygons. It costs nothing per step.

Contact flags and the fall test are those of the contacts found at the start of the last step
(Chipmunk's collision detection runs before its solve, on the positions the step starts from), as
Box2D's contact update precedes its solve.
"""

from __future__ import annotations

import math

import pymunk

from env_service.bodies.box2d import LIMIT_MAX_BIAS, Box2DStep
from env_service.bodies.spec import BodySpec
from env_service.constants import (
    CAT_TERRAIN,
    CAT_WALKER,
    COLLTYPE_PART_BASE,
    COLLTYPE_TERRAIN,
    GROUND_FRICTION,
)

try:  # Chipmunk's own getters and setters, for the per-step calls (pymunk 7.4's cffi handle)
    if not pymunk.version.startswith("7.4."):
        raise ImportError(pymunk.version)
    from pymunk._chipmunk import lib as _cp
except (ImportError, AttributeError):  # pragma: no cover - other pymunk versions: the public API
    _cp = None

WALKER_GROUP = 1
WALKER_FILTER = pymunk.ShapeFilter(group=WALKER_GROUP, categories=CAT_WALKER, mask=CAT_TERRAIN)


def _rotate(p, angle):
    c, s = math.cos(angle), math.sin(angle)
    return (c * p[0] - s * p[1], s * p[0] + c * p[1])


def spawn_poses(spec: BodySpec) -> dict[str, tuple[float, float, float]]:
    """(x, y, angle) of every part with the root at the origin and joints at init_angle."""
    poses = {spec.parts[0].name: (0.0, 0.0, 0.0)}
    for j in spec.joints:
        px, py, pa = poses[j.parent]
        ax, ay = _rotate(j.parent_anchor, pa)
        angle = pa + j.init_angle
        cx, cy = _rotate(j.child_anchor, angle)
        poses[j.child] = (px + ax - cx, py + ay - cy, angle)
    return poses


def initial_poses(spec: BodySpec) -> dict[str, tuple[float, float, float]]:
    """Where build_walker creates the parts (root at the origin): spawn_poses, except the parts
    that declare a `spawn_pose` (the original's placement, joints not satisfied)."""
    poses = spawn_poses(spec)
    for part in spec.parts[1:]:
        if part.spawn_pose is not None:
            poses[part.name] = tuple(float(v) for v in part.spawn_pose)
    return poses


def _lowest_point(spec: BodySpec, poses) -> float:
    low = math.inf
    for part in spec.parts:
        x, y, a = poses[part.name]
        for poly in part.polygons:
            for v in poly:
                low = min(low, y + _rotate(v, a)[1])
    return low


class Walker:
    """Run-time handle on one built embodiment."""

    def __init__(self, spec: BodySpec, bodies: dict[str, pymunk.Body], motors, motor_bodies, pivots=()):
        self.spec = spec
        self.bodies = bodies
        self.head = bodies[spec.head]
        self.motors: list[pymunk.SimpleMotor] = motors
        self._motor_bodies = motor_bodies  # (parent body, child body) per motor
        self._motor_handles = [(pa._body, pb._body) for pa, pb in motor_bodies]  # Chipmunk's
        self._speeds = [j.motor.speed for j in spec.motors]
        self._torques = [j.motor.torque for j in spec.motors]
        self._offsets = [j.obs_angle_offset - j.reference_angle for j in spec.motors]
        part_index = {p.name: i for i, p in enumerate(spec.parts)}
        self._contact_of_motor = [
            None if j.contact_part is None else part_index[j.contact_part] for j in spec.motors
        ]
        self.contacts = [0] * len(spec.parts)  # terrain-contact count per part
        self.touched = False  # a critical part has touched the terrain
        self.solver = Box2DStep(spec, bodies, list(pivots))
        self._critical = [i for i, p in enumerate(spec.parts) if p.critical]

    @property
    def fallen(self) -> bool:
        """A critical part has touched the terrain (or hit it in the last step, ``Box2DStep.impacts``)."""
        if not self.touched and self.solver._any_impact:
            impacts = self.solver.impacts
            self.touched = any(impacts[i] for i in self._critical)
        return self.touched

    @fallen.setter
    def fallen(self, value: bool) -> None:
        self.touched = bool(value)

    def apply_action(self, action) -> None:
        if _cp is not None:
            self._apply_action_direct(action)
            return
        for motor, speed, torque, a in zip(self.motors, self._speeds, self._torques, action):
            a = float(a)
            if a > 0.0:
                motor.rate = -speed  # Chipmunk drives (child.w - parent.w) towards -rate
                motor.max_force = torque * min(a, 1.0)
            elif a < 0.0:
                motor.rate = speed
                motor.max_force = torque * min(-a, 1.0)
            else:
                motor.rate = 0.0
                motor.max_force = 0.0

    def _apply_action_direct(self, action) -> None:
        # The same settings through Chipmunk's setters, without pymunk's per-attribute checks.
        set_rate, set_force = _cp.cpSimpleMotorSetRate, _cp.cpConstraintSetMaxForce
        for motor, speed, torque, a in zip(self.motors, self._speeds, self._torques, action):
            a = float(a)
            handle = motor._constraint
            if a > 0.0:
                set_rate(handle, -speed)
                set_force(handle, torque * min(a, 1.0))
            elif a < 0.0:
                set_rate(handle, speed)
                set_force(handle, torque * min(-a, 1.0))
            else:
                set_rate(handle, 0.0)
                set_force(handle, 0.0)

    def joint_observation(self) -> list[float]:
        out: list[float] = []
        contacts = self.contacts
        if self.solver._any_impact:  # a contact begun at a time of impact in the last step
            contacts = [c + 1 if hit else c for c, hit in zip(contacts, self.solver.impacts)]
        if _cp is not None:
            angle, spin = _cp.cpBodyGetAngle, _cp.cpBodyGetAngularVelocity
            for (ha, hb), speed, off, ci in zip(
                self._motor_handles, self._speeds, self._offsets, self._contact_of_motor
            ):
                out.append(angle(hb) - angle(ha) + off)
                out.append((spin(hb) - spin(ha)) / speed)
                if ci is not None:
                    out.append(1.0 if contacts[ci] > 0 else 0.0)
            return out
        for (pa, pb), speed, off, ci in zip(
            self._motor_bodies, self._speeds, self._offsets, self._contact_of_motor
        ):
            out.append(pb.angle - pa.angle + off)
            out.append((pb.angular_velocity - pa.angular_velocity) / speed)
            if ci is not None:
                out.append(1.0 if contacts[ci] > 0 else 0.0)
        return out


def _mixed_friction(box2d_friction: float) -> float:
    # pymunk multiplies the two coefficients; Box2D takes sqrt(f1 * f2). Pick the part's
    # coefficient so that part x ground gives the Box2D value.
    return math.sqrt(GROUND_FRICTION * box2d_friction) / GROUND_FRICTION


def build_walker(space: pymunk.Space, spec: BodySpec, x: float, ground_y: float,
                 clearance: float = 0.0, *, root_height: float | None = None,
                 fast: bool = False) -> Walker:
    """Add `spec` to `space` at `x`; the root's origin goes `root_height` (default
    `spec.spawn_height`) above `ground_y`, or else the lowest point `clearance` above it.
    Parts with a `spawn_pose` are created there, joints open: the first step closes them. `fast`:
    without Box2D's continuous collision and its position solver over the joints at every step."""
    spec.validate()
    poses = initial_poses(spec)
    if root_height is None:
        root_height = spec.spawn_height
    if root_height is not None:
        dy = ground_y + root_height
    else:
        dy = ground_y + clearance - _lowest_point(spec, poses)
    margin = spec.contact_margin
    bodies: dict[str, pymunk.Body] = {}
    to_add = []
    for index, part in enumerate(spec.parts):
        body = pymunk.Body()
        shapes = []
        for poly in part.polygons:
            shape = pymunk.Poly(body, poly)
            shape.density = part.density
            shape.friction = _mixed_friction(part.friction)
            shape.elasticity = 0.0
            shape.filter = WALKER_FILTER
            shape.collision_type = COLLTYPE_PART_BASE + index
            shapes.append(shape)
        bodies[part.name] = body
        to_add.append(body)
        to_add.extend(shapes)
    space.add(*to_add)
    if margin > 0.0:
        # After the shapes' mass is accumulated: the radius then only changes collisions.
        for shape in to_add:
            if isinstance(shape, pymunk.Poly):
                shape.unsafe_set_radius(margin)
    for part in spec.parts:
        px, py, pa = poses[part.name]
        body = bodies[part.name]
        # Only now are mass and centre of gravity known (pymunk accumulates them when shapes
        # enter the space); setting the angle turns about the centre of gravity, so set the
        # angle first and then put the origin in place.
        body.angle = pa
        body.position = (x + px, dy + py)

    motors, motor_bodies, constraints, pivots = [], [], [], []
    for j in spec.joints:
        a, b = bodies[j.parent], bodies[j.child]
        pivot = pymunk.PivotJoint(a, b, j.parent_anchor, j.child_anchor)
        constraints.append(pivot)
        pivots.append(pivot)
        if j.limits is not None:
            limit = pymunk.RotaryLimitJoint(a, b, j.reference_angle + j.limits[0],
                                            j.reference_angle + j.limits[1])
            limit.max_bias = LIMIT_MAX_BIAS  # stops the approach only; the position solver pulls back
            constraints.append(limit)
        if j.motor is not None:
            motor = pymunk.SimpleMotor(a, b, 0.0)
            motor.max_force = 0.0
            constraints.append(motor)
            motors.append(motor)
            motor_bodies.append((a, b))
    for c in constraints:
        c.collide_bodies = False
    space.add(*constraints)

    walker = Walker(spec, bodies, motors, motor_bodies, pivots)
    walker.solver.open_spawn = any(p.spawn_pose is not None for p in spec.parts)
    # Box2D's continuous collision (box2d.py, Box2DStep._continuous) for walkers, on the parts whose
    # contacts are observed or end the episode
    walker.solver.continuous = not fast and spec.kind == "walker"
    # Box2D's position solver over the joints at every step (box2d.py): not for climbers, whose
    # statistics agree without it and whose steps it would slow by 16 %
    walker.solver.joints_each_step = not fast and spec.kind in ("walker", "amphibian")
    walker.solver.toi_parts = [i for i, p in enumerate(spec.parts) if p.contact_sensor or p.critical]
    _track_contacts(space, spec, walker)
    return walker


def _track_contacts(space: pymunk.Space, spec: BodySpec, walker: Walker) -> None:
    for index, part in enumerate(spec.parts):
        if not (part.critical or part.contact_sensor):
            continue
        begin, separate = _contact_callbacks(walker, index, part.critical, part.contact_sensor)
        space.on_collision(COLLTYPE_TERRAIN, COLLTYPE_PART_BASE + index,
                           begin=begin, separate=separate)


def _contact_callbacks(walker: Walker, index: int, critical: bool, sensor: bool):
    # The callbacks close over this episode's walker: a separate() fired while an old space is
    # freed only touches the old walker.
    contacts = walker.contacts

    def begin(arbiter, space, data):
        if critical:
            walker.touched = True
        if sensor:
            contacts[index] += 1

    def separate(arbiter, space, data):
        if sensor:
            contacts[index] -= 1

    return begin, separate
