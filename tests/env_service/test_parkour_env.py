"""ParkourEnv: gymnasium conformance, sizes, reward, termination, death, lidar, determinism (dry and wet)."""

import dataclasses
import hashlib
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import env_service
from env_service.bodies import ENV_BODIES, get_body
from env_service.constants import SCALE, TERRAIN_HEIGHT, TORQUE_PENALTY
from env_service.parkour import lidar as pk_lidar
from env_service.parkour.constants import COLLTYPE_CEILING, COLLTYPE_GROUND, FINISH_X, LIDAR_RANGE
from env_service.parkour.env import ParkourEnv
from env_service.parkour.terrain import flat_heights
from env_service.parkour.world import part_is_critical
from env_service.stump_tracks import StumpTracksEnv

SIZES = {"classic_bipedal": (36, 4), "climbing_profile_chimpanzee": (54, 12),
         "climbing_chest_profile_chimpanzee": (44, 8), "fish": (38, 4), "amphibious_bipedal": (36, 4)}  # PARKOUR.md §10.1


@pytest.mark.parametrize("body", ENV_BODIES["parkour"])
def test_check_env_for_every_parkour_body(body):
    env = ParkourEnv(body=body)
    check_env(env, skip_render_check=True)
    spec = get_body(body)
    assert env.observation_space.shape == (spec.parkour_obs_size,)
    assert env.action_space.shape == (spec.action_size,)


@pytest.mark.parametrize("body", list(SIZES))
def test_observation_and_action_sizes_of_the_original(body):
    env = gym.make("tma/Parkour-v0", body=body)
    assert (env.observation_space.shape[0], env.action_space.shape[0]) == SIZES[body]
    assert env.spec.max_episode_steps == 2000
    obs, info = env.reset(seed=0)
    assert obs.shape == (SIZES[body][0],) and info["task"]["terrain_cppn_scale"] == 10.0


def test_climbers_and_the_fish_are_refused_by_stump_tracks():
    with pytest.raises(ValueError, match="climber"):
        StumpTracksEnv(body="climbing_profile_chimpanzee")
    with pytest.raises(ValueError, match="swimmer"):
        StumpTracksEnv(body="fish")
    with pytest.raises(ValueError, match="unknown body"):
        ParkourEnv(body="shark")


def _rollout(body, seed, steps=300, task=None):
    env = ParkourEnv(body=body, task=task)
    obs, _ = env.reset(seed=seed)
    actions = np.random.default_rng(11).uniform(-1, 1, (steps, env.action_space.shape[0]))
    out = [obs]
    for a in actions:
        obs, r, term, trunc, _ = env.step(a)
        out.append(np.append(obs, [r, term, trunc]))
        if term or trunc:
            out.append(env.reset()[0])
    return np.concatenate(out)


TASK = {"cppn_input_0": -0.3, "cppn_input_1": 0.9, "cppn_input_2": 0.2, "creepers_height": 2.0,
        "creepers_spacing": 0.5}
# Water 1.5 m above the start pad: the walker's legs in it, the fish at its surface (clipped polygons).
WET = dict(TASK, water_level=0.85)
DEEP = dict(TASK, water_level=1.0)


@pytest.mark.parametrize("body, task", [("classic_bipedal", TASK), ("climbing_profile_chimpanzee", TASK),
                                        ("classic_bipedal", WET), ("fish", WET), ("fish", DEEP),
                                        ("climbing_chest_profile_chimpanzee", DEEP)])
def test_same_seed_task_and_actions_give_identical_episodes(body, task):
    a, b = _rollout(body, 4, task=task), _rollout(body, 4, task=task)
    assert a.tobytes() == b.tobytes()
    if body != "fish":  # the seed draws the spawn push (the fish gets none) and creepers out of its sight
        c = _rollout(body, 5, task=task)
        assert a.shape != c.shape or a.tobytes() != c.tobytes()


@pytest.mark.parametrize("body, task", [("climbing_chest_profile_chimpanzee", "TASK"), ("fish", "WET")])
def test_episodes_are_identical_in_another_process(body, task):
    code = ("import hashlib, sys; sys.path.insert(0, '.');"
            "from tests.env_service.test_parkour_env import _rollout, TASK, WET;"
            f"print(hashlib.sha256(_rollout({body!r}, 9, 200, {task}).tobytes()).hexdigest())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    here = hashlib.sha256(_rollout(body, 9, 200, {"TASK": TASK, "WET": WET}[task]).tobytes()).hexdigest()
    assert out.stdout.strip() == here


def test_walker_reward_is_shaping_difference_minus_the_80_torque_cost():
    env = ParkourEnv(body="classic_bipedal")
    env.reset(seed=0)
    head = env.walker.head
    x0, a0 = head.position.x, head.angle
    action = np.array([0.5, -1.0, 2.0, 0.0])
    _, reward, term, _, info = env.step(action)
    assert not term
    shaping = lambda x, ang: 130.0 * x / SCALE - 5.0 * abs(ang)  # noqa: E731  (walkers keep the angle term)
    cost = TORQUE_PENALTY * 80 * (0.5 + 1.0 + 1.0 + 0.0)
    assert reward == pytest.approx(shaping(head.position.x, head.angle) - shaping(x0, a0) - cost, abs=1e-9)
    assert info["return"] == pytest.approx(reward)


def test_climber_reward_has_no_angle_term_and_charges_grasp_actions():
    env = ParkourEnv(body="climbing_chest_profile_chimpanzee")
    env.reset(seed=0)
    x0 = env.walker.head.position.x
    action = np.array([1.0, -0.5, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0])  # both hands keep holding
    _, reward, term, _, _ = env.step(action)
    assert not term
    cost = TORQUE_PENALTY / 5 * 80 * (1.0 + 0.5 + 1.0 + 1.0)
    assert reward == pytest.approx(130.0 * (env.walker.head.position.x - x0) / SCALE - cost, abs=1e-9)


def test_walkers_hull_is_not_critical_in_parkour():
    """Zero actions make the classic bipedal sit on its hull: that ends a Stump Tracks episode only
    (with some initial pushes it stays sitting on its folded legs, as the original's does with a
    quarter of them: the first seed that tips it over is used)."""
    stump = StumpTracksEnv()

    def fall_step(seed):
        stump.reset(seed=seed, options={"task": {"stump_height": 0.0, "obstacle_spacing": 6.0}})
        return next((t for t in range(1, 400) if stump.step(np.zeros(4))[2]), None)

    ended_at = next(t for t in map(fall_step, range(10)) if t is not None)
    park = ParkourEnv(body="classic_bipedal", heights=flat_heights())
    park.reset(seed=0)
    hull = next(iter(park.walker.bodies["hull"].shapes))
    hull_on_ground = 0
    for _ in range(ended_at + 50):
        _, reward, term, trunc, _ = park.step(np.zeros(4))
        assert not term
        hull_on_ground += any(hit.shape.collision_type == COLLTYPE_GROUND for hit in park.space.shape_query(hull))
    assert hull_on_ground > 0


def test_climber_falls_to_a_critical_contact_when_it_lets_go():
    env = ParkourEnv(body="climbing_profile_chimpanzee", heights=flat_heights(gap=7.0))  # feet 1.9 m up
    env.reset(seed=0)
    start_y = env.walker.head.position.y
    release = np.zeros(12)
    release[-2:] = -1.0
    for t in range(300):
        _, reward, term, _, _ = env.step(release)
        if term:
            break
    assert term and reward == -100.0 and env.contact_state.critical
    assert 10 < t < 100 and env.walker.head.position.y < start_y - 1.0


def _teleported_head(env, dy):
    """Let go with both hands and move the whole climber by dy, at rest; return the head's shape."""
    env.grasping.before_step([-1.0, -1.0])
    for body in env.walker.bodies.values():
        body.position = (body.position.x, body.position.y + dy)
        body.velocity, body.angular_velocity = (0.0, 0.0), 0.0
    return next(iter(env.walker.head.shapes))


@pytest.mark.parametrize("surface", ["ceiling", "ground"])
def test_a_climbers_head_may_touch_the_ceiling_but_not_the_ground(surface):
    env = ParkourEnv(body="climbing_chest_profile_chimpanzee", heights=flat_heights(gap=7.0))
    env.reset(seed=0)
    head_y = env.walker.head.position.y
    top_gap = env.terrain.start_ceiling - (head_y + 10 / SCALE)
    bottom_gap = head_y - 10 / SCALE - TERRAIN_HEIGHT
    head = _teleported_head(env, top_gap + 0.05 if surface == "ceiling" else -(bottom_gap + 0.05))
    action = np.zeros(8)
    action[-2:] = -1.0
    # The step's collision detection sees the contact (the position solver then pushes the head out).
    touched = {hit.shape.collision_type for hit in env.space.shape_query(head)}
    _, reward, term, _, _ = env.step(action)
    if surface == "ceiling":
        assert COLLTYPE_CEILING in touched and not term and reward != -100.0
    else:
        assert term and reward == -100.0


def test_the_parkour_criticality_rule():
    walker, climber = ParkourEnv(body="classic_bipedal"), ParkourEnv(body="climbing_profile_chimpanzee")
    chimp = ParkourEnv(body="profile_chimpanzee")
    for env in (walker, climber, chimp):
        env.reset(seed=0)
    critical = {name: [(p.name, on_ceiling) for i, p in enumerate(env.walker.spec.parts) for on_ceiling in (0, 1)
                       if part_is_critical(env.walker, i, bool(on_ceiling))]
                for name, env in (("walker", walker), ("climber", climber), ("chimp", chimp))}
    assert critical["walker"] == []
    assert critical["climber"] == [("torso", 0), ("head", 0), ("left_lower_leg", 0), ("right_lower_leg", 0)]
    assert {p for p, _ in critical["chimp"]} == {"pelvis", "chest", "head"} and len(critical["chimp"]) == 6


def test_head_under_water_for_more_than_the_limit_is_death():
    env = ParkourEnv(body="classic_bipedal", heights=flat_heights(), survival_steps=3)
    obs, _ = env.reset(seed=0)
    assert obs[4] == 0.0 and obs[5] == 0.0
    env.terrain = dataclasses.replace(env.terrain, water_y=50.0)  # a constructed flood
    flags, costs = [], []
    head = env.walker.head
    shaping = lambda: 130.0 * head.position.x / SCALE - 5.0 * abs(head.angle)  # noqa: E731
    for _ in range(6):
        before = shaping()
        obs, reward, term, _, info = env.step(np.ones(4))
        flags.append((obs[4], obs[5], info["dead"]))
        costs.append(shaping() - before - reward)
    # Steps 1-3 under water and alive; after the 4th consecutive one the body is dead for good.
    assert flags[:3] == [(1.0, 0.0, False)] * 3
    assert flags[3] == (1.0, 0.0, True) and flags[4] == (1.0, 1.0, True) and flags[5] == (1.0, 1.0, True)
    assert costs[1] == pytest.approx(4 * TORQUE_PENALTY * 80)
    assert costs[4] == pytest.approx(0.0, abs=1e-9)  # dead: actions zeroed, no torque cost
    env.terrain = dataclasses.replace(env.terrain, water_y=-50.0)
    obs, *_ = env.step(np.ones(4))
    assert obs[4] == 0.0 and obs[5] == 1.0  # death is permanent for the episode


def test_wet_tasks_run_and_the_water_acts():
    env = ParkourEnv(body="classic_bipedal")
    env.reset(seed=0, options={"task": {"water_level": 0.2}})  # far below the track: no water work at all
    assert env.water is None
    obs, _ = env.reset(seed=0, options={"task": {"water_level": 1.0}})
    assert obs[4] == 1.0 and env.water is not None and env.water.active
    assert env.water.force[0].imag > 0.0  # the hull's buoyancy
    ParkourEnv(task={"water_level": 1.0}).reset(seed=0)


def test_finish_line_terminates_without_bonus():
    env = ParkourEnv(body="classic_bipedal", heights=flat_heights())
    env.reset(seed=0)
    for body in env.walker.bodies.values():
        body.position = (body.position.x + FINISH_X - 4.5, body.position.y)
    env.terrain_shapes.cover(FINISH_X)
    _, reward, term, trunc, info = env.step(np.zeros(4))
    assert term and not trunc and reward > -5.0 and info["x"] > FINISH_X


def test_lidar_fans_and_readings_on_a_flat_track():
    walker = ParkourEnv(body="classic_bipedal", heights=flat_heights())
    obs, _ = walker.reset(seed=0)
    fractions, types = obs[16:26], obs[26:36]
    head_y = walker.walker.head.position.y
    assert fractions[0] == pytest.approx((head_y - TERRAIN_HEIGHT) / LIDAR_RANGE, abs=1e-3)  # straight down
    assert (types == 0).all()
    assert [round(a, 3) for a in pk_lidar.fan_offsets("up")[0]] == [round(LIDAR_RANGE * np.sin(1.5), 3),
                                                                    round(-LIDAR_RANGE * np.cos(1.5), 3)]
    climber = ParkourEnv(body="climbing_chest_profile_chimpanzee", heights=flat_heights(),
                         task={"creepers_height": 3.0, "creepers_spacing": 0.0})
    obs, _ = climber.reset(seed=0)
    types = obs[-10:]
    assert set(types.tolist()) <= {0.0, 1.0} and types.sum() >= 3  # looking up into the creepers


def test_box_entry_ignores_a_box_around_the_ray_origin():
    box = (1.0, 2.0, -1.0, 1.0)
    assert pk_lidar._box_entry(0.0, 0.0, 4.0, 0.0, *box) == pytest.approx(0.25)
    assert pk_lidar._box_entry(1.5, 0.0, 4.0, 0.0, *box) == 2.0  # from inside: not seen
    assert pk_lidar._box_entry(0.0, 2.0, 4.0, 0.0, *box) == 2.0  # passes above
    assert pk_lidar._box_entry(0.0, 0.0, 0.5, 0.0, *box) == 2.0  # too short


def test_reset_options_and_tasks_are_checked():
    env = ParkourEnv()
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"stump": 1})
    with pytest.raises(ValueError, match="unknown Parkour task parameter"):
        env.reset(options={"task": {"stump_height": 1.0}})
    env.reset(seed=0, options={"task": [-0.2, 0.9, 0.1, 1.0, 2.0, 0.0]})
    assert env.task["creepers_spacing"] == 2.0
    with pytest.raises(ValueError, match="4 values"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([0.0, np.nan, 0.0, 0.0]))
    assert ParkourEnv(terrain_cppn_scale=20.0).task["terrain_cppn_scale"] == 20.0
    assert env_service.PARKOUR_ENV_ID in gym.registry


@pytest.mark.parametrize("seed", [0, 1])
def test_the_scripted_gait_crosses_a_flat_parkour_track(seed):
    """Documented: seeds 0-9 all finish, returns 358.8-359.9 in 1,872-1,919 steps (the gait tuned
    with Box2D's continuous collision; 357.8-358.5 in 1,780-1,818 with the former tuning and step),
    the gait reading the Stump Tracks part of the observation."""
    from env_service.scripted_gait import ScriptedGait
    from env_service.video import StumpTracksView

    env = ParkourEnv(body="classic_bipedal", heights=flat_heights())
    obs, _ = env.reset(seed=seed)
    assert env.walker.bodies["hull"].position.y == pytest.approx(5.918, abs=0.01)  # the original's, after its repair
    policy = StumpTracksView(ScriptedGait())
    for _ in range(2000):
        obs, reward, term, trunc, info = env.step(policy(obs))
        if term or trunc:
            break
    assert term and info["x"] > FINISH_X and 1800 < info["steps"] < 1950
    assert 355.0 < info["return"] < 362.0 and info["success"]
