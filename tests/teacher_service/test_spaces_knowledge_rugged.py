"""Task spaces, expert-knowledge levels, reward scaling, the rugged transform, state packing."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_service.knowledge import ExpertKnowledge, KnowledgeLevel
from teacher_service.rugged import RuggedTransform
from teacher_service.spaces import BUILTIN_SPACES, TaskSpace, TaskSpaceError, resolve_space
from teacher_service.state import pack_state, rng_from_state, state_digest, unpack_state


def test_builtin_stump_tracks_spaces_have_the_benchmark_bounds():
    assert BUILTIN_SPACES["stump_tracks"].low == (0.0, 0.0) and BUILTIN_SPACES["stump_tracks"].high == (3.0, 6.0)
    assert BUILTIN_SPACES["stump_tracks_mostly_unfeasible"].high == (9.0, 6.0)
    assert BUILTIN_SPACES["stump_tracks_mostly_trivial"].low == (-3.0, 0.0)
    for name, space in BUILTIN_SPACES.items():
        if name.startswith("stump_tracks"):
            assert space.names == ("stump_height", "obstacle_spacing")
            assert space.easy == (0.0, 6.0) and space.reward_range == (-150.0, 350.0)


def test_builtin_parkour_spaces_have_the_paper_boxes_and_no_easy_point():
    medium, easy, hard = (BUILTIN_SPACES[n] for n in ("parkour", "parkour_easy", "parkour_hard"))
    assert medium.names == ("cppn_input_0", "cppn_input_1", "cppn_input_2", "creepers_height", "creepers_spacing",
                            "water_level")
    assert medium.low == (-0.35, 0.6, -0.1, 0.0, 0.0, 0.0) and medium.high == (0.05, 1.0, 0.3, 4.0, 5.0, 1.0)
    assert easy.low[:3] == (-0.25, 0.8, 0.0) and easy.high[:3] == (-0.05, 1.0, 0.2)
    assert hard.low[:3] == (-1.0,) * 3 and hard.high[:3] == (1.0,) * 3
    for space in (medium, easy, hard):
        assert space.easy is None and space.reward_range == (-150.0, 360.0) and space.names == medium.names


def test_user_defined_spaces_round_trip_and_are_validated():
    spec = {"name": "mine", "dims": [{"name": "a", "low": -1, "high": 1}], "reward_range": [0, 10]}
    space = resolve_space(spec)
    assert resolve_space(space.to_spec()) == space
    for bad, fragment in [({"dims": [{"name": "a", "low": 1, "high": 1}]}, "low < high"),
                          ({"dims": [{"name": "a", "low": 0, "high": 1}, {"name": "a", "low": 0, "high": 1}]}, "unique"),
                          ({"dims": [{"name": "9a", "low": 0, "high": 1}]}, "invalid dimension name"),
                          ({"dims": [{"name": "a", "low": 0, "high": 1}], "easy": [2]}, "must lie"),
                          ({"dims": [{"name": "a", "low": 0, "high": "1"}]}, "must be a number"),
                          ({"dims": [], "x": 1}, "unknown task space fields")]:
        with pytest.raises(TaskSpaceError, match=fragment):
            resolve_space(bad)
    with pytest.raises(TaskSpaceError, match="built-in spaces"):
        resolve_space("nope")


def test_expert_knowledge_levels_follow_the_benchmark_definitions():
    space = BUILTIN_SPACES["stump_tracks"]
    high = ExpertKnowledge.build(space, "high", np.random.default_rng(0))
    assert high.initial.mean.tolist() == [0.0, 6.0] and high.initial.std.tolist() == pytest.approx([0.3, 0.6])
    assert high.target.mean.tolist() == [1.5, 3.0] and high.target.std.tolist() == [0.75, 1.5]
    assert high.has_reward_mastery_range
    low = ExpertKnowledge.build(space, KnowledgeLevel.LOW, np.random.default_rng(0))
    none = ExpertKnowledge.build(space, "none", np.random.default_rng(0))
    assert low.has_reward_mastery_range and not none.has_reward_mastery_range
    assert np.array_equal(low.initial.mean, none.initial.mean)  # the same seeded random mean
    assert space.contains(low.initial.mean) and low.initial.mean.tolist() != [0.0, 6.0]
    with pytest.raises(ValueError, match="unknown expert-knowledge level"):
        ExpertKnowledge.build(space, "medium", np.random.default_rng(0))


def test_reward_scaling_maps_the_env_range_to_unit_interval():
    knowledge = ExpertKnowledge.build(BUILTIN_SPACES["stump_tracks"], "low", np.random.default_rng(0), True)
    assert knowledge.reward_scale(-150.0) == 0.0 and knowledge.reward_scale(350.0) == 1.0
    assert knowledge.reward_scale(230.0) == pytest.approx(0.76)
    plain = ExpertKnowledge.build(BUILTIN_SPACES["stump_tracks"], "low", np.random.default_rng(0))
    assert plain.reward_scale(123.0) == 123.0
    unscalable = TaskSpace(("x",), (0.0,), (1.0,))
    with pytest.raises(ValueError, match="reward_range"):
        ExpertKnowledge.build(unscalable, "low", np.random.default_rng(0), True)


def test_rugged_transform_shuffles_four_intervals_per_dimension():
    space = BUILTIN_SPACES["stump_tracks"]
    t = RuggedTransform(space, seed=3)
    assert all(sorted(p) == [0, 1, 2, 3] for p in t.permutation)
    assert not all((p == np.arange(4)).all() for p in t.permutation)
    rng = np.random.default_rng(0)
    tasks = space.uniform(rng)[None, :] * 0 + np.array([space.uniform(rng) for _ in range(500)])
    mapped = np.array([t(x) for x in tasks])
    assert all(space.contains(m) for m in mapped)
    width = space.range_array / 4
    for x, m in zip(tasks, mapped):
        src = np.minimum((x / width).astype(int), 3)
        dst = np.minimum((m / width).astype(int), 3)
        assert (dst == t.permutation[np.arange(2), src]).all()  # moved to the shuffled interval
        assert np.allclose(x - src * width, m - dst * width)  # same offset inside it
        assert np.allclose(t.inverse(m), x)
    assert np.array_equal(RuggedTransform(space, 3).permutation, t.permutation)


def test_state_packing_is_lossless_for_arrays_big_ints_and_rng_states():
    rng = np.random.default_rng(9)
    rng.random(3)
    state = {"rng": rng.bit_generator.state, "a": np.arange(6, dtype=np.float32).reshape(2, 3), "t": (1, 2.5),
             "nested": [{"x": np.int64(3)}, None, b"raw"]}
    back = unpack_state(pack_state(state))
    assert back["a"].dtype == np.float32 and np.array_equal(back["a"], state["a"])
    assert back["t"] == (1, 2.5) and back["nested"][0]["x"] == 3 and back["nested"][2] == b"raw"
    assert rng_from_state(back["rng"]).random() == rng.random()
    assert state_digest(state) == state_digest(back)
