"""SAC and PPO learn a cheap task where success is certain (PointGoalEnv), with a fixed seed."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from student_service.testing import POINT_GOAL_SPACE, PointGoalEnv  # noqa: E402
from student_service.train import Trainer, TrainConfig, evaluate, make_student  # noqa: E402
from teacher_service.local import LocalTeacher  # noqa: E402

GOALS = [{"goal": g} for g in (-1.0, -0.6, 0.6, 1.0)]
FAST = {
    "sac": {"hidden_sizes": [64, 64], "batch_size": 64, "train_every": 1, "random_steps": 300,
            "learning_starts": 300},
    "ppo": {"hidden_sizes": [64, 64], "rollout_steps": 256, "batch_size": 64, "epochs": 10},
}
STEPS = {"sac": 1500, "ppo": 6000}


@pytest.mark.parametrize("algo", ["sac", "ppo"])
def test_student_learns_to_reach_goals(algo, tmp_path):
    env = PointGoalEnv()
    student = make_student(algo, env.observation_space, env.action_space, seed=0, device="cpu",
                           hyperparameters=FAST[algo])
    before, _ = evaluate(student.act_deterministic, PointGoalEnv, GOALS, seed=0)
    teacher = LocalTeacher("random", POINT_GOAL_SPACE, "low", seed=0)
    summary = Trainer(student, teacher, PointGoalEnv, tmp_path, TrainConfig(steps=STEPS[algo], eval_every=0, progress=False,
                                                                            mastery_threshold=-6.0),
                      test_tasks=GOALS).run()
    after, lengths = evaluate(student.act_deterministic, PointGoalEnv, GOALS, seed=0)
    # An untrained policy drifts (about -10 to -30 per goal); reaching the goal directly scores
    # about -3.4 for |goal| = 1 and about -1 for |goal| = 0.6.
    assert after.mean() > before.mean() + 5.0, (before, after)
    assert np.all(after > -5.0), after
    assert np.all(lengths < 30), lengths  # every goal reached before the time limit
    assert summary["percent_mastered"] == 100.0
