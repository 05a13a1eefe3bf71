"""Covar-GMM (Moulin-Frier et al. 2014) as described in REFERENCE.md.

Each episode is stored as a row ``[task, t, return]`` where ``t = i / n`` is the episode's position
``i`` inside the current batch of ``n`` episodes.  Every ``n`` episodes (the first ``n`` being the
bootstrap) GMMs with k = 2..max_k full-covariance components are fitted on the batch and the
lowest-AIC one is kept.  A Gaussian's learning progress is the covariance of its time and return
dimensions: a Gaussian is chosen proportionally to ``max(0, cov(t, return))`` (``|cov(t, return)|``
with ``absolute_lp``), sampled, its time and return dimensions dropped, and the task clipped.  With
probability ``r_p`` the task is uniform instead; during the bootstrap it is uniform, or drawn from the
initial Gaussian at ``high`` expert knowledge.

Choices where the description leaves room, documented here:
* ``r_p`` exploration stays uniform at every level: the paper (appendix A) adds the initial Gaussian
  to the bootstrap phase only, and describes ``r_p`` as uniform sampling;
* the GMM fitting, selection and sampling helpers are shared with ALP-GMM (see ``alp_gmm``): k runs
  over 2..max_k inclusive and one fit seed is drawn from ``self.rng`` per refit;
* the returns the teacher sees are used as they are (reward-scaled when the curriculum scales them).
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from ..knowledge import ALL_LEVELS, KnowledgeLevel
from .alp_gmm import GaussianTaskSampler, GMMFit, fit_gmm_by_aic, proportional_choice
from .base import Hyperparameter, HyperparameterError, Teacher

_FIT_SEED_LIMIT = 2**31 - 1


class CovarGMM(Teacher):
    name = "covar_gmm"
    summary = "GMMs over (task, time, return); samples Gaussians where return grows with time."
    levels = ALL_LEVELS
    hyperparameters = (
        Hyperparameter("n", int, 150, 10, 1_000_000, doc="episodes per batch: between GMM fits (and bootstrap)"),
        Hyperparameter("max_k", int, 15, 2, 100, doc="largest number of Gaussians tried (k = 2..max_k)"),
        Hyperparameter("r_p", float, 0.1, 0.0, 1.0, doc="probability of a uniform random task"),
        Hyperparameter("absolute_lp", bool, False, doc="use |cov(t, return)| (the ALP variant) instead of max(0, .)"),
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
        self._batch: list[np.ndarray] = []  # [task..., t, return] rows of the current batch
        self._set_fit(None)

    def _set_fit(self, fit: GMMFit | None) -> None:
        self.gmm = fit
        if fit is None:
            self._sampler = None
            self.gaussian_lps = None
        else:
            self._sampler = GaussianTaskSampler(fit, self.space.ndim)
            self.gaussian_lps = self.learning_progress(fit, self.space.ndim, self.hp["absolute_lp"])

    @staticmethod
    def learning_progress(fit: GMMFit, ndim: int, absolute: bool) -> np.ndarray:
        """Per Gaussian: max(0, cov(t, return)), or |cov(t, return)| when ``absolute``."""
        cov_t_return = fit.covariances[:, ndim, ndim + 1]
        return np.abs(cov_t_return) if absolute else np.maximum(cov_t_return, 0.0)

    def episodic_update(self, task: np.ndarray, episodic_return: float, success: bool) -> None:
        x = np.asarray(task, dtype=np.float64).reshape(-1)
        if x.shape != (self.space.ndim,):
            raise ValueError(f"task must have {self.space.ndim} values, got {x.shape[0]}")
        n = self.hp["n"]
        t = (self.episodes % n) / n
        self._batch.append(np.concatenate([x, [t, float(episodic_return)]]))
        self.episodes += 1
        if self.episodes % n == 0:
            data = np.array(self._batch)
            self._batch = []
            self._set_fit(fit_gmm_by_aic(data, self.hp["max_k"], int(self.rng.integers(_FIT_SEED_LIMIT))))
            self.n_fits += 1

    def _bootstrap_sample(self, rng: np.random.Generator) -> np.ndarray:
        if self.bootstrap_from_initial:
            return self.knowledge.initial.sample(rng, self.space)
        return self.space.uniform(rng)

    def _gmm_sample(self, rng: np.random.Generator) -> np.ndarray:
        index = proportional_choice(self.gaussian_lps, rng)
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
        return {
            "episodes": self.episodes,
            "n_fits": self.n_fits,
            "batch": np.array(self._batch, dtype=np.float64).reshape(-1, self.space.ndim + 2),
            "gmm": None if self.gmm is None else self.gmm.to_state(),
        }

    def _load_state(self, state: Mapping[str, Any]) -> None:
        self.episodes = int(state["episodes"])
        self.n_fits = int(state["n_fits"])
        batch = np.array(state["batch"], dtype=np.float64).reshape(-1, self.space.ndim + 2)
        self._batch = [row.copy() for row in batch]
        self._set_fit(None if state["gmm"] is None else GMMFit.from_state(state["gmm"]))

    def describe(self) -> dict[str, Any]:
        info: dict[str, Any] = {
            "episodes": self.episodes,
            "bootstrapping": self.gmm is None,
            "n_fits": self.n_fits,
            "dims": list(self.space.names) + ["time", "return"],
            "gmm": None,
        }
        if self.gmm is not None:
            cov_t_return = self.gmm.covariances[:, self.space.ndim, self.space.ndim + 1]
            info["gmm"] = {**self.gmm.describe(), "cov_time_return": cov_t_return.tolist(),
                           "lp": self.gaussian_lps.tolist()}
        return info
