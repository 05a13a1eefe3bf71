"""benchmark.dynamics: the statistics on a scripted fake env, and a tiny run on the real one."""

import json

import numpy as np
import pytest

from benchmark import dynamics


class FakeEnv:
    """Episodes with even seeds fall at step 50, odd ones run to the cap; the contact flag
    (obs[0]) is on at even steps; the knee (obs[1]) crosses its threshold at step 3. Zero
    actions fall at step 120 for seeds 0-2 only; other actions follow the seed rule."""

    action_size = 2
    contact_indices = [0]
    knee_indices = [1]
    knee_thresholds = [0.0]

    def reset(self, seed, task):
        self.seed, self.t = seed, 0
        self.fall_at = 50 if seed % 2 == 0 else None
        self.first = None
        return np.zeros(2)

    def step(self, action):
        self.t += 1
        if self.t == 1 and not np.any(action):  # zero actions
            self.fall_at = 120 if self.seed < 3 else None
        obs = np.array([1.0 if self.t % 2 == 0 else 0.0, 1.0 - self.t / 3.0])
        fell = self.fall_at is not None and self.t == self.fall_at
        return obs, (-100.0 if fell else -0.01), fell, False, fell


def test_statistics_are_computed_right_on_a_scripted_env():
    stats = dynamics.measure(FakeEnv(), episodes=4, seeds=5, cap=200)
    # random actions: seeds 1000 t + e, e in 0..3 -> half fall at 50, half reach the cap (200)
    assert stats["episodes"] == 16
    assert stats["fall_within_100"] == 0.5 and stats["fall_after_200"] == 0.0
    assert (stats["fall_share"], stats["cap_share"], stats["end_share"]) == (0.5, 0.5, 0.0)
    assert stats["median_length"] == 125.0 and stats["mean_length"] == 125.0
    falls = -100.0 - 0.01 * 49
    caps = -0.01 * 200
    assert stats["return_mean"] == pytest.approx((falls + caps) / 2)
    assert stats["return_std"] == pytest.approx(abs(falls - caps) / 2)
    # flags over the first 100 steps: 25 of 50 (falls), 50 of 100 (caps)
    assert stats["contact_on_rate"] == [pytest.approx(0.5)]
    assert stats["zero_knee_buckle_step"] == 4  # 1 - t / 3 < 0 first at t = 4
    assert stats["zero_hull_ground_step"] == 120 and stats["zero_hull_ground_runs"] == 3
    assert stats["constant_falls"] == {name: 3 for name in dynamics.CONSTANT_ACTIONS}  # 0, 2, 4


def test_target_rule():
    assert dynamics.within_target("fall_share", 0.80, 0.76)
    assert not dynamics.within_target("fall_share", 0.82, 0.76)
    assert dynamics.within_target("mean_length", 590.0, 539.0)
    assert not dynamics.within_target("mean_length", 600.0, 539.0)
    assert dynamics.within_target("contact_on_rate", [0.45, 0.50], [0.47, 0.48])
    assert dynamics.within_target("x", 1.0, None) is None


def test_cli_tiny_run_prints_a_table_and_a_json_line(capsys):
    assert dynamics.main(["--body", "classic_bipedal", "--episodes", "1", "--seeds", "1",
                          "--cap", "60"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert any(line.startswith("fall_within_100") for line in lines)
    last = json.loads(lines[-1])
    assert last["body"] == "classic_bipedal" and last["stats"]["episodes"] == 4
    assert last["original"]["fall_within_100"] == 0.68
