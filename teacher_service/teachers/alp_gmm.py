"""ALP-GMM (Portelas et al. 2019) as described in REFERENCE.md.

This module owns:

* :class:`NearestNeighbourIndex`: exact 1-NN over an append-only point set (the logarithmic method);
* :class:`ALPGMM`, the teacher.

ALP-GMM: each episode's ALP is ``|r - r_nn|``, with ``r_nn`` the return of the nearest previously
seen task (1-NN over the whole history; 0 for the very first episode).  Rows ``[task, ALP]`` are
kept and every ``n`` episodes GMMs are fitted on the last ``n`` rows and selected by AIC.  A task is
drawn from a Gaussian chosen proportionally to its mean ALP (uniformly if all are 0), with the ALP
dimension dropped and the task clipped.  With probability ``r_p`` the task is uniform instead.
Until the first fit (the bootstrap of ``n`` episodes) tasks are uniform, or drawn from the initial
Gaussian at ``high`` expert knowledge.

Choices where the description leaves room, documented here:
* a task seen before (bit-identical vector) is its own nearest neighbour: its ALP is measured
  against the latest return it got, which then replaces the stored one.  Distinct tasks at equal
  distance resolve deterministically (the KD-tree layout is a function of the history alone;
  between trees and the buffer the more recent point wins);
* k runs over 2..max_k inclusive (the original code stops at max_k - 1); AIC ties keep the smaller k;
* one fit seed is drawn from ``self.rng`` per refit and used for every k;
* a batch's mixture is used ``fit_lag`` episodes after the batch closes (see ``gmm``: this keeps the
  fit off the daemon's request path deterministically; ``fit_lag=0`` is the original timing);
* a Gaussian is sampled on its task-dimension marginal (mean and covariance block), which is the
  same distribution as sampling the full Gaussian and dropping the ALP dimension.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np
from scipy.spatial import cKDTree

from ..knowledge import ALL_LEVELS
from .base import Hyperparameter
from .gmm import GMMFit, GMMTeacher, fit_gmm_by_aic, proportional_choice

__all__ = ["ALPGMM", "GMMFit", "NearestNeighbourIndex", "fit_gmm_by_aic", "proportional_choice"]


# --- nearest neighbour over the whole history ---------------------------------------------------


def _squared_distances(rows: np.ndarray, point: np.ndarray) -> np.ndarray:
    diff = rows - point
    return np.einsum("ij,ij->i", diff, diff)


class NearestNeighbourIndex:
    """Exact nearest neighbour over an append-only set of points (a logarithmic method).

    Points live in one growing array.  The oldest are covered by KD-trees over contiguous index
    ranges, larger the older; the newest ``< buffer_size`` points sit in an unsorted buffer scanned
    with numpy.  A full buffer becomes a tree, then the two newest trees are merged (one rebuild
    over their joint range) while the older is at most ``merge_ratio`` times the newer.  With
    ``merge_ratio`` 1 this is the binary counter (sizes ``buffer_size * 2**j``); larger ratios keep
    fewer trees (each query costs ~12 us of Python overhead per tree) for a few more rebuilds: each
    point is rebuilt O(ratio * log n) times over its life, a query visits O(log n / log ratio) trees.
    The layout depends only on the number of points, so :meth:`from_points` rebuilds the same one.

    Ties: the smallest distance wins; between trees and the buffer the more recent candidate, inside
    the buffer the most recent point, inside one tree the tree's own (deterministic) pick.
    """

    def __init__(self, ndim: int, buffer_size: int = 256, merge_ratio: int = 8):
        if buffer_size < 1 or merge_ratio < 1:
            raise ValueError("buffer_size and merge_ratio must be at least 1")
        self.ndim = ndim
        self.buffer_size = buffer_size
        self.merge_ratio = merge_ratio
        self._points = np.empty((max(64, buffer_size), ndim), dtype=np.float64)
        self._size = 0
        self._trees: list[tuple[int, int, cKDTree]] = []  # (start, end, tree over points[start:end])

    def __len__(self) -> int:
        return self._size

    @property
    def points(self) -> np.ndarray:
        """A read-only view of the points, in insertion order."""
        view = self._points[: self._size]
        view.flags.writeable = False
        return view

    @property
    def tree_ranges(self) -> list[tuple[int, int]]:
        return [(start, end) for start, end, _ in self._trees]

    @property
    def _buffer_start(self) -> int:
        return self._trees[-1][1] if self._trees else 0

    def add(self, point: np.ndarray) -> int:
        """Append ``point``; returns its index."""
        if self._size == len(self._points):
            grown = np.empty((2 * len(self._points), self.ndim), dtype=np.float64)
            grown[: self._size] = self._points[: self._size]
            # Existing trees keep referencing the old array, whose rows never change.
            self._points = grown
        index = self._size
        self._points[index] = point
        self._size += 1
        if self._size - self._buffer_start == self.buffer_size:
            ranges = self._merged_ranges(self.tree_ranges, self._buffer_start, self._size)
            start, end = ranges[-1]
            while self._trees and self._trees[-1][0] >= start:
                self._trees.pop()
            self._trees.append((start, end, self._build(start, end)))
        return index

    def _merged_ranges(self, ranges: list[tuple[int, int]], start: int, end: int) -> list[tuple[int, int]]:
        """``ranges`` after the range [start, end) is added and the merge rule applied."""
        ranges.append((start, end))
        while len(ranges) >= 2:
            (old_start, old_end), (new_start, new_end) = ranges[-2], ranges[-1]
            if old_end - old_start > self.merge_ratio * (new_end - new_start):
                break
            ranges[-2:] = [(old_start, new_end)]
        return ranges

    def _build(self, start: int, end: int) -> cKDTree:
        # balanced_tree=False (sliding midpoint) builds large trees about twice as fast.
        return cKDTree(self._points[start:end], balanced_tree=False)

    def nearest(self, point: np.ndarray) -> tuple[int, float]:
        """(index, Euclidean distance) of the point nearest to ``point``; the index must not be empty."""
        if self._size == 0:
            raise ValueError("nearest() on an empty index")
        query = np.asarray(point, dtype=np.float64).reshape(1, self.ndim)  # a 2-D query is faster
        best_index, best_distance = -1, np.inf
        for start, _end, tree in self._trees:  # oldest first, so "<=" lets the more recent win ties
            distance, j = tree.query(query)
            if distance[0] <= best_distance:
                best_index, best_distance = start + int(j[0]), float(distance[0])
        start = self._buffer_start
        if self._size > start:
            diff = self._points[start:self._size] - query
            d2 = np.einsum("ij,ij->i", diff, diff)
            j = len(d2) - 1 - int(np.argmin(d2[::-1]))  # the most recent of equal minima
            distance = float(np.sqrt(d2[j]))
            if distance <= best_distance:
                best_index, best_distance = start + j, distance
        return best_index, best_distance

    @classmethod
    def from_points(cls, points: np.ndarray, ndim: int, buffer_size: int = 256,
                    merge_ratio: int = 8) -> "NearestNeighbourIndex":
        """The index that adding ``points`` one by one would give, built directly."""
        index = cls(ndim, buffer_size, merge_ratio)
        points = np.asarray(points, dtype=np.float64).reshape(-1, ndim)
        n = len(points)
        capacity = len(index._points)
        while capacity < n:
            capacity *= 2
        index._points = np.empty((capacity, ndim), dtype=np.float64)
        index._points[:n] = points
        index._size = n
        ranges: list[tuple[int, int]] = []
        for end in range(buffer_size, n + 1, buffer_size):
            ranges = index._merged_ranges(ranges, ranges[-1][1] if ranges else 0, end)
        index._trees = [(start, end, index._build(start, end)) for start, end in ranges]
        return index


# --- the teacher --------------------------------------------------------------------------------


class ALPGMM(GMMTeacher):
    name = "alp_gmm"
    summary = "GMMs over (task, absolute learning progress); samples Gaussians with high ALP."
    levels = ALL_LEVELS
    hyperparameters = (
        Hyperparameter("n", int, 150, 10, 1_000_000, doc="episodes between GMM fits (and bootstrap length)"),
        Hyperparameter("max_k", int, 10, 2, 100, doc="largest number of Gaussians tried (k = 2..max_k)"),
        Hyperparameter("r_p", float, 0.05, 0.0, 1.0, doc="probability of a uniform random task"),
        *GMMTeacher.common_hyperparameters,
    )

    def __init__(self, space, knowledge, seed, **hyperparameters):
        self._index = NearestNeighbourIndex(space.ndim)
        self._returns: list[float] = []  # latest return of each distinct task, by index position
        self._task_ids: dict[bytes, int] = {}
        self._window: list[np.ndarray] = []  # [task..., ALP] rows since the last fit
        super().__init__(space, knowledge, seed, **hyperparameters)

    def gaussian_weights(self, fit: GMMFit) -> np.ndarray:
        return fit.means[:, -1].copy()  # each Gaussian's mean ALP

    def _as_task(self, task: np.ndarray) -> np.ndarray:
        # "+ 0.0" turns -0.0 into 0.0 so equal tasks have equal bytes.
        x = np.asarray(task, dtype=np.float64).reshape(-1) + 0.0
        if x.shape != (self.space.ndim,):
            raise ValueError(f"task must have {self.space.ndim} values, got {x.shape[0]}")
        return x

    def _record_episode(self, task: np.ndarray, episodic_return: float) -> float:
        """Adds the episode to the 1-NN history and returns its ALP against the history before it."""
        key = task.tobytes()
        known = self._task_ids.get(key)
        if known is not None:
            alp = abs(episodic_return - self._returns[known])
            self._returns[known] = episodic_return
            return alp
        alp = abs(episodic_return - self._returns[self._index.nearest(task)[0]]) if self._returns else 0.0
        self._task_ids[key] = self._index.add(task)
        self._returns.append(episodic_return)
        return alp

    def episodic_update(self, task: np.ndarray, episodic_return: float, success: bool) -> None:
        x = self._as_task(task)
        alp = self._record_episode(x, float(episodic_return))
        self._window.append(np.append(x, alp))
        self._episode_done(self._close_window)

    def _close_window(self) -> np.ndarray:
        data = np.array(self._window[-self.hp["n"]:])
        self._window.clear()
        return data

    def _state(self) -> dict[str, Any]:
        ndim = self.space.ndim
        return {
            **self._gmm_state(),
            "tasks": self._index.points.copy(),
            "returns": np.array(self._returns, dtype=np.float64),
            "window": np.array(self._window, dtype=np.float64).reshape(-1, ndim + 1),
        }

    def _load_state(self, state: Mapping[str, Any]) -> None:
        ndim = self.space.ndim
        tasks = np.array(state["tasks"], dtype=np.float64).reshape(-1, ndim)
        self._index = NearestNeighbourIndex.from_points(tasks, ndim)
        self._returns = np.asarray(state["returns"], dtype=np.float64).tolist()
        self._task_ids = {row.tobytes(): i for i, row in enumerate(tasks)}
        self._window = [row.copy() for row in np.array(state["window"], dtype=np.float64).reshape(-1, ndim + 1)]
        self._load_gmm_state(state)

    def describe(self) -> dict[str, Any]:
        info = self._gmm_describe(list(self.space.names) + ["alp"])
        info["distinct_tasks"] = len(self._index)
        if self.gmm is not None:
            info["gmm"] = {**self.gmm.describe(), "alp": self._weights.tolist()}
        return info
