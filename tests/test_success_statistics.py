"""The evaluation's statistics against scipy and a published paired table."""

from __future__ import annotations

import math

import pytest
from scipy.stats import binomtest

from vhgrasp.evaluation.statistics import (
    fewest_significant_discordant, mcnemar_exact_p, paired_comparison, smallest_resolvable_difference,
    wilson_interval,
)


def paired(both, only_a, only_b, neither):
    a = [True] * both + [True] * only_a + [False] * only_b + [False] * neither
    b = [True] * both + [False] * only_a + [True] * only_b + [False] * neither
    return a, b


def wilson_by_formula(k, n, z=1.959963984540054):
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return centre - half, centre + half


@pytest.mark.parametrize("k, n", [(0, 5), (5, 5), (57, 60), (1100, 1200), (3, 10)])
def test_wilson_interval_is_scipys_and_the_score_formula(k, n):
    interval = binomtest(k, n).proportion_ci(method="wilson")
    low, high = wilson_interval(k, n)
    assert (low, high) == pytest.approx((interval.low, interval.high))
    assert (low, high) == pytest.approx(wilson_by_formula(k, n), abs=1e-12)
    assert low <= k / n <= high


def test_wilson_interval_keeps_width_where_the_normal_one_collapses():
    low, high = wilson_interval(60, 60)
    assert high == pytest.approx(1.0) and 0.93 < low < 0.95
    assert wilson_interval(0, 0) != wilson_interval(0, 0)  # NaN: no trials, no interval
    with pytest.raises(ValueError, match="0..5"):
        wilson_interval(6, 5)


def test_paired_comparison_matches_newcombes_published_interval():
    """Fagerland, Lydersen and Laake, Statistical Analysis of Contingency Tables, ch. 8: complete
    response before and after consolidation therapy (Cavo et al. 2012), 59 / 6 / 16 / 80:
    difference -0.0621, Newcombe's square-and-add interval -0.1186 to -0.0046, McNemar's exact
    conditional p 0.052."""
    comparison = paired_comparison(*paired(59, 6, 16, 80))
    assert (comparison.pairs, comparison.only_a, comparison.only_b) == (161, 6, 16)
    assert comparison.difference == pytest.approx(-0.0621, abs=5e-5)
    assert comparison.low == pytest.approx(-0.1186, abs=5e-5)
    assert comparison.high == pytest.approx(-0.0046, abs=5e-5)
    assert comparison.p_value == pytest.approx(binomtest(6, 22, 0.5).pvalue) == pytest.approx(0.0525, abs=5e-4)
    assert not comparison.resolved


def test_paired_comparison_close_to_wald_for_a_large_table():
    """Agresti's presidential approval table (794 / 150 / 86 / 570): difference 0.04, Wald
    interval 0.019 to 0.061; the score interval lies within a point of it."""
    comparison = paired_comparison(*paired(794, 150, 86, 570))
    assert comparison.difference == pytest.approx(0.04)
    assert comparison.low == pytest.approx(0.019, abs=0.004) and comparison.high == pytest.approx(0.061, abs=0.004)
    assert comparison.resolved and comparison.p_value < 1e-4


def test_identical_outcomes_have_no_difference_and_p_one():
    comparison = paired_comparison(*paired(50, 0, 0, 10))
    assert comparison.difference == 0 and comparison.p_value == 1.0
    assert comparison.low < 0 < comparison.high  # 60 pairs cannot exclude a small difference
    with pytest.raises(ValueError, match="one length"):
        paired_comparison([True], [True, False])


def test_the_smallest_resolvable_difference():
    assert fewest_significant_discordant() == 6  # 2 * 0.5**6 = 0.031; 2 * 0.5**5 = 0.0625
    assert mcnemar_exact_p(6, 0) < 0.05 <= mcnemar_exact_p(5, 0)
    assert smallest_resolvable_difference(1200) == pytest.approx(0.005)
    assert smallest_resolvable_difference(60) == pytest.approx(0.1)
    assert math.isnan(smallest_resolvable_difference(5))
