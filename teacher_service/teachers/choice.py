"""Drawing an index in proportion to weights: how RIAC picks a region and the GMM teachers a Gaussian.

:func:`proportional_choice` treats negative weights as 0 and falls back to a uniform index when no
weight is positive; it draws only from the generator it is given.
"""

from __future__ import annotations

import numpy as np


def proportional_choice(weights: np.ndarray, rng: np.random.Generator) -> int:
    """An index drawn with probability proportional to ``max(0, weights)``; uniform if they sum to 0."""
    w = np.maximum(np.asarray(weights, dtype=np.float64), 0.0)
    cdf = np.cumsum(w)
    if not cdf[-1] > 0.0:  # also catches NaN
        return int(rng.integers(len(w)))
    # side="right" never lands on a zero-weight entry.
    return int(min(np.searchsorted(cdf, rng.random() * cdf[-1], side="right"), len(w) - 1))
