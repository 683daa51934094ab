"""Comparison statistics over seeds: distance to the target, improvement, paired gains, bootstrap CIs.

What an RL reviewer expects (Agarwal et al. 2021, "Deep RL at the Edge of the Statistical
Precipice"): paired comparisons over seeds, 95 % percentile-bootstrap confidence
intervals (``scipy.stats.bootstrap``, 10,000 resamples, seeded from the spec), the
probability of improvement, the interquartile mean, and every seed listed. With fewer
than ``MIN_SEEDS_FOR_INTERVAL`` seeds no interval is given: a bootstrap over two values
says nothing.

Pure functions of rewards: numpy, and scipy (imported on use) for the bootstrap.

Example
-------
>>> c, v = [-300.0, -250.0, -320.0], [-400.0, -380.0, -290.0]
>>> r = compare(-200.0, c, v, seed=0)
>>> r["improvement"]["value"]  # I of the means: vanilla is 156.67 away, the curriculum 90
0.4255...
>>> r["gain"]["value"], r["seeds"]
(66.66..., 3)
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from typing import TypedDict

import numpy as np

from engine.planning import distance, improvement

__all__ = [
    "CONFIDENCE",
    "HOW_TO_READ",
    "MIN_SEEDS_FOR_INTERVAL",
    "MIN_SEEDS_FOR_IQM",
    "RESAMPLES",
    "Comparison",
    "Estimate",
    "compare",
    "distance",
    "format_estimate",
    "improvement",
    "iqm",
    "probability_of_improvement",
]

CONFIDENCE = 0.95
"""The confidence level of every interval."""
RESAMPLES = 10_000
"""Bootstrap resamples per interval."""
MIN_SEEDS_FOR_INTERVAL = 3
"""Fewer seeds than this get their values, and no interval."""
MIN_SEEDS_FOR_IQM = 4
"""The interquartile mean needs at least this many seeds to differ from a plain or trimmed mean."""


HOW_TO_READ = (
    "How to read this: brackets are 95 % percentile-bootstrap confidence intervals over the {n} seeds "
    "(10,000 resamples of seeds, pairs kept together). An interval that crosses 0 (or 0.5 for P(C > V)) "
    "means these seeds cannot tell the curriculum from vanilla training. I is computed from the mean "
    "rewards, with shortfall δ(R) = max(0, T − R)."
)
"""The note under every comparison, in the CLI and the dashboard; ``{n}`` is the number of seeds."""


class Estimate(TypedDict):
    """A figure and its 95 % bootstrap CI; None where undefined (``low``/``high`` with too few seeds)."""

    value: float | None
    low: float | None
    high: float | None


class Comparison(TypedDict):
    """The curriculum runs against one kind of vanilla run, over the seeds that have both."""

    seeds: int
    curriculum: Estimate
    """The mean evaluation reward C of the curriculum runs."""
    vanilla: Estimate
    """The mean evaluation reward V of the vanilla runs."""
    gain: Estimate
    """The mean paired reward gain C_s − V_s."""
    improvement: Estimate
    """I of the means (``improvement(T, mean V, mean C)``); None when vanilla reached the target."""
    vanilla_reached_target: bool
    """Whether the mean vanilla reward reaches T, so that I is undefined."""
    probability_of_improvement: Estimate
    """P(C > V): the share of (seed, seed) pairs in which the curriculum run beats the vanilla run, ties ½."""
    iqm_curriculum: float | None
    """The interquartile mean of C (None below ``MIN_SEEDS_FOR_IQM`` seeds)."""
    iqm_vanilla: float | None


def probability_of_improvement(curriculum: Sequence[float], vanilla: Sequence[float]) -> float:
    """P(C > V) over every (curriculum seed, vanilla seed) pair, ties counting ½ (rliable's definition).

    >>> probability_of_improvement([3.0, 1.0], [2.0, 1.0])
    0.625
    """
    c, v = np.asarray(curriculum, dtype=float), np.asarray(vanilla, dtype=float)
    return float(_poi(c[None, :], v[None, :])[0])


def iqm(values: Sequence[float]) -> float | None:
    """The interquartile mean: the mean of the middle 50 % (25 % trimmed from each end); None below 4 values.

    >>> iqm([1.0, 2.0, 3.0, 100.0])
    2.5
    """
    if len(values) < MIN_SEEDS_FOR_IQM:
        return None
    from scipy import stats as scipy_stats  # imported on use: reading results needs no scipy

    return float(scipy_stats.trim_mean(np.asarray(values, dtype=float), 0.25))


def compare(target: float, curriculum: Sequence[float], vanilla: Sequence[float], seed: int) -> Comparison:
    """Every figure of the curriculum runs against the vanilla runs, paired by seed, with 95 % CIs.

    ``curriculum[i]`` and ``vanilla[i]`` come from the same seed and were evaluated on the
    same episodes. Intervals resample seeds with replacement, keeping pairs together, and
    recompute the figure; ``seed`` makes them reproducible.

    Raises
    ------
    ValueError
        If the two lists differ in length or are empty, or hold a non-finite reward.
    """
    from scipy import stats as scipy_stats  # imported on use: reading results needs no scipy

    c, v = np.asarray(curriculum, dtype=float), np.asarray(vanilla, dtype=float)
    if c.shape != v.shape or c.ndim != 1 or not len(c):
        raise ValueError(f"curriculum and vanilla: need one reward per seed each, got {len(c)} and {len(v)}")
    if not (np.isfinite(c).all() and np.isfinite(v).all()):
        raise ValueError("curriculum and vanilla: every reward must be finite")
    n = len(c)

    def interval(statistic: Callable[..., np.ndarray], value: float | None) -> Estimate:
        if value is None or n < MIN_SEEDS_FOR_INTERVAL:
            return {"value": value, "low": None, "high": None}
        with warnings.catch_warnings():
            # Resamples where vanilla reaches T have no I: the bound is undefined (None below). scipy
            # warns of it as "The BCa confidence interval cannot be calculated", though this is not BCa.
            warnings.simplefilter("ignore", scipy_stats.DegenerateDataWarning)
            result = scipy_stats.bootstrap(
                (c, v),
                statistic,
                paired=True,
                vectorized=True,
                n_resamples=RESAMPLES,
                confidence_level=CONFIDENCE,
                method="percentile",
                rng=np.random.default_rng(seed),
            )
        low, high = result.confidence_interval
        return {"value": value, "low": _finite(low), "high": _finite(high)}

    def i_of_means(cs: np.ndarray, vs: np.ndarray, axis: int = -1) -> np.ndarray:
        gap = np.maximum(0.0, target - vs.mean(axis=axis))
        closed = gap - np.maximum(0.0, target - cs.mean(axis=axis))
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(gap > 0, closed / np.where(gap > 0, gap, 1.0), np.nan)

    headline = improvement(target, float(v.mean()), float(c.mean()))
    reached = math.isnan(headline)
    return {
        "seeds": n,
        "curriculum": interval(lambda cs, vs, axis=-1: cs.mean(axis=axis), float(c.mean())),
        "vanilla": interval(lambda cs, vs, axis=-1: vs.mean(axis=axis), float(v.mean())),
        "gain": interval(lambda cs, vs, axis=-1: (cs - vs).mean(axis=axis), float((c - v).mean())),
        "improvement": interval(i_of_means, None if reached else headline),
        "vanilla_reached_target": reached,
        "probability_of_improvement": interval(_poi, probability_of_improvement(c, v)),
        "iqm_curriculum": iqm(c),
        "iqm_vanilla": iqm(v),
    }


def format_estimate(
    estimate: Estimate, seeds: int, percent: bool = False, digits: int = 1, signed: bool | None = None
) -> str:
    """``−35.5 % [−80.1, +12.0] (95 % CI, 3 seeds)``; the value alone, with the reason, when there is no interval.

    ``percent`` writes fractions as percentages with one decimal; otherwise numbers get
    ``digits`` decimals. ``signed`` (default: as ``percent``) writes a + before positives,
    as differences need.

    >>> format_estimate({"value": -0.355, "low": -0.801, "high": 0.12}, 3, percent=True)
    '−35.5 % [−80.1, +12.0] (95 % CI, 3 seeds)'
    >>> format_estimate({"value": 412.25, "low": None, "high": None}, 2)
    '412.2 (2 seeds: too few for a CI)'
    """
    value = estimate["value"]
    if value is None or not math.isfinite(value):
        return "undefined"
    plus = "+" if (percent if signed is None else signed) else ""

    def text(x: float) -> str:
        return (f"{100 * x:{plus}.1f}" if percent else f"{x:{plus}.{digits}f}").replace("-", "−")

    head = text(value) + (" %" if percent else "")
    if estimate["low"] is None or estimate["high"] is None:
        if seeds >= MIN_SEEDS_FOR_INTERVAL:
            return f"{head} ({seeds} seeds; no finite interval)"
        return f"{head} ({seeds} seed{'s' if seeds != 1 else ''}: too few for a CI)"
    return f"{head} [{text(estimate['low'])}, {text(estimate['high'])}] (95 % CI, {seeds} seeds)"


def _poi(cs: np.ndarray, vs: np.ndarray, axis: int = -1) -> np.ndarray:
    """P(C > V) of each resample: ``cs`` and ``vs`` are (..., n) arrays (seeds last), compared over all n × n pairs."""
    diff = cs[..., :, None] - vs[..., None, :]
    return ((diff > 0) + 0.5 * (diff == 0)).mean(axis=(-2, -1))


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
