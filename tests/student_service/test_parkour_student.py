"""`tma student train --env parkour`: the env, and the test set that follows the body's kind."""

from __future__ import annotations

import json

import pytest

from student_service.cli import default_test_set
from tma.cli import main


def test_each_parkour_body_is_evaluated_on_its_kinds_test_set():
    assert default_test_set("stump_tracks", "classic_bipedal") == "stump_tracks"
    assert default_test_set("parkour", "classic_bipedal") == "parkour_walking"
    assert default_test_set("parkour", "spider") == "parkour_walking"
    assert default_test_set("parkour", "climbing_profile_chimpanzee") == "parkour_climbing"
    assert default_test_set("parkour", "fish") == "parkour_swimming"
    assert default_test_set("parkour", "amphibious_bipedal") == "parkour_walking"
    with pytest.raises(ValueError, match="unknown body"):
        default_test_set("parkour", "dragon")


def test_a_bad_test_set_or_body_is_a_one_line_error(tmp_path, capsys):
    base = ["student", "train", "--teacher", "local:random", "--env", "parkour", "--steps", "10",
            "--run-dir", str(tmp_path / "run")]
    assert main(base + ["--test-set", "parkour_flying"]) == 2
    assert "unknown test set 'parkour_flying'" in capsys.readouterr().err
    assert main(base + ["--body", "dragon"]) == 2
    assert "unknown body 'dragon'" in capsys.readouterr().err


def test_a_short_parkour_run_records_its_test_set(tmp_path):
    pytest.importorskip("torch")
    run = tmp_path / "run"
    code = main(["student", "train", "--teacher", "local:random", "--env", "parkour",
                 "--body", "climbing_chest_profile_chimpanzee", "--steps", "300", "--eval-every", "0",
                 "--eval-tasks", "1", "--hp", "random_steps=300", "--hp", "learning_starts=300",
                 "--run-dir", str(run), "--no-progress"])
    assert code == 0
    config = json.loads((run / "config.json").read_text())
    assert config["test_set"] == "parkour_climbing" and len(config["test_tasks"]) == 1
    assert set(config["test_tasks"][0]) >= {"cppn_input_0", "creepers_width", "terrain_cppn_scale"}
