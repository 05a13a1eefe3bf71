"""The task object a learner receives from a teacher (remote or in-process)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class Task:
    """One sampled task: its id (quote it when reporting), the parameter vector and its names."""

    id: int
    params: np.ndarray
    names: tuple[str, ...]

    @property
    def named(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.params)}

    def __repr__(self) -> str:
        inner = ", ".join(f"{n}={v:.4g}" for n, v in self.named.items())
        return f"Task(id={self.id}, {inner})"
