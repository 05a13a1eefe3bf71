"""rgb_array rendering, the shared test-set loader, registration and gymnasium's env checker (every body)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import env_service
from env_service.bodies import BODIES
from env_service.constants import SCALE, VIEWPORT_H, VIEWPORT_W
from env_service.render import LIDAR, SKY
from env_service.stump_tracks import StumpTracksEnv
from env_service.test_sets import load_test_set, make_stump_tracks_v1


@pytest.mark.parametrize("body", ["classic_bipedal", "profile_chimpanzee"])
def test_render_returns_image_with_walker_pixels(body):
    env = StumpTracksEnv(body=body, render_mode="rgb_array")
    env.reset(seed=0, options={"task": {"stump_height": 1.0, "obstacle_spacing": 1.0}})
    frame = env.render()
    assert isinstance(frame, np.ndarray)
    assert frame.shape == (VIEWPORT_H, VIEWPORT_W, 3) and frame.dtype == np.uint8
    # The head (drawn last) sits at a fifth of the width; its pixel has the part's colour.
    head = env.walker.head
    part = env.walker.spec.part(env.walker.spec.head)
    cog = head.local_to_world(head.center_of_gravity)
    scroll = head.position.x - VIEWPORT_W / SCALE / 5
    px, py = int((cog.x - scroll) * SCALE), int(VIEWPORT_H - cog.y * SCALE)
    assert tuple(frame[py, px]) == part.color
    # Sky at the top, lidar rays (red) somewhere, and more than one colour overall.
    assert tuple(frame[2, 2]) == SKY
    assert np.any(np.all(frame == np.array(LIDAR, np.uint8), axis=-1))
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 5


def test_render_without_mode_returns_none():
    env = StumpTracksEnv()
    env.reset(seed=0)
    assert env.render() is None
    with pytest.raises(ValueError):
        StumpTracksEnv(render_mode="human")


def test_stump_tracks_test_set_is_the_10x10_grid():
    tasks = load_test_set("stump_tracks", 1)
    assert len(tasks) == 100
    assert len({(t["stump_height"], t["obstacle_spacing"]) for t in tasks}) == 100
    for t in tasks:
        assert set(t) == {"stump_height", "obstacle_spacing"}
        assert 0.0 <= t["stump_height"] <= 3.0 and 0.0 <= t["obstacle_spacing"] <= 6.0
    assert sorted({t["stump_height"] for t in tasks}) == list(np.linspace(0, 3, 10))
    assert sorted({t["obstacle_spacing"] for t in tasks}) == list(np.linspace(0, 6, 10))
    assert tasks == make_stump_tracks_v1()
    assert load_test_set() == tasks
    tasks[0]["stump_height"] = 99.0  # callers get a fresh copy
    assert load_test_set()[0]["stump_height"] == 0.0


def test_unknown_test_set_raises():
    with pytest.raises(ValueError, match="known: parkour_climbing v1, .*stump_tracks v1"):
        load_test_set("parkour", 1)
    with pytest.raises(ValueError):
        load_test_set("stump_tracks", 2)


def test_registered_with_gymnasium():
    assert env_service.ENV_ID in gym.registry
    env = gym.make("tma/StumpTracks-v0", body="classic_bipedal")
    assert env.spec.max_episode_steps == 2000
    obs, info = env.reset(seed=0, options={"task": {"stump_height": 2.0, "obstacle_spacing": 1.0}})
    assert obs.shape == (24,) and info["task"]["stump_height"] == 2.0
    env.unwrapped.set_task(stump_height=0.5)
    assert gym.make("tma/StumpTracks-v0", body="spider").observation_space.shape == (42,)
    env.close()


@pytest.mark.parametrize("body", sorted(BODIES))
def test_gymnasium_check_env_passes_for_every_body(body):
    env = gym.make("tma/StumpTracks-v0", body=body, render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # Only the documented choice of unbounded kinematic observations may be reported.
    messages = [str(w.message) for w in caught]
    assert all("infinity" in m for m in messages), messages
