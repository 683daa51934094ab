"""Intervals at a reward floor: which comparisons sit at one, and the intervals that keep their word there.

``docs/study-protocol.md``, "Intervals at a floor", written before the runs: on a row whose vanilla
seeds have at least half their scores within 1 % of the floor, the report prints the interval whose
coverage the floor scenario measures at 93 % or more (a rank-based or permutation interval), or
else the coverage measured for that case beside the interval.

``benchmarks/coverage_bench.py`` measures it in two floor rows (``docs/benchmarks.md``, "Interval
coverage"): ``floor`` (80 % of both runs' seeds at the floor) and ``vanilla-floor`` (90 % of vanilla's
seeds at the floor, the curriculum's above it, as 9 of 10 acrobot seeds sat at −500). What it found,
and so what a floor row prints:

- the **mean** paired gain's Student-t interval covers under 93 % there, and so does the sign-flip
  (permutation) interval of the same mean: both miss when none of the seeds drew vanilla's rare good
  runs, which no interval of a mean can see. The t-interval is printed with the coverage measured
  for it (``FLOOR_COVERAGE``) in place of "95 %";
- the **median** paired gain gets the sign-test interval (``sign_test_interval``): order statistics
  of the paired differences, which cover the median at least at their stated level whatever the
  seeds' shape, atoms included. It is a different estimand from the mean, and is printed as "median";
- I's Fieller interval and P(C > V)'s logit-DeLong interval carry the coverage measured for them
  where it is under 93 %.

The coverage printed is the least the two floor rows measured; seeds of another shape at a floor
may cover less (the further vanilla's rare good runs sit above the floor against the curriculum's
spread, the more a mean's interval misses), which is why the median's interval, sure of its level
at any shape, is printed beside the mean's.

Pure Python and numpy.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

__all__ = [
    "FLOOR_COVERAGE",
    "FLOOR_SHARE",
    "FLOOR_TOLERANCE",
    "MEDIAN_MIN_SEEDS",
    "at_floor",
    "sign_test_interval",
    "sign_test_rank",
]

FLOOR_SHARE = 0.5
"""A comparison is at a floor where at least this share of its baseline's seeds sits there."""
FLOOR_TOLERANCE = 0.01
"""A seed sits at the floor where its score is within this share of the floor's size of it."""
FLOOR_COVERAGE: dict[str, float] = {
    "gain": 0.91,
    "improvement": 0.87,
    "probability_of_improvement": 0.95,
    "median_gain": 0.95,
}
"""The least coverage the coverage benchmark's floor rows measured for each figure's interval (over their
effects, on the replications the detector calls at a floor, from the number of seeds at which the figure
gets an interval), rounded down to a whole percent. ``stats.compare`` prints the share in place of
"95 %" where it is under ``stats.MIN_COVERAGE``; the benchmark prints whether these still hold."""
MEDIAN_MIN_SEEDS = 6
"""The fewest seeds whose sign-test interval reaches 95 %: at 5, the widest one, min to max, covers 93.75 %."""


def at_floor(baseline: Sequence[float], floor: float | None) -> bool:
    """Whether at least half the baseline's seeds score within 1 % of the family's reward floor.

    The protocol's words read exactly: seed s sits at the floor where |V_s − floor| ≤ 0.01 · |floor|
    (``FLOOR_TOLERANCE``: acrobot's floor −500 takes −505 to −495), and the comparison is at a floor
    where at least ``FLOOR_SHARE`` of the seeds do (5 of 10 is enough; 4 of 10 is not). At a floor of
    0 (breakout) 1 % of it is 0, so only scores of exactly 0 sit there. The baseline is the run the
    curriculum is compared with (vanilla, or domain randomization). No floor (None): never.

    >>> at_floor([-500.0] * 5 + [-120.0] * 5, -500.0), at_floor([-500.0] * 4 + [-120.0] * 6, -500.0)
    (True, False)
    >>> at_floor([-504.9, -496.0, -300.0], -500.0), at_floor([-494.9, -300.0], -500.0), at_floor([0.0], None)
    (True, False, False)

    Raises
    ------
    ValueError
        If the baseline is empty or holds a non-finite score, or the floor is not a finite number.
    """
    if floor is None:
        return False
    if isinstance(floor, bool) or not isinstance(floor, numbers.Real) or not math.isfinite(floor):
        raise ValueError(f"floor: {floor!r} is not allowed; it must be a finite number or None")
    v = np.asarray(baseline, dtype=float)
    if v.ndim != 1 or not len(v) or not np.isfinite(v).all():
        raise ValueError("baseline: need one finite score per seed, at least one")
    near = np.abs(v - floor) <= FLOOR_TOLERANCE * abs(floor)
    return bool(near.sum() >= FLOOR_SHARE * len(v))


def sign_test_rank(n: int, confidence: float = 0.95) -> tuple[int, float] | None:
    """The rank k of the sign-test interval [d_(k), d_(n+1−k)] of n seeds, and the level it is sure of.

    k is the largest with 1 − 2 P(B ≤ k − 1) ≥ ``confidence``, B ~ Binomial(n, ½): the share of
    samples of any distribution whose k-th smallest and k-th largest values hold the median between
    them. None where even k = 1 (min to max, 1 − 2 / 2^n) falls short: below ``MEDIAN_MIN_SEEDS``.

    >>> sign_test_rank(10)  # 1 − 2 (1 + 10) / 1024
    (2, 0.978515625)
    >>> sign_test_rank(5) is None  # 1 − 2 / 32 = 93.75 %
    True
    """
    if n < 1:
        raise ValueError(f"n: {n} is not allowed; it must be at least 1")
    found, below = None, 0
    for k in range(1, (n + 1) // 2 + 1):
        below += math.comb(n, k - 1)  # P(B ≤ k − 1) · 2^n
        level = 1 - 2 * below / 2**n
        if level < confidence:
            break
        found = (k, level)
    return found


def sign_test_interval(differences: Sequence[float], confidence: float = 0.95) -> tuple[float, float] | None:
    """The sign-test interval of the median of the paired differences: [d_(k), d_(n+1−k)] (``sign_test_rank``).

    It covers the median C_s − V_s at least at ``sign_test_rank``'s level for any distribution of the
    differences, ties and atoms included (a closed interval of order statistics). It is the interval
    of the sign test inverted: the values θ that a two-sided sign test of median(d) = θ does not
    reject. None below ``MEDIAN_MIN_SEEDS`` seeds.

    >>> sign_test_interval([5.0, -1.0, 3.0, 8.0, 0.0, 2.0, 7.0, 4.0, 6.0, 1.0])  # the 2nd smallest, 2nd largest
    (0.0, 7.0)
    """
    d = np.sort(np.asarray(differences, dtype=float))
    if d.ndim != 1 or not np.isfinite(d).all():
        raise ValueError("differences: need one finite difference per seed")
    rank = sign_test_rank(len(d), confidence) if len(d) else None
    if rank is None:
        return None
    k = rank[0]
    return float(d[k - 1]), float(d[len(d) - k])
