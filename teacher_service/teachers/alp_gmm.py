"""ALP-GMM (Portelas et al. 2019) as described in REFERENCE.md, and the GMM pieces Covar-GMM shares.

This module owns:

* :func:`fit_gmm_by_aic`: full-covariance GaussianMixtures for k = 2..max_k on a data matrix, the
  lowest-AIC one kept.  A pure function of (data, max_k, seed) returning plain parameters
  (:class:`GMMFit`), so it can run anywhere (off the request path, in another process);
* :class:`GaussianTaskSampler`: draws tasks from one Gaussian of a fit, keeping the task dimensions;
* :func:`proportional_choice`: an index drawn proportionally to non-negative weights;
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
* a Gaussian is sampled on its task-dimension marginal (mean and covariance block), which is the
  same distribution as sampling the full Gaussian and dropping the ALP dimension.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any, Mapping

import numpy as np
from scipy.spatial import cKDTree
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import GaussianMixture
from threadpoolctl import threadpool_limits

from ..knowledge import ALL_LEVELS, KnowledgeLevel
from .base import Hyperparameter, HyperparameterError, Teacher

_FIT_SEED_LIMIT = 2**31 - 1


# --- shared GMM helpers -------------------------------------------------------------------------


@dataclass(frozen=True)
class GMMFit:
    """The parameters of a fitted Gaussian mixture (float64 arrays) and its AIC."""

    weights: np.ndarray  # (k,)
    means: np.ndarray  # (k, D)
    covariances: np.ndarray  # (k, D, D)
    aic: float

    @property
    def k(self) -> int:
        return len(self.weights)

    def to_state(self) -> dict[str, Any]:
        return {"weights": self.weights.copy(), "means": self.means.copy(),
                "covariances": self.covariances.copy(), "aic": self.aic}

    @classmethod
    def from_state(cls, state: Mapping[str, Any]) -> "GMMFit":
        return cls(np.array(state["weights"], dtype=np.float64), np.array(state["means"], dtype=np.float64),
                   np.array(state["covariances"], dtype=np.float64), float(state["aic"]))

    def describe(self) -> dict[str, Any]:
        return {"k": self.k, "aic": float(self.aic), "weights": self.weights.tolist(),
                "means": self.means.tolist(), "covariances": self.covariances.tolist()}


def fit_gmm_by_aic(data: np.ndarray, max_k: int, seed: int) -> GMMFit:
    """Fit full-covariance GMMs with k = 2..max_k components on ``data`` and keep the lowest AIC.

    Deterministic for given (data, max_k, seed): every fit uses ``random_state=seed`` and BLAS /
    OpenMP are capped to one thread (small fits are overhead-bound and oversubscribe otherwise).
    Values of k above the number of rows are skipped.
    """
    data = np.asarray(data, dtype=np.float64)
    if data.ndim != 2 or len(data) < 2:
        raise ValueError(f"need a 2-D data matrix with at least 2 rows, got shape {data.shape}")
    best: GaussianMixture | None = None
    best_aic = np.inf
    with threadpool_limits(limits=1), warnings.catch_warnings():
        # Degenerate batches (many identical tasks) make k-means find fewer distinct clusters than k;
        # the fit is still usable (reg_covar keeps covariances positive definite).
        warnings.simplefilter("ignore", ConvergenceWarning)
        for k in range(2, min(max_k, len(data)) + 1):
            gmm = GaussianMixture(n_components=k, covariance_type="full", random_state=seed).fit(data)
            aic = float(gmm.aic(data))
            if best is None or aic < best_aic:
                best, best_aic = gmm, aic
    assert best is not None
    return GMMFit(best.weights_.astype(np.float64), best.means_.astype(np.float64),
                  best.covariances_.astype(np.float64), best_aic)


def _sqrt_factor(cov: np.ndarray) -> np.ndarray:
    """A matrix L with L @ L.T == cov (Cholesky; eigen-decomposition if cov is only semi-definite)."""
    try:
        return np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        values, vectors = np.linalg.eigh(cov)
        return vectors * np.sqrt(np.clip(values, 0.0, None))


class GaussianTaskSampler:
    """Draws the first ``ndim`` coordinates of a fit's Gaussians (factors computed once per fit)."""

    def __init__(self, fit: GMMFit, ndim: int):
        self.means = fit.means[:, :ndim].copy()
        self.factors = np.stack([_sqrt_factor(c[:ndim, :ndim]) for c in fit.covariances])

    def sample(self, index: int, rng: np.random.Generator) -> np.ndarray:
        return self.means[index] + self.factors[index] @ rng.standard_normal(self.means.shape[1])


def proportional_choice(weights: np.ndarray, rng: np.random.Generator) -> int:
    """An index drawn with probability proportional to ``max(0, weights)``; uniform if they sum to 0."""
    w = np.maximum(np.asarray(weights, dtype=np.float64), 0.0)
    cdf = np.cumsum(w)
    if not cdf[-1] > 0.0:  # also catches NaN
        return int(rng.integers(len(w)))
    # side="right" never lands on a zero-weight entry.
    return int(min(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"), len(w) - 1))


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


class ALPGMM(Teacher):
    name = "alp_gmm"
    summary = "GMMs over (task, absolute learning progress); samples Gaussians with high ALP."
    levels = ALL_LEVELS
    hyperparameters = (
        Hyperparameter("n", int, 150, 10, 1_000_000, doc="episodes between GMM fits (and bootstrap length)"),
        Hyperparameter("max_k", int, 10, 2, 100, doc="largest number of Gaussians tried (k = 2..max_k)"),
        Hyperparameter("r_p", float, 0.05, 0.0, 1.0, doc="probability of a uniform random task"),
    )

    @classmethod
    def check_hyperparameters(cls, values: dict[str, Any]) -> None:
        if values["max_k"] > values["n"]:
            raise HyperparameterError(f"max_k ({values['max_k']}) must not exceed n ({values['n']})")

    def __init__(self, space, knowledge, seed, **hyperparameters):
        super().__init__(space, knowledge, seed, **hyperparameters)
        self.bootstrap_from_initial = knowledge.level is KnowledgeLevel.HIGH
        self.episodes = 0
        self.n_fits = 0
        self._index = NearestNeighbourIndex(space.ndim)
        self._returns: list[float] = []  # latest return of each distinct task, by index position
        self._task_ids: dict[bytes, int] = {}
        self._window: list[np.ndarray] = []  # [task..., ALP] rows since the last fit
        self._set_fit(None)

    def _set_fit(self, fit: GMMFit | None) -> None:
        self.gmm = fit
        if fit is None:
            self._sampler = None
            self._gaussian_alps = None
        else:
            self._sampler = GaussianTaskSampler(fit, self.space.ndim)
            self._gaussian_alps = fit.means[:, -1].copy()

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
        self.episodes += 1
        if self.episodes % self.hp["n"] == 0:
            data = np.array(self._window[-self.hp["n"]:])
            self._window.clear()
            self._set_fit(fit_gmm_by_aic(data, self.hp["max_k"], self._draw_fit_seed()))
            self.n_fits += 1

    def _draw_fit_seed(self) -> int:
        return int(self.rng.integers(_FIT_SEED_LIMIT))

    def _bootstrap_sample(self, rng: np.random.Generator) -> np.ndarray:
        if self.bootstrap_from_initial:
            return self.knowledge.initial.sample(rng, self.space)
        return self.space.uniform(rng)

    def _gmm_sample(self, rng: np.random.Generator) -> np.ndarray:
        index = proportional_choice(self._gaussian_alps, rng)
        return self.space.clip(self._sampler.sample(index, rng))

    def sample_task(self) -> np.ndarray:
        if self.gmm is None:
            return self._bootstrap_sample(self.rng)
        if self.rng.random() < self.hp["r_p"]:
            return self.space.uniform(self.rng)
        return self._gmm_sample(self.rng)

    def non_exploratory_sample(self, rng: np.random.Generator) -> np.ndarray:
        if self.gmm is None:
            return self._bootstrap_sample(rng)
        return self._gmm_sample(rng)

    def _state(self) -> dict[str, Any]:
        ndim = self.space.ndim
        return {
            "episodes": self.episodes,
            "n_fits": self.n_fits,
            "tasks": self._index.points.copy(),
            "returns": np.array(self._returns, dtype=np.float64),
            "window": np.array(self._window, dtype=np.float64).reshape(-1, ndim + 1),
            "gmm": None if self.gmm is None else self.gmm.to_state(),
        }

    def _load_state(self, state: Mapping[str, Any]) -> None:
        ndim = self.space.ndim
        self.episodes = int(state["episodes"])
        self.n_fits = int(state["n_fits"])
        tasks = np.array(state["tasks"], dtype=np.float64).reshape(-1, ndim)
        self._index = NearestNeighbourIndex.from_points(tasks, ndim)
        self._returns = np.asarray(state["returns"], dtype=np.float64).tolist()
        self._task_ids = {row.tobytes(): i for i, row in enumerate(tasks)}
        self._window = [row.copy() for row in np.array(state["window"], dtype=np.float64).reshape(-1, ndim + 1)]
        self._set_fit(None if state["gmm"] is None else GMMFit.from_state(state["gmm"]))

    def describe(self) -> dict[str, Any]:
        info: dict[str, Any] = {
            "episodes": self.episodes,
            "bootstrapping": self.gmm is None,
            "n_fits": self.n_fits,
            "distinct_tasks": len(self._index),
            "dims": list(self.space.names) + ["alp"],
            "gmm": None,
        }
        if self.gmm is not None:
            info["gmm"] = {**self.gmm.describe(), "alp": self._gaussian_alps.tolist()}
        return info
