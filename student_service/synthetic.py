"""A synthetic student: competence on a cell grid, for driving teachers without RL.

The model follows the spirit of the toy environment of Portelas et al. (2019, ALP-GMM paper).
The bounded, continuous task space ``[low, high]`` is split into a regular grid of cells
(``cells_per_dim`` per dimension).  Each cell holds a competence ``c`` in ``[0, 1]``.

* **Learning.**  Practising a task (:meth:`SyntheticStudent.episode`) raises the competence of
  the task's cell by ``c += learn_rate * (1 - c)`` (diminishing returns) -- but only if the cell
  is *feasible* and *reachable*.  A cell is reachable when it is an *easy* starting cell (by
  default the one holding ``easy_point``, itself defaulting to ``low``), or when one of its
  neighbours has competence above ``mastery_level``.  Neighbours are axis-aligned
  (``neighbour_rule="axis"``) or also diagonal (``"diagonal"``).  Unfeasible cells never learn.
  Learning progress is therefore high in partly-learnt reachable cells and ~0 elsewhere.
* **Returns** use the Stump Tracks scale: ``-150 + 500 * c + N(0, noise_std)`` clipped to
  ``[-150, 350]``, computed from the competence *before* this episode's update.  An episode is a
  success when its return exceeds 230 (so a cell is mastered once ``c > 0.76``).
* **Task lookup.**  Tasks outside the bounds are clipped to the bounds to find their cell; the
  upper bound belongs to the last cell.  Wrong-length or non-finite tasks raise ``ValueError``.

Masks (``unfeasible``, ``initial_mastered``) are boolean arrays of the grid's shape, or callables
that take the cell centres as an ``(n_cells, n_dims)`` array and return ``n_cells`` booleans
(e.g. ``lambda c: c[:, 0] > 1.5``).  Initially mastered cells start at competence 1; unfeasible
cells take precedence and stay at 0.  All randomness comes from one seeded numpy Generator, so
the same seed and task sequence give the same results; :meth:`state_dict` allows exact resumes.
"""

from __future__ import annotations

import copy
import itertools
from typing import Any, Callable, Literal, NamedTuple, Sequence, Union

import numpy as np

from protocol.benchmark import STUMP_TRACKS, TEST_GRID_POINTS, grid
from protocol.benchmark import SUCCESS_THRESHOLD as SUCCESS_RETURN

RETURN_MIN, RETURN_MAX = STUMP_TRACKS.reward_range
MASTERY_COMPETENCE = (SUCCESS_RETURN - RETURN_MIN) / (RETURN_MAX - RETURN_MIN)  # 0.76
MAX_EPISODE_LENGTH = 2000
MIN_EPISODE_LENGTH = 50
MAX_CELLS = 10_000_000

CellMask = Union[np.ndarray, Callable[[np.ndarray], Any]]
NeighbourRule = Literal["axis", "diagonal"]


class EpisodeResult(NamedTuple):
    """Outcome of one synthetic episode."""

    episodic_return: float
    success: bool
    length: int


def grid_test_set(low: Sequence[float], high: Sequence[float], points_per_dim: int = TEST_GRID_POINTS) -> np.ndarray:
    """Return a ``(points_per_dim ** d, d)`` grid of tasks spanning ``[low, high]`` (ends included)."""
    return grid(*_check_bounds(low, high), points_per_dim)


def _check_bounds(low: Sequence[float], high: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    lo = np.asarray(low, dtype=float)
    hi = np.asarray(high, dtype=float)
    if lo.ndim != 1 or lo.size == 0 or lo.shape != hi.shape:
        raise ValueError(f"low and high must be non-empty 1-D sequences of equal length, got {lo.shape} and {hi.shape}")
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
        raise ValueError(f"need finite low < high in every dimension, got low={lo.tolist()} high={hi.tolist()}")
    return lo, hi


class SyntheticStudent:
    """Grid-of-cells student whose competence spreads outward from easy cells (see module doc)."""

    def __init__(
        self,
        low: Sequence[float],
        high: Sequence[float],
        *,
        cells_per_dim: int | Sequence[int] = 10,
        seed: int = 0,
        easy_point: Sequence[float] | None = None,
        unfeasible: CellMask | None = None,
        initial_mastered: CellMask | None = None,
        learn_rate: float = 0.1,
        mastery_level: float = MASTERY_COMPETENCE,
        neighbour_rule: NeighbourRule = "axis",
        noise_std: float = 10.0,
    ) -> None:
        self.low, self.high = _check_bounds(low, high)
        d = self.low.size
        cells = np.broadcast_to(np.asarray(cells_per_dim, dtype=int), (d,)).copy()
        if np.any(cells < 1) or float(np.prod(cells.astype(float))) > MAX_CELLS:
            raise ValueError(f"cells_per_dim must be >= 1 with at most {MAX_CELLS} cells in all, got {cells.tolist()}")
        if not 0.0 < learn_rate <= 1.0:
            raise ValueError(f"learn_rate must be in (0, 1], got {learn_rate}")
        if not 0.0 <= mastery_level < 1.0:
            raise ValueError(f"mastery_level must be in [0, 1), got {mastery_level}")
        if not noise_std >= 0.0:
            raise ValueError(f"noise_std must be >= 0, got {noise_std}")
        if neighbour_rule not in ("axis", "diagonal"):
            raise ValueError(f"neighbour_rule must be 'axis' or 'diagonal', got {neighbour_rule!r}")
        self.shape: tuple[int, ...] = tuple(int(n) for n in cells)
        self.learn_rate = float(learn_rate)
        self.mastery_level = float(mastery_level)
        self.neighbour_rule = neighbour_rule
        self.noise_std = float(noise_std)
        self._rng = np.random.default_rng(seed)
        self._offsets = self._neighbour_offsets(d, neighbour_rule)

        width = (self.high - self.low) / cells
        grids = np.meshgrid(*[self.low[i] + width[i] * (np.arange(n) + 0.5) for i, n in enumerate(self.shape)], indexing="ij")
        # Cell centres, (n_cells, d), in the C (row-major) order of the competence grid's cells.
        self.cell_centres: np.ndarray = np.stack([g.ravel() for g in grids], axis=1)

        self.feasible = ~self._mask(unfeasible, "unfeasible")
        self.easy_cell = self.cell_of(self.low if easy_point is None else easy_point)
        if not self.feasible[self.easy_cell]:
            raise ValueError(f"the easy cell {self.easy_cell} is unfeasible, so nothing could ever be learnt")
        self._initial = np.where(self._mask(initial_mastered, "initial_mastered") & self.feasible, 1.0, 0.0)
        self._competence = self._initial.copy()
        self.n_episodes = 0

    @staticmethod
    def _neighbour_offsets(d: int, rule: str) -> np.ndarray:
        if rule == "axis":
            eye = np.eye(d, dtype=int)
            return np.concatenate([eye, -eye])
        return np.array([o for o in itertools.product((-1, 0, 1), repeat=d) if any(o)], dtype=int)

    def _mask(self, mask: CellMask | None, name: str) -> np.ndarray:
        if mask is None:
            return np.zeros(self.shape, dtype=bool)
        values = np.asarray(mask(self.cell_centres) if callable(mask) else mask)
        if callable(mask) and values.shape == (self.cell_centres.shape[0],):
            values = values.reshape(self.shape)
        if values.shape != self.shape:
            raise ValueError(
                f"{name} must be a boolean array of shape {self.shape} or a callable returning "
                f"{self.cell_centres.shape[0]} booleans for an (n_cells, d) array of centres; got shape {values.shape}"
            )
        return values.astype(bool)

    @property
    def competence(self) -> np.ndarray:
        """A copy of the competence grid, shape :attr:`shape`, values in [0, 1]."""
        return self._competence.copy()

    def _task_array(self, task: Sequence[float] | np.ndarray) -> np.ndarray:
        x = np.asarray(task, dtype=float)
        if x.shape != self.low.shape:
            raise ValueError(f"a task must be a vector of {self.low.size} floats, got shape {x.shape}")
        if not np.all(np.isfinite(x)):
            raise ValueError(f"a task must hold finite numbers, got {x.tolist()}")
        return x

    def cell_of(self, task: Sequence[float] | np.ndarray) -> tuple[int, ...]:
        """Index of the cell holding ``task``; out-of-bounds tasks are clipped to the bounds first."""
        x = np.clip(self._task_array(task), self.low, self.high)
        n = np.asarray(self.shape)
        idx = np.floor((x - self.low) / (self.high - self.low) * n).astype(int)
        return tuple(int(i) for i in np.minimum(idx, n - 1))

    def is_reachable(self, cell: tuple[int, ...]) -> bool:
        """True if ``cell`` may learn: feasible, and easy or next to a cell above the mastery level."""
        if not self.feasible[cell]:
            return False
        if cell == self.easy_cell:
            return True
        neighbours = np.asarray(cell) + self._offsets
        inside = np.all((neighbours >= 0) & (neighbours < np.asarray(self.shape)), axis=1)
        neighbours = neighbours[inside]
        return bool(np.any(self._competence[tuple(neighbours.T)] > self.mastery_level))

    def expected_return(self, task: Sequence[float] | np.ndarray) -> float:
        """Noise-free return of ``task`` given the current competence."""
        return RETURN_MIN + (RETURN_MAX - RETURN_MIN) * float(self._competence[self.cell_of(task)])

    def episode(self, task: Sequence[float] | np.ndarray) -> EpisodeResult:
        """Play one episode on ``task`` (scored with the current competence), then learn from it."""
        cell = self.cell_of(task)
        c = float(self._competence[cell])
        noise = self._rng.normal(0.0, self.noise_std) if self.noise_std > 0 else 0.0
        u = self._rng.uniform(0.5, 1.0)  # always drawn, so the rng advances the same way each episode
        ret = float(np.clip(RETURN_MIN + (RETURN_MAX - RETURN_MIN) * c + noise, RETURN_MIN, RETURN_MAX))
        success = ret > SUCCESS_RETURN
        # Successful walkers reach the time limit; failing ones fall earlier, later the more competent.
        length = MAX_EPISODE_LENGTH if success else MIN_EPISODE_LENGTH + int((MAX_EPISODE_LENGTH - MIN_EPISODE_LENGTH) * c * u)
        if self.is_reachable(cell):
            self._competence[cell] = c + self.learn_rate * (1.0 - c)
        self.n_episodes += 1
        return EpisodeResult(ret, bool(success), int(length))

    def percent_mastered(self, test_tasks: Sequence[Sequence[float]] | np.ndarray | None = None) -> float:
        """Share (0..100) of test tasks whose expected return exceeds 230; default: 10-per-dim grid."""
        tasks = grid_test_set(self.low, self.high) if test_tasks is None else np.asarray(test_tasks, dtype=float)
        if tasks.ndim != 2 or tasks.shape[0] == 0:
            raise ValueError(f"test_tasks must be a non-empty (n_tasks, {self.low.size}) array, got shape {tasks.shape}")
        hits = sum(self.expected_return(t) > SUCCESS_RETURN for t in tasks)
        return 100.0 * hits / tasks.shape[0]

    def reset_competence(self) -> None:
        """Forget everything: competence returns to its initial state (initially mastered cells stay)."""
        self._competence = self._initial.copy()

    def state_dict(self) -> dict[str, Any]:
        """Everything that changes while learning: competence, rng state and episode count."""
        return {
            "competence": self._competence.copy(),
            "rng_state": copy.deepcopy(self._rng.bit_generator.state),
            "n_episodes": self.n_episodes,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore a :meth:`state_dict`; later episodes then match the original run exactly."""
        comp = np.asarray(state["competence"], dtype=float)
        if comp.shape != self.shape or not np.all((comp >= 0.0) & (comp <= 1.0)):
            raise ValueError(f"competence must have shape {self.shape} with values in [0, 1], got shape {comp.shape}")
        self._rng.bit_generator.state = copy.deepcopy(state["rng_state"])
        self._competence = comp.copy()
        self.n_episodes = int(state.get("n_episodes", 0))
