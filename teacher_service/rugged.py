"""The rugged-difficulty-landscape transform (the benchmark's "rugged" challenge).

Each dimension is cut into ``n_intervals`` equal intervals whose order is shuffled per dimension
with a seeded RNG.  A teacher's task is mapped into the environment's space by moving each value,
by linear interpolation, from its own interval to the shuffled one.  The teacher keeps learning
from its own (unmapped) task; only the environment sees the mapped one.
"""

from __future__ import annotations

import numpy as np

from .spaces import TaskSpace


class RuggedTransform:
    def __init__(self, space: TaskSpace, seed: int, n_intervals: int = 4):
        if n_intervals < 1:
            raise ValueError("n_intervals must be >= 1")
        self.space = space
        self.n_intervals = n_intervals
        rng = np.random.default_rng(seed)
        # permutation[d][i] = index of the interval that interval i of dimension d is sent to
        self.permutation = np.stack([rng.permutation(n_intervals) for _ in range(space.ndim)])
        self._width = space.range_array / n_intervals
        self._low = space.low_array

    def __call__(self, task: np.ndarray) -> np.ndarray:
        task = np.asarray(task, dtype=np.float64)
        rel = (task - self._low) / self._width
        index = np.clip(np.floor(rel).astype(np.int64), 0, self.n_intervals - 1)
        offset = rel - index  # position inside the interval, in [0, 1] (1 only at the top limit)
        target = self.permutation[np.arange(self.space.ndim), index]
        return self._low + (target + offset) * self._width

    def inverse(self, mapped: np.ndarray) -> np.ndarray:
        mapped = np.asarray(mapped, dtype=np.float64)
        rel = (mapped - self._low) / self._width
        target = np.clip(np.floor(rel).astype(np.int64), 0, self.n_intervals - 1)
        offset = rel - target
        inverse_perm = np.argsort(self.permutation, axis=1)
        index = inverse_perm[np.arange(self.space.ndim), target]
        return self._low + (index + offset) * self._width
