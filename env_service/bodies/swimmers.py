"""The swimmer of Parkour, the fish, as a BodySpec (PARKOUR.md §10.2).

A hull (the head, facing +x), a chain of three body parts behind it ending in the tail, and one fin
under the hull, all of density 0.99: 0.01 lighter than the water, so that a motionless fish rises
slowly. Geometry, limits and motors are the original's (its pixels divided by SCALE): hull a
hexagon 35 x 24 px with its nose at +15 px; P1 16 px long, 18 px high at the front and 24 at the
back; P2 16 px, 8 to 18 px; tail P3 8 px, 4 to 8 px; fin 2 x 20 px hanging from 11 px below the
hull's centre plus 0.2 m, turned by -0.2 pi at spawn (the fin joint's reference angle, so it reads 0
there and its limits [-0.3 pi, 0.2 pi] count from it). Joint limits: hull-P1 [-0.1 pi, 0.2 pi],
P1-P2 +-0.15 pi, P2-P3 +-0.3 pi. Four motors (hull-P1, P1-P2, P2-P3, hull-fin), speed 6, torque 80,
each reporting its child's contact.

The fish spawns with its hull's origin 9 px + 1 m above the start pad (the original's rule), gets
no initial push, has no critical part and no head-angle term in its reward, looks around with the
"full" lidar fan, and dies after 600 consecutive steps out of water (ParkourEnv).
"""

from __future__ import annotations

import math

from env_service.bodies.spec import BodySpec, JointSpec, MotorSpec, PartSpec, box
from env_service.constants import SCALE

P = 1.0 / SCALE
DENSITY = 1.0 - 0.01  # the water's density minus 0.01 (the original's SwimmerAbstractBody)
MOTOR = MotorSpec(speed=6.0, torque=80.0)
FIN_ANGLE = -0.2 * math.pi
HULL = ((-20, 12), (6, 12), (15, 4), (15, -4), (6, -12), (-20, -12))
BODY_P1 = ((-8, 9), (8, 12), (8, -12), (-8, -9))
BODY_P2 = ((-8, 4), (8, 9), (8, -9), (-8, -4))
TAIL = ((-4, 2), (4, 4), (4, -4), (-4, -2))
BLUE, DARK = (128, 102, 230), (77, 77, 128)


def _px(points) -> tuple[tuple[float, float], ...]:
    return tuple((x * P, y * P) for x, y in points)


def fish() -> BodySpec:
    hull = PartSpec("hull", (_px(HULL),), density=DENSITY, friction=0.1, color=BLUE)
    p1 = PartSpec("body_p1", (_px(BODY_P1),), density=DENSITY, contact_sensor=True, color=BLUE)
    p2 = PartSpec("body_p2", (_px(BODY_P2),), density=DENSITY, contact_sensor=True, color=BLUE)
    tail = PartSpec("tail", (_px(TAIL),), density=DENSITY, contact_sensor=True, color=DARK)
    fin = PartSpec("fin", (box(2 * P, 20 * P),), density=DENSITY, contact_sensor=True, color=DARK)
    joints = (
        JointSpec("hull_p1", "hull", "body_p1", (-17.5 * P, 0.0), (8 * P, 0.0),
                  limits=(-0.1 * math.pi, 0.2 * math.pi), motor=MOTOR, contact_part="body_p1"),
        JointSpec("p1_p2", "body_p1", "body_p2", (-8 * P, 0.0), (8 * P, 0.0),
                  limits=(-0.15 * math.pi, 0.15 * math.pi), motor=MOTOR, contact_part="body_p2"),
        JointSpec("p2_tail", "body_p2", "tail", (-8 * P, 0.0), (4 * P, 0.0),
                  limits=(-0.3 * math.pi, 0.3 * math.pi), motor=MOTOR, contact_part="tail"),
        JointSpec("fin", "hull", "fin", (0.0, -11 * P + 0.2), (0.0, 10 * P), init_angle=FIN_ANGLE,
                  reference_angle=FIN_ANGLE, limits=(-0.3 * math.pi, 0.2 * math.pi), motor=MOTOR,
                  contact_part="fin"),
    )
    return BodySpec("fish", (hull, p1, p2, tail, fin), joints, head="hull", head_angle_penalty=False,
                    torque_penalty_divisor=1.0, kind="swimmer", spawn_height=9 * P + 1.0,
                    description="Parkour swimmer: a fish with a hull, two body parts, a tail and a fin, "
                                "a little lighter than water.")


SWIMMERS = {"fish": fish}
