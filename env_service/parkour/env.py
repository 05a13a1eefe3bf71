"""ParkourEnv: the Parkour environment (gymnasium API) on pymunk, for every body kind.

A track of 220 points: a flat start pad, then ground and ceiling drawn by the CPPN from the task's
three inputs (``terrain``), creepers hanging from the ceiling, and water up to a level. Walkers and
the amphibian start standing on the pad, the fish 1 m higher (it swims, or falls on dry tasks);
climbers start hanging from the pad's ceiling by both hands (5 steps with both grasps on, then the
usual reset step).

Observation (PARKOUR.md §8.2): [head angle, 2 w / 50, 0.12 vx, 0.08 vy, head under water, dead],
then per motor [angle + correction, speed / motor speed (, contact flag)], then per grasp sensor
[has_contact, has_joint], then 10 lidar fractions and their 10 type flags (-1 water, +1 creeper).
Actions: one per motor in [-1, 1], then (climbers) one per grasp sensor: > 0 holds.

Reward: shaping = 130 x / 30 (minus 5 |head angle| for bodies that keep that term), its change
since the last step, minus TORQUE_PENALTY / divisor * 80 * clip(|a_i|, 0, 1) over every action,
grasps included. A critical contact (climbers' head, torso and lower legs on the ground; walkers
have none here) or x < 0 gives -100 and terminates; passing x = 100.33 terminates; 2000 steps
truncate (``env_service.track_env.TrackEnv`` holds that scaffolding, shared with Stump Tracks).

Water (``water``, PARKOUR.md §6): buoyancy, drag, lift and the push of the motors act on every body
part in it, computed after each step and held during the next. Survival (§8.5): a walker's or
climber's head under water, or the fish's out of it, for more than 600 consecutive steps is death
for the rest of the episode (the 602nd step's observation says so): actions are replaced by zeros
(limp motors, grasps released, no torque cost) and the episode goes on. The amphibian never dies.

The task is set with ``set_task`` or ``reset(options={"task": ...})``; creeper width and the
smoothing divisor are constructor options (0.25 and 10) that a task may override. ``body`` is a
catalogue name or a ``BodySpec``; ``lidar_fan`` overrides the body kind's fan (walkers "down",
climbers "up", fish and amphibian "full"), ``survival_steps`` the 600-step rule, and ``heights`` =
(ground, ceiling) replaces the CPPN's track by a hand-made one (220 heights each;
``terrain.flat_heights()`` is a flat one), a hook for tests and custom tracks. ``physics="fast"``
is the faster step, less like the original (``track_env.PHYSICS``). Each reset builds a fresh
pymunk space, so a seed and a task give bitwise-identical episodes.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pymunk
from gymnasium import spaces

from env_service.bodies import BodySpec, build_walker, get_body
from env_service.bodies.builder import spawn_poses
from env_service.constants import (
    COLLISION_SLOP,
    DT,
    FPS,
    GRAVITY,
    ITERATIONS,
    MAX_EPISODE_STEPS,
    SCALE,
    TERRAIN_HEIGHT,
    TORQUE_PENALTY,
    VIEWPORT_H,
    VIEWPORT_W,
)
from env_service.parkour import terrain as terrain_gen
from env_service.parkour.climbing import Grasping
from env_service.parkour.constants import (
    CLIMBER_HANG_STEPS,
    DEFAULT_CPPN_SCALE,
    DEFAULT_CREEPERS_WIDTH,
    FINISH_X,
    INITIAL_PUSH,
    N_LIDARS,
    SPAWN_X,
    SURVIVAL_STEPS,
    TORQUE_COST_CONSTANT,
)
from env_service.parkour.lidar import ParkourLidar
from env_service.parkour.tasks import DEFAULT_TASK, validate_task
from env_service.parkour.water import Water
from env_service.parkour.world import SOLID_DEPTH, TerrainShapes, track_contacts
from env_service.stepping import step_world
from env_service.track_env import TrackEnv

_VX_SCALE = 0.3 * (VIEWPORT_W / SCALE) / FPS
_VY_SCALE = 0.3 * (VIEWPORT_H / SCALE) / FPS
FANS = {"walker": "down", "climber": "up", "swimmer": "full", "amphibian": "full"}
# Which counter kills a body of each kind (PARKOUR.md §8.5); the amphibian never dies.
DIES = {"walker": "under_water", "climber": "under_water", "swimmer": "outside_water", "amphibian": None}


class ParkourEnv(TrackEnv):
    finish_x = FINISH_X

    def __init__(self, body: str = "classic_bipedal", render_mode: str | None = None, task: dict | None = None,
                 max_episode_steps: int = MAX_EPISODE_STEPS, creepers_width: float = DEFAULT_CREEPERS_WIDTH,
                 terrain_cppn_scale: float = DEFAULT_CPPN_SCALE, lidar_fan: str | None = None,
                 survival_steps: int = SURVIVAL_STEPS, heights=None, physics: str = "box2d"):
        super().__init__(render_mode, max_episode_steps, physics)
        if isinstance(body, BodySpec):
            body.validate()
            self.body_spec = spec = body
        else:
            self.body_spec = spec = get_body(body)
        if spec.kind not in FANS:
            raise ValueError(f"body {spec.name!r} is a {spec.kind}; Parkour takes {', '.join(FANS)} bodies")
        self._dies = DIES[spec.kind]
        self.survival_steps = int(survival_steps)
        self.lidar_fan = FANS[spec.kind] if lidar_fan is None else lidar_fan
        base = validate_task({"creepers_width": creepers_width, "terrain_cppn_scale": terrain_cppn_scale},
                             base=DEFAULT_TASK)
        self.heights = None if heights is None else terrain_gen.check_heights(heights)
        self._task = validate_task({} if task is None else task, base=base)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(spec.action_size,), dtype=np.float32)
        self.observation_space = spaces.Box(*self._obs_bounds(), dtype=np.float32)
        self._n_motors = len(spec.motors)
        # the original charges every action value, grasps included, the same (PARKOUR.md §8.4)
        cost = TORQUE_PENALTY / spec.torque_penalty_divisor * TORQUE_COST_CONSTANT
        self._action_costs = [cost] * spec.action_size
        self.terrain: terrain_gen.ParkourTerrain | None = None
        self.grasping: Grasping | None = None
        self.water: Water | None = None
        self.steps_under_water = self.steps_outside_water = 0
        self.lidar_fractions = [1.0] * N_LIDARS
        self.lidar_types = [0.0] * N_LIDARS

    def _validate_task(self, task, base) -> dict[str, float]:
        """A mapping of Parkour names or a 6-vector over ``base`` (``tasks.validate_task``)."""
        return validate_task(task, base=base)

    # ----- gymnasium API ----------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self._apply_reset_options(options)
        self._build()
        zeros = [0.0] * self.body_spec.action_size
        if self.grasping is not None:
            hang = [0.0] * self._n_motors + [1.0] * len(self.grasping.sensors)
            for _ in range(CLIMBER_HANG_STEPS):
                self._advance(hang)
            zeros = hang
        obs = self._advance(zeros)
        self.steps_under_water = self.steps_outside_water = 0
        self._start_episode()
        return obs, self._info()

    def step(self, action):
        action = self._checked_action(action)
        if self.dead:
            action = [0.0] * len(action)
        obs = self._advance(action)
        return self._end_step(obs, action, self.contact_state.critical)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from env_service.parkour.render import render_frame

        return render_frame(self)

    def close(self):
        self.space = None
        self.walker = None
        self.grasping = None
        self.water = None

    # ----- state ------------------------------------------------------------------------------
    @property
    def dead(self) -> bool:
        if self._dies == "under_water":
            return self.steps_under_water > self.survival_steps
        if self._dies == "outside_water":
            return self.steps_outside_water > self.survival_steps
        return False

    @property
    def death_progress(self) -> float:
        """The counter that kills this body over its limit, from 0 to 1 (the renderer reddens the head
        by it); always 0 for the amphibian."""
        if self._dies is None:
            return 0.0
        counter = self.steps_under_water if self._dies == "under_water" else self.steps_outside_water
        return min(1.0, counter / self.survival_steps) if self.survival_steps > 0 else 1.0

    @property
    def under_water(self) -> bool:
        return self.walker.head.position.y <= self.terrain.water_y

    # ----- internals --------------------------------------------------------------------------
    def _obs_bounds(self):
        spec = self.body_spec
        low, high = [-np.inf] * 4 + [0.0, 0.0], [np.inf] * 4 + [1.0, 1.0]
        for j in spec.motors:
            low += [-np.inf, -np.inf]
            high += [np.inf, np.inf]
            if j.contact_part is not None:
                low.append(0.0)
                high.append(1.0)
        low += [0.0] * (2 * len(spec.grasp_sensors)) + [0.0] * N_LIDARS + [-1.0] * N_LIDARS
        high += [1.0] * (2 * len(spec.grasp_sensors)) + [1.0] * N_LIDARS + [1.0] * N_LIDARS
        return np.array(low, dtype=np.float32), np.array(high, dtype=np.float32)

    def _build(self) -> None:
        space = pymunk.Space()
        space.gravity = (0.0, GRAVITY)
        space.iterations = ITERATIONS
        space.collision_slop = COLLISION_SLOP
        space.solver_mode = pymunk.SolverMode.BASELINE
        self.terrain = terrain = terrain_gen.generate(self._task, self.np_random, self.heights)
        self.terrain_shapes = TerrainShapes(space, terrain)
        self.terrain_shapes.cover(SPAWN_X)
        spec = self.body_spec
        if spec.kind == "climber":
            self.walker = build_walker(space, spec, SPAWN_X, self._hanging_ground_y(terrain.start_ceiling))
        else:
            self.walker = build_walker(space, spec, SPAWN_X, TERRAIN_HEIGHT, root_height=spec.parkour_spawn_height,
                                       fast=self.physics == "fast")
        self.contact_state = track_contacts(space, self.walker)
        self.grasping = Grasping(space, self.walker, self.terrain_shapes) if spec.grasp_sensors else None
        push = self.np_random.uniform(-INITIAL_PUSH, INITIAL_PUSH)
        if spec.kind != "swimmer":  # the original draws it for every body but the fish ignores it
            # Box2D applies this force during the first step; pymunk clears forces after each step.
            self.walker.head.apply_impulse_at_local_point((push * DT, 0.0))
        self.lidar = ParkourLidar(terrain, self.lidar_fan)
        self.space = space
        # Bodies stay above the ground's solid quads: water deeper than them is never reached.
        reachable = terrain.water_y > min(terrain.ground) - SOLID_DEPTH
        self.water = Water(space, self.walker, terrain.water_y) if reachable else None
        self.steps_under_water = self.steps_outside_water = 0

    def _hanging_ground_y(self, sensor_y: float) -> float:
        """The ``ground_y`` for build_walker that puts the last grasp sensor's centre at ``sensor_y``."""
        spec = self.body_spec
        poses = spawn_poses(spec)

        def world_y(part_name, point):
            x, y, a = poses[part_name]
            return y + math.sin(a) * point[0] + math.cos(a) * point[1]

        lowest = min(world_y(p.name, v) for p in spec.parts for poly in p.polygons for v in poly)
        sensor = spec.grasp_sensors[-1]
        return sensor_y - (world_y(sensor.part, sensor.point) - lowest)

    def _advance(self, action) -> np.ndarray:
        """One 1/50 s step with ``action`` (already zeroed if dead); returns the observation."""
        dead = self.dead
        self.walker.apply_action(action)
        grasping = self.grasping
        if grasping is not None:
            grasping.before_step(action[self._n_motors:])
        water = self.water
        if water is not None and water.engaged:
            water.step()
        else:
            step_world(self.space, self.walker.solver)
        if grasping is not None:
            grasping.after_step()
        if water is not None:
            water.update()
        head = self.walker.head
        position = head.position
        self.terrain_shapes.cover(position.x)
        self.lidar_fractions, self.lidar_types = self.lidar.cast(self.space, position)
        under = position.y <= self.terrain.water_y
        if not dead:
            if under:
                self.steps_under_water += 1
                self.steps_outside_water = 0
            else:
                self.steps_outside_water += 1
                self.steps_under_water = 0
        vx, vy = head.velocity
        state = [head.angle, 2.0 * head.angular_velocity / FPS, vx * _VX_SCALE, vy * _VY_SCALE,
                 1.0 if under else 0.0, 1.0 if dead else 0.0]
        state += self.walker.joint_observation()
        if grasping is not None:
            state += grasping.observation()
        state += self.lidar_fractions
        state += self.lidar_types
        return np.array(state, dtype=np.float32)

    def _status(self) -> dict[str, Any]:
        return {"dead": self.dead}
