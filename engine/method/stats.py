"""Comparison statistics over seeds: paired gains, improvement, intervals whose coverage is measured, p-values.

What an RL reviewer expects (Agarwal et al. 2021, "Deep RL at the Edge of the Statistical
Precipice"): paired comparisons over seeds, 95 % intervals, the probability of improvement, the
interquartile mean, every seed listed, and a correction when several policies are tried.

Each interval is one stated rule, and ``benchmarks/coverage_bench.py`` measures its coverage on
normal, skewed (lognormal) and bimodal (stall-or-solve) seeds at n = 3, 5, 10 and 20:

- **the paired gain** C − V: Student-t over the per-seed differences, so pairs stay together;
- **means C and V**: Student-t too, but never printed: no n up to 20 covers 93 % of skewed seeds;
- **I of the means**: Fieller's interval, the values θ that a paired t-test of
  mean(C_s − V_s − θ (T − V_s)) = 0 does not reject (I = (mean C − mean V) / (T − mean V) while
  both means fall short of T), cut at 1, which no I exceeds;
- **P(C > V)**: the normal interval of the logit of P(C > V), with DeLong's placement-value
  variance and a t quantile of n − 1 degrees of freedom.

An interval is printed only from the number of seeds at which the benchmark found that every
cell covers at least 93 % (``MIN_SEEDS``); with fewer the value stands alone, with the reason.

At a reward floor (``floors.at_floor``: at least half the baseline's seeds within 1 % of the family's
floor, ``docs/study-protocol.md``) an interval whose coverage the benchmark's floor rows measure under
93 % is printed with that coverage in place of "95 %" (``floors.FLOOR_COVERAGE``), and the median
paired gain gets the sign-test interval (``floors.sign_test_interval``), which covers at any shape.

The p-value of a comparison is the exact paired sign-flip test of the mean gain (every one of the
2^n sign assignments up to ``EXACT_SIGN_FLIP_SEEDS`` seeds, a seeded Monte Carlo draw above), and
``holm`` adjusts a family of them.

Pure functions of rewards: numpy, and scipy (imported on use) for the t quantile.

Example
-------
>>> c, v = [-300.0, -250.0, -320.0], [-400.0, -380.0, -290.0]
>>> r = compare(-200.0, c, v, seed=0)
>>> r["improvement"]["value"]  # I of the means: vanilla is 156.67 away, the curriculum 90
0.4255...
>>> r["gain"]["value"], r["seeds"], r["seeds_won"], r["p_value"]
(66.66..., 3, 2, 0.5)
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NotRequired, TypedDict

import numpy as np

from engine.method.floors import FLOOR_COVERAGE, MEDIAN_MIN_SEEDS, at_floor, sign_test_interval
from engine.method.planning import distance, improvement

__all__ = [
    "CONFIDENCE",
    "EXACT_SIGN_FLIP_SEEDS",
    "FIGURE_NAMES",
    "HOW_TO_READ",
    "MINUS",
    "MIN_COVERAGE",
    "MIN_SEEDS",
    "MIN_SEEDS_FOR_IQM",
    "SIGN_FLIP_DRAWS",
    "UNSTABLE_MARK",
    "UNSTABLE_SHORTFALL",
    "Comparison",
    "Estimate",
    "compare",
    "distance",
    "fieller_improvement",
    "floor_label",
    "format_estimate",
    "format_figure",
    "format_p",
    "gain_leads",
    "headline",
    "holm",
    "improvement",
    "improvement_unstable",
    "iqm",
    "logit_poi_interval",
    "mean_interval",
    "no_interval_reason",
    "probability_of_improvement",
    "sign_flip_p",
]

CONFIDENCE = 0.95
"""The confidence level of every interval."""
MIN_COVERAGE = 0.93
"""The least coverage, in every cell of the coverage benchmark, of an interval the tool calls 95 %."""
MIN_SEEDS: dict[str, int | None] = {"mean": None, "gain": 3, "improvement": 10, "probability_of_improvement": 3}
"""The fewest seeds at which each figure gets an interval: the smallest n of the coverage benchmark
(``docs/benchmarks.md``, "Interval coverage") from which every cell covers at least ``MIN_COVERAGE``.
None: no n up to 20 does (the t-interval of one mean covers 92 % of skewed seeds even at 20), so a
mean reward is never given an interval. The benchmark prints whether these still hold."""
FIGURE_NAMES = {
    "mean": "a mean reward",
    "gain": "the paired gain",
    "improvement": "I of the means",
    "probability_of_improvement": "P(C > V)",
}
"""How ``no_interval_reason`` names each figure."""
MIN_SEEDS_FOR_IQM = 4
"""The interquartile mean needs at least this many seeds to differ from a plain or trimmed mean."""
EXACT_SIGN_FLIP_SEEDS = 16
"""Up to this many seeds the sign-flip test enumerates all 2^n assignments; above, it draws ``SIGN_FLIP_DRAWS``."""
SIGN_FLIP_DRAWS = 100_000
"""Monte Carlo sign assignments above ``EXACT_SIGN_FLIP_SEEDS`` seeds (seeded from the spec)."""


UNSTABLE_SHORTFALL = 0.05
"""I is unstable when vanilla's mean falls short of T by less than this share of |T| (or of 1 when T = 0)."""

HOW_TO_READ = (
    "How to read this: brackets are 95 % confidence intervals over the {n} seeds, each printed only from the "
    "number of seeds at which the coverage benchmark shows it covers at least 93 %: the paired gain from "
    f"{MIN_SEEDS['gain']} (Student-t), P(C > V) from {MIN_SEEDS['probability_of_improvement']} (logit-DeLong), "
    f"I from {MIN_SEEDS['improvement']} (Fieller); a mean reward alone gets none (no rule covered skewed seeds at "
    "up to 20). An interval that crosses 0 (or 0.5 for P(C > V)) means these seeds cannot "
    "tell the curriculum from vanilla training. At a reward floor (at least half the vanilla seeds within 1 % of "
    "the environment's floor) an interval the benchmark's floor rows saw cover under 93 % says the coverage "
    "measured there in place of 95 %, and the median C − V gets a sign-test interval, sure of 95 % at any shape "
    f"of seeds from {MEDIAN_MIN_SEEDS}. p is the paired sign-flip test of the gain (exact up to "
    f"{EXACT_SIGN_FLIP_SEEDS} seeds, {SIGN_FLIP_DRAWS:,} seeded draws above). P(C > V) is the "
    'chance that a random curriculum run beats a random vanilla run; "seeds won" counts the seeds whose '
    "curriculum run beat their own vanilla run. I is computed from the mean rewards, with shortfall "
    "δ(R) = max(0, T − R). ‡ marks an unstable I: vanilla's mean falls short of T by under "
    f"{UNSTABLE_SHORTFALL:.0%} of |T|, or I's interval is unbounded, so I divides by a shortfall near 0; read the "
    "gain there."
)
"""The note under every comparison, in the CLI and the dashboard; ``{n}`` is the number of seeds."""


class Estimate(TypedDict):
    """A figure and its 95 % interval; bounds None where there is none, with the reason in ``note``."""

    value: float | None
    low: float | None
    high: float | None
    note: NotRequired[str]
    """Why there is no interval (too few seeds for this figure, or no finite interval)."""
    short: NotRequired[str]
    """The same in a few words, for a table cell: ``no CI below 10 seeds``, ``no finite CI``, ``no CI``."""
    label: NotRequired[str]
    """What the bracket is, where it is not a 95 % CI: ``CI covering 91 % at a floor`` (``floor_label``), or
    ``95 % sign-test CI of the median``."""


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
    """P(C > V): the chance that a random curriculum run beats a random vanilla run (all n × n pairs, ties ½)."""
    seeds_won: int
    """The seeds whose curriculum run beat their own vanilla run (C_s > V_s)."""
    p_value: float
    """The two-sided exact paired sign-flip p-value of the mean gain (not corrected for other comparisons)."""
    iqm_curriculum: float | None
    """The interquartile mean of C (None below ``MIN_SEEDS_FOR_IQM`` seeds)."""
    iqm_vanilla: float | None
    at_floor: NotRequired[bool]
    """Whether at least half the baseline's seeds sit at the family's reward floor (``floors.at_floor``); older
    summaries lack it."""
    median_gain: NotRequired[Estimate]
    """At a floor only: the median of C_s − V_s, with its sign-test interval (``floors.sign_test_interval``)."""


def probability_of_improvement(curriculum: Sequence[float], vanilla: Sequence[float]) -> float:
    """P(C > V) over every (curriculum seed, vanilla seed) pair, ties counting ½ (rliable's definition).

    >>> probability_of_improvement([3.0, 1.0], [2.0, 1.0])
    0.625
    """
    return float(_wins(np.asarray(curriculum, dtype=float), np.asarray(vanilla, dtype=float)).mean())


def iqm(values: Sequence[float]) -> float | None:
    """The interquartile mean: 25 % trimmed from each end, rounded down to whole seeds; None below 4 values.

    With 10 seeds that drops 2 from each end and averages the middle 6 (``scipy.stats.trim_mean``).

    >>> iqm([1.0, 2.0, 3.0, 100.0])
    2.5
    """
    if len(values) < MIN_SEEDS_FOR_IQM:
        return None
    from scipy import stats as scipy_stats  # imported on use: reading results needs no scipy

    return float(scipy_stats.trim_mean(np.asarray(values, dtype=float), 0.25))


def no_interval_reason(figure: str, seeds: int) -> str | None:
    """Why ``seeds`` seeds give ``figure`` no interval, or None when they can.

    >>> no_interval_reason("improvement", 3)
    '3 seeds cannot give a 95 % interval of I of the means (it needs 10)'
    """
    need = MIN_SEEDS[figure]
    if need is None:
        return (
            f"no 95 % interval of {FIGURE_NAMES[figure]}: none reached 93 % coverage on skewed seeds in the coverage"
            " benchmark, at up to 20 seeds"
        )
    if seeds >= need:
        return None
    plural = "s" if seeds != 1 else ""
    return f"{seeds} seed{plural} cannot give a 95 % interval of {FIGURE_NAMES[figure]} (it needs {need})"


def _t_quantile(n: int) -> float:
    from scipy import stats as scipy_stats  # imported on use: reading results needs no scipy

    return float(scipy_stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1))


def mean_interval(values: np.ndarray, axis: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """The Student-t 95 % interval of the mean along ``axis`` (NaN where fewer than 2 values).

    >>> low, high = mean_interval(np.array([1.0, 2.0, 3.0]))
    >>> round(float(low), 3), round(float(high), 3)  # 2 ± 4.303 · 1 / √3
    (-0.484, 4.484)
    """
    x = np.asarray(values, dtype=float)
    n = x.shape[axis]
    if n < 2:
        nan = np.full(np.delete(np.array(x.shape), axis % x.ndim).tolist() or (), np.nan)
        return nan, nan
    m = x.mean(axis=axis)
    half = _t_quantile(n) * x.std(axis=axis, ddof=1) / math.sqrt(n)
    return m - half, m + half


def fieller_improvement(target: float, curriculum: np.ndarray, vanilla: np.ndarray) -> tuple[float, float] | None:
    """Fieller's 95 % interval of I = (μ_C − μ_V) / (T − μ_V), cut at 1; None when it is not a finite interval.

    It is the set of θ for which a paired t-test does not reject mean(a_s − θ b_s) = 0, with
    a_s = C_s − V_s and b_s = T − V_s: a quadratic in θ. It is finite only when the mean
    shortfall of vanilla is clear of 0 at this level; otherwise the set is unbounded.

    >>> fieller_improvement(10.0, np.array([5.0, 6.0, 7.0]), np.array([0.0, 1.0, 2.0]))
    (0.4353..., 0.7673...)

    Here a_s = 5 and b_s = 10, 9, 8, so |5 − 9θ| ≤ t · θ · 1 / √3 with t = 4.303: θ from 5 / 11.484 to 5 / 6.516.
    """
    c, v = np.asarray(curriculum, dtype=float), np.asarray(vanilla, dtype=float)
    n = len(c)
    a, b = c - v, target - v
    k = _t_quantile(n) ** 2 / n
    sa, sb = a.var(ddof=1), b.var(ddof=1)
    sab = float(np.cov(a, b, ddof=1)[0, 1])
    qa = b.mean() ** 2 - k * sb
    qb = a.mean() * b.mean() - k * sab
    qc = a.mean() ** 2 - k * sa
    disc = qb * qb - qa * qc
    if qa <= 0 or disc < 0:
        return None
    root = math.sqrt(disc)
    return float(min((qb - root) / qa, 1.0)), float(min((qb + root) / qa, 1.0))


def logit_poi_interval(curriculum: np.ndarray, vanilla: np.ndarray) -> tuple[float, float] | None:
    """The 95 % interval of P(C > V): logit scale, DeLong's placement-value variance, a t quantile (n − 1 df).

    None when the placement values do not vary (every curriculum run beats every vanilla run,
    none does, or all tie): DeLong's variance is then 0, and an interval of no width would claim
    certainty. Otherwise 0 < P(C > V) < 1, so the logit is finite.
    """
    c, v = np.asarray(curriculum, dtype=float), np.asarray(vanilla, dtype=float)
    nc, nv = len(c), len(v)
    h = _wins(c, v)
    p = float(h.mean())
    var = h.mean(axis=1).var(ddof=1) / nc + h.mean(axis=0).var(ddof=1) / nv
    if var <= 0:
        return None
    half = _t_quantile(min(nc, nv)) * math.sqrt(var) / (p * (1 - p))
    centre = math.log(p / (1 - p))
    return 1 / (1 + math.exp(-(centre - half))), 1 / (1 + math.exp(-(centre + half)))


def sign_flip_p(differences: Sequence[float], seed: int = 0) -> float:
    """The two-sided paired sign-flip p-value of mean(differences) = 0.

    Exact over all 2^n sign assignments up to ``EXACT_SIGN_FLIP_SEEDS`` values; above, the
    share of ``SIGN_FLIP_DRAWS`` seeded random assignments, counting the observed one.

    >>> sign_flip_p([1.0, 2.0, 3.0])  # only all-plus and all-minus reach |mean| = 2: 2 of 8
    0.25
    >>> sign_flip_p([0.0, 0.0])  # nothing to tell apart
    1.0
    """
    d = np.asarray(differences, dtype=float)
    n = len(d)
    observed = abs(d.sum())
    tol = 1e-9 * max(1.0, float(np.abs(d).sum()))
    if n <= EXACT_SIGN_FLIP_SEEDS:
        bits = (np.arange(2**n)[:, None] >> np.arange(n)) & 1
        sums = np.abs((1 - 2 * bits) @ d)
        return float(np.mean(sums >= observed - tol))
    signs = np.random.default_rng(seed).choice([-1.0, 1.0], size=(SIGN_FLIP_DRAWS, n))
    hits = int(np.sum(np.abs(signs @ d) >= observed - tol))
    return (hits + 1) / (SIGN_FLIP_DRAWS + 1)


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjustment of a family of p-values, in their order (each capped at 1).

    >>> holm([0.01, 0.04, 0.03])  # sorted 0.01·3, 0.03·2, then max(0.06, 0.04·1)
    [0.03, 0.06, 0.06]
    """
    m = len(p_values)
    order = sorted(range(m), key=lambda i: p_values[i])
    adjusted = [0.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


def compare(
    target: float, curriculum: Sequence[float], vanilla: Sequence[float], seed: int, floor: float | None = None
) -> Comparison:
    """Every figure of the curriculum runs against the vanilla runs, paired by seed, with 95 % intervals.

    ``curriculum[i]`` and ``vanilla[i]`` come from the same seed and were evaluated on the
    same episodes. ``seed`` seeds the sign-flip test's draws above ``EXACT_SIGN_FLIP_SEEDS``.
    ``floor`` is the family's reward floor (``EnvFamily.reward_floor``; None: it has none): where the
    vanilla seeds sit at it (``floors.at_floor``), each interval the benchmark's floor rows saw cover
    under ``MIN_COVERAGE`` is labelled with that coverage (``floor_label``), and ``median_gain`` is added.

    Raises
    ------
    ValueError
        If the two lists differ in length or are empty, or hold a non-finite reward, or the floor is
        not a finite number or None.
    """
    c, v = np.asarray(curriculum, dtype=float), np.asarray(vanilla, dtype=float)
    if c.shape != v.shape or c.ndim != 1 or not len(c):
        raise ValueError(f"curriculum and vanilla: need one reward per seed each, got {len(c)} and {len(v)}")
    if not (np.isfinite(c).all() and np.isfinite(v).all()):
        raise ValueError("curriculum and vanilla: every reward must be finite")
    n = len(c)

    def estimate(figure: str, value: float | None, bounds) -> Estimate:
        reason = no_interval_reason(figure, n)
        if value is None:
            return {"value": None, "low": None, "high": None}
        need = MIN_SEEDS[figure]
        short = "no CI" if need is None else f"no CI below {need} seeds"
        if reason is None:
            found = bounds()
            if found is not None and found[0] < found[1]:
                return {"value": value, "low": _finite(found[0]), "high": _finite(found[1])}
            short = "no finite CI"
            reason = (
                "no interval: the seeds do not vary"
                if found is not None
                else "no finite interval: vanilla's shortfall from T is within noise of 0"
                if figure == "improvement"
                else "no interval: every curriculum run beats every vanilla run, none does, or all tie"
            )
        return {"value": value, "low": None, "high": None, "note": reason, "short": short}

    headline = improvement(target, float(v.mean()), float(c.mean()))
    reached = math.isnan(headline)
    out: Comparison = {
        "seeds": n,
        "curriculum": estimate("mean", float(c.mean()), lambda: mean_interval(c)),
        "vanilla": estimate("mean", float(v.mean()), lambda: mean_interval(v)),
        "gain": estimate("gain", float((c - v).mean()), lambda: mean_interval(c - v)),
        "improvement": estimate(
            "improvement", None if reached else headline, lambda: fieller_improvement(target, c, v)
        ),
        "vanilla_reached_target": reached,
        "probability_of_improvement": estimate(
            "probability_of_improvement", probability_of_improvement(c, v), lambda: logit_poi_interval(c, v)
        ),
        "seeds_won": int(np.sum(c > v)),
        "p_value": sign_flip_p(c - v, seed),
        "iqm_curriculum": iqm(c),
        "iqm_vanilla": iqm(v),
        "at_floor": at_floor(v, floor),
    }
    if out["at_floor"]:
        for figure in ("gain", "improvement", "probability_of_improvement"):
            if out[figure]["low"] is not None and (label := floor_label(figure)):
                out[figure]["label"] = label
        out["median_gain"] = _median_gain(c - v)
    return out


def floor_label(figure: str) -> str | None:
    """How a floor row names ``figure``'s bracket: the coverage the benchmark's floor rows measured for it, where
    that is under ``MIN_COVERAGE``; None where its 95 % keeps its word there too.

    >>> floor_label("median_gain") is None
    True
    """
    measured = FLOOR_COVERAGE[figure]
    return None if measured >= MIN_COVERAGE else f"CI covering {100 * measured:.0f} % at a floor"


def _median_gain(d: np.ndarray) -> Estimate:
    """The median paired gain and its sign-test interval (or, below ``MEDIAN_MIN_SEEDS`` seeds, the reason)."""
    value = float(np.median(d))
    found = sign_test_interval(d)
    if found is None:
        note = f"{len(d)} seeds cannot give a 95 % sign-test interval of the median (it needs {MEDIAN_MIN_SEEDS})"
        short = f"no CI below {MEDIAN_MIN_SEEDS} seeds"
        return {"value": value, "low": None, "high": None, "note": note, "short": short}
    label = floor_label("median_gain") or "95 % sign-test CI of the median"
    return {"value": value, "low": found[0], "high": found[1], "label": label}


MINUS = "\u2212"
"""The minus sign of every number shown to a person (a hyphen is not one)."""


def format_figure(
    x: float | None, *, digits: int = 1, signed: bool | None = None, percent: bool = False, missing: str = ""
) -> str:
    """One number as every page, table, report and the CLI write it: ``412.2``, ``+3.4``, ``−16.9 %``.

    ``percent`` writes a fraction as a percentage (``digits`` decimals, a space before ``%``);
    ``signed`` (default: as ``percent``) writes a + before positives, as differences need. The minus sign is U+2212. An
    undefined number (None, NaN) is ``missing``: blank in a table, a word where a sentence needs one.

    >>> format_figure(0.2685, percent=True), format_figure(-0.169, percent=True), format_figure(3.44, signed=True)
    ('+26.9 %', '\u221216.9 %', '+3.4')
    >>> format_figure(None), format_figure(float("nan"), missing="undefined"), format_figure(1234.5, digits=0)
    ('', 'undefined', '1234')
    """
    if x is None or not math.isfinite(float(x)):
        return missing
    plus = "+" if (percent if signed is None else signed) else ""
    if percent:
        return f"{100 * float(x):{plus}.{digits}f} %".replace("-", MINUS)
    return f"{float(x):{plus}.{digits}f}".replace("-", MINUS)


def format_estimate(
    estimate: Estimate,
    seeds: int,
    percent: bool = False,
    digits: int = 1,
    signed: bool | None = None,
    short: bool = False,
) -> str:
    """``−35.5 % [−80.1, +12.0] (95 % CI, 10 seeds)``; the value alone, with the reason, when there is no interval.

    ``percent`` writes fractions as percentages with one decimal; otherwise numbers get
    ``digits`` decimals. ``signed`` (default: as ``percent``) writes a + before positives,
    as differences need. ``short`` gives the few-word reason (``Estimate.short``), for a table cell.

    >>> format_estimate({"value": -0.355, "low": -0.801, "high": 0.12}, 10, percent=True)
    '−35.5 % [−80.1, +12.0] (95 % CI, 10 seeds)'
    >>> format_estimate({"value": 412.25, "low": None, "high": None, "note": "why"}, 2)
    '412.2 (why)'
    """
    value = estimate["value"]
    if value is None or not math.isfinite(value):
        return "undefined"
    plus = "+" if (percent if signed is None else signed) else ""

    def text(x: float) -> str:
        return format_figure(x, digits=1 if percent else digits, signed=bool(plus), percent=percent).removesuffix(" %")

    head = text(value) + (" %" if percent else "")
    if estimate["low"] is None or estimate["high"] is None:
        note = (estimate.get("short") if short else None) or estimate.get("note") or f"{seeds} seeds: no interval"
        return f"{head} ({note})"
    label = estimate.get("label", "95 % CI")
    return f"{head} [{text(estimate['low'])}, {text(estimate['high'])}] ({label}, {seeds} seeds)"


UNSTABLE_MARK = "‡"
"""What marks an unstable I (``improvement_unstable``) in every table, chart and export."""


def improvement_unstable(comparison: Comparison, target: float) -> bool:
    """Whether I has a value that cannot be read: vanilla's shortfall from T, which I divides by, is near 0.

    That is where vanilla's mean is within ``UNSTABLE_SHORTFALL`` of T (yet short of it), or where I's
    interval is unbounded ("no finite CI": the shortfall is within noise of 0). One rule for every page
    and export, marked ``UNSTABLE_MARK``: read the gain there. False where I is undefined (vanilla
    reached T), which is said as such.

    >>> c = compare(-200.0, [-203.0, -204.0, -205.0], [-207.0, -208.0, -208.0], seed=0)
    >>> improvement_unstable(c, -200.0), round(100 * c["improvement"]["value"])
    (True, 48)
    """
    estimate = comparison["improvement"]
    if comparison["vanilla_reached_target"] or estimate["value"] is None:
        return False
    if estimate.get("short") == "no finite CI":
        return True
    return target - comparison["vanilla"]["value"] < UNSTABLE_SHORTFALL * (abs(target) or 1.0)


def gain_leads(comparison: Comparison, target: float) -> bool:
    """Whether a headline should lead with the reward gain rather than I.

    It does where I is undefined (vanilla reached T), unstable (``improvement_unstable``), or has no
    interval (too few seeds): the gain, whose interval needs the fewest seeds, then leads.
    """
    if comparison["vanilla_reached_target"] or comparison["improvement"]["value"] is None:
        return True
    return improvement_unstable(comparison, target) or comparison["improvement"]["low"] is None


def headline(comparison: Comparison, target: float, compact: bool = False, baseline: str = "V") -> str:
    """One comparison in a line: I and the gain (the gain first where I is unstable), p and seeds won.

    ``compact`` keeps the leading figure only, for a table cell: its interval without the seed count, or
    "no CI" in place of the reason. ``baseline`` names the run compared with in the gain: ``V`` (vanilla),
    ``DR`` (domain randomization: ``C − DR``).

    >>> c = compare(-200.0, [-300.0, -250.0, -320.0], [-400.0, -380.0, -290.0], seed=0)
    >>> for part in headline(c, -200.0).split(" · "):
    ...     print(part)
    C − V = +66.7 [−144.6, +277.9] (95 % CI, 3 seeds)
    I = +42.6 % (3 seeds cannot give a 95 % interval of I of the means (it needs 10))
    p = 0.50
    seeds won 2 of 3
    """
    n = comparison["seeds"]

    def shown(estimate: Estimate, **how) -> str:
        if not compact:
            return format_estimate(estimate, n, **how)
        label = estimate.get("label")  # a floor row's bracket keeps its name in a cell too
        return format_estimate(estimate, n, short=True, **how).replace(
            f" ({label or '95 % CI'}, {n} seeds)", f" ({label})" if label else ""
        )

    gain = f"C − {baseline} = " + shown(comparison["gain"], signed=True)
    if "median_gain" in comparison:  # at a floor: the median's interval keeps its word where the mean's cannot
        gain += f" · median C − {baseline} = " + shown(comparison["median_gain"], signed=True)
    if comparison["vanilla_reached_target"]:
        i = "I undefined (vanilla reached T)"
    else:
        i = "I = " + shown(comparison["improvement"], percent=True)
    parts = [gain, i] if gain_leads(comparison, target) else [i, gain]
    if compact:
        parts = parts[:1]
    return " · ".join([*parts, f"p = {format_p(comparison['p_value'])}", f"seeds won {comparison['seeds_won']} of {n}"])


def format_p(p: float) -> str:
    """A p-value to two decimals, to three below 0.01 (``0.002``), and ``< 0.001`` below that: never as 0.

    >>> format_p(0.0273), format_p(0.00195), format_p(1.0), format_p(3e-05)
    ('0.03', '0.002', '1.00', '< 0.001')
    """
    if p < 0.001:
        return "< 0.001"
    return f"{p:.2f}" if p >= 0.01 else f"{p:.3f}"


def _wins(c: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The (n_c, n_v) matrix of 1 where C_i > V_j, ½ on ties, 0 otherwise."""
    diff = c[:, None] - v[None, :]
    return (diff > 0) + 0.5 * (diff == 0)


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None
