"""Grasping for climbers: sensor discs on the hands, and the joints they make with graspables.

Each :class:`GraspSensorSpec` of a climber becomes a sensor disc on its hand (density 1, so it adds
the original sensor body's mass). It keeps an ordered list of the graspable shapes it overlaps
(ceiling quads and creepers; the ground is not graspable). With its action ``a`` (the actions after
the motors, in sensor order), around each physics step (PARKOUR.md §7):

* before the step: ``a > 0`` makes the sensor ready to grasp; otherwise it lets go (its joint is
  removed, so a release acts in the same step);
* after the step: a ready sensor without a joint takes the first listed shape; if the disc, grown
  by 1 cm, still overlaps that shape's box, it pins the hand to the world at the disc's centre with
  a pivot joint (acting from the next step), else that shape leaves the list.

Observation per sensor: [has_contact, has_joint]. Deliberate differences from the original: the
joint does not take the grasped shape out of the sensor's contacts (Box2D's does, so its
``has_contact`` dropped to 0 while holding a single creeper); ours stays 1 while grasping. The
joint joins the hand to the static world with collisions kept on, so the hand's own polygon still
touches the ceiling, as the original's separately welded sensor body let it (a pivot to pymunk's
static body with collisions off would silence the hand's contacts with every static shape).
"""

from __future__ import annotations

import pymunk

from env_service.bodies.builder import Walker
from env_service.constants import JOINT_ERROR_BIAS
from env_service.parkour.constants import CAT_AGENT, CAT_CEILING, CAT_CREEPER, COLLTYPE_CEILING, COLLTYPE_CREEPER, \
    COLLTYPE_GRASP_BASE
from env_service.parkour.world import AGENT_GROUP, TerrainShapes

SENSOR_FILTER = pymunk.ShapeFilter(group=AGENT_GROUP, categories=CAT_AGENT, mask=CAT_CEILING | CAT_CREEPER)
REACH_MARGIN = 0.01


class GraspSensor:
    def __init__(self, body: pymunk.Body, shape: pymunk.Circle):
        self.body = body
        self.shape = shape
        self.touching: list[pymunk.Shape] = []
        self.ready = False
        self.joint: pymunk.PivotJoint | None = None

    @property
    def has_contact(self) -> bool:
        return bool(self.touching)

    def centre(self) -> pymunk.Vec2d:
        return self.body.local_to_world(self.shape.offset)


class Grasping:
    """The grasp sensors of one climber in one episode's space."""

    def __init__(self, space: pymunk.Space, walker: Walker, terrain: TerrainShapes):
        self.space = space
        self.terrain = terrain
        self.sensors: list[GraspSensor] = []
        for k, spec in enumerate(walker.spec.grasp_sensors):
            body = walker.bodies[spec.part]
            shape = pymunk.Circle(body, spec.radius, spec.point)
            shape.sensor = True
            shape.density = spec.density
            shape.filter = SENSOR_FILTER
            shape.collision_type = COLLTYPE_GRASP_BASE + k
            space.add(shape)
            sensor = GraspSensor(body, shape)
            self.sensors.append(sensor)
            for graspable in (COLLTYPE_CEILING, COLLTYPE_CREEPER):
                space.on_collision(graspable, COLLTYPE_GRASP_BASE + k, **_callbacks(sensor))

    def before_step(self, grasp_actions) -> None:
        for sensor, a in zip(self.sensors, grasp_actions):
            if a > 0.0:
                sensor.ready = True
            else:
                sensor.ready = False
                if sensor.joint is not None:
                    self.space.remove(sensor.joint)
                    sensor.joint = None

    def after_step(self) -> None:
        for sensor in self.sensors:
            if not (sensor.ready and sensor.joint is None and sensor.touching):
                continue
            target = sensor.touching[0]
            x0, x1, y0, y1 = self.terrain.graspable_box[target]
            cx, cy = sensor.centre()
            r = sensor.shape.radius + REACH_MARGIN
            if cx + r > x0 and cx - r < x1 and cy + r > y0 and cy - r < y1:
                joint = pymunk.PivotJoint(sensor.body, self.space.static_body, (cx, cy))
                joint.error_bias = JOINT_ERROR_BIAS
                self.space.add(joint)
                sensor.joint = joint
            else:
                sensor.touching.remove(target)

    def observation(self) -> list[float]:
        out: list[float] = []
        for sensor in self.sensors:
            out += (1.0 if sensor.touching else 0.0, 1.0 if sensor.joint is not None else 0.0)
        return out

    def anchors(self) -> list[tuple[float, float]]:
        """World points of the grasp joints now held (for rendering)."""
        return [tuple(s.joint.a.local_to_world(s.joint.anchor_a)) for s in self.sensors if s.joint is not None]


def _callbacks(sensor: GraspSensor):
    touching = sensor.touching

    def begin(arbiter, space, data):
        shape = arbiter.shapes[0]
        if shape not in touching:
            touching.append(shape)

    def separate(arbiter, space, data):
        shape = arbiter.shapes[0]
        if shape in touching:
            touching.remove(shape)

    return {"begin": begin, "separate": separate}
