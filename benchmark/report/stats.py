"""Numbers over seed populations: summary statistics and Welch's t-test.

This module owns the arithmetic only; it knows nothing of runs or reports, so any part of the
benchmark (the proxy benchmark included) can share it.

* :func:`describe` gives ``n``, ``mean``, ``std`` and ``se`` of a population.  ``std`` is the
  *sample* standard deviation (``ddof=1``, the usual estimate from seeds, as in the paper's tables);
  ``se = std / sqrt(n)`` is the standard error of the mean.  Both are ``None`` for a single value,
  where they are undefined (a lone seed has no spread; reporting 0 would claim certainty).
* :func:`welch_p` is the two-sided p-value of Welch's t-test
  (``scipy.stats.ttest_ind(a, b, equal_var=False)``), ``None`` where it is undefined: fewer than two
  values in either population, or both populations constant and equal.  Two constant populations
  with different values give ``p = 0.0`` (scipy's answer: they are perfectly separated).
* :func:`welch_p_from_stats` is the same test from means, standard deviations and sizes
  (``scipy.stats.ttest_ind_from_stats``), for published numbers whose raw seeds are unknown.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Sequence

import numpy as np

ALPHA = 0.05
"""Significance level of every test in the reports (the paper's p < 0.05)."""

DDOF = 1
"""Delta degrees of freedom of every standard deviation: the sample standard deviation."""


@dataclass(frozen=True)
class Described:
    """Summary of one population of seeds."""

    n: int
    mean: float | None
    std: float | None
    se: float | None

    def as_dict(self) -> dict[str, float | int | None]:
        return {"n": self.n, "mean": self.mean, "std": self.std, "se": self.se}


def describe(values: Sequence[float]) -> Described:
    """``n``, mean, sample std (ddof=1) and standard error of ``values`` (std/se ``None`` when n < 2)."""
    data = np.asarray(list(values), dtype=float)
    n = int(data.size)
    if n == 0:
        return Described(0, None, None, None)
    mean = float(np.mean(data))
    if n < 2:
        return Described(n, mean, None, None)
    std = float(np.std(data, ddof=DDOF))
    return Described(n, mean, std, std / math.sqrt(n))


def welch_p(a: Sequence[float], b: Sequence[float]) -> float | None:
    """Two-sided p-value of Welch's t-test between ``a`` and ``b``, or ``None`` when undefined."""
    a, b = list(a), list(b)
    if len(a) < 2 or len(b) < 2:
        return None
    from scipy.stats import ttest_ind

    with warnings.catch_warnings():  # constant populations: scipy warns, its answer stands
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(ttest_ind(a, b, equal_var=False).pvalue)
    return None if math.isnan(p) else p


def welch_p_from_stats(mean_a: float, std_a: float, n_a: int, mean_b: float, std_b: float, n_b: int) -> float | None:
    """Welch's two-sided p-value from summary statistics (sample stds), ``None`` when undefined."""
    if n_a < 2 or n_b < 2 or std_a is None or std_b is None:
        return None
    if std_a == 0 and std_b == 0:
        return None if mean_a == mean_b else 0.0
    from scipy.stats import ttest_ind_from_stats

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        p = float(ttest_ind_from_stats(mean_a, std_a, n_a, mean_b, std_b, n_b, equal_var=False).pvalue)
    return None if math.isnan(p) else p


def significant(p: float | None, alpha: float = ALPHA) -> bool:
    """Whether a p-value is below ``alpha`` (an undefined p-value never is)."""
    return p is not None and p < alpha
