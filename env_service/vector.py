"""EnvBatch: N environments of one kind stepped in-process, gymnasium NEXT_STEP autoreset.

This is what an env worker serves and what ``perf.remote_env_steps`` compares it with.  Semantics
(the same as ``gymnasium.vector.SyncVectorEnv`` with ``AutoresetMode.NEXT_STEP``): an env that ended
at one step is reset at the next ``step`` call, whose action for it is ignored; that call returns
its reset observation and info, reward 0 and both flags False.  Every request is checked in full
before any env changes (shape, finiteness, every task), so a bad request changes nothing.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from env_service import tasks as stump_tasks
from env_service.parkour import tasks as parkour_tasks
from env_service.parkour.env import ParkourEnv
from env_service.stump_tracks import StumpTracksEnv

# name -> (env class, the task names teachers use, the task validator)
ENVS = {
    "stump_tracks": (StumpTracksEnv, stump_tasks.PARAM_NAMES, stump_tasks.validate_task),
    "parkour": (ParkourEnv, parkour_tasks.PARAM_NAMES, parkour_tasks.validate_task),
}


class EnvBatch:
    def __init__(self, env: str = "stump_tracks", body: str = "classic_bipedal", num_envs: int = 1):
        if env not in ENVS:
            raise ValueError(f"unknown env {env!r}; known envs: {', '.join(sorted(ENVS))}")
        if not isinstance(num_envs, int) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        cls, self.task_names, self._validate_task = ENVS[env]
        self.env_name, self.body, self.num_envs = env, body, num_envs
        self.envs = [cls(body=body) for _ in range(num_envs)]
        first = self.envs[0]
        self.observation_space, self.action_space = first.observation_space, first.action_space
        self.max_episode_steps = first.max_episode_steps
        self._low = self.action_space.low.astype(np.float32)
        self._high = self.action_space.high.astype(np.float32)
        self._needs_reset = [True] * num_envs
        self._started = False

    def _tasks(self, tasks: Sequence[Mapping[str, Any] | None] | None) -> list[dict[str, float] | None]:
        if tasks is None:
            return [None] * self.num_envs
        if len(tasks) != self.num_envs:
            raise ValueError(f"{len(tasks)} tasks for {self.num_envs} envs")
        return [None if t is None else self._validate_task(t, base=env.task) for t, env in zip(tasks, self.envs)]

    def reset(self, seeds: Sequence[int | None] | None = None,
              tasks: Sequence[Mapping[str, Any] | None] | None = None) -> tuple[np.ndarray, list[dict]]:
        seeds = [None] * self.num_envs if seeds is None else list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"{len(seeds)} seeds for {self.num_envs} envs")
        checked = self._tasks(tasks)
        obs, infos = [], []
        for env, seed, task in zip(self.envs, seeds, checked):
            o, info = env.reset(seed=seed, options=None if task is None else {"task": task})
            obs.append(o)
            infos.append(info)
        self._needs_reset = [False] * self.num_envs
        self._started = True
        return np.stack(obs), infos

    def step(self, actions: np.ndarray, tasks: Sequence[Mapping[str, Any] | None] | None = None):
        """(obs, rewards float64, terminated, truncated, infos); ``tasks[i]`` applies if env i autoresets."""
        if not self._started:
            raise ValueError("step before reset: call reset first")
        actions = np.asarray(actions, dtype=np.float32)
        expected = (self.num_envs,) + self.action_space.shape
        if actions.shape != expected:
            raise ValueError(f"actions must have shape {list(expected)}, got {list(actions.shape)}")
        if not np.isfinite(actions).all():
            raise ValueError("actions contain NaN or inf")
        actions = np.clip(actions, self._low, self._high)
        checked = self._tasks(tasks)
        n = self.num_envs
        obs, infos = [None] * n, [None] * n
        rewards = np.zeros(n, dtype=np.float64)
        terminated, truncated = [False] * n, [False] * n
        for i, env in enumerate(self.envs):
            if self._needs_reset[i]:
                task = checked[i]
                obs[i], infos[i] = env.reset(options=None if task is None else {"task": task})
                self._needs_reset[i] = False
                continue
            obs[i], rewards[i], terminated[i], truncated[i], infos[i] = env.step(actions[i])
            self._needs_reset[i] = terminated[i] or truncated[i]
        return np.stack(obs), rewards, terminated, truncated, infos

    def close(self) -> None:
        for env in self.envs:
            env.close()
