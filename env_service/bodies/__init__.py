"""Embodiments: declarative specs (spec.py), the one pymunk builder (builder.py), the catalogue."""

from env_service.bodies.builder import Walker, build_walker
from env_service.bodies.catalogue import BODIES, ENV_BODIES, get_body
from env_service.bodies.spec import BodySpec, JointSpec, MotorSpec, PartSpec

__all__ = ["BODIES", "ENV_BODIES", "BodySpec", "JointSpec", "MotorSpec", "PartSpec", "Walker", "build_walker",
           "get_body"]
