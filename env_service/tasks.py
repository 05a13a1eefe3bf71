"""Stump Tracks task parameters: names, the default task and validation, and the task parser
(:func:`merge_task`, :func:`as_float`) that Parkour's tasks share.

The names, benchmark bounds and reward range are :data:`protocol.benchmark.STUMP_TRACKS`; the env
itself accepts any finite value. The default task is the benchmark's easy point (no stumps, as far
apart as the bounds allow).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from numbers import Real

import numpy as np

from protocol.benchmark import STUMP_TRACKS

PARAM_NAMES = STUMP_TRACKS.names
DEFAULT_TASK = dict(zip(PARAM_NAMES, STUMP_TRACKS.easy))


def as_float(name: str, value) -> float:
    """A task parameter's value as a finite float; ValueError naming the parameter otherwise."""
    real = isinstance(value, (Real, np.floating, np.integer))
    if isinstance(value, (bool, np.bool_)) or not real:
        raise ValueError(
            f"task parameter {name!r} must be a real number, got {type(value).__name__}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"task parameter {name!r} must be finite, got {value}")
    return value


def merge_task(task, base: Mapping[str, float], vector_names: Sequence[str],
               known_names: Sequence[str] | None = None, env: str = "") -> dict[str, float]:
    """``task`` (a mapping of names from ``known_names``, or a sequence of values in
    ``vector_names`` order) merged over ``base``, every value checked by :func:`as_float`."""
    known = tuple(vector_names if known_names is None else known_names)
    what = f"{env} task" if env else "task"
    out = dict(base)
    if isinstance(task, Mapping):
        unknown = sorted(str(k) for k in task if k not in known)
        if unknown:
            extra = [n for n in known if n not in vector_names]
            also = f" and optionally {extra}" if extra else ""
            raise ValueError(f"unknown {what} parameter(s) {unknown}; expected {list(vector_names)}{also}")
        items = task.items()
    elif isinstance(task, (Sequence, np.ndarray)) and not isinstance(task, (str, bytes)):
        if len(task) != len(vector_names):
            raise ValueError(f"a {what} vector needs {len(vector_names)} values {list(vector_names)}, "
                             f"got {len(task)}")
        items = zip(vector_names, task)
    else:
        raise ValueError(f"a task must be a mapping or a sequence, got {type(task).__name__}")
    for name, value in items:
        out[name] = as_float(name, value)
    return out


def validate_task(task, base: Mapping[str, float] | None = None) -> dict[str, float]:
    """Merge `task` over `base` (default task when None) and return a clean dict of floats.

    `task` is a mapping of parameter names (a subset is fine) or a length-2 sequence in
    PARAM_NAMES order. Raises ValueError on unknown names, non-numbers, NaN or inf.
    """
    return merge_task(task, DEFAULT_TASK if base is None else base, PARAM_NAMES)
