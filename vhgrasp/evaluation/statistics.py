"""Success rates as evidence: intervals, paired comparisons and what a run can resolve.

An evaluation counts successes over trials. Three questions are asked of such counts, each
answered with scipy's tests rather than a formula of our own where one exists:

* How sure is one rate? `wilson_interval`: the 95% Wilson score interval
  (``scipy.stats.binomtest(...).proportion_ci(method="wilson")``), which keeps its coverage near
  0 and 1 where the normal (Wald) interval collapses to a point: at 60 of 60 the Wald interval
  is [100%, 100%], Wilson's [94%, 100%].
* Is A better than B on the same observations? `paired_comparison`: the trials are paired
  (the same object pose, view and judge for both), so only the discordant pairs carry the
  difference. McNemar's exact test is the two-sided binomial test of the discordant pairs
  against 1/2 (``scipy.stats.binomtest``); the interval of the difference is Newcombe's hybrid
  score interval for paired proportions (Newcombe 1998, method 10), built from the two
  marginal Wilson intervals and the pairs' correlation.
* How small a difference can this run see? `smallest_resolvable_difference`: the fewest
  discordant pairs, all one way, that McNemar's exact test calls significant (6 at 5%),
  over the number of pairs.

Plain numpy and scipy: no evaluation types, so reports, benchmarks and notebooks share it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

CONFIDENCE = 0.95
ALPHA = 1.0 - CONFIDENCE


def wilson_interval(successes: int, trials: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """The Wilson score interval of `successes` of `trials`; (NaN, NaN) for no trials."""
    from scipy.stats import binomtest

    successes, trials = int(successes), int(trials)
    if trials == 0:
        return float("nan"), float("nan")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must lie in 0..{trials}, got {successes}")
    interval = binomtest(successes, trials).proportion_ci(confidence_level=confidence, method="wilson")
    return float(interval.low), float(interval.high)


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """McNemar's exact two-sided p-value from the discordant pairs (1 when there are none)."""
    from scipy.stats import binomtest

    discordant = int(only_a) + int(only_b)
    if discordant == 0:
        return 1.0
    return float(binomtest(int(only_a), discordant, 0.5).pvalue)


@dataclass(frozen=True)
class PairedComparison:
    """A against B on the same trials: the 2 x 2 table of their outcomes and its tests.

    `difference` is rate A - rate B; [`low`, `high`] its Newcombe interval; `p_value` McNemar's
    exact test of A = B."""

    pairs: int
    both: int
    only_a: int
    only_b: int
    neither: int
    rate_a: float
    rate_b: float
    difference: float
    low: float
    high: float
    p_value: float

    @property
    def resolved(self) -> bool:
        """Whether the difference is beyond chance at the interval's confidence."""
        return self.p_value < ALPHA


def paired_comparison(a: Sequence[bool], b: Sequence[bool], confidence: float = CONFIDENCE) -> PairedComparison:
    """A's successes against B's on the same trials (`a[i]` and `b[i]`: trial i)."""
    a, b = np.asarray(a, bool), np.asarray(b, bool)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired outcomes need two sequences of one length, got {a.shape} and {b.shape}")
    n = len(a)
    both, only_a = int(np.sum(a & b)), int(np.sum(a & ~b))
    only_b, neither = int(np.sum(~a & b)), int(np.sum(~a & ~b))
    if n == 0:
        nan = float("nan")
        return PairedComparison(0, 0, 0, 0, 0, nan, nan, nan, nan, nan, 1.0)
    rate_a, rate_b = (both + only_a) / n, (both + only_b) / n
    low_a, high_a = wilson_interval(both + only_a, n, confidence)
    low_b, high_b = wilson_interval(both + only_b, n, confidence)
    # The correlation of the pairs (phi of the 2 x 2 table), 0 where a margin is empty; a positive
    # one is shrunk by N/2 (Newcombe's correction), which keeps the interval from being too narrow.
    margins = (both + only_a) * (only_b + neither) * (both + only_b) * (only_a + neither)
    cross = both * neither - only_a * only_b
    corrected = max(cross - n / 2, 0.0) if cross > 0 else cross
    phi = corrected / math.sqrt(margins) if margins > 0 else 0.0
    difference = rate_a - rate_b
    low = difference - math.sqrt(max(0.0, (rate_a - low_a) ** 2 - 2 * phi * (rate_a - low_a) * (high_b - rate_b)
                                     + (high_b - rate_b) ** 2))
    high = difference + math.sqrt(max(0.0, (rate_b - low_b) ** 2 - 2 * phi * (rate_b - low_b) * (high_a - rate_a)
                                      + (high_a - rate_a) ** 2))
    return PairedComparison(pairs=n, both=both, only_a=only_a, only_b=only_b, neither=neither, rate_a=rate_a,
                            rate_b=rate_b, difference=difference, low=max(-1.0, low), high=min(1.0, high),
                            p_value=mcnemar_exact_p(only_a, only_b))


def fewest_significant_discordant(alpha: float = ALPHA) -> int:
    """The fewest discordant pairs, all one way, whose McNemar exact p-value is below `alpha`."""
    k = 1
    while mcnemar_exact_p(k, 0) >= alpha:
        k += 1
    return k


def smallest_resolvable_difference(pairs: int, alpha: float = ALPHA) -> float:
    """The smallest paired difference of rates that `pairs` trials can call significant: the
    fewest one-way discordant pairs McNemar's exact test needs, over `pairs` (NaN when even all
    pairs would not do)."""
    needed = fewest_significant_discordant(alpha)
    return needed / pairs if pairs >= needed else float("nan")
