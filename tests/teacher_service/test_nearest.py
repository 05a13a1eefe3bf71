"""The append-only 1-NN index: exact answers, a logarithmic layout rebuilt identically from its
points, deterministic ties."""

from __future__ import annotations

import numpy as np
import pytest

from teacher_service.teachers.nearest import NearestNeighbourIndex


@pytest.mark.parametrize("ndim,buffer_size,merge_ratio", [(2, 256, 8), (3, 16, 1), (5, 8, 2)])
def test_nearest_neighbour_matches_brute_force(ndim, buffer_size, merge_ratio):
    rng = np.random.default_rng(ndim)
    points = rng.random((3000, ndim))
    index = NearestNeighbourIndex(ndim, buffer_size, merge_ratio)
    for i, p in enumerate(points):
        if i and i % 7 == 0:
            query = rng.random(ndim)
            distances = np.linalg.norm(points[:i] - query, axis=1)
            found, distance = index.nearest(query)
            assert found == int(np.argmin(distances))
            assert distance == pytest.approx(distances.min(), rel=1e-12, abs=1e-15)
        assert index.add(p) == i
    assert len(index) == len(points)
    np.testing.assert_array_equal(index.points, points)


def test_index_layout_stays_logarithmic_and_from_points_rebuilds_it():
    rng = np.random.default_rng(0)
    points = rng.random((20_000, 2))
    index = NearestNeighbourIndex(2, buffer_size=64, merge_ratio=2)
    most_trees = 0
    for p in points:
        index.add(p)
        most_trees = max(most_trees, len(index.tree_ranges))
    ranges = index.tree_ranges
    # Contiguous, oldest largest, covering everything but a partial buffer.
    assert ranges[0][0] == 0 and all(a[1] == b[0] for a, b in zip(ranges, ranges[1:]))
    assert len(points) - ranges[-1][1] < 64
    assert most_trees <= 2 * np.log2(len(points) / 64) + 1
    rebuilt = NearestNeighbourIndex.from_points(points, 2, buffer_size=64, merge_ratio=2)
    assert rebuilt.tree_ranges == ranges
    for query in rng.random((50, 2)):
        assert rebuilt.nearest(query) == index.nearest(query)


def test_nearest_neighbour_ties_go_to_the_most_recent_point():
    index = NearestNeighbourIndex(2, buffer_size=4)
    for p in ([0.0, 0.0], [1.0, 1.0], [0.0, 0.0], [5.0, 5.0]):  # the 4th add turns these into a tree
        index.add(np.array(p))
    index.add(np.array([1.0, 1.0]))  # in the buffer, equal to index 1 in the tree
    assert index.nearest(np.array([1.0, 1.0])) == (4, 0.0)
    index.add(np.array([1.0, 1.0]))
    assert index.nearest(np.array([1.1, 1.0]))[0] == 5


def test_empty_index_refuses_queries():
    with pytest.raises(ValueError):
        NearestNeighbourIndex(2).nearest(np.zeros(2))
