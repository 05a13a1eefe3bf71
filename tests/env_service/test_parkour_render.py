"""Parkour on screen and in numbers: frames, `tma env video --env parkour`, the terrain figure,
and perf.env_steps --env parkour (tiny runs: they check the tools, not the figures)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from env_service.parkour.env import ParkourEnv
from env_service.parkour.render import CEILING, CREEPER, SENSOR_HOLDING, SKY
from tma.cli import main

ROOT = Path(__file__).resolve().parents[2]


def _count(frame: np.ndarray, colour) -> int:
    return int(np.all(frame == np.array(colour, dtype=np.uint8), axis=-1).sum())


def test_a_hanging_climber_frame_shows_ceiling_creepers_and_holding_sensors():
    env = ParkourEnv(body="climbing_profile_chimpanzee", render_mode="rgb_array",
                     task={"creepers_height": 2.0, "creepers_spacing": 1.0})
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    assert _count(frame, CEILING) > 5000 and _count(frame, CREEPER) > 300 and _count(frame, SKY) > 50000
    assert _count(frame, SENSOR_HOLDING) > 5  # both hands hold: their sensors are yellow
    walker = ParkourEnv(body="classic_bipedal", render_mode="rgb_array")
    walker.reset(seed=0)
    w = walker.render()
    assert _count(w, CEILING) == 0 and not np.array_equal(w, frame)  # a walker's camera: the ceiling is 20 m up
    assert ParkourEnv().render() is None


def test_tma_env_video_writes_a_parkour_gif(tmp_path, capsys):
    out = tmp_path / "climb.gif"
    code = main(["env", "video", "--env", "parkour", "--body", "climbing_chest_profile_chimpanzee",
                 "--task", "creepers_height=2.0,creepers_spacing=1.0", "--steps", "12", "--out", str(out)])
    assert code == 0 and "wrote 13 frames" in capsys.readouterr().out
    with Image.open(out) as gif:
        assert gif.n_frames == 13 and gif.size == (600, 400)
    assert main(["env", "video", "--env", "parkour", "--task", "stump_height=1", "--steps", "1",
                 "--out", str(tmp_path / "x.gif")]) == 2
    assert "unknown Parkour task parameter" in capsys.readouterr().err


def test_the_terrain_figure_draws_every_box(tmp_path):
    from benchmark.parkour_terrains import draw

    result = draw(per_box=1, seed=3, out=tmp_path / "t.png")
    assert set(result["tracks"]) == {"easy", "medium", "hard"}
    for box, (track,) in result["tracks"].items():
        assert track["min_gap"] >= 0.0 and track["creepers"] == len(range(0, 219, 6))  # every 6th segment at 2 m
    with Image.open(tmp_path / "t.png") as img:
        assert img.size[0] > 400


def test_perf_env_steps_for_parkour_prints_one_json_object_last():
    out = subprocess.run([sys.executable, "-m", "perf.env_steps", "--env", "parkour", "--steps", "300",
                          "--body-steps", "100", "--resets", "5", "--repeats", "1", "--water", "1",
                          "--bodies", "classic_bipedal,climbing_profile_chimpanzee,fish"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["env"] == "parkour" and result["steps_per_s"] > 0 and result["baseline_steps_per_s"] > 0
    assert result["water_level"] == 1.0 and result["wet_steps_per_s"] > 0  # dry and wet, one run
    assert set(result["per_body"]) == {"classic_bipedal", "climbing_profile_chimpanzee", "fish"}
    assert result["per_body"]["climbing_profile_chimpanzee"]["kind"] == "climber"
    assert result["per_body"]["climbing_profile_chimpanzee"]["obs"] == 54
    fish = result["per_body"]["fish"]
    assert fish["kind"] == "swimmer" and fish["obs"] == 38 and fish["wet"]["steps_per_s"] > 0


def test_the_test_set_figure_draws_one_task_of_each_set(tmp_path):
    from benchmark.parkour_terrains import draw_test_sets

    result = draw_test_sets(out=tmp_path / "sets.png")
    tasks = result["tasks"]
    assert set(tasks) == {"parkour_walking", "parkour_swimming", "parkour_climbing"}
    assert tasks["parkour_swimming"]["water_y"] == pytest.approx(tasks["parkour_swimming"]["ceiling_max"])
    assert tasks["parkour_walking"]["task"]["terrain_cppn_scale"] == 20.0
    with Image.open(tmp_path / "sets.png") as img:
        assert img.size[0] > 600
