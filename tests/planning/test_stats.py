from __future__ import annotations

import math

import pytest

from torchrl_compas.planning.stats import mean_ci, wilson_ci

Z95 = 1.959963984540054  # the normal's 97.5% quantile
T95_DF2 = 0.95 / math.sqrt(2 * 0.975 * 0.025)  # Student t's 97.5% quantile, 2 degrees of freedom (closed form)
T90_DF4 = 2.1318467863266495  # Student t's 95% quantile, 4 degrees of freedom (tables: 2.132)


def _wilson_by_hand(k: int, n: int, z: float) -> tuple[float, float]:
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def test_mean_ci_is_the_student_t_interval():
    m, lo, hi = mean_ci([1.0, 2.0, 3.0])  # mean 2, sample std 1
    half = T95_DF2 / math.sqrt(3)
    assert (m, lo, hi) == pytest.approx((2.0, 2.0 - half, 2.0 + half), abs=1e-12)
    values = [0.5, 1.5, -1.0, 2.0, 3.0]  # mean 1.2, sample variance 2.325
    m, lo, hi = mean_ci(values, level=0.9)
    half = T90_DF4 * math.sqrt(2.325 / 5)
    assert (m, lo, hi) == pytest.approx((1.2, 1.2 - half, 1.2 + half), abs=1e-12)


def test_mean_ci_of_one_value_or_equal_values_has_zero_width():
    assert mean_ci([0.25]) == (0.25, 0.25, 0.25)
    assert mean_ci([-1.5, -1.5, -1.5]) == (-1.5, -1.5, -1.5)
    with pytest.raises(ValueError, match="mean_ci needs at least one value"):
        mean_ci([])


@pytest.mark.parametrize(("k", "n"), [(7, 10), (3, 7), (0, 10), (10, 10), (20, 20), (0, 1), (1, 1)])
def test_wilson_ci_matches_the_score_interval_by_hand(k, n):
    rate, lo, hi = wilson_ci(k, n)
    assert rate == k / n
    assert (lo, hi) == pytest.approx(_wilson_by_hand(k, n, Z95), abs=1e-12)
    assert 0.0 <= lo <= rate <= hi <= 1.0


def test_wilson_ci_known_values_and_edges():
    # 7 of 10 at 95%: the textbook [0.397, 0.892]
    assert [round(v, 3) for v in wilson_ci(7, 10)] == [0.7, 0.397, 0.892]
    # no success: the interval starts at 0; all successes: it ends at 1
    assert wilson_ci(0, 10)[1] == 0.0 and wilson_ci(10, 10)[2] == pytest.approx(1.0, abs=1e-12)
    # a wider level gives a wider interval
    assert wilson_ci(7, 10, level=0.99)[1] < wilson_ci(7, 10)[1] < wilson_ci(7, 10, level=0.5)[1]


@pytest.mark.parametrize(("k", "n"), [(1, 0), (-1, 5), (6, 5)])
def test_wilson_ci_refuses_impossible_counts(k, n):
    with pytest.raises(ValueError, match=rf"0 <= successes <= trials and trials >= 1; got {k}, {n}"):
        wilson_ci(k, n)
