"""Covar-GMM: batch time dimension, learning progress from cov(t, return), sampling, state."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from teacher_service.knowledge import ExpertKnowledge
from teacher_service.spaces import BUILTIN_SPACES, TaskSpace
from teacher_service.state import pack_state, state_digest, unpack_state
from teacher_service.teachers import HyperparameterError, make_teacher
from teacher_service.testing import drive as run
from teacher_service.testing import improving_return as synthetic_return
from teacher_service.teachers.gmm import GMMFit, fit_gmm_by_aic
from teacher_service.teachers.covar_gmm import CovarGMM

STUMPS = BUILTIN_SPACES["stump_tracks"]
UNIT = TaskSpace(names=("x", "y"), low=(0.0, 0.0), high=(1.0, 1.0))


def build(space=STUMPS, level="none", seed=7, **hp) -> CovarGMM:
    knowledge = ExpertKnowledge.build(space, level, np.random.default_rng(123))
    hp.setdefault("fit_lag", 0)  # these tests check the original timing: a batch's fit is used at once
    return make_teacher("covar_gmm", space, knowledge, seed, hp)




def hand_made_fit(cov_time_return: list[float]) -> tuple[GMMFit, np.ndarray]:
    """Tiny Gaussians over (x, y, t, return) at distinct places, with the given cov(t, return)."""
    k = len(cov_time_return)
    centres = np.array([[0.2 + 0.6 * i / max(1, k - 1), 0.5] for i in range(k)])
    means = np.column_stack([centres, np.full(k, 0.5), np.full(k, 10.0)])
    covariances = np.stack([np.diag([1e-6, 1e-6, 1.0, 10.0]) for _ in range(k)])
    covariances[:, 2, 3] = covariances[:, 3, 2] = cov_time_return
    return GMMFit(np.full(k, 1.0 / k), means, covariances, 0.0), centres


def nearest_centre(samples: np.ndarray, centres: np.ndarray) -> np.ndarray:
    return np.argmin(np.linalg.norm(samples[:, None, :] - centres[None], axis=2), axis=1)


# --- hyperparameters ----------------------------------------------------------------------------


def test_defaults_are_table_2_values():
    knowledge = ExpertKnowledge.build(STUMPS, "none", np.random.default_rng(0))
    assert make_teacher("covar_gmm", STUMPS, knowledge, 0).hp == {
        "n": 150, "max_k": 15, "r_p": 0.1, "absolute_lp": False, "fit_lag": 50}


@pytest.mark.parametrize("bad", [{"r_p": 2.0}, {"max_k": 1}, {"max_k": 101}, {"n": 1.5}, {"n": 0},
                                 {"max_k": 20, "n": 15}, {"absolute_lp": 1}, {"fit_rate": 10}])
def test_invalid_hyperparameters_are_rejected(bad):
    with pytest.raises(HyperparameterError):
        build(**bad)


def test_runs_at_every_level():
    assert {level.value for level in CovarGMM.levels} == {"none", "low", "high"}


# --- rows and learning progress -----------------------------------------------------------------


def test_rows_carry_the_position_inside_the_batch_and_the_return():
    teacher = build(n=20, max_k=3)
    run(teacher, 12)
    batch = np.array(teacher._batch)
    assert batch.shape == (12, 4)
    np.testing.assert_array_equal(batch[:, 2], np.arange(12) / 20)
    run(teacher, 8, start=12)
    assert teacher.n_fits == 1 and teacher._batch == []
    run(teacher, 3, start=20)
    np.testing.assert_array_equal(np.array(teacher._batch)[:, 2], [0.0, 0.05, 0.1])  # time restarts


def test_learning_progress_is_the_positive_part_of_cov_time_return():
    fit, _ = hand_made_fit([-2.0, 0.0, 1.0, 3.0])
    np.testing.assert_array_equal(CovarGMM.learning_progress(fit, 2, absolute=False), [0.0, 0.0, 1.0, 3.0])
    np.testing.assert_array_equal(CovarGMM.learning_progress(fit, 2, absolute=True), [2.0, 0.0, 1.0, 3.0])


@pytest.mark.parametrize("absolute,expected", [(False, [0.0, 0.25, 0.75]), (True, [1 / 3, 1 / 6, 1 / 2])])
def test_gaussians_are_chosen_proportionally_to_max0_or_abs_of_cov(absolute, expected):
    teacher = build(space=UNIT, absolute_lp=absolute)
    fit, centres = hand_made_fit([-2.0, 1.0, 3.0])
    teacher._set_fit(fit)
    rng = np.random.default_rng(0)
    samples = np.array([teacher.non_exploratory_sample(rng) for _ in range(6000)])
    shares = np.bincount(nearest_centre(samples, centres), minlength=3) / len(samples)
    np.testing.assert_allclose(shares, expected, atol=0.025)
    assert np.abs(samples - centres[nearest_centre(samples, centres)]).max() < 0.01  # t, return dropped


def test_no_positive_progress_chooses_gaussians_uniformly():
    teacher = build(space=UNIT)
    fit, centres = hand_made_fit([-1.0, -3.0])
    teacher._set_fit(fit)
    rng = np.random.default_rng(1)
    samples = np.array([teacher.non_exploratory_sample(rng) for _ in range(2000)])
    assert np.mean(nearest_centre(samples, centres) == 0) == pytest.approx(0.5, abs=0.05)


def test_progress_concentrates_where_returns_rise_over_the_batch():
    rng = np.random.default_rng(1)
    n = 150
    t = np.arange(n) / n
    x = rng.random((n, 2))
    returns = np.where(x[:, 0] < 0.5, 100.0 * t, 20.0) + rng.normal(0.0, 1.0, n)
    fit = fit_gmm_by_aic(np.column_stack([x, t, returns]), 15, seed=1)
    lp = CovarGMM.learning_progress(fit, 2, absolute=False)
    assert lp.sum() > 0
    assert lp[fit.means[:, 0] >= 0.5].sum() / lp.sum() < 0.05


def test_r_p_exploration_is_uniform_even_at_high_knowledge():
    teacher = build(space=STUMPS, level="high", r_p=1.0)
    teacher._set_fit(hand_made_fit([1.0, 1.0])[0])
    samples = np.array([teacher.sample_task() for _ in range(2000)])
    assert samples[:, 0].mean() == pytest.approx(1.5, abs=0.1)
    assert samples[:, 1].mean() == pytest.approx(3.0, abs=0.2)


# --- schedule, bootstrap, bounds ----------------------------------------------------------------


def test_bootstrap_is_uniform_without_and_initial_gaussian_with_high_knowledge():
    teacher = build(level="low")
    uniform = np.array([teacher.sample_task() for _ in range(400)])
    assert uniform[:, 0].std() == pytest.approx(3 / np.sqrt(12), rel=0.15)
    teacher = build(level="high")
    easy = np.array([teacher.sample_task() for _ in range(400)])
    assert easy[:, 0].mean() < 0.3 and easy[:, 1].mean() > 5.7
    run(teacher, 150)
    assert teacher.gmm is not None and not teacher.describe()["bootstrapping"]


@pytest.mark.parametrize("space_name,level", [("stump_tracks", "none"), ("stump_tracks_mostly_unfeasible", "high")])
def test_every_sampled_task_is_inside_the_bounds(space_name, level):
    space = BUILTIN_SPACES[space_name]
    teacher = build(space=space, level=level, n=50, max_k=5, r_p=0.2)
    tasks = run(teacher, 300)
    rng = np.random.default_rng(0)
    tasks += [teacher.non_exploratory_sample(rng) for _ in range(200)]
    assert all(space.contains(t) for t in tasks)
    assert teacher.n_fits == 6


# --- reproducibility and state ------------------------------------------------------------------


def test_same_seed_gives_the_same_first_500_tasks():
    a, b = run(build(seed=3), 500), run(build(seed=3), 500)
    np.testing.assert_array_equal(np.array(a), np.array(b))
    assert not np.array_equal(np.array(a), np.array(run(build(seed=4), 500)))


def test_state_round_trip_mid_run_continues_bit_for_bit():
    original = build(level="high", seed=9, n=100, max_k=8)
    run(original, 250)  # two fits and half a batch
    state = original.state_dict()
    restored = build(level="high", seed=9, n=100, max_k=8)
    restored.load_state_dict(unpack_state(pack_state(state)))
    assert state_digest(restored.state_dict()) == state_digest(state)
    np.testing.assert_array_equal(np.array(run(original, 200, start=250)), np.array(run(restored, 200, start=250)))
    assert state_digest(restored.state_dict()) == state_digest(original.state_dict())
    assert restored.n_fits == 4


def test_non_exploratory_sample_leaves_the_state_unchanged():
    teacher = build(n=50, max_k=4)
    rng = np.random.default_rng(0)
    for episodes in (0, 70):
        run(teacher, episodes)
        before = state_digest(teacher.state_dict())
        samples = [teacher.non_exploratory_sample(rng) for _ in range(100)]
        assert state_digest(teacher.state_dict()) == before
        assert all(STUMPS.contains(s) for s in samples)


def test_describe_gives_plain_mixture_book_keeping():
    teacher = build(n=50, max_k=4)
    assert teacher.describe()["gmm"] is None
    run(teacher, 50)
    info = teacher.describe()
    msgpack.packb(info, strict_types=True)
    gmm = info["gmm"]
    k = gmm["k"]
    covariances = np.array(gmm["covariances"])
    assert covariances.shape == (k, 4, 4) and len(gmm["weights"]) == len(gmm["means"]) == k
    assert gmm["cov_time_return"] == covariances[:, 2, 3].tolist()
    assert gmm["lp"] == [max(0.0, c) for c in gmm["cov_time_return"]]
    assert info["dims"] == ["stump_height", "obstacle_spacing", "time", "return"]
