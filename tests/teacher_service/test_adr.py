"""ADR on constructed situations with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_service.knowledge import ExpertKnowledge
from teacher_service.spaces import BUILTIN_SPACES, TaskSpace
from teacher_service.state import pack_state, unpack_state
from teacher_service.teachers import HyperparameterError
from teacher_service.teachers.adr import ADR

SPACE = BUILTIN_SPACES["stump_tracks"]


def make(level="high", seed=0, scale=False, **hp) -> ADR:
    knowledge = ExpertKnowledge.build(SPACE, level, np.random.default_rng(seed), scale)
    return ADR(SPACE, knowledge, seed, **hp)


def pinned_dim_side(adr: ADR, task: np.ndarray):
    return adr.pinned.get(task.tobytes())


def test_starts_on_the_easy_point_at_high_expert_knowledge():
    adr = make("high")
    assert adr.lower.tolist() == [0.0, 6.0] and adr.upper.tolist() == [0.0, 6.0]
    for _ in range(20):
        assert adr.sample_task().tolist() == [0.0, 6.0]


def test_starts_on_a_seeded_random_point_at_low_expert_knowledge():
    a, b, c = make("low", seed=1), make("low", seed=1), make("low", seed=2)
    assert np.array_equal(a.lower, b.lower) and not np.array_equal(a.lower, c.lower)
    assert SPACE.contains(a.lower)


def test_an_upper_bound_expands_after_m_boundary_returns_at_or_above_t_high():
    # the exact reading: only the pinned (dimension, side) is credited (test_adr_bounds.py has the default's)
    adr = make("high", m=10, delta=0.1, p_b=1.0, original_bounds=False)
    moves = []
    while adr.upper[0] == 0.0:
        task = adr.sample_task()
        pin = pinned_dim_side(adr, task)
        adr.episodic_update(task, 180.0, True)  # exactly t_H: expands
        moves.append(pin)
    # the height's upper bound moved after its 10th upper-boundary episode, by delta
    assert moves.count((0, 1)) == 10
    assert adr.upper[0] == pytest.approx(0.1)
    assert adr.lower[0] == 0.0  # the lower bound already sits on the space limit


@pytest.mark.parametrize("original", [True, False])
def test_a_bound_shrinks_on_low_returns_but_never_past_the_opposite_bound(original):
    adr = make("high", m=2, delta=0.5, p_b=1.0, original_bounds=original)
    adr.upper[0] = 1.0  # as if it had grown
    for _ in range(200):
        task = adr.sample_task()
        adr.episodic_update(task, -10.0, False)  # <= t_L: shrink
        assert adr.lower[0] <= adr.upper[0]
    # both sides shrank towards each other until the interval collapsed inside [0, 1]
    assert adr.lower[0] == pytest.approx(adr.upper[0]) and 0.0 <= adr.lower[0] <= 1.0
    assert adr.bound_moves > 2
    assert adr.lower[1] == pytest.approx(6.0) and adr.upper[1] == pytest.approx(6.0)


@pytest.mark.parametrize("original", [True, False])
def test_returns_between_the_thresholds_leave_bounds_unchanged(original):
    adr = make("high", m=3, p_b=1.0, original_bounds=original)
    for _ in range(100):
        task = adr.sample_task()
        adr.episodic_update(task, 90.0, False)
    assert adr.lower.tolist() == [0.0, 6.0] and adr.upper.tolist() == [0.0, 6.0]
    assert all(len(side) < 3 for sides in adr.buffers for side in sides)


def test_without_boundary_sampling_nothing_is_buffered():
    # the exact reading; by default a single point is at both bounds, pinned or not (test_adr_bounds.py)
    adr = make("high", p_b=0.0, original_bounds=False)
    for _ in range(50):
        task = adr.sample_task()
        adr.episodic_update(task, 300.0, True)
    assert adr.bound_moves == 0 and not adr.pinned


def test_reward_scaling_scales_the_thresholds_too():
    adr = make("high", scale=True)
    assert adr.t_high == pytest.approx((180 + 150) / 500)
    assert adr.t_low == pytest.approx(150 / 500)


@pytest.mark.parametrize("original", [True, False])
def test_expansion_is_clipped_to_the_space(original):
    space = TaskSpace(("x",), (0.0,), (1.0,), easy=(0.95,))
    adr = ADR(space, ExpertKnowledge.build(space, "high", np.random.default_rng(0)), 0, m=1, delta=0.2, p_b=1.0,
              original_bounds=original)
    for _ in range(50):
        task = adr.sample_task()
        adr.episodic_update(task, 300.0, True)
    assert adr.upper[0] == 1.0 and adr.lower[0] == 0.0
    # both bounds at the limits: no more pinning
    tasks = [adr.sample_task()[0] for _ in range(20)]
    assert not adr.pinned and all(0.0 < t < 1.0 for t in tasks)


@pytest.mark.parametrize("original", [True, False])
def test_state_round_trip_continues_bit_for_bit(original):
    a = make("low", seed=5, m=3, original_bounds=original)
    for i in range(300):
        task = a.sample_task()
        a.episodic_update(task, 250.0 if task[0] < 1 else 0.0, True)
    b = make("low", seed=5, m=3, original_bounds=original)
    b.load_state_dict(unpack_state(pack_state(a.state_dict())))
    for _ in range(200):
        ta, tb = a.sample_task(), b.sample_task()
        assert np.array_equal(ta, tb)
        a.episodic_update(ta, float(ta[1] * 40), True)
        b.episodic_update(tb, float(tb[1] * 40), True)
    assert np.array_equal(a.lower, b.lower) and np.array_equal(a.upper, b.upper)
    assert pack_state(a.state_dict()) == pack_state(b.state_dict())


def test_non_exploratory_samples_stay_in_bounds_and_do_not_touch_state():
    adr = make("high")
    adr.upper[:] = [1.0, 6.0]
    adr.lower[:] = [0.0, 5.0]
    before = pack_state(adr.state_dict())
    samples = np.array([adr.non_exploratory_sample(np.random.default_rng(i)) for i in range(100)])
    assert pack_state(adr.state_dict()) == before
    assert (samples >= adr.lower).all() and (samples <= adr.upper).all()


@pytest.mark.parametrize("hp, fragment", [({"p_b": 1.5}, "range"), ({"m": 0}, "range"), ({"m": 2.5}, "integer"),
                                          ({"t_L": 200.0}, "must not exceed"), ({"speed": 1}, "unknown"),
                                          ({"original_bounds": 1}, "bool")])
def test_bad_hyperparameters_are_errors(hp, fragment):
    with pytest.raises(HyperparameterError, match=fragment):
        make(**hp)
