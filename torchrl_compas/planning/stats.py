"""Confidence intervals for control results: a mean over episodes, and a success rate (scipy's)."""

from __future__ import annotations

import statistics
from collections.abc import Sequence

from scipy import stats


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """``(mean, low, high)``: the mean and its Student-t confidence interval at ``level``
    (a single value, or values all equal: an interval of zero width).

    Examples:
        >>> [round(v, 3) for v in mean_ci([1.0, 2.0, 3.0])]
        [2.0, -0.484, 4.484]
    """
    if not values:
        raise ValueError("mean_ci needs at least one value.")
    m = statistics.fmean(values)
    if len(values) < 2:
        return m, m, m
    half = float(stats.t.ppf(0.5 + level / 2, len(values) - 1) * stats.sem(values))
    return m, m - half, m + half


def wilson_ci(successes: int, trials: int, level: float = 0.95) -> tuple[float, float, float]:
    """``(rate, low, high)``: a success rate and its Wilson score interval at ``level``.

    Examples:
        >>> [round(v, 3) for v in wilson_ci(20, 20)]
        [1.0, 0.839, 1.0]
    """
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"wilson_ci needs 0 <= successes <= trials and trials >= 1; got {successes}, {trials}.")
    ci = stats.binomtest(successes, trials).proportion_ci(confidence_level=level, method="wilson")
    return successes / trials, float(ci.low), float(ci.high)
