"""The calibration heatmap: the scripted gait masters flat tracks and fails on the tallest stumps."""

from __future__ import annotations

import json

from benchmark.calibration import main


def test_calibration_corners_of_the_test_grid(tmp_path):
    assert main(["--points", "2", "--seeds", "1", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "calibration.json").read_text())
    by_task = {(t["stump_height"], t["obstacle_spacing"]): t["mean_return"] for t in summary["tasks"]}
    assert set(by_task) == {(0.0, 0.0), (0.0, 6.0), (3.0, 0.0), (3.0, 6.0)}
    assert by_task[(0.0, 0.0)] > 230 and by_task[(0.0, 6.0)] > 230  # no stumps: it walks the track
    assert by_task[(3.0, 0.0)] < 0 and by_task[(3.0, 6.0)] < 0      # stumps of 3: impassable
    assert summary["percent_mastered"] == 50.0
    assert (tmp_path / "calibration.png").stat().st_size > 10_000
