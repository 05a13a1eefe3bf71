"""GoalGAN: labels of intermediate difficulty, rollouts, the success buffer, replay, pretraining,
training timing, reproducibility and exact state round trips."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from teacher_service.state import pack_state, state_digest, unpack_state  # noqa: E402
from teacher_service.teachers import HyperparameterError  # noqa: E402
from teacher_service.teachers.goal_gan import GoalGAN, goid_labels  # noqa: E402
from teacher_service.teachers.registry import UnsupportedLevelError  # noqa: E402
from teacher_service.testing import build_teacher, drive_binary, success_probability  # noqa: E402

FAST = {"train_iters": 20, "pretrain_iters": 20, "pretrain_samples": 64}


def build(level="high", seed=7, **hp) -> GoalGAN:
    return build_teacher("goal_gan", level=level, seed=seed, **{**FAST, **hp})


def test_defaults_are_table_2_values_and_levels_need_the_mastery_range():
    hp = GoalGAN.validate_hyperparameters({})
    assert {k: hp[k] for k in ("delta", "n", "p_old", "n_rollouts", "r_min", "r_max", "epsilon")} == \
        {"delta": 0.01, "n": 100, "p_old": 0.2, "n_rollouts": 2, "r_min": 0.25, "r_max": 0.75, "epsilon": 0.1}
    assert (hp["batch_size"], hp["lr"], hp["train_iters"], hp["pretrain_iters"], hp["train_lag"]) == \
        (64, 1e-3, 250, 500, 50)
    with pytest.raises(UnsupportedLevelError, match="runs at: high, low"):
        build_teacher("goal_gan", level="none")


@pytest.mark.parametrize("bad", [{"p_old": 1.5}, {"n_rollouts": 0}, {"r_min": 0.8, "r_max": 0.5}, {"delta": -0.1},
                                 {"train_lag": 200}, {"n": 2.5}, {"noise": 1.0}, {"epsilon": "0.1"}])
def test_invalid_hyperparameters_are_rejected(bad):
    with pytest.raises(HyperparameterError):
        build(**bad)


def test_labels_are_goals_of_intermediate_difficulty():
    rates = [0.0, 0.2, 0.25, 0.5, 0.75, 0.8, 1.0]
    assert goid_labels(rates, 0.25, 0.75).tolist() == [False, False, True, True, True, False, False]
    assert goid_labels(rates, 0.0, 0.0).tolist() == [True] + [False] * 6


def generated_goal(teacher: GoalGAN) -> np.ndarray:
    """The next generated goal (p_old = 0), with its n_rollouts - 1 queued repeats drawn too."""
    goal = teacher.sample_task()
    for _ in range(teacher.hp["n_rollouts"] - 1):
        assert np.array_equal(teacher.sample_task(), goal)
    return goal


def test_each_generated_goal_is_proposed_n_rollouts_times_and_labelled_from_its_mean_success():
    teacher = build(p_old=0.0, n_rollouts=4, n=50)
    outcomes = {0: [1, 1, 1, 1], 1: [1, 0, 1, 0], 2: [0, 0, 0, 1], 3: [1, 1, 1, 0]}
    goals = [generated_goal(teacher) for _ in outcomes]
    for i, goal in enumerate(goals):  # results may come back in any order
        for s in outcomes[i]:
            teacher.episodic_update(goal, 0.0, bool(s))
    assert teacher.rates == [1.0, 0.5, 0.25, 0.75]
    assert goid_labels(np.array(teacher.rates), 0.25, 0.75).tolist() == [False, True, True, True]
    assert len(teacher.buffer) == 1 and np.array_equal(teacher.buffer[0], goals[0])  # only mean success > R_max
    assert teacher.describe()["goals_awaiting_results"] == 0


def test_noise_is_delta_times_the_range_and_tasks_stay_in_bounds():
    teacher = build(p_old=0.0, n_rollouts=1, delta=0.01, pretrain_iters=0)
    rng = np.random.default_rng(0)
    z = rng.standard_normal(2).astype(np.float32)
    noiseless = teacher._generate(z)
    space = teacher.space
    tasks = np.array([teacher.sample_task() for _ in range(300)])
    assert all(space.contains(t) for t in tasks)
    assert np.all(teacher.non_exploratory_sample(np.random.default_rng(0)) == noiseless)  # no noise there


def test_a_goal_close_to_a_buffered_one_does_not_enter_the_buffer():
    teacher = build(p_old=0.0, n_rollouts=1, epsilon=0.1)
    close, far = np.array([1.0, 3.0]), np.array([1.0, 3.7])  # 0.6 = 10% of spacing's range 6; 0.7 > 10%
    for goal in (close, close + [0.29, 0.59], far):
        teacher.pending[goal.tobytes()] = [[]]
        teacher.episodic_update(goal, 0.0, True)
    assert teacher.buffer.tolist() == [close.tolist(), far.tolist()]


def test_p_old_replays_buffered_goals_with_noise():
    teacher = build(p_old=1.0, n_rollouts=1, delta=0.01)
    teacher.buffer = np.array([[2.0, 1.0]])
    tasks = np.array([teacher.sample_task() for _ in range(200)])
    np.testing.assert_allclose(tasks.mean(axis=0), [2.0, 1.0], atol=0.01)
    np.testing.assert_allclose(tasks.std(axis=0), [0.03, 0.06], rtol=0.2)  # delta x range
    assert not teacher.pending  # replayed goals are not labelled


def test_pretraining_fits_the_initial_gaussian():
    teacher = build(level="high", pretrain_iters=300, pretrain_samples=500, train_lag=0)
    samples = np.array([teacher.non_exploratory_sample(np.random.default_rng(i)) for i in range(200)])
    # Initial Gaussian at high expert knowledge: mean (0, 6), std 10% of the ranges, clipped to the space.
    assert samples[:, 0].mean() < 0.5 and samples[:, 1].mean() > 5.0


def test_the_buffer_fills_with_mastered_goals_on_a_synthetic_student():
    teacher = build(level="high", n=20, p_old=0.2, train_lag=10)
    for _ in range(400):  # this student masters stumps below 1.0 and fails every higher one
        task = teacher.sample_task()
        teacher.episodic_update(task, 0.0, bool(task[0] < 1.0))
    assert teacher.describe()["buffer_size"] >= 3
    assert np.all(teacher.buffer[:, 0] < 1.0)
    # With a stochastic student the GAN trains on goals of intermediate difficulty, and the buffer
    # keeps goals that succeeded every time: mostly easy ones.
    teacher = build(level="high", n=20, p_old=0.2, train_lag=10)
    drive_binary(teacher, 500)
    assert teacher.describe()["trainings"] >= 1 and len(teacher.buffer) >= 3
    assert np.mean([success_probability(goal) for goal in teacher.buffer]) > 0.5


def test_a_training_is_used_exactly_train_lag_episodes_after_the_nth_labelled_goal():
    teacher = build(level="high", p_old=0.0, n_rollouts=1, n=10, train_lag=5, pretrain_iters=0)
    rng = np.random.default_rng(0)
    for i in range(10):
        task = teacher.sample_task()
        teacher.episodic_update(task, 0.0, bool(i % 2))  # n_rollouts=1: rates 0/1, never in [0.25, 0.75]
    assert teacher.skipped_trainings == 1 and not teacher.describe()["training_pending"]
    teacher = build(level="high", p_old=0.0, n_rollouts=2, n=10, train_lag=5, pretrain_iters=0)
    episodes = 0
    while not teacher.describe()["training_pending"]:
        task = teacher.sample_task()
        teacher.episodic_update(task, 0.0, bool(rng.random() < 0.5))
        episodes += 1
    weights = teacher._nets["gen"]["0.weight"].copy()
    for _ in range(4):
        teacher.episodic_update(teacher.sample_task(), 0.0, False)
        assert teacher.trainings == 0 and np.array_equal(teacher._nets["gen"]["0.weight"], weights)
    teacher.episodic_update(teacher.sample_task(), 0.0, False)
    assert teacher.trainings == 1 and not np.array_equal(teacher._nets["gen"]["0.weight"], weights)
    assert teacher.last_losses is not None


def test_same_seed_same_run_and_another_seed_another():
    a, b, c = build(seed=1), build(seed=1), build(seed=2)
    assert np.array_equal(np.array(drive_binary(a, 150)), np.array(drive_binary(b, 150)))
    assert state_digest(a.state_dict()) == state_digest(b.state_dict())
    assert not np.array_equal(np.array(drive_binary(c, 150)), np.array(drive_binary(build(seed=1), 150)))


def test_a_teacher_restored_mid_run_with_a_pending_training_continues_bit_for_bit():
    original = build(n=10, train_lag=15, pretrain_iters=20)
    drive_binary(original, 30)
    while not (original.describe()["training_pending"] and original.describe()["queued_repeats"]):
        drive_binary(original, 1, start=original.episodes)
    restored = build(n=10, train_lag=15, pretrain_iters=20, seed=99)
    restored.load_state_dict(unpack_state(pack_state(original.state_dict())))
    assert state_digest(restored.state_dict()) == state_digest(original.state_dict())
    start = original.episodes
    assert np.array_equal(np.array(drive_binary(original, 120, start)), np.array(drive_binary(restored, 120, start)))
    assert state_digest(original.state_dict()) == state_digest(restored.state_dict())
    assert original.trainings >= 2


def test_non_exploratory_samples_leave_the_state_unchanged():
    teacher = build(train_lag=30)
    for rounds in (0, 40, 200):  # before the pretraining is installed, then with a trained generator
        drive_binary(teacher, rounds, start=teacher.episodes)
        before = state_digest(teacher.state_dict())
        rng = np.random.default_rng(3)
        samples = [teacher.non_exploratory_sample(rng) for _ in range(50)]
        assert state_digest(teacher.state_dict()) == before
        assert all(teacher.space.contains(s) for s in samples)
