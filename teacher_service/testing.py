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


def drive(teacher: Teacher, episodes: int, start: int = 0) -> list[np.ndarray]:
    """Run ``episodes`` sample/update rounds with :func:`improving_return`; the sampled tasks."""
    tasks = []
    for i in range(start, start + episodes):
        task = teacher.sample_task()
        tasks.append(task)
        teacher.episodic_update(task, improving_return(task, i), False)
    return tasks
