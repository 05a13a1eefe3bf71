"""proportional_choice: frequencies in proportion to the weights, never a zero-weight index, uniform
when no weight is positive."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_service.teachers.choice import proportional_choice


def test_proportional_choice_frequencies_and_zero_weights():
    rng = np.random.default_rng(0)
    picks = np.bincount([proportional_choice(np.array([0.0, 1.0, 3.0]), rng) for _ in range(8000)], minlength=3)
    assert picks[0] == 0
    assert picks[2] / picks.sum() == pytest.approx(0.75, abs=0.02)
    uniform = np.bincount([proportional_choice(np.zeros(4), rng) for _ in range(8000)], minlength=4)
    assert uniform.min() > 1800


@pytest.mark.parametrize("weights", [[-1.0, -2.0, 0.0], [np.nan, 1.0, 2.0], [0.0, 0.0]])
def test_no_positive_total_falls_back_to_a_uniform_index(weights):
    rng = np.random.default_rng(1)
    picks = np.bincount([proportional_choice(np.array(weights), rng) for _ in range(3000)], minlength=len(weights))
    assert picks.min() > 3000 / len(weights) * 0.85


def test_negative_weights_count_as_zero():
    rng = np.random.default_rng(2)
    picks = {proportional_choice(np.array([-5.0, 2.0, -1.0, 0.0]), rng) for _ in range(500)}
    assert picks == {1}
