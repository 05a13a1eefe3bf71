"""The video command writes a GIF with one frame per step; the scripted gait walks flat ground."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from env_service.scripted_gait import ScriptedGait, run_episode
from env_service.stump_tracks import StumpTracksEnv
from env_service.video import parse_task, record
from tma.cli import main


def test_tma_env_video_writes_a_gif_with_one_frame_per_step_plus_the_first(tmp_path, capsys):
    out = tmp_path / "walk.gif"
    code = main(["env", "video", "--body", "classic_bipedal", "--task", "stump_height=1.0,obstacle_spacing=2.0",
                 "--steps", "24", "--policy", "heuristic", "--out", str(out)])
    assert code == 0 and "wrote 25 frames" in capsys.readouterr().out
    with Image.open(out) as gif:
        assert gif.format == "GIF" and gif.size == (600, 400)
        assert gif.n_frames == 25


def test_video_frames_show_the_walker_and_survive_episode_ends():
    frames = record(body="spider", task={"stump_height": 0.5, "obstacle_spacing": 1.0}, steps=5, policy="zero")
    assert len(frames) == 6
    assert not np.array_equal(np.asarray(frames[0]), np.asarray(frames[1]))  # the caption at least changes
    assert len(record(body="classic_bipedal", steps=10, policy="random", seed=3, max_episode_steps=4)) == 11


def test_video_rejects_bad_arguments(tmp_path, capsys):
    assert main(["env", "video", "--task", "stump_height=high", "--out", str(tmp_path / "x.gif")]) == 2
    assert main(["env", "video", "--body", "spider", "--policy", "heuristic", "--steps", "1",
                 "--out", str(tmp_path / "x.gif")]) == 2
    assert main(["env", "video", "--steps", "1", "--out", str(tmp_path / "x.avi")]) == 2
    assert "unsupported video format" in capsys.readouterr().err
    assert parse_task("stump_height=1,obstacle_spacing=2.5") == {"stump_height": 1.0, "obstacle_spacing": 2.5}


@pytest.mark.parametrize("seed, spacing", [(0, 6.0), (1, 3.0), (2, 0.0)])
def test_scripted_gait_crosses_flat_ground_with_a_successful_return(seed, spacing):
    env = StumpTracksEnv(body="classic_bipedal")
    result = run_episode(env, seed=seed, task={"stump_height": 0.0, "obstacle_spacing": spacing})
    assert result["terminated"] and not result["fell"], result
    assert result["x"] > 88.0 and result["steps"] <= 2000  # the finish line is at 88.67 m
    assert result["return"] > 230 and result["success"]


def test_scripted_gait_rejects_other_bodies_observations():
    with pytest.raises(ValueError, match="classic_bipedal"):
        ScriptedGait()(np.zeros(42))
