"""A tiny task-settable environment for testing students and training loops in seconds.

``PointGoalEnv``: a point on a line starts near 0 and must reach ``goal`` (the task). Observation
``[x, goal - x]``; action in [-1, 1] moves the point by ``0.1 * a``; reward ``-|goal - x|`` per step;
the episode terminates (with a +1 bonus) once the point is within 0.05 of the goal, and is
truncated after ``max_steps`` steps. ``info["success"]`` says whether the goal was reached. A random
policy scores about -15 on goal 1; a good one about -5. The start position uses the env's seeded
``np_random``, so episodes are reproducible for a seed and a task.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

POINT_GOAL_SPACE = {"dims": [{"name": "goal", "low": -1.0, "high": 1.0}], "reward_range": [-40.0, 1.0]}


class PointGoalEnv(gym.Env):
    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, max_steps: int = 30, goal: float = 1.0):
        self.max_steps = int(max_steps)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        self._goal = float(goal)
        self.x = 0.0
        self.steps = 0

    def set_task(self, task: dict[str, float] | None = None, /, **params: float) -> None:
        task = dict(task or {}, **params)
        unknown = set(task) - {"goal"}
        if unknown:
            raise ValueError(f"unknown task parameter(s) {sorted(unknown)}")
        if "goal" in task:
            self._goal = float(task["goal"])

    @property
    def task(self) -> dict[str, float]:
        return {"goal": self._goal}

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options and options.get("task") is not None:
            self.set_task(options["task"])
        self.x = float(self.np_random.uniform(-0.1, 0.1))
        self.steps = 0
        return self._obs(), {"success": False}

    def step(self, action):
        a = float(np.clip(np.asarray(action, np.float64).reshape(-1)[0], -1.0, 1.0))
        self.x = float(np.clip(self.x + 0.1 * a, -2.0, 2.0))
        self.steps += 1
        distance = abs(self._goal - self.x)
        reached = distance < 0.05
        reward = -distance + (1.0 if reached else 0.0)
        truncated = not reached and self.steps >= self.max_steps
        return self._obs(), reward, reached, truncated, {"success": reached}

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self._goal - self.x], dtype=np.float32)
