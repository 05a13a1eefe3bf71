"""RIAC: region ALP, splits of maximal ALP difference, bounded windows, the discard fallback, sampling."""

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
from teacher_service.teachers.riac import RIAC, window_alp

STUMPS = BUILTIN_SPACES["stump_tracks"]
UNIT = TaskSpace(names=("x", "y"), low=(0.0, 0.0), high=(1.0, 1.0))


def build(space=STUMPS, level="none", seed=7, **hp) -> RIAC:
    knowledge = ExpertKnowledge.build(space, level, np.random.default_rng(123))
    return make_teacher("riac", space, knowledge, seed, hp)




def feed_left_rising_right_flat(teacher: RIAC, episodes: int, rng: np.random.Generator) -> None:
    """Tasks alternate between x < 0.5 (return = episode number) and x >= 0.5 (return 5)."""
    for i in range(episodes):
        x = rng.uniform(0.0, 0.5) if i % 2 == 0 else rng.uniform(0.5, 1.0)
        teacher.episodic_update(np.array([x, rng.random()]), float(i) if x < 0.5 else 5.0, False)


# --- hyperparameters ----------------------------------------------------------------------------


def test_defaults_are_table_2_values():
    assert build().hp == {"max_s": 150, "n": 75, "min_d": 0.1, "min_points": 3}


@pytest.mark.parametrize("bad", [{"min_d": 0.6}, {"min_d": -0.1}, {"max_s": 2}, {"n": 0}, {"n": 2.5},
                                 {"max_s": 10, "min_points": 6}, {"alp_window": 5}, {"max_s": True}])
def test_invalid_hyperparameters_are_rejected(bad):
    with pytest.raises(HyperparameterError):
        build(**bad)


def test_runs_at_every_level():
    assert {level.value for level in RIAC.levels} == {"none", "low", "high"}


# --- ALP of a window ----------------------------------------------------------------------------


def test_window_alp_is_the_absolute_difference_of_the_halves_means():
    assert window_alp(np.array([1.0, 2.0, 3.0, 4.0])) == 2.0
    assert window_alp(np.array([4.0, 3.0, 2.0, 1.0])) == 2.0
    assert window_alp(np.array([1.0, 2.0, 6.0])) == 4.5  # older half [1, 2], newer [6]
    assert window_alp(np.array([7.0, 7.0, 7.0, 7.0])) == 0.0
    assert window_alp(np.array([1.0, 9.0])) == 0.0  # too few values
    assert window_alp(np.array([])) == 0.0


def test_regions_on_the_path_get_each_episode_and_their_alp():
    teacher = build(space=UNIT)
    for i, r in enumerate([1.0, 2.0, 3.0, 4.0]):
        teacher.episodic_update(np.array([0.1 * i, 0.5]), r, False)
    root = teacher.describe()["regions"][0]
    assert root["n_points"] == 4 and root["alp"] == 2.0 and root["leaf"]


# --- splitting ----------------------------------------------------------------------------------


def test_split_separates_the_half_with_rising_returns():
    teacher = build(space=UNIT, seed=3)
    feed_left_rising_right_flat(teacher, 150, np.random.default_rng(0))
    assert teacher.n_splits == 0
    feed_left_rising_right_flat(teacher, 1, np.random.default_rng(1))  # the 151st value: the root splits
    info = teacher.describe()
    assert info["n_splits"] == 1 and info["n_regions"] == 3
    root, left, right = info["regions"]
    assert root["split"]["dim"] == "x"
    threshold = root["split"]["value"]
    assert threshold == pytest.approx(0.5, abs=0.05)
    assert left["high"] == [threshold, 1.0] and right["low"] == [threshold, 0.0]
    assert left["low"] == [0.0, 0.0] and right["high"] == [1.0, 1.0]
    assert left["n_points"] + right["n_points"] == 151
    assert left["alp"] > 50 and right["alp"] < left["alp"] / 5


@pytest.mark.parametrize("seed", [0, 1, 2, 3, 4])
def test_best_split_threshold_is_near_the_change_for_many_draws(seed):
    teacher = build(space=UNIT, seed=seed)
    rng = np.random.default_rng(seed)
    tasks = rng.random((151, 2))
    returns = np.where(tasks[:, 0] < 0.5, np.arange(151.0), 5.0)
    dim, threshold = teacher.best_split(UNIT.low_array, UNIT.high_array, tasks, returns)
    assert dim == 0 and abs(threshold - 0.5) < 0.05


def test_children_partition_the_parent_and_later_episodes_follow_the_split():
    teacher = build(space=UNIT, seed=3)
    feed_left_rising_right_flat(teacher, 151, np.random.default_rng(0))
    root = teacher.regions[0]
    left, right = (teacher.regions[i] for i in root.children)
    assert all(t[root.split_dim] < root.split_value for t in left.tasks)
    assert all(t[root.split_dim] >= root.split_value for t in right.tasks)
    n_left = len(left.returns)
    teacher.episodic_update(np.array([0.01, 0.5]), 1.0, False)
    assert len(left.returns) == n_left + 1 and teacher.leaf_of(np.array([0.99, 0.5])) == root.children[1]


def test_split_children_respect_min_d_and_min_points():
    teacher = build(space=STUMPS, n=100, min_d=0.2, min_points=20)
    run(teacher, 3000)
    assert teacher.n_splits > 0
    for region in teacher.regions:
        width = region.high - region.low
        assert np.all(width >= 0.2 * STUMPS.range_array - 1e-12)
    # Children start with >= min_points values; windows never shrink below that afterwards.
    assert min(len(r.returns) for r in teacher.regions[1:]) >= 20


def test_windows_are_bounded_deques_of_max_s_plus_one():
    teacher = build(max_s=40)
    run(teacher, 1500)
    sizes = [len(r.returns) for r in teacher.regions]
    assert max(sizes) <= 41 and len(teacher.regions[0].returns) == 41
    assert all(len(r.tasks) == len(r.returns) for r in teacher.regions)
    # The root's window holds the latest 41 episodes, oldest first.
    last = [synthetic_return(t, 1459 + i) for i, t in enumerate(list(teacher.regions[0].tasks))]
    assert list(teacher.regions[0].returns) == last


@pytest.mark.parametrize("max_s,kept", [(150, 151 - 37), (20, 21 - 5)])
def test_without_a_valid_split_the_oldest_quarter_is_dropped(max_s, kept):
    teacher = build(space=UNIT, max_s=max_s, min_d=0.5)  # a valid split needs a threshold exactly in the middle
    for i in range(max_s + 1):
        teacher.episodic_update(np.array([(i % 10) / 10, 0.5]), float(i), False)
    root = teacher.regions[0]
    assert teacher.n_splits == 0 and teacher.n_discards == 1
    assert list(root.returns) == [float(i) for i in range(max_s + 1 - kept, max_s + 1)]
    assert root.alp == window_alp(np.array(list(root.returns)))


def test_too_few_points_on_either_side_is_no_valid_split():
    teacher = build(space=UNIT, max_s=20, min_points=10)
    for i in range(21):  # all tasks in one corner: any split leaves one side nearly empty
        teacher.episodic_update(np.array([0.001 * i, 0.001 * i]), float(i % 3), False)
    assert teacher.n_splits == 0 and teacher.n_discards == 1


# --- sampling -----------------------------------------------------------------------------------


def test_non_exploratory_sampling_follows_the_regions_alp():
    teacher = build(space=UNIT, seed=3)
    feed_left_rising_right_flat(teacher, 151, np.random.default_rng(0))
    alps = np.array([r.alp for r in teacher.regions])
    share_right = [max(0.0, min(r.high[0], 1.0) - max(r.low[0], 0.5)) / (r.high[0] - r.low[0])
                   for r in teacher.regions]
    expected = float(np.dot(alps, share_right) / alps.sum())
    rng = np.random.default_rng(5)
    samples = np.array([teacher.non_exploratory_sample(rng) for _ in range(6000)])
    assert np.mean(samples[:, 0] >= 0.5) == pytest.approx(expected, abs=0.02)


def test_sampling_mixes_regions_uniform_and_mutated_worst_tasks():
    teacher = build(space=UNIT, seed=4)
    for i in range(100):  # one region; the worst return at (0.5, 0.5), the other tasks along y = 0.9
        task = np.array([0.5, 0.5]) if i == 40 else np.array([(i % 10) / 10 + 0.05, 0.9])
        teacher.episodic_update(task, -50.0 if i == 40 else float(i), False)
    samples = np.array([teacher.sample_task() for _ in range(5000)])
    near_worst = np.mean(np.linalg.norm(samples - [0.5, 0.5], axis=1) < 0.3)
    # 10%: the worst task + N(0, 0.1^2 I), inside radius 0.3 with probability 1 - exp(-4.5);
    # 90% (20% uniform, 70% uniform in the only region): uniform, inside the disc with its area.
    expected = 0.1 * (1 - np.exp(-4.5)) + 0.9 * np.pi * 0.3**2
    assert near_worst == pytest.approx(expected, abs=0.02)
    assert all(UNIT.contains(s) for s in samples)


def test_before_any_episode_every_sample_is_uniform():
    teacher = build(space=UNIT)
    samples = np.array([teacher.sample_task() for _ in range(2000)])
    assert samples.mean(axis=0) == pytest.approx([0.5, 0.5], abs=0.03)
    assert teacher.episodes == 0


@pytest.mark.parametrize("space_name", ["stump_tracks", "stump_tracks_mostly_trivial"])
def test_every_sampled_task_is_inside_the_bounds(space_name):
    space = BUILTIN_SPACES[space_name]
    teacher = build(space=space, max_s=50)
    tasks = run(teacher, 1500)
    rng = np.random.default_rng(0)
    tasks += [teacher.non_exploratory_sample(rng) for _ in range(300)]
    assert teacher.n_splits > 3
    assert all(space.contains(t) for t in tasks)


# --- reproducibility and state ------------------------------------------------------------------


def test_same_seed_gives_the_same_first_500_tasks():
    a, b = run(build(seed=3), 500), run(build(seed=3), 500)
    np.testing.assert_array_equal(np.array(a), np.array(b))
    assert not np.array_equal(np.array(a), np.array(run(build(seed=4), 500)))


def test_state_round_trip_mid_run_continues_bit_for_bit():
    original = build(level="high", seed=9, max_s=60)
    run(original, 700)
    assert original.n_splits >= 2
    state = original.state_dict()
    restored = build(level="high", seed=9, max_s=60)
    restored.load_state_dict(unpack_state(pack_state(state)))
    assert state_digest(restored.state_dict()) == state_digest(state)
    np.testing.assert_array_equal(np.array(run(original, 500, start=700)), np.array(run(restored, 500, start=700)))
    assert state_digest(restored.state_dict()) == state_digest(original.state_dict())
    assert restored.describe() == original.describe()


def test_non_exploratory_sample_leaves_the_state_unchanged():
    teacher = build(max_s=50)
    rng = np.random.default_rng(0)
    for episodes in (0, 400):
        run(teacher, episodes)
        before = state_digest(teacher.state_dict())
        samples = [teacher.non_exploratory_sample(rng) for _ in range(200)]
        assert state_digest(teacher.state_dict()) == before
        assert all(STUMPS.contains(s) for s in samples)


def test_describe_gives_plain_regions_and_alp():
    teacher = build(max_s=50)
    run(teacher, 400)
    info = teacher.describe()
    msgpack.packb(info, strict_types=True)
    assert info["n_regions"] == len(info["regions"]) == 1 + 2 * info["n_splits"]
    assert info["n_leaves"] == info["n_splits"] + 1
    for region in info["regions"]:
        assert len(region["low"]) == len(region["high"]) == 2 and region["alp"] >= 0.0
        assert (region["split"] is None) == region["leaf"]
