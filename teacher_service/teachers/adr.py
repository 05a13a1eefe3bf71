"""ADR (Automatic Domain Randomization, OpenAI et al. 2019) as described in REFERENCE.md.

ADR starts from a single task (the initial mean) and keeps per-dimension lower and upper bounds.
Each episode it samples uniformly inside the bounds and, with probability ``p_b``, pins one
uniformly chosen dimension to its lower or upper bound (50/50).  Returns of pinned ("boundary")
episodes are buffered per dimension and side; when a buffer holds ``m`` returns its mean moves the
bound: ``>= t_H`` expands it by ``delta`` (clipped to the space), ``<= t_L`` shrinks it (never past
the opposite bound).  The buffer is then emptied.

Choices where the description leaves room, documented here:
* if the chosen dimension's bounds both sit at the space limits, that episode is not pinned;
* ``delta`` is in the task space's own units (as the thresholds are in return units);
* with reward scaling on, ``t_L`` and ``t_H`` are scaled like the returns ADR receives.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..knowledge import KnowledgeLevel
from .base import Hyperparameter, HyperparameterError, Teacher

_LOW, _HIGH = 0, 1


class ADR(Teacher):
    name = "adr"
    summary = "Automatic Domain Randomization: grows uniform bounds from an easy task."
    levels = frozenset({KnowledgeLevel.LOW, KnowledgeLevel.HIGH})
    hyperparameters = (
        Hyperparameter("t_L", float, 0.0, doc="mean return at or below which a bound shrinks"),
        Hyperparameter("t_H", float, 180.0, doc="mean return at or above which a bound expands"),
        Hyperparameter("p_b", float, 0.7, 0.0, 1.0, doc="probability of pinning a dimension to a bound"),
        Hyperparameter("m", int, 10, 1, 100_000, doc="boundary returns buffered before a bound moves"),
        Hyperparameter("delta", float, 0.1, 0.0, None, doc="step by which a bound moves (task units)"),
    )

    @classmethod
    def check_hyperparameters(cls, values: dict[str, Any]) -> None:
        if values["t_L"] > values["t_H"]:
            raise HyperparameterError(f"t_L ({values['t_L']}) must not exceed t_H ({values['t_H']})")

    def __init__(self, space, knowledge, seed, **hyperparameters):
        super().__init__(space, knowledge, seed, **hyperparameters)
        start = space.clip(np.asarray(knowledge.initial.mean, dtype=np.float64))
        self.lower = start.copy()
        self.upper = start.copy()
        self.t_low = knowledge.reward_scale(self.hp["t_L"])
        self.t_high = knowledge.reward_scale(self.hp["t_H"])
        self.buffers: list[list[list[float]]] = [[[], []] for _ in range(space.ndim)]
        self.pinned: dict[bytes, tuple[int, int]] = {}  # task bytes -> (dimension, side)
        self.bound_moves = 0

    def _uniform_in_bounds(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.lower, self.upper)

    def sample_task(self) -> np.ndarray:
        task = self._uniform_in_bounds(self.rng)
        if self.rng.random() < self.hp["p_b"]:
            dim = int(self.rng.integers(self.space.ndim))
            side = int(self.rng.integers(2))
            fully_open = (self.lower[dim] <= self.space.low[dim]) and (self.upper[dim] >= self.space.high[dim])
            if not fully_open:
                task[dim] = self.lower[dim] if side == _LOW else self.upper[dim]
                self.pinned[task.tobytes()] = (dim, side)
        return task

    def episodic_update(self, task: np.ndarray, episodic_return: float, success: bool) -> None:
        pin = self.pinned.pop(np.asarray(task, dtype=np.float64).tobytes(), None)
        if pin is None:
            return
        dim, side = pin
        buffer = self.buffers[dim][side]
        buffer.append(float(episodic_return))
        if len(buffer) < self.hp["m"]:
            return
        mean = float(np.mean(buffer))
        buffer.clear()
        delta = self.hp["delta"]
        lo_limit, hi_limit = self.space.low[dim], self.space.high[dim]
        if mean >= self.t_high:
            if side == _LOW:
                self.lower[dim] = max(lo_limit, self.lower[dim] - delta)
            else:
                self.upper[dim] = min(hi_limit, self.upper[dim] + delta)
            self.bound_moves += 1
        elif mean <= self.t_low:
            if side == _LOW:
                self.lower[dim] = min(self.upper[dim], self.lower[dim] + delta)
            else:
                self.upper[dim] = max(self.lower[dim], self.upper[dim] - delta)
            self.bound_moves += 1

    def non_exploratory_sample(self, rng: np.random.Generator) -> np.ndarray:
        return self._uniform_in_bounds(rng)

    def _state(self) -> dict[str, Any]:
        return {
            "lower": self.lower.copy(),
            "upper": self.upper.copy(),
            "buffers": [[list(b) for b in sides] for sides in self.buffers],
            "pinned": [[k, d, s] for k, (d, s) in self.pinned.items()],
            "bound_moves": self.bound_moves,
        }

    def _load_state(self, state: Mapping[str, Any]) -> None:
        self.lower = np.array(state["lower"], dtype=np.float64)
        self.upper = np.array(state["upper"], dtype=np.float64)
        self.buffers = [[list(b) for b in sides] for sides in state["buffers"]]
        self.pinned = {bytes(k): (int(d), int(s)) for k, d, s in state["pinned"]}
        self.bound_moves = int(state["bound_moves"])

    def describe(self) -> dict[str, Any]:
        return {
            "bounds": {n: [float(lo), float(hi)] for n, lo, hi in zip(self.space.names, self.lower, self.upper)},
            "boundary_buffer_sizes": {
                n: [len(sides[_LOW]), len(sides[_HIGH])] for n, sides in zip(self.space.names, self.buffers)
            },
            "bound_moves": self.bound_moves,
            "pending_pinned_tasks": len(self.pinned),
        }
