"""ADR's bound arithmetic and crediting: the original code's (default) and the exact reading.

Every float below marked "original" is what TeachMyAgent's own ADR (teachers/algos/adr.py, run
under Python 3.7 and numpy 1.21) gives on the same constructed sequence of tasks and returns.
"""

from __future__ import annotations

import numpy as np
import pytest

from teacher_service.knowledge import ExpertKnowledge
from teacher_service.spaces import BUILTIN_SPACES, TaskSpace
from teacher_service.teachers.adr import ADR

STUMP = BUILTIN_SPACES["stump_tracks"]  # [0, 3] x [0, 6], easy point (0, 6)
HEIGHT = TaskSpace(("h",), (0.0,), (3.0,), easy=(0.0,))
SPACING = TaskSpace(("s",), (0.0,), (6.0,), easy=(6.0,))
LOW, HIGH = 0, 1


def make(space: TaskSpace = STUMP, seed: int = 0, **hp) -> ADR:
    return ADR(space, ExpertKnowledge.build(space, "high", np.random.default_rng(seed)), seed, **hp)


def report(adr: ADR, task, episodic_return: float) -> None:
    adr.episodic_update(np.array(task, dtype=np.float64), episodic_return, episodic_return > 230)


def sizes(adr: ADR) -> list[list[int]]:
    return [[len(side) for side in sides] for sides in adr.buffers]


# ------------------------------------------------------------------ thirty expansions of 0.1 in [0, 3]

def test_thirty_expansions_of_a_tenth_end_below_three_in_float32_and_the_dimension_stays_pinned():
    adr = make(HEIGHT, m=1, delta=0.1, p_b=1.0)
    for _ in range(30):
        report(adr, [adr.upper[0]], 300.0)
    assert adr.upper.dtype == np.float32 and adr.lower[0] == 0.0
    assert float(adr.upper[0]) == 2.9999992847442627  # original; float32 2.9999993, not 3.0
    # not at the space limit (not equal to 3.0): every sample is still pinned, to either bound
    tasks = {adr.sample_task()[0] for _ in range(50)}
    assert tasks == {0.0, 2.9999992847442627}
    # the 31st expansion clips to exactly 3.0: only then does the dimension stop being pinned
    report(adr, [adr.upper[0]], 300.0)
    assert float(adr.upper[0]) == 3.0  # original
    assert all(0.0 < adr.sample_task()[0] < 3.0 for _ in range(50))


def test_sixty_expansions_of_a_tenth_from_six_stop_just_above_zero_as_the_original():
    # float64 steps from the float32 bound, rounded back (numpy 1.x); pure float32 steps would end
    # at 3.4719706e-06 and float64 bounds at 4.6e-15
    adr = make(SPACING, m=1, delta=0.1, p_b=1.0)
    for _ in range(60):
        report(adr, [adr.lower[0]], 300.0)
    assert float(adr.lower[0]) == 3.473460765235359e-06  # original
    report(adr, [adr.lower[0]], 300.0)
    assert float(adr.lower[0]) == 0.0 and float(adr.upper[0]) == 6.0  # original


def test_exact_bounds_reach_three_after_thirty_expansions_and_stop_pinning():
    adr = make(HEIGHT, m=1, delta=0.1, p_b=1.0, original_bounds=False)
    upper_pins = 0
    while adr.upper[0] < 3.0:
        task = adr.sample_task()
        upper_pins += adr.pinned.get(task.tobytes()) == (0, HIGH)
        report(adr, task, 300.0)
    assert upper_pins == 30 and adr.upper[0] == 3.0 and adr.upper.dtype == np.float64
    tasks = [adr.sample_task()[0] for _ in range(50)]
    assert not adr.pinned and all(0.0 < t < 3.0 for t in tasks)


def test_after_forgetting_the_original_keeps_moving_a_nearly_open_dimension_the_exact_reading_does_not():
    original = make(HEIGHT, m=1, delta=0.1, p_b=1.0)
    for _ in range(30):
        report(original, [original.upper[0]], 300.0)
    report(original, [0.0], -100.0)  # a failure pinned at the lower bound raises it
    assert float(original.lower[0]) == 0.10000000149011612 and float(original.upper[0]) == 2.9999992847442627

    exact = make(HEIGHT, m=1, delta=0.1, p_b=1.0, original_bounds=False)
    while exact.upper[0] < 3.0:
        task = exact.sample_task()
        report(exact, task, 300.0)
    moves = exact.bound_moves
    for _ in range(100):  # the student has forgotten everything: no task is pinned, nothing moves
        report(exact, exact.sample_task(), -100.0)
    assert exact.lower[0] == 0.0 and exact.upper[0] == 3.0 and exact.bound_moves == moves


# ------------------------------------------------------------------ a single point feeds every buffer

def test_one_episode_on_the_starting_point_lands_in_both_buffers_of_every_dimension():
    adr = make(m=10, p_b=0.0)  # not even pinned: the point is each dimension's lower and upper bound
    task = adr.sample_task()
    assert task.tolist() == [0.0, 6.0]
    report(adr, task, 300.0)
    assert sizes(adr) == [[1, 1], [1, 1]]  # original


def test_with_m_1_one_episode_on_the_starting_point_moves_all_four_bounds():
    adr = make(m=1)
    report(adr, adr.sample_task(), 300.0)
    assert [float(v) for v in adr.lower] == [0.0, 5.900000095367432]  # original
    assert [float(v) for v in adr.upper] == [0.10000000149011612, 6.0]  # original
    assert adr.bound_moves == 4  # two of the expansions are clipped to the space limits
    assert sizes(adr) == [[0, 0], [0, 0]]


def test_without_pinning_the_bounds_leave_the_starting_point_once_and_then_stay():
    adr = make(m=10, p_b=0.0)
    for _ in range(10):
        report(adr, adr.sample_task(), 300.0)
    lower, upper = [float(v) for v in adr.lower], [float(v) for v in adr.upper]
    assert lower == [0.0, 5.900000095367432] and upper == [0.10000000149011612, 6.0]
    for _ in range(500):  # inside an interval a uniform task never sits on a bound
        report(adr, adr.sample_task(), 300.0)
    assert [float(v) for v in adr.lower] == lower and [float(v) for v in adr.upper] == upper
    assert sizes(adr) == [[0, 0], [0, 0]]


def test_exact_reading_credits_only_the_pinned_side_of_the_starting_point():
    adr = make(m=10, p_b=1.0, original_bounds=False)
    task = adr.sample_task()
    pin = adr.pinned[task.tobytes()]
    report(adr, task, 300.0)
    expected = [[0, 0], [0, 0]]
    expected[pin[0]][pin[1]] = 1
    assert sizes(adr) == expected
    exact = make(m=10, p_b=0.0, original_bounds=False)
    report(exact, exact.sample_task(), 300.0)
    assert sizes(exact) == [[0, 0], [0, 0]]


# ------------------------------------------------------------------ a bound moves after m returns, not before

def test_a_bound_moves_on_its_m_th_return_and_not_before():
    adr = make(m=10)
    for _ in range(10):
        report(adr, [0.0, 6.0], 300.0)
    assert float(adr.upper[0]) == 0.10000000149011612 and float(adr.lower[1]) == 5.900000095367432
    for k in range(1, 11):  # on the height's upper bound only (5.95 is inside the spacing's interval)
        report(adr, [adr.upper[0], 5.95], 300.0)
        if k < 10:
            assert float(adr.upper[0]) == 0.10000000149011612 and sizes(adr) == [[0, k], [0, 0]]
    assert float(adr.upper[0]) == 0.20000000298023224 and sizes(adr) == [[0, 0], [0, 0]]  # original
    for k in range(1, 11):  # failures on the spacing's lower bound shrink it back to the point 6
        report(adr, [0.05, adr.lower[1]], -50.0)
        if k < 10:
            assert float(adr.lower[1]) == 5.900000095367432 and sizes(adr) == [[0, 0], [k, 0]]
    assert float(adr.lower[1]) == 6.0 and sizes(adr) == [[0, 0], [0, 0]]  # original


def test_exact_reading_a_bound_moves_on_its_m_th_pinned_return_and_not_before():
    adr = make(m=10, p_b=1.0, original_bounds=False)
    adr.lower[:], adr.upper[:] = [1.0, 1.0], [2.0, 5.0]  # an interval inside the space on both dimensions
    pins = 0
    while pins < 10:
        task = adr.sample_task()
        pin = adr.pinned.get(task.tobytes())
        pins += pin == (0, HIGH)
        report(adr, task, 300.0 if pin == (0, HIGH) else 90.0)  # 90: between the thresholds
        if pins < 10:
            assert adr.upper[0] == 2.0 and len(adr.buffers[0][HIGH]) == pins
    assert adr.upper[0] == 2.1 and adr.buffers[0][HIGH] == []
    assert adr.lower.tolist() == [1.0, 1.0] and adr.upper[1] == 5.0


# ------------------------------------------------------------------ crediting is decided when the return comes back

@pytest.mark.parametrize("original, upper", [(True, 2.0999999046325684), (False, 2.2)])
def test_a_task_pinned_to_a_bound_that_has_moved_since(original, upper):
    adr = make(m=1, p_b=1.0, original_bounds=original)
    adr.lower[:], adr.upper[:] = [1.0, 1.0], [2.0, 5.0]
    pending = []
    while len(pending) < 2:  # two tasks pinned to the height's upper bound, reported late
        task = adr.sample_task()
        if task[0] == adr.upper[0]:
            pending.append(task)
        else:
            report(adr, task, 90.0)
    for task in pending:
        report(adr, task, 300.0)
    # the original credits the second one to nothing (2.0 is no longer the bound); the exact reading
    # credits it to the bound it was pinned to
    assert float(adr.upper[0]) == upper


# ------------------------------------------------------------------ float32 details

def test_default_tasks_and_bounds_are_float32_values_and_the_state_keeps_them():
    adr = make(seed=3, m=2)
    for i in range(400):
        task = adr.sample_task()
        assert np.array_equal(task.astype(np.float32).astype(np.float64), task) and STUMP.contains(task)
        report(adr, task, 300.0 if i < 300 else -100.0)
    assert adr.bound_moves > 0
    state = adr.state_dict()
    assert state["lower"].dtype == np.float32 and state["upper"].dtype == np.float32 and state["pinned"] == []


def test_a_limit_float32_cannot_hold_is_clipped_to_inside_the_space_and_never_counts_as_reached():
    space = TaskSpace(("x",), (0.7,), (1.0,), easy=(0.8,))  # float32(0.7) = 0.69999999 < 0.7
    adr = make(space, m=1, delta=0.05, p_b=1.0)
    for _ in range(10):
        report(adr, [adr.lower[0]], 300.0)
    # the original stores float32(0.7) = 0.699999988079071, just outside the space; ours is one
    # float32 step up, inside
    assert float(adr.lower[0]) == 0.7000000476837158
    for _ in range(5):  # 0.8 + 5 x 0.05: clipped to 1.0, which float32 holds
        report(adr, [adr.upper[0]], 300.0)
    assert float(adr.upper[0]) == 1.0
    # as in the original, the lower bound never equals 0.7: the dimension is still pinned
    tasks = [adr.sample_task() for _ in range(50)]
    assert {t[0] for t in tasks} == {0.7000000476837158, 1.0} and all(space.contains(t) for t in tasks)
    exact = make(space, m=1, delta=0.05, p_b=1.0, original_bounds=False)
    while exact.lower[0] > 0.7 or exact.upper[0] < 1.0:
        report(exact, exact.sample_task(), 300.0)
    assert all(0.7 < exact.sample_task()[0] < 1.0 for _ in range(50))
