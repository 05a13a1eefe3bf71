"""Curriculum algorithms (pure, no I/O) and the registry of teachers by name."""

from .base import Hyperparameter, HyperparameterError, Teacher
from .registry import TEACHERS, UnknownTeacherError, get_teacher_class, make_teacher, register_teacher

__all__ = [
    "Hyperparameter",
    "HyperparameterError",
    "Teacher",
    "TEACHERS",
    "UnknownTeacherError",
    "get_teacher_class",
    "make_teacher",
    "register_teacher",
]
