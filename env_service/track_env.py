"""TrackEnv: what Stump Tracks and Parkour share around their physics (one home for both).

Both envs walk a body's head along a track from x = 0 towards a finish line, and both score and end
an episode the same way (the original's rule, ST:281 and PK:410-435):

    shaping = 130 * head x / SCALE - 5 * |head angle|      (the angle term only if the body keeps it)
    reward  = shaping - previous shaping - sum_i cost_i * clip(|a_i|, 0, 1)

A fall (the env says what counts: a critical contact) or head x < 0 replaces the reward by -100 and
terminates; head x past ``finish_x`` terminates; ``max_episode_steps`` truncate. ``info`` holds the
running return, "success" (return > 230), the head's x, the step count, the env's own ``_status()``
entries and the task.

A subclass builds its space and body and defines ``_validate_task(task, base)``, ``finish_x`` and
``_action_costs`` (one cost per action value); it calls ``_apply_reset_options`` and
``_start_episode`` in ``reset`` and ``_checked_action`` and ``_end_step`` in ``step``. This class
holds the task (``task``, ``set_task``), the render-mode and action checks, and the reward and
termination bookkeeping; nothing here touches the physics.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np

from env_service.constants import FALL_REWARD, FPS, MAX_EPISODE_STEPS, SCALE
from protocol.benchmark import SUCCESS_THRESHOLD


# How a walker's or the amphibian's step follows Box2D's (bodies/box2d.py): "box2d" with its continuous
# collision and its position solver over the joints at every step, as the original; "fast" without
# them (about 1.8 times the steps per second on Stump Tracks, foot contact seen a step late, and the
# falls, episode lengths and limp knees that measured apart from the original's; issue 23).
PHYSICS = ("box2d", "fast")


class TrackEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": FPS}
    finish_x: float
    _action_costs: list[float]

    def __init__(self, render_mode: str | None, max_episode_steps: int = MAX_EPISODE_STEPS,
                 physics: str = "box2d"):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.max_episode_steps = int(max_episode_steps)
        if physics not in PHYSICS:
            raise ValueError(f"physics must be one of {', '.join(PHYSICS)}, got {physics!r}")
        self.physics = physics
        self.space = None  # the episode's pymunk Space, built at reset
        self.walker = None
        self.steps = 0
        self.episode_return = 0.0

    def _validate_task(self, task, base) -> dict[str, float]:
        raise NotImplementedError

    # ----- task -------------------------------------------------------------------------------
    @property
    def task(self) -> dict[str, float]:
        return dict(self._task)

    def set_task(self, task=None, /, **params) -> None:
        """Set the task for the next reset: one mapping or vector, or keyword parameters."""
        if task is not None and params:
            raise ValueError("pass the task either as one mapping/vector or as keywords, not both")
        self._task = self._validate_task(params if task is None else task, self._task)

    # ----- reset and step scaffolding ---------------------------------------------------------
    def _apply_reset_options(self, options: dict[str, Any] | None) -> None:
        """Check ``reset``'s options ('task' is the only one) and set the task they carry."""
        if not options:
            return
        unknown = set(options) - {"task"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; expected 'task'")
        if options.get("task") is not None:
            self.set_task(options["task"])

    def _start_episode(self) -> None:
        """Zero the step count and the return; the shaping of the start pose is the reference."""
        self.steps = 0
        self.episode_return = 0.0
        self._prev_shaping = self._shaping()

    def _checked_action(self, action) -> list[float]:
        """``action`` as a list of floats, after checking that a reset came first, the size and that
        every value is finite."""
        if self.space is None:
            raise RuntimeError("call reset() before step()")
        values = np.asarray(action, dtype=np.float64).reshape(-1).tolist()
        if len(values) != len(self._action_costs):
            raise ValueError(f"action must have {len(self._action_costs)} values, got {len(values)}")
        if not all(map(math.isfinite, values)):
            raise ValueError("action contains NaN or inf")
        return values

    def _end_step(self, obs: np.ndarray, action: list[float], fell: bool):
        """Count the step, score it and decide the end; returns gymnasium's 5-tuple."""
        self.steps += 1
        shaping = self._shaping()
        reward = shaping - self._prev_shaping
        self._prev_shaping = shaping
        for cost, a in zip(self._action_costs, action):
            reward -= cost * min(abs(a), 1.0)
        x = self.walker.head.position.x
        terminated = False
        if fell or x < 0.0:
            reward = FALL_REWARD
            terminated = True
        elif x > self.finish_x:
            terminated = True
        truncated = not terminated and self.steps >= self.max_episode_steps
        self.episode_return += reward
        return obs, float(reward), terminated, truncated, self._info()

    # ----- internals --------------------------------------------------------------------------
    def _shaping(self) -> float:
        head = self.walker.head
        shaping = 130.0 * head.position.x / SCALE
        if self.body_spec.head_angle_penalty:
            shaping -= 5.0 * abs(head.angle)
        return shaping

    def _status(self) -> dict[str, Any]:
        """Env-specific entries of ``info``, between "steps" and "task"."""
        return {}

    def _info(self) -> dict[str, Any]:
        return {
            "return": self.episode_return,
            "success": self.episode_return > SUCCESS_THRESHOLD,
            "x": self.walker.head.position.x,
            "steps": self.steps,
            **self._status(),
            "task": dict(self._task),
        }
