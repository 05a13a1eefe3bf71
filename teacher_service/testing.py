"""Helpers for testing teachers: build one by name and drive it with a simple improving student.

Used by this project's teacher tests, and meant for anyone adding a teacher (see the README).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .knowledge import ExpertKnowledge
from .spaces import BUILTIN_SPACES, TaskSpace
from .teachers import Teacher, make_teacher


def build_teacher(name: str, space: TaskSpace = BUILTIN_SPACES["stump_tracks"], level: str = "none",
                  seed: int = 7, knowledge_seed: int = 123, **hyperparameters: Any) -> Teacher:
    """A registered teacher with validated hyperparameters at the given expert-knowledge level."""
    knowledge = ExpertKnowledge.build(space, level, np.random.default_rng(knowledge_seed))
    return make_teacher(name, space, knowledge, seed, hyperparameters)


def improving_return(task: np.ndarray, episode: int) -> float:
    """A Stump Tracks student that improves over 400 episodes on low stumps, never on high ones."""
    height, spacing = task[0], task[1]
    progress = min(1.0, episode / 400)
    return float(300.0 * progress * max(0.0, 1.0 - height / 1.5) * (0.5 + spacing / 12) - 100.0)


def drive(teacher: Teacher, episodes: int, start: int = 0, episode_length: int | None = None,
          success_above: float | None = None) -> list[np.ndarray]:
    """Run ``episodes`` sample/update rounds with :func:`improving_return`; the sampled tasks.

    Success is False, or ``return > success_above`` when given (for teachers of the binary success
    signal: the returns of this student stay below the benchmark's 230).  With ``episode_length``,
    teachers that count student steps (SPDL) are told each episode's id and length first, as a
    curriculum does."""
    tasks = []
    for i in range(start, start + episodes):
        task = teacher.sample_task()
        tasks.append(task)
        ret = improving_return(task, i)
        if episode_length is not None and teacher.needs_steps:
            teacher.observe_episode(i, episode_length)
        teacher.episodic_update(task, ret, success_above is not None and ret > success_above)
    return tasks


def success_probability(task: np.ndarray) -> float:
    """A Stump Tracks student of the binary signal: low stumps succeed, high ones fail, a coin between."""
    return float(np.clip(1.0 - task[0] / 1.5, 0.0, 1.0))


def drive_binary(teacher: Teacher, episodes: int, start: int = 0, episode_length: int = 20) -> list[np.ndarray]:
    """Like :func:`drive`, with a student whose success (probability :func:`success_probability`,
    drawn from an RNG seeded by the episode index) is what GoalGAN and Setter-Solver learn from; its
    return is 250 on success, else a slowly rising negative value.  Teachers that count steps are
    told each episode's index and ``episode_length``."""
    tasks = []
    for i in range(start, start + episodes):
        task = teacher.sample_task()
        tasks.append(task)
        success = bool(np.random.default_rng(i).random() < success_probability(task))
        if teacher.needs_steps:
            teacher.observe_episode(i, episode_length)
        teacher.episodic_update(task, 250.0 if success else -100.0 + 50.0 * min(1.0, i / 1000), success)
    return tasks



class SlowExecutor:
    """A ``fit_executor`` that runs each call in ``pool`` after a delay, so results come back late:
    a teacher must give the same run with it as with the inline default."""

    def __init__(self, pool, delay_s: float = 0.05):
        self.pool = pool
        self.delay_s = delay_s

    def submit(self, fn, *args):
        return self.pool.submit(_call_after, self.delay_s, fn, *args)


def _call_after(delay_s: float, fn, *args):
    import time

    time.sleep(delay_s)
    return fn(*args)
