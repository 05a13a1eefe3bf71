"""The synthetic Stump Tracks student: a :class:`SyntheticStudent` that stands in for a walker.

Owns the Stump Tracks instance of the grid-competence student: the original space ``[0, 3] x [0, 6]``
(stump height, obstacle spacing, ``STUMP_LOW`` / ``STUMP_HIGH``), the easy corner ``(0, 6)``
(``STUMP_EASY``: low stumps, far apart) where competence starts to spread, and the unfeasible cells
(tall stumps packed close together: ``h / 3 - s / 6 > 0.4``, 16 of the 100).
``stump_tracks_student(seed, **overrides)`` builds it; overrides go to :class:`SyntheticStudent`.
The synthetic worker trains it against a daemon, and the proxy benchmark's challenge students
are built on it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from protocol.benchmark import STUMP_TRACKS

from .synthetic import SyntheticStudent

STUMP_LOW, STUMP_HIGH, STUMP_EASY = STUMP_TRACKS.low, STUMP_TRACKS.high, STUMP_TRACKS.easy


def stump_tracks_unfeasible(centres: np.ndarray) -> np.ndarray:
    """Cells of tall stumps packed close together: no walker gets through them."""
    return centres[:, 0] / 3.0 - centres[:, 1] / 6.0 > 0.4


def stump_tracks_student(seed: int, **overrides: Any) -> SyntheticStudent:
    """The demo's proxy of a walker on Stump Tracks: tall stumps packed close together are unfeasible."""
    kwargs: dict[str, Any] = dict(seed=seed, easy_point=STUMP_EASY, unfeasible=stump_tracks_unfeasible)
    kwargs.update(overrides)
    return SyntheticStudent(STUMP_LOW, STUMP_HIGH, **kwargs)


__all__ = ["STUMP_EASY", "STUMP_HIGH", "STUMP_LOW", "stump_tracks_student", "stump_tracks_unfeasible"]
