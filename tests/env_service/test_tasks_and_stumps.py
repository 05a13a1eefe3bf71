"""Task validation and the stump geometry measured from the built pymunk space."""

import math

import numpy as np
import pytest

from env_service.constants import FINISH_X, STARTPAD_END_X, TERRAIN_HEIGHT, TERRAIN_STEP
from env_service.stump_tracks import StumpTracksEnv
from env_service.terrain import TERRAIN_FILTER


def _measured_stumps(env):
    """(left x, width, height) of every static box standing on the ground, sorted by x."""
    out = []
    for shape in env.space.static_body.shapes:
        assert shape.filter == TERRAIN_FILTER
        bb = shape.cache_bb()
        if bb.bottom < TERRAIN_HEIGHT - 1e-9:
            continue  # the ground itself
        out.append((bb.left, bb.right - bb.left, bb.top - TERRAIN_HEIGHT))
    return sorted(out)


def _expected_count(spacing):
    gap = max(0.01, spacing)
    return math.floor((FINISH_X - STARTPAD_END_X - TERRAIN_STEP) / (TERRAIN_STEP + gap) + 1e-9) + 1


@pytest.mark.parametrize("height,spacing", [(1.0, 2.0), (0.0, 6.0), (2.5, 0.0), (3.0, 0.7)])
def test_stump_count_width_spacing_and_first_position(height, spacing):
    env = StumpTracksEnv()
    env.reset(seed=1, options={"task": {"stump_height": height, "obstacle_spacing": spacing}})
    stumps = _measured_stumps(env)
    assert len(stumps) == _expected_count(spacing) == len(env.stumps)
    assert stumps[0][0] == pytest.approx(STARTPAD_END_X)
    assert stumps[-1][0] + stumps[-1][1] <= FINISH_X + 1e-9
    for (x0, w0, _), (x1, _, _) in zip(stumps, stumps[1:]):
        assert w0 == pytest.approx(TERRAIN_STEP)
        assert x1 - (x0 + w0) == pytest.approx(max(0.01, spacing))
    heights = np.array([h for _, _, h in stumps]) / TERRAIN_STEP
    assert heights.min() >= 0.05 - 1e-9


def test_stump_heights_follow_the_task_mean():
    env = StumpTracksEnv()
    env.reset(seed=2, options={"task": {"stump_height": 2.0, "obstacle_spacing": 0.0}})
    heights = np.array([h for _, _, h in _measured_stumps(env)]) / TERRAIN_STEP
    assert len(heights) > 150
    assert heights.mean() == pytest.approx(2.0, abs=0.05)
    assert 0.05 < heights.std() < 0.15  # N(mu, 0.1)


def test_heights_clipped_at_minimum_and_negative_mean_drawn_as_is():
    env = StumpTracksEnv()
    env.reset(seed=3, options={"task": {"stump_height": 0.0, "obstacle_spacing": 1.0}})
    heights = np.array([h for _, _, h in _measured_stumps(env)]) / TERRAIN_STEP
    # mu_s = 0: about half the draws are below 0.05 and floored to it.
    assert heights.min() == pytest.approx(0.05)
    assert 0.3 < np.mean(np.isclose(heights, 0.05)) < 0.8
    assert heights.max() < 0.5
    # The original draws N(mu_s, 0.1) around a negative mean too, then floors: every stump of
    # mu_s = -3 (and all but about 1 in 40 of mu_s = -0.15) sits at the floor.
    for mean, floored in ((-3.0, 1.0), (-0.15, 0.9)):
        env.reset(seed=3, options={"task": {"stump_height": mean, "obstacle_spacing": 1.0}})
        heights = np.array([h for _, _, h in _measured_stumps(env)]) / TERRAIN_STEP
        assert heights.min() == pytest.approx(0.05)
        assert np.mean(np.isclose(heights, 0.05)) >= floored


def test_negative_spacing_gives_minimum_gap():
    env = StumpTracksEnv()
    env.reset(seed=0, options={"task": {"stump_height": 1.0, "obstacle_spacing": -2.0}})
    s = _measured_stumps(env)
    assert s[1][0] - (s[0][0] + s[0][1]) == pytest.approx(0.01)


def test_same_seed_same_stumps_other_seed_other_stumps():
    task = {"stump_height": 1.0, "obstacle_spacing": 1.0}
    a, b, c = StumpTracksEnv(), StumpTracksEnv(), StumpTracksEnv()
    a.reset(seed=5, options={"task": task})
    b.reset(seed=5, options={"task": task})
    c.reset(seed=6, options={"task": task})
    assert _measured_stumps(a) == _measured_stumps(b)
    assert _measured_stumps(a) != _measured_stumps(c)


def test_set_task_applies_at_next_reset_and_merges():
    env = StumpTracksEnv()
    env.set_task(stump_height=2.0, obstacle_spacing=3.0)
    assert env.task == {"stump_height": 2.0, "obstacle_spacing": 3.0}
    env.set_task({"obstacle_spacing": 1.5})
    assert env.task == {"stump_height": 2.0, "obstacle_spacing": 1.5}
    env.set_task(np.array([0.5, 4.0]))
    _, info = env.reset(seed=0)
    assert info["task"] == {"stump_height": 0.5, "obstacle_spacing": 4.0}
    assert len(env.stumps) == _expected_count(4.0)
    # A task given to reset stays for later resets.
    env.reset(seed=0, options={"task": {"stump_height": 1.0, "obstacle_spacing": 2.0}})
    _, info = env.reset(seed=0)
    assert info["task"] == {"stump_height": 1.0, "obstacle_spacing": 2.0}


@pytest.mark.parametrize("bad,match", [
    ({"stump_hieght": 1.0}, "unknown task parameter"),
    ({"stump_height": "high"}, "real number"),
    ({"stump_height": None}, "real number"),
    ({"stump_height": True}, "real number"),
    ({"obstacle_spacing": float("nan")}, "finite"),
    ({"obstacle_spacing": float("inf")}, "finite"),
    ({"stump_height": -np.inf}, "finite"),
    ([1.0], "needs 2 values"),
    ("1.0, 2.0", "mapping or a sequence"),
    (3.0, "mapping or a sequence"),
])
def test_invalid_tasks_raise_value_error(bad, match):
    env = StumpTracksEnv()
    with pytest.raises(ValueError, match=match):
        env.set_task(bad)
    with pytest.raises(ValueError, match=match):
        env.reset(seed=0, options={"task": bad})
    assert env.task == {"stump_height": 0.0, "obstacle_spacing": 6.0}  # unchanged


def test_invalid_keywords_and_options():
    env = StumpTracksEnv()
    with pytest.raises(ValueError, match="unknown task parameter"):
        env.set_task(height=1.0)
    with pytest.raises(ValueError, match="not both"):
        env.set_task({"stump_height": 1.0}, obstacle_spacing=2.0)
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"tsak": {}})
    with pytest.raises(ValueError):
        StumpTracksEnv(task={"stump_height": float("nan")})
