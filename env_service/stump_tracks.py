"""StumpTracksEnv: the Stump Tracks environment (gymnasium API) on pymunk.

Units and reward: positions are in metres. The forward shaping term is 130 * x / SCALE with x
the head's horizontal position in metres (SCALE = 30, the original pixels per metre), exactly as
the original computes it from Box2D's metre positions; walking from the spawn (x = 4.67 m) to
the finish line (x = 88.67 m) therefore earns 130 * 84 / 30 = 364 before torque costs, the
original "300+" scale. Per step:

    shaping = 130 * x / SCALE - 5 * |head angle|      (angle term only if the body keeps it)
    reward  = shaping - previous shaping
              - 0.00035 * sum_i(torque_i * clip(|a_i|, 0, 1)) / torque_penalty_divisor

A critical part (the hull for walkers) touching the terrain, or x < 0, gives reward -100 and
terminates; crossing the finish line terminates without penalty; 2000 steps truncate. info holds
"return" (running episodic return), "success" (return > 230; final at the episode's last step),
"x" (head position, metres) and "task". That scaffolding (reward, termination, the task, the checks
of reset options and actions) is ``env_service.track_env.TrackEnv``'s, shared with Parkour.

The task is set with set_task(...) or reset(options={"task": {...}}) and takes effect at that
reset (set_task between resets applies to the next one). Each reset builds a fresh pymunk Space,
single-threaded with the baseline solver, so a seed and a task give bitwise-identical episodes.
``physics="fast"`` steps walkers and the amphibian without Box2D's continuous collision and its
position solver at every step (``track_env.PHYSICS``): faster, less like the original.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pymunk
from gymnasium import spaces

from env_service import lidar
from env_service.bodies import build_walker, get_body
from env_service.constants import (
    COLLISION_SLOP,
    DT,
    FINISH_X,
    FPS,
    GRAVITY,
    INITIAL_RANDOM,
    ITERATIONS,
    MAX_EPISODE_STEPS,
    SCALE,
    SPAWN_X,
    TERRAIN_HEIGHT,
    TORQUE_PENALTY,
    VIEWPORT_H,
    VIEWPORT_W,
)
from env_service.stepping import step_world
from env_service.tasks import validate_task
from env_service.terrain import add_terrain, generate_stumps
from env_service.track_env import TrackEnv

_VX_SCALE = 0.3 * (VIEWPORT_W / SCALE) / FPS
_VY_SCALE = 0.3 * (VIEWPORT_H / SCALE) / FPS


class StumpTracksEnv(TrackEnv):
    finish_x = FINISH_X

    def __init__(self, body: str = "classic_bipedal", render_mode: str | None = None,
                 task: dict | None = None, max_episode_steps: int = MAX_EPISODE_STEPS,
                 physics: str = "box2d"):
        super().__init__(render_mode, max_episode_steps, physics)
        self.body_spec = get_body(body)
        if self.body_spec.kind not in ("walker", "amphibian"):
            raise ValueError(f"body {body!r} is a {self.body_spec.kind}: Stump Tracks takes walkers and the "
                             f"amphibian (climbers need Parkour's ceiling, the fish its water: tma/Parkour-v0)")
        self._task = validate_task({} if task is None else task)
        spec = self.body_spec
        n_act = spec.action_size
        self.action_space = spaces.Box(-1.0, 1.0, shape=(n_act,), dtype=np.float32)
        self.observation_space = spaces.Box(*self._obs_bounds(), dtype=np.float32)
        self._action_costs = [TORQUE_PENALTY * j.motor.torque / spec.torque_penalty_divisor
                              for j in spec.motors]
        self.stumps = []

    def _validate_task(self, task, base) -> dict[str, float]:
        """A mapping of Stump Tracks names or a 2-vector over ``base`` (``tasks.validate_task``)."""
        return validate_task(task, base=base)

    # ----- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._apply_reset_options(options)
        self._build()
        # One zero-action step settles contacts and yields the first observation, as in the
        # original; it is not counted towards the episode.
        self._physics_step([0.0] * self.body_spec.action_size)
        obs = self._observe()
        self._start_episode()
        return obs, self._info()

    def step(self, action):
        action = self._checked_action(action)
        self._physics_step(action)
        return self._end_step(self._observe(), action, self.walker.fallen)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from env_service.render import render_frame

        return render_frame(self)

    def close(self):
        self.space = None
        self.walker = None

    # ----- internals --------------------------------------------------------------------------
    def _obs_bounds(self):
        low, high = [-np.inf] * 4, [np.inf] * 4
        for j in self.body_spec.motors:
            low += [-np.inf, -np.inf]
            high += [np.inf, np.inf]
            if j.contact_part is not None:
                low.append(0.0)
                high.append(1.0)
        low += [0.0] * lidar.N_LIDARS
        high += [1.0] * lidar.N_LIDARS
        return np.array(low, dtype=np.float32), np.array(high, dtype=np.float32)

    def _build(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, GRAVITY)
        space.iterations = ITERATIONS
        space.collision_slop = COLLISION_SLOP
        space.solver_mode = pymunk.SolverMode.BASELINE
        self.stumps = generate_stumps(self._task, self.np_random)
        add_terrain(space, self.stumps)
        self.walker = build_walker(space, self.body_spec, SPAWN_X, TERRAIN_HEIGHT,
                                   fast=self.physics == "fast")
        push = self.np_random.uniform(-INITIAL_RANDOM, INITIAL_RANDOM)
        # Box2D applies this force for the first step; pymunk clears forces after each step.
        self.walker.head.apply_impulse_at_local_point((push * DT, 0.0))
        self.space = space
        self._lidar = [1.0] * lidar.N_LIDARS

    def _physics_step(self, action) -> None:
        self.walker.apply_action(action)
        step_world(self.space, self.walker.solver)

    def _observe(self) -> np.ndarray:
        head = self.walker.head
        vx, vy = head.velocity
        self._lidar = lidar.cast(self.space, head.position)
        state = [head.angle, 2.0 * head.angular_velocity / FPS, vx * _VX_SCALE, vy * _VY_SCALE]
        state += self.walker.joint_observation()
        state += self._lidar
        return np.array(state, dtype=np.float32)

