"""Synthetic students for the proxy benchmark: one variant per challenge of the paper.

Every student is a :class:`~student_service.synthetic.SyntheticStudent` over the *original* Stump
Tracks space ``[0, 3] x [0, 6]`` (stump height, obstacle spacing), 10 x 10 cells, wrapped in a
:class:`ProxyStudent` that turns the env parameters of the challenge's space into what the student
plays.  The base difficulty (the demo's): tall stumps packed close together (cells with
``h / 3 - s / 6 > 0.4``, 16 of the 100) are unfeasible; competence spreads from the easy corner
``(0, 6)``.  The proxy base differs from the demo's student in two ways, so that every teacher has
a frontier to find within a few thousand episodes: a *floor* (the cells of the lowest height row,
``h < 0.3``, the nearly flat tracks, are mastered from the start: 10% of the test set) and a
learn rate of 0.2 (a practised reachable cell is mastered after 7 episodes instead of 14).

The test set is always the 100-task 10 x 10 grid over ``[0, 3] x [0, 6]``, one task per cell.

Challenges (``CHALLENGES``):

* ``mostly_unfeasible``: space ``stump_tracks_mostly_unfeasible`` (``h`` in ``[0, 9]``).  A task with
  ``h > 3`` always fails (return ~ -150, nothing learnt); the rest is the base student.  Two thirds
  of the space is unfeasible.
* ``mostly_trivial``: space ``stump_tracks_mostly_trivial`` (``h`` in ``[-3, 3]``).  The env clips
  negative heights to 0, so the student plays ``max(h, 0)``: the negative half of the space lands on
  the floor row, which is mastered from the start (by construction more than half of the space is
  trivial for a fresh student).
* ``forgetting``: base space; the competence is wiped (back to the floor) after 1/4, 1/2 and 3/4 of
  the run's episodes: 3 resets (the paper resets twice in 20M steps, the last at 14M).
* ``rugged``: base space, and the curriculum gets a ``rugged_seed``: the daemon (or the in-process
  curriculum) maps the teacher's task into the env space through the shuffled-intervals transform;
  the student plays the mapped parameters, the teacher learns from its own task.
* ``diverse``: base space; two student profiles (``DIVERSE_PROFILES``): a slow learner (learn rate
  0.1) whose competence spreads to axis neighbours only, and a fast one (0.3) whose competence also
  spreads diagonally (the paper pools 2 bodies x 2 learners); each profile is a separate run and
  the table pools all of them (seeds x profiles).

The base is ``student_service.synthetic_stump_tracks.stump_tracks_student`` (the demo's student,
no floor), re-exported here with its space bounds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from student_service.synthetic import (MIN_EPISODE_LENGTH, RETURN_MAX, RETURN_MIN, SUCCESS_RETURN, EpisodeResult,
                                       SyntheticStudent, grid_test_set)
from student_service.synthetic_stump_tracks import STUMP_HIGH, STUMP_LOW, stump_tracks_student

FLOOR_HEIGHT = 0.3  # top of the lowest row of cells
TEST_SET = grid_test_set(STUMP_LOW, STUMP_HIGH)
TEST_SET.setflags(write=False)


def floor_cells(centres: np.ndarray) -> np.ndarray:
    return centres[:, 0] < FLOOR_HEIGHT


@dataclass(frozen=True)
class Profile:
    """How a student learns: competence gain per practice and which neighbours unlock a cell."""

    name: str
    learn_rate: float = 0.2
    neighbour_rule: str = "axis"


BASE_PROFILE = Profile("base")
# Two profiles rather than the paper's four experiments keep the default run within its time budget.
DIVERSE_PROFILES = (
    Profile("slow-axis", 0.1, "axis"),
    Profile("fast-diagonal", 0.3, "diagonal"),
)


@dataclass(frozen=True)
class Challenge:
    """A challenge of the benchmark: the teacher's task space and how the student is altered."""

    name: str
    space: str
    label: str
    profiles: tuple[Profile, ...] = (BASE_PROFILE,)
    rugged: bool = False
    forget: bool = False
    max_height: float | None = None  # tasks above this height always fail
    clip_negative: bool = False


CHALLENGES: Mapping[str, Challenge] = {c.name: c for c in (
    Challenge("mostly_unfeasible", "stump_tracks_mostly_unfeasible", "Mostly unf.", max_height=3.0),
    Challenge("mostly_trivial", "stump_tracks_mostly_trivial", "Mostly triv.", clip_negative=True),
    Challenge("forgetting", "stump_tracks", "Forgetting stud.", forget=True),
    Challenge("rugged", "stump_tracks", "Rugged dif.", rugged=True),
    Challenge("diverse", "stump_tracks", "Diverse stud.", profiles=DIVERSE_PROFILES),
)}


def reset_points(episodes: int) -> tuple[int, ...]:
    """After which episodes a forgetting student is reset: every ``episodes // 4``, 3 times in a run."""
    period = episodes // 4
    return tuple(period * k for k in (1, 2, 3)) if period >= 1 else ()


class ProxyStudent:
    """A base student seen through a challenge: maps env parameters, fails beyond ``max_height``,
    forgets after the episodes in ``reset_at``.  Has the ``episode`` / ``percent_mastered`` methods
    that ``student_service.synthetic_worker.train`` uses."""

    def __init__(self, base: SyntheticStudent, *, seed: int, max_height: float | None = None,
                 clip_negative: bool = False, reset_at: Sequence[int] = ()):
        self.base = base
        self.max_height = max_height
        self.clip_negative = clip_negative
        self.reset_at = frozenset(reset_at)
        self.resets = 0
        self.n_episodes = 0
        # Failed episodes beyond max_height draw their noise here, so the base student's own
        # random stream is the same whichever tasks fail.
        self._rng = np.random.default_rng([seed, 7])

    def student_task(self, params: np.ndarray) -> np.ndarray:
        """The task the base student plays for env parameters ``params``."""
        task = np.array(params, dtype=float)
        if self.clip_negative:
            task[0] = max(task[0], 0.0)
        return task

    def episode(self, params: np.ndarray) -> EpisodeResult:
        task = self.student_task(params)
        if self.max_height is not None and task[0] > self.max_height:
            result = self._failed_episode()
        else:
            result = self.base.episode(task)
        self.n_episodes += 1
        if self.n_episodes in self.reset_at:
            self.base.reset_competence()
            self.resets += 1
        return result

    def _failed_episode(self) -> EpisodeResult:
        noise = self._rng.normal(0.0, self.base.noise_std) if self.base.noise_std > 0 else 0.0
        ret = float(np.clip(RETURN_MIN + noise, RETURN_MIN, RETURN_MAX))
        return EpisodeResult(ret, ret > SUCCESS_RETURN, MIN_EPISODE_LENGTH)

    def percent_mastered(self, test_tasks: np.ndarray | None = None) -> float:
        return self.base.percent_mastered(TEST_SET if test_tasks is None else test_tasks)


def make_student(challenge: Challenge | str, profile: Profile, seed: int, episodes: int) -> ProxyStudent:
    """The student of one run of ``challenge`` (``episodes`` long: it sets the forgetting period)."""
    ch = CHALLENGES[challenge] if isinstance(challenge, str) else challenge
    base = stump_tracks_student(seed, initial_mastered=floor_cells, learn_rate=profile.learn_rate,
                                neighbour_rule=profile.neighbour_rule)
    return ProxyStudent(base, seed=seed, max_height=ch.max_height, clip_negative=ch.clip_negative,
                        reset_at=reset_points(episodes) if ch.forget else ())
