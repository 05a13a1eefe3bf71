"""Curriculum algorithms (pure, no I/O) and the registry of teachers by name."""

from .base import Hyperparameter, HyperparameterError, Teacher
from .registry import (TEACHERS, UnknownTeacherError, can_run, get_teacher_class, make_teacher, register_teacher,
                       teacher_label)

__all__ = [
    "Hyperparameter",
    "HyperparameterError",
    "Teacher",
    "TEACHERS",
    "UnknownTeacherError",
    "can_run",
    "get_teacher_class",
    "make_teacher",
    "register_teacher",
    "teacher_label",
]
