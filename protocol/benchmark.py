"""The benchmark's shared facts: the success threshold and each environment's task parameters.

Every service needs some of these facts: the env reports ``success``, a teacher scales returns and
builds the built-in task spaces that a create request names, a student counts % mastered on the
test grid, the benchmark draws them. Each fact lives here once, and everyone imports it from here,
because ``protocol`` is the one package every service may import (teacher_service and env_service
may not import each other). They belong to the contract: a report that omits ``success`` is judged
against :data:`SUCCESS_THRESHOLD`, and a built-in space name on the wire stands for the bounds,
easy point and reward range defined here.

* :data:`SUCCESS_THRESHOLD`: an episode succeeds, and a test task is mastered, when its return
  exceeds 230.
* :data:`STUMP_TRACKS`: the parameter names, benchmark bounds, easy point and reward range of Stump
  Tracks; ``STUMP_TRACKS.test_grid()`` is its 10 x 10 test grid (bounds included, stump height the
  outer loop), the tasks of the stump_tracks v1 test set.
* :func:`parkour`: the same for Parkour, with one of the paper's CPPN input boxes
  (:data:`PARKOUR_CPPN_BOXES`); Parkour has no easy point and no test grid (its test sets are files).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

SUCCESS_THRESHOLD = 230.0
TEST_GRID_POINTS = 10  # per dimension


def grid(low: Sequence[float], high: Sequence[float], points: int) -> np.ndarray:
    """A ``(points ** d, d)`` array of tasks: ``points`` evenly spaced values per dimension, both
    bounds included, the first dimension as the outer loop."""
    if int(points) < 1:
        raise ValueError(f"a grid needs at least 1 point per dimension, got {points}")
    axes = [np.linspace(a, b, int(points)) for a, b in zip(low, high)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


@dataclass(frozen=True)
class TaskParameters:
    """One environment's teacher-facing task parameters, in task-vector order."""

    names: tuple[str, ...]
    low: tuple[float, ...]
    high: tuple[float, ...]
    easy: tuple[float, ...] | None  # where the high expert-knowledge initial distribution sits
    reward_range: tuple[float, float]  # the episodic-return range teachers scale returns with

    @property
    def bounds(self) -> dict[str, tuple[float, float]]:
        return {n: (lo, hi) for n, lo, hi in zip(self.names, self.low, self.high)}

    def test_grid(self, points: int = TEST_GRID_POINTS) -> np.ndarray:
        return grid(self.low, self.high, points)


STUMP_TRACKS = TaskParameters(
    names=("stump_height", "obstacle_spacing"),
    low=(0.0, 0.0),
    high=(3.0, 6.0),
    easy=(0.0, 6.0),
    reward_range=(-150.0, 350.0),
)

# The CPPN input boxes of the paper (APP C.4); "medium" is the benchmark's.
PARKOUR_CPPN_BOXES = {
    "easy": ((-0.25, -0.05), (0.8, 1.0), (0.0, 0.2)),
    "medium": ((-0.35, 0.05), (0.6, 1.0), (-0.1, 0.3)),
    "hard": ((-1.0, 1.0), (-1.0, 1.0), (-1.0, 1.0)),
}
_PARKOUR_NAMES = ("cppn_input_0", "cppn_input_1", "cppn_input_2", "creepers_height", "creepers_spacing",
                  "water_level")
_PARKOUR_OTHER_BOUNDS = ((0.0, 4.0), (0.0, 5.0), (0.0, 1.0))  # creepers height, creepers spacing, water level
_PARKOUR_REWARD_RANGE = (-150.0, 360.0)


def parkour(box: str = "medium") -> TaskParameters:
    """Parkour's six parameters with the CPPN input box ``box`` (easy, medium or hard)."""
    try:
        cppn = PARKOUR_CPPN_BOXES[box]
    except KeyError:
        raise ValueError(f"unknown CPPN input box {box!r}; known: {', '.join(PARKOUR_CPPN_BOXES)}") from None
    dims = cppn + _PARKOUR_OTHER_BOUNDS
    return TaskParameters(names=_PARKOUR_NAMES, low=tuple(lo for lo, _ in dims), high=tuple(hi for _, hi in dims),
                          easy=None, reward_range=_PARKOUR_REWARD_RANGE)


__all__ = ["SUCCESS_THRESHOLD", "TEST_GRID_POINTS", "TaskParameters", "STUMP_TRACKS", "PARKOUR_CPPN_BOXES", "grid",
           "parkour"]
