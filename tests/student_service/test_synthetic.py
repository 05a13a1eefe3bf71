"""Behaviour of the synthetic grid-competence student."""

from __future__ import annotations

import math

import numpy as np
import pytest

from student_service.synthetic import (
    MASTERY_COMPETENCE,
    EpisodeResult,
    SyntheticStudent,
    grid_test_set,
)

LOW, HIGH = [0.0, 0.0], [3.0, 6.0]  # Stump Tracks: stump height x spacing
PRACTICE = 15  # with learn_rate 0.1, 14 practices take a cell from 0 past 0.76


def make(**kwargs) -> SyntheticStudent:
    return SyntheticStudent(LOW, HIGH, **kwargs)


def centre(s: SyntheticStudent, cell: tuple[int, ...]) -> np.ndarray:
    return s.cell_centres[np.ravel_multi_index(cell, s.shape)]


def practise(s: SyntheticStudent, cell: tuple[int, ...], n: int = PRACTICE) -> list[EpisodeResult]:
    return [s.episode(centre(s, cell)) for _ in range(n)]


def walk_outward(s: SyntheticStudent) -> int:
    """Practise every feasible cell, in order of Manhattan distance from the easy corner."""
    n = 0
    for cell in sorted(np.ndindex(s.shape), key=sum):
        if s.feasible[cell]:
            practise(s, cell)
            n += PRACTICE
    return n


def test_grid_test_set_matches_benchmark_grid() -> None:
    grid = grid_test_set(LOW, HIGH)
    assert grid.shape == (100, 2)
    assert grid.min(axis=0).tolist() == LOW and grid.max(axis=0).tolist() == HIGH
    assert len({tuple(p) for p in grid}) == 100
    assert grid_test_set([0.0], [1.0], 5).tolist() == [[0.0], [0.25], [0.5], [0.75], [1.0]]
    # Each default test task lands in a different cell of a 10x10 student.
    s = make()
    assert len({s.cell_of(t) for t in grid}) == 100


def test_untouched_student_masters_nothing() -> None:
    s = make()
    assert s.percent_mastered() == 0.0
    assert np.all(s.competence == 0.0)


def test_initial_mastered_share_is_reported() -> None:
    s = make(initial_mastered=lambda c: c[:, 1] < 3.0)  # half the space (spacing < 3) mastered
    assert s.percent_mastered() == pytest.approx(50.0)
    s.episode([2.0, 5.0])
    s.reset_competence()
    assert s.percent_mastered() == pytest.approx(50.0)  # forgetting keeps the innate skills
    mask = np.zeros((10, 10), dtype=bool)
    mask[:3, :] = True
    assert make(initial_mastered=mask).percent_mastered() == pytest.approx(30.0)


def test_practising_easy_cell_masters_it_and_nothing_else() -> None:
    s = make()
    assert s.easy_cell == (0, 0)
    results = practise(s, (0, 0), 40)
    comp = s.competence
    assert comp[0, 0] > 0.95
    assert np.count_nonzero(comp) == 1
    assert s.percent_mastered() == pytest.approx(1.0)
    # Diminishing returns: the gain per practice shrinks as the cell is mastered.
    returns = [r.episodic_return for r in results]
    assert np.mean(returns[:5]) < 0 < 300 < np.mean(returns[-5:])
    assert results[-1].success and results[-1].length == 2000
    assert not results[0].success and results[0].length < 2000


def test_growth_has_diminishing_returns() -> None:
    s = make(learn_rate=0.2)
    levels = [0.0]
    for _ in range(10):
        s.episode(centre(s, (0, 0)))
        levels.append(float(s.competence[0, 0]))
    gains = np.diff(levels)
    assert gains[0] == pytest.approx(0.2)
    assert np.all(gains[1:] < gains[:-1])
    assert levels[-1] == pytest.approx(1.0 - 0.8**10)


def test_custom_easy_point_moves_the_starting_cell() -> None:
    s = make(easy_point=[3.0, 6.0])
    assert s.easy_cell == (9, 9)
    practise(s, (0, 0))
    assert s.competence[0, 0] == 0.0
    practise(s, (9, 9))
    assert s.competence[9, 9] > MASTERY_COMPETENCE


def test_neighbour_of_mastered_cell_learns_far_cell_does_not() -> None:
    s = make()
    practise(s, (0, 0))
    practise(s, (1, 0))  # axis neighbour: learns
    practise(s, (5, 5))  # far away: unreachable
    practise(s, (1, 1))  # diagonal of the easy cell, but (1, 0) is now mastered: learns
    comp = s.competence
    assert comp[1, 0] > MASTERY_COMPETENCE
    assert comp[1, 1] > MASTERY_COMPETENCE
    assert comp[5, 5] == 0.0


def test_neighbour_rule_axis_vs_diagonal() -> None:
    axis, diag = make(), make(neighbour_rule="diagonal")
    for s in (axis, diag):
        practise(s, (0, 0))
        practise(s, (1, 1))
    assert axis.competence[1, 1] == 0.0
    assert diag.competence[1, 1] > MASTERY_COMPETENCE


def test_learning_needs_neighbour_above_mastery_level() -> None:
    s = make()
    practise(s, (0, 0), 5)  # partly learnt, below 0.76
    assert 0.0 < s.competence[0, 0] < MASTERY_COMPETENCE
    practise(s, (0, 1))
    assert s.competence[0, 1] == 0.0


def test_unfeasible_cells_never_grow() -> None:
    s = make(unfeasible=lambda c: c[:, 0] > 0.9, neighbour_rule="diagonal")
    walk_outward(s)
    for cell in [(3, 0), (3, 5), (4, 4), (9, 9)]:
        practise(s, cell, 50)
    comp = s.competence
    assert np.all(comp[3:, :] == 0.0)
    assert np.all(comp[:3, :] > MASTERY_COMPETENCE)  # neighbours (2, *) are mastered
    for r in practise(s, (3, 3), 3):
        assert r.episodic_return < 0  # still scored at competence 0


def test_unfeasible_easy_cell_is_rejected() -> None:
    with pytest.raises(ValueError, match="easy cell"):
        make(unfeasible=lambda c: c[:, 0] < 1.0)


def test_outward_walk_beats_random_tasks_on_mostly_unfeasible_space() -> None:
    unfeasible = lambda c: c[:, 0] > 0.9  # only stump heights below 0.9 (30% of the space) feasible
    walker = make(unfeasible=unfeasible)
    budget = walk_outward(walker)
    assert walker.percent_mastered() == pytest.approx(30.0)
    rng = np.random.default_rng(1)
    scores = []
    for seed in range(3):
        rand = make(unfeasible=unfeasible, seed=seed)
        for _ in range(budget):
            rand.episode(rng.uniform(LOW, HIGH))
        scores.append(rand.percent_mastered())
    assert max(scores) < 10.0


def test_outward_walk_masters_whole_open_space() -> None:
    s = make()
    walk_outward(s)
    assert s.percent_mastered() == pytest.approx(100.0)


def test_returns_stay_in_range_and_success_matches_threshold() -> None:
    s = make(noise_std=200.0, initial_mastered=lambda c: c[:, 1] > 4.0)
    rng = np.random.default_rng(0)
    for _ in range(500):
        r = s.episode(rng.uniform([-1.0, -1.0], [4.0, 7.0]))
        assert -150.0 <= r.episodic_return <= 350.0
        assert r.success == (r.episodic_return > 230.0)
        assert isinstance(r.length, int) and 50 <= r.length <= 2000


def test_out_of_bounds_tasks_are_clipped() -> None:
    s = make()
    assert s.cell_of([-5.0, -5.0]) == (0, 0)
    assert s.cell_of([99.0, 6.0]) == (9, 9)
    practise(s, (0, 0))
    assert s.expected_return([-1.0, -1.0]) > 230.0


def test_same_seed_same_returns() -> None:
    tasks = np.random.default_rng(3).uniform(LOW, HIGH, size=(200, 2))
    tasks[:50] = [0.1, 0.1]
    runs = []
    for _ in range(2):
        s = make(seed=7)
        runs.append([s.episode(t) for t in tasks])
    assert runs[0] == runs[1]
    other = make(seed=8)
    assert [other.episode(t) for t in tasks] != runs[0]


def test_state_round_trip_continues_identically() -> None:
    tasks = np.random.default_rng(5).uniform(LOW, HIGH, size=(120, 2))
    tasks[:40:2] = [0.0, 0.0]
    a = make(seed=11)
    for t in tasks[:60]:
        a.episode(t)
    state = a.state_dict()
    b = make(seed=999)
    b.load_state_dict(state)
    assert b.n_episodes == 60 and np.array_equal(b.competence, a.competence)
    assert [a.episode(t) for t in tasks[60:]] == [b.episode(t) for t in tasks[60:]]
    # The saved state is a snapshot, not a view.
    a.reset_competence()
    assert np.count_nonzero(state["competence"]) > 0


def test_reset_competence_forgets() -> None:
    s = make()
    practise(s, (0, 0))
    assert s.percent_mastered() > 0
    s.reset_competence()
    assert s.percent_mastered() == 0.0 and np.all(s.competence == 0.0)


@pytest.mark.parametrize("dims", [1, 3, 6])
def test_other_dimensionalities(dims: int) -> None:
    s = SyntheticStudent([0.0] * dims, [1.0] * dims, cells_per_dim=4)
    assert s.competence.shape == (4,) * dims
    practise(s, (0,) * dims)
    practise(s, (1,) + (0,) * (dims - 1))
    assert s.percent_mastered(grid_test_set([0.0] * dims, [1.0] * dims, 4)) == pytest.approx(100.0 * 2 / 4**dims)


@pytest.mark.parametrize(
    "task, message",
    [([1.0], "vector of 2"), ([1.0, 2.0, 3.0], "vector of 2"), ([math.nan, 1.0], "finite"),
     ([1.0, math.inf], "finite"), ([[1.0, 2.0]], "vector of 2")],
)
def test_bad_tasks_raise(task, message) -> None:
    s = make()
    with pytest.raises(ValueError, match=message):
        s.episode(task)


@pytest.mark.parametrize(
    "kwargs",
    [dict(low=[0.0, 1.0], high=[1.0, 1.0]), dict(low=[0.0], high=[1.0, 2.0]), dict(low=[], high=[]),
     dict(learn_rate=0.0), dict(learn_rate=1.5), dict(noise_std=-1.0), dict(neighbour_rule="hex"),
     dict(cells_per_dim=0), dict(unfeasible=np.zeros((3, 3), dtype=bool)), dict(mastery_level=1.0)],
)
def test_bad_construction_raises(kwargs) -> None:
    args = dict(low=LOW, high=HIGH) | kwargs
    with pytest.raises(ValueError):
        SyntheticStudent(args.pop("low"), args.pop("high"), **args)


def test_bad_state_and_test_set_raise() -> None:
    s = make()
    with pytest.raises(ValueError, match="shape"):
        s.load_state_dict({"competence": np.zeros((3, 3)), "rng_state": s.state_dict()["rng_state"]})
    with pytest.raises(ValueError, match="test_tasks"):
        s.percent_mastered(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="finite"):
        s.percent_mastered([[math.nan, 0.0]])
