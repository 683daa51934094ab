"""How often the 95 % intervals of ``engine.method.stats`` contain the truth: ``python -m benchmarks.coverage_bench``.

A benchmark (a script, not a timed test). ``engine.method.stats.MIN_SEEDS`` gives each figure an
interval only from the number of seeds at which this benchmark finds that every cell covers
at least ``MIN_COVERAGE`` (93 %); this script measures that coverage, so the thresholds are
justified by a measurement or shown wrong by one. The protocol is fixed, not tuned:

- **Cells:** n = 3, 5, 10 and 20 seeds; one run's reward across seeds drawn from ``normal``
  N(0, 1), ``lognormal`` exp(N(0, 0.5²)) (skewed) or ``bimodal`` (stall-or-solve, as cartpole
  seeds are: N(6, 1) with probability 0.3, else N(0, 1)); a stress row ``lognormal-1``
  exp(N(0, 1)) is printed but is not part of the rule, and so are the two floor rows: ``floor``,
  80 % of seeds at the reward floor 0 exactly (an atom), the rest N(4, 1) above it, as most of a
  study row's vanilla seeds sat at −500 (issue 33), and ``vanilla-floor``, the case the issue names:
  vanilla 90 % at the floor, the rest N(4, 1), and a curriculum that leaves it, N(4, 1) for every
  seed, with T = 14 (acrobot's T = −50 is 450 above its floor, 3.6 times the 126 of its one vanilla
  seed off it). Ties count ½ in P(C > V), as ``stats.probability_of_improvement`` counts them,
  so its truth at effect 0 is ½ there too. The curriculum's reward is a draw of the
  same distribution (``vanilla-floor``: of its own) plus effect · sd (effect 0, 0.5 or 1.5, sd that
  distribution's standard deviation); vanilla's is an independent draw, paired by seed index. The
  target is T = μ + 3 sd, so both means fall short of it and I is defined.
- **Truths**, once per (distribution, effect): the means μ + effect · sd and μ, the gain
  effect · sd, I of the means (μ_C − μ_V) / (T − μ_V) = effect / 3 (vanilla-floor: from its two
  means), and P(C > V): Φ(effect / √2) for normal, ½ at effect 0 where C and V share one
  distribution, otherwise a seeded Monte
  Carlo mean of F(X + effect · sd) over ``TRUTH_DRAWS`` draws X, with F the distribution's
  exact CDF.
- **Replications:** ``--reps`` per cell (default 2,000), seeded from ``--seed``. Each calls the
  product's functions directly, so n below ``MIN_SEEDS`` is measured too: ``mean_interval`` of
  C (vectorised) and of C − V (the gain), ``fieller_improvement`` (I) and ``logit_poi_interval``
  (P(C > V)). Coverage is the share of replications whose interval contains the truth; for I
  only over the replications where ``compare`` would print one (mean V short of T and
  Fieller's interval finite), and for P(C > V) where its placement values vary; the share
  printed is reported beside each.
- **At a floor:** in the floor rows, on the replications ``floors.at_floor`` calls at a floor (at
  least half of vanilla's seeds within 1 % of the floor): the paired gain's t-interval and, beside
  it, the sign-flip (permutation) interval of the same mean (``sign_flip_interval``, a candidate not
  chosen), the median gain's sign-test interval (``floors.sign_test_interval``, against the true
  median of C − V), I's Fieller and P(C > V)'s logit-DeLong interval, each with its Monte-Carlo
  standard error; and the least of each against ``floors.FLOOR_COVERAGE``.
- **Size:** at effect 0, the share of replications with ``sign_flip_p(C − V)`` < 0.05.
- **Multiple testing:** 10 seeds, 6 policies sharing one vanilla, no true effect (normal
  rewards), ``MT_ENVIRONMENTS`` environments: how often some policy has p < 0.05, unadjusted
  and after ``holm``, and how often a study of 6 environments has at least 2 such environments.

It prints Markdown tables; ``--write docs/benchmarks.md`` puts them under "## Interval coverage"
with the protocol and the command.
"""

from __future__ import annotations

import argparse
import math
import sys
import textwrap
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
from scipy.special import ndtr

from benchmarks.render_bench import command_line, replace_section
from engine.method import floors, stats

__all__ = [
    "DISTRIBUTIONS",
    "EFFECTS",
    "FIGURES",
    "SEEDS",
    "Cell",
    "Distribution",
    "main",
    "multiple_testing",
    "run_cell",
    "sign_flip_interval",
    "smallest_n",
    "true_values",
]

SECTION = "## Interval coverage"
SEEDS = (3, 5, 10, 20)
"""The numbers of seeds n of the grid."""
EFFECTS = (0.0, 0.5, 1.5)
"""The curriculum's shift, in standard deviations of the distribution."""
TARGET_SDS = 3.0
"""T = μ + 3 sd: above both means at every effect, so I is defined."""
FIGURES = ("mean", "gain", "improvement", "probability_of_improvement")
"""The figures, named as in ``stats.MIN_SEEDS``."""
TRUTH_DRAWS = 2_000_000
"""Monte Carlo draws for the true P(C > V) where it has no closed form."""
ALPHA = 0.05
"""The level of the sign-flip test."""
MT_SEEDS = 10
MT_POLICIES = 6
MT_ENVIRONMENTS = 2000
MT_STUDY = 6
"""Environments per study in the multiple-testing simulation."""


@dataclass(frozen=True)
class Distribution:
    """One run's reward across seeds: a sampler, its exact CDF, its mean and standard deviation."""

    name: str
    mean: float
    sd: float
    sample: Callable[[np.random.Generator, tuple[int, ...]], np.ndarray]
    cdf: Callable[[np.ndarray], np.ndarray]
    in_rule: bool = True
    """False for a stress row: printed, but not part of the smallest-n rule."""
    floor: float | None = None
    """The reward floor of a floor row (``floors.at_floor`` is asked of its vanilla seeds); None elsewhere."""
    curriculum: Distribution | None = None
    """The curriculum's own distribution, where it is not this one (its draw plus effect · its sd)."""
    target: float | None = None
    """T, where it is not μ + 3 sd."""

    @property
    def label(self) -> str:
        """The name as the tables write it."""
        return self.name if self.in_rule else f"{self.name} (stress, not in the rule)"


def _normal() -> Distribution:
    return Distribution("normal", 0.0, 1.0, lambda rng, shape: rng.normal(size=shape), ndtr)


def _lognormal(sigma: float, name: str, in_rule: bool = True) -> Distribution:
    s2 = sigma * sigma

    def cdf(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return np.where(x > 0, ndtr(np.log(np.maximum(x, 1e-300)) / sigma), 0.0)

    return Distribution(
        name,
        math.exp(s2 / 2),
        math.sqrt((math.exp(s2) - 1) * math.exp(s2)),
        lambda rng, shape: np.exp(sigma * rng.normal(size=shape)),
        cdf,
        in_rule,
    )


def _bimodal(solve: float = 0.3, solved: float = 6.0) -> Distribution:
    mean = solve * solved
    var = solve * (solved**2 + 1) + (1 - solve) - mean**2

    def sample(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return rng.normal(size=shape) + solved * (rng.random(shape) < solve)

    def cdf(x: np.ndarray) -> np.ndarray:
        return solve * ndtr(np.asarray(x) - solved) + (1 - solve) * ndtr(x)

    return Distribution("bimodal", mean, math.sqrt(var), sample, cdf)


def _floor(at_floor: float = 0.8, above: float = 4.0, name: str = "floor") -> Distribution:
    """Most seeds at the reward floor exactly (an atom at 0), the rest well above it: N(4, 1). As the study's
    acrobot vanilla seeds sit at −500, 9 of 10 (issue 33)."""
    rest = 1 - at_floor
    mean = rest * above
    var = rest * (above**2 + 1) - mean**2

    def sample(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
        return np.where(rng.random(shape) < at_floor, 0.0, above + rng.normal(size=shape))

    def cdf(x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return at_floor * (x >= 0) + rest * ndtr(x - above)

    return Distribution(name, mean, math.sqrt(var), sample, cdf, in_rule=False, floor=0.0)


def _vanilla_floor() -> Distribution:
    """The issue's case: 90 % of vanilla's seeds at the floor, the rest N(4, 1); every curriculum seed N(4, 1),
    off the floor; T = 14 (acrobot's T is 450 above its floor, 3.6 times its lucky vanilla seed's 126)."""
    return replace(_floor(0.9, name="vanilla-floor"), curriculum=_shifted_normal(4.0), target=14.0)


def _shifted_normal(mean: float) -> Distribution:
    return Distribution(
        f"N({mean:g}, 1)", mean, 1.0, lambda rng, shape: mean + rng.normal(size=shape), lambda x: ndtr(x - mean)
    )


DISTRIBUTIONS = (
    _normal(),
    _lognormal(0.5, "lognormal"),
    _bimodal(),
    _lognormal(1.0, "lognormal-1", in_rule=False),
    _floor(),
    _vanilla_floor(),
)
"""The rule's three distributions, then the stress rows."""


@dataclass
class Cell:
    """The measurements of one (distribution, effect, n) cell."""

    distribution: str
    effect: float
    n: int
    coverage: dict[str, float | None] = field(default_factory=dict)
    """Per figure, the share of (printed) intervals that contain the truth; None where none was printed."""
    printed: float = 1.0
    """The share of replications for which ``compare`` would print an interval of I."""
    printed_p: float = 1.0
    """The share of replications where P(C > V) got an interval."""
    size: float | None = None
    """At effect 0: the share of replications with sign-flip p < ``ALPHA``."""
    detected: float | None = None
    """In a floor row: the share of replications ``floors.at_floor`` calls at a floor."""
    at_floor: dict[str, tuple[int, int]] = field(default_factory=dict)
    """In a floor row, per ``FLOOR_INTERVALS`` key: (covered, printed) over the replications at a floor."""


FLOOR_INTERVALS = {
    "gain": "C − V, mean: Student-t",
    "gain_sign_flip": "C − V, mean: sign-flip (candidate)",
    "median_gain": "C − V, median: sign test",
    "improvement": "I: Fieller",
    "probability_of_improvement": "P(C > V): logit-DeLong",
}
"""The intervals measured at a floor, keyed as ``floors.FLOOR_COVERAGE`` (and the one candidate not chosen)."""
SIGN_FLIP_SUBSETS = 999
"""Above ``EXACT_SUBSETS_SEEDS`` seeds, ``sign_flip_interval`` draws this many random subsets (Hartigan's)."""
EXACT_SUBSETS_SEEDS = 10


def sign_flip_interval(d: np.ndarray, rng: np.random.Generator) -> tuple[float, float] | None:
    """The sign-flip (permutation) 95 % interval of the mean of ``d``: Hartigan's subset means.

    The means of the nonempty subsets of the seeds, sorted, cut the line into pieces that each hold the
    centre of a symmetric distribution with the same chance; the interval drops the k lowest and k
    highest pieces, k = ⌊0.025 · pieces⌋: every subset up to ``EXACT_SUBSETS_SEEDS`` seeds (1,023 at 10,
    k = 25: 95.1 %), ``SIGN_FLIP_SUBSETS`` random ones above (k = 25 of 1,000 pieces: 95 %). It is the
    set of θ the sign-flip test of mean(d − θ) does not reject, one-sided at 2.5 % each way; None below
    6 seeds (2^5 = 32 pieces: k = 0). Exact for differences symmetric about their mean, not otherwise.
    """
    n = len(d)
    if n <= EXACT_SUBSETS_SEEDS:
        masks = ((np.arange(1, 2**n)[:, None] >> np.arange(n)) & 1).astype(float)
    else:
        masks = (rng.random((SIGN_FLIP_SUBSETS, n)) < 0.5).astype(float)
        masks[masks.sum(axis=1) == 0, 0] = 1.0  # an empty subset has no mean; 2^-n of draws
    means = np.sort(masks @ d / masks.sum(axis=1))
    k = math.floor(0.025 * (len(means) + 1))
    return None if k < 1 else (float(means[k - 1]), float(means[len(means) - k]))


def true_values(dist: Distribution, effect: float, rng: np.random.Generator) -> dict[str, float]:
    """The true value of each figure for curriculum = draw + effect · sd against vanilla = an independent draw.

    Returns
    -------
    dict
        ``mean`` (of C), ``gain``, ``improvement`` (I of the means against T = μ + 3 sd) and
        ``probability_of_improvement``, keyed as ``FIGURES``.
    """
    cur = dist.curriculum or dist
    shift = effect * cur.sd
    target = _target(dist)
    if effect == 0 and cur is dist:
        poi = 0.5  # C and V are then the same distribution (ties count ½)
    elif dist.name == "normal":
        poi = float(ndtr(shift / math.sqrt(2)))
    else:  # P(C > V) = E[F(X + shift)]: Monte Carlo over the curriculum's X, exact over V
        poi = float(dist.cdf(cur.sample(rng, (TRUTH_DRAWS,)) + shift).mean())
    gain = cur.mean + shift - dist.mean
    out = {
        "mean": cur.mean + shift,
        "gain": gain,
        "improvement": gain / (target - dist.mean),
        "probability_of_improvement": poi,
    }
    if dist.floor is not None:  # the median of C − V: the shift where C − V is symmetric, else Monte Carlo
        draws = cur.sample(rng, (TRUTH_DRAWS,)) + shift - dist.sample(rng, (TRUTH_DRAWS,))
        out["median_gain"] = shift if cur is dist else float(np.median(draws))
    return out


def _target(dist: Distribution) -> float:
    return dist.target if dist.target is not None else dist.mean + TARGET_SDS * dist.sd


def run_cell(
    dist: Distribution, effect: float, n: int, reps: int, truth: dict[str, float], rng: np.random.Generator
) -> Cell:
    """Draw ``reps`` replications of n paired seeds and measure every figure's coverage (and, at effect 0, size).

    The means and the gain go through ``stats.mean_interval`` over all replications at once;
    Fieller's interval, the logit-DeLong interval and the sign-flip test one replication at a time.
    """
    target = _target(dist)
    cur = dist.curriculum or dist
    c = cur.sample(rng, (reps, n)) + effect * cur.sd
    v = dist.sample(rng, (reps, n))
    cell = Cell(dist.name, effect, n)

    def share(low: np.ndarray, high: np.ndarray, value: float) -> float:
        return float(np.mean((low <= value) & (value <= high)))

    gain_low, gain_high = stats.mean_interval(c - v, axis=1)
    cell.coverage["mean"] = share(*stats.mean_interval(c, axis=1), truth["mean"])
    cell.coverage["gain"] = share(gain_low, gain_high, truth["gain"])
    floor = dict.fromkeys(FLOOR_INTERVALS, (0, 0))

    def count(key: str, found: tuple[float, float] | None, value: float) -> None:
        if found is not None:
            covered, shown = floor[key]
            floor[key] = (covered + int(found[0] <= value <= found[1]), shown + 1)

    detected = 0
    printed = printed_p = covered_i = covered_p = rejected = 0
    for r in range(reps):
        here = dist.floor is not None and floors.at_floor(v[r], dist.floor)
        detected += here
        found = None
        if v[r].mean() < target:  # else compare says "vanilla reached T": no I, no interval
            found = stats.fieller_improvement(target, c[r], v[r])
            if found is not None:
                printed += 1
                covered_i += found[0] <= truth["improvement"] <= found[1]
        found_p = stats.logit_poi_interval(c[r], v[r])
        if found_p is not None:  # None: the placement values do not vary, and compare prints no interval
            printed_p += 1
            covered_p += found_p[0] <= truth["probability_of_improvement"] <= found_p[1]
        if here:  # the intervals a floor row prints, on the replications the detector calls at a floor
            d = c[r] - v[r]
            count("gain", (gain_low[r], gain_high[r]) if n >= 2 else None, truth["gain"])
            count("gain_sign_flip", sign_flip_interval(d, rng), truth["gain"])
            count("median_gain", floors.sign_test_interval(d), truth["median_gain"])
            count("improvement", found, truth["improvement"])
            count("probability_of_improvement", found_p, truth["probability_of_improvement"])
        if effect == 0 and cur is dist:  # a null only where C and V are one distribution
            rejected += stats.sign_flip_p(c[r] - v[r], seed=r) < ALPHA
    cell.coverage["improvement"] = covered_i / printed if printed else None
    cell.printed = printed / reps
    cell.coverage["probability_of_improvement"] = covered_p / printed_p if printed_p else None
    cell.printed_p = printed_p / reps
    if effect == 0 and cur is dist:
        cell.size = rejected / reps
    if dist.floor is not None:
        cell.detected, cell.at_floor = detected / reps, floor
    return cell


def floor_coverage(cells: list[Cell], figure: str) -> tuple[float | None, Cell | None]:
    """The least coverage of ``figure``'s interval at a floor over the floor rows and effects, from the number of
    seeds at which it is printed (``stats.MIN_SEEDS``; the median's ``floors.MEDIAN_MIN_SEEDS``), and its cell."""
    need = floors.MEDIAN_MIN_SEEDS if figure == "median_gain" else stats.MIN_SEEDS.get(figure) or 0
    worst: tuple[float | None, Cell | None] = (None, None)
    for x in cells:
        covered, shown = x.at_floor.get(figure, (0, 0))
        if x.n >= need and shown and (worst[0] is None or covered / shown < worst[0]):
            worst = (covered / shown, x)
    return worst


def floor_verdict(figure: str, measured: float | None) -> bool:
    """Whether ``floors.FLOOR_COVERAGE`` still says what was measured: the measurement rounded down to a whole
    percent where the label prints it (under ``MIN_COVERAGE``), else at least ``MIN_COVERAGE`` both."""
    said = floors.FLOOR_COVERAGE[figure]
    if measured is None:
        return False
    if said < stats.MIN_COVERAGE:
        return math.floor(100 * measured + 1e-9) == round(100 * said)
    return measured >= stats.MIN_COVERAGE


def smallest_n(cells: list[Cell], figure: str) -> int | None:
    """The smallest n of the grid from which every rule cell (every distribution and effect; this n and above) covers.

    A cell covers when its coverage is at least ``stats.MIN_COVERAGE``; a cell of I with no
    printed interval does not. None when even the largest n fails.
    """
    rule = {d.name for d in DISTRIBUTIONS if d.in_rule}
    ok = {
        n: all((x.coverage[figure] or 0.0) >= stats.MIN_COVERAGE for x in cells if x.n == n and x.distribution in rule)
        for n in SEEDS
    }
    found = None
    for n in reversed(SEEDS):
        if not ok[n]:
            break
        found = n
    return found


def multiple_testing(rng: np.random.Generator, environments: int = MT_ENVIRONMENTS) -> dict[str, float]:
    """Six policies against one shared vanilla on ten seeds, no true effect, in ``environments`` environments.

    Returns
    -------
    dict
        ``any`` / ``any_holm``: the share of environments where some policy has p < 0.05,
        unadjusted and after Holm; ``studies`` / ``studies_holm``: the share of disjoint studies of
        ``MT_STUDY`` environments with at least 2 such environments; ``binomial`` /
        ``binomial_holm``: the same share as a Binomial(6, q) from the per-environment share q;
        ``n_studies``.
    """
    hits, hits_holm = np.zeros(environments, bool), np.zeros(environments, bool)
    for e in range(environments):
        vanilla = rng.normal(size=MT_SEEDS)
        p = [stats.sign_flip_p(rng.normal(size=MT_SEEDS) - vanilla, seed=e) for _ in range(MT_POLICIES)]
        hits[e] = min(p) < ALPHA
        hits_holm[e] = min(stats.holm(p)) < ALPHA
    studies = environments // MT_STUDY

    def at_least_two(h: np.ndarray) -> float:
        return float(np.mean(h[: studies * MT_STUDY].reshape(studies, MT_STUDY).sum(axis=1) >= 2))

    def binomial(q: float) -> float:
        return 1 - (1 - q) ** MT_STUDY - MT_STUDY * q * (1 - q) ** (MT_STUDY - 1)

    return {
        "any": float(hits.mean()),
        "any_holm": float(hits_holm.mean()),
        "studies": at_least_two(hits),
        "studies_holm": at_least_two(hits_holm),
        "binomial": binomial(float(hits.mean())),
        "binomial_holm": binomial(float(hits_holm.mean())),
        "n_studies": studies,
    }


def run_benchmark(reps: int, seed: int, log: Callable[[str], None]) -> dict:
    """Every cell, the size and the multiple-testing simulation; a dict for ``tables``."""
    cells: list[Cell] = []
    for i, dist in enumerate(DISTRIBUTIONS):
        for j, effect in enumerate(EFFECTS):
            truth = true_values(dist, effect, np.random.default_rng([seed, 1, i, j]))
            for n in SEEDS:
                cells.append(run_cell(dist, effect, n, reps, truth, np.random.default_rng([seed, 0, i, j, n])))
            log(f"{dist.name}, effect {effect}: done")
    mt = multiple_testing(np.random.default_rng([seed, 2]))
    log("multiple testing: done")
    return {"cells": cells, "multiple_testing": mt, "reps": reps, "seed": seed}


def _pct(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.1f} %"


def _of(share: float, total: int) -> str:
    return f"{_pct(share)} ({round(share * total)} of {total})"


PRINTED = {"improvement": "printed", "probability_of_improvement": "printed_p"}
"""The figures whose interval can be absent at any n, and the Cell field with the share printed."""


def _covers(x: float | None) -> str:
    text = _pct(x)
    return text if x is not None and x >= stats.MIN_COVERAGE else f"**{text}**"


def _effect(e: float) -> str:
    return f"{e:g}"


def tables(result: dict) -> str:
    """The coverage tables, the smallest n per figure against ``MIN_SEEDS``, the size and multiple testing."""
    cells: list[Cell] = result["cells"]
    by = {(x.distribution, x.effect, x.n): x for x in cells}
    head = "| figure | distribution | " + " | ".join(f"n = {n}" for n in SEEDS) + " |"
    rule = "|---|---|" + "---:|" * len(SEEDS)
    out = [
        "**Coverage, the worst effect** (the least coverage over effects 0, 0.5 and 1.5, and that effect; "
        f"bold: under {100 * stats.MIN_COVERAGE:.0f} %; for I and P(C > V) also the share of replications with a "
        "printed interval at that effect):",
        "",
        head,
        rule,
    ]
    for figure in FIGURES:
        for dist in DISTRIBUTIONS:
            row = []
            for n in SEEDS:
                worst = min(
                    (by[dist.name, e, n] for e in EFFECTS),
                    key=lambda x: -1.0 if x.coverage[figure] is None else x.coverage[figure],
                )
                text = f"{_covers(worst.coverage[figure])} at {_effect(worst.effect)}"
                if figure in PRINTED:
                    text += f", {_pct(getattr(worst, PRINTED[figure]))} printed"
                row.append(text)
            out.append(f"| {figure} | {dist.label} | " + " | ".join(row) + " |")
    out += [
        "",
        "**Coverage, every cell** (for I and P(C > V), the share printed in parentheses):",
        "",
        "| figure | distribution | effect | " + " | ".join(f"n = {n}" for n in SEEDS) + " |",
        "|---|---|---:|" + "---:|" * len(SEEDS),
    ]
    for figure in FIGURES:
        for dist in DISTRIBUTIONS:
            for e in EFFECTS:
                row = []
                for n in SEEDS:
                    x = by[dist.name, e, n]
                    text = _covers(x.coverage[figure])
                    row.append(f"{text} ({_pct(getattr(x, PRINTED[figure]))})" if figure in PRINTED else text)
                out.append(f"| {figure} | {dist.label} | {_effect(e)} | " + " | ".join(row) + " |")
    rule_names = ", ".join(d.name for d in DISTRIBUTIONS if d.in_rule)
    out += [
        "",
        f"**The smallest n** from which every rule cell ({rule_names}; every effect; that n and every larger n "
        f"of the grid) covers at least {100 * stats.MIN_COVERAGE:.0f} %, against `stats.MIN_SEEDS`:",
        "",
        "| figure | measured smallest n | `MIN_SEEDS` | verdict |",
        "|---|---:|---:|---|",
    ]
    for figure in FIGURES:
        measured = smallest_n(cells, figure)
        said = stats.MIN_SEEDS[figure]
        shown = str(measured) if measured is not None else f"none up to {SEEDS[-1]}"
        said_text = str(said) if said is not None else "None (never printed)"
        verdict = "holds" if measured == said else f"**MIN_SEEDS says {said_text}, measured {shown}**"
        out.append(f"| {figure} | {shown} | {said_text} | {verdict} |")
    out += ["", *floor_tables(cells, result["reps"])]
    out += [
        "",
        f"**Size of the sign-flip test** at effect 0: the share of replications with p < {ALPHA:g} "
        "(the exact test's smallest p is 2 / 2^n: 0.25 at n = 3, 0.0625 at n = 5, so it cannot reject there):",
        "",
        "| distribution | " + " | ".join(f"n = {n}" for n in SEEDS) + " |",
        "|---|" + "---:|" * len(SEEDS),
    ]
    for dist in DISTRIBUTIONS:
        if dist.curriculum is None:  # vanilla-floor's effect 0 is no null: its curriculum leaves the floor
            out.append(f"| {dist.label} | " + " | ".join(_pct(by[dist.name, 0.0, n].size) for n in SEEDS) + " |")
    mt = result["multiple_testing"]
    out += [
        "",
        f"**Multiple testing**: {MT_SEEDS} seeds, {MT_POLICIES} policies sharing one vanilla, no true effect "
        f"(normal rewards), {MT_ENVIRONMENTS} simulated environments:",
        "",
        "| share | unadjusted | Holm |",
        "|---|---:|---:|",
        f"| environments where some policy has p < {ALPHA:g} | {_of(mt['any'], MT_ENVIRONMENTS)} "
        f"| {_of(mt['any_holm'], MT_ENVIRONMENTS)} |",
        f"| {MT_STUDY}-environment studies with at least 2 such environments ({mt['n_studies']} disjoint studies) "
        f"| {_of(mt['studies'], mt['n_studies'])} | {_of(mt['studies_holm'], mt['n_studies'])} |",
        f"| the same, as Binomial({MT_STUDY}, share of environments) | {_pct(mt['binomial'])} "
        f"| {_pct(mt['binomial_holm'])} |",
    ]
    return "\n".join(out)


def _with_error(covered: int, shown: int) -> str:
    if not shown:
        return "—"
    p = covered / shown
    text = f"{100 * p:.1f} ± {100 * math.sqrt(p * (1 - p) / shown):.1f} %"
    return text if p >= stats.MIN_COVERAGE else f"**{text}**"


def floor_tables(cells: list[Cell], reps: int) -> list[str]:
    """The intervals at a floor, cell by cell with their Monte-Carlo error, and the least of each against
    ``floors.FLOOR_COVERAGE``."""
    by = {(x.distribution, x.effect, x.n): x for x in cells}
    rows = [d for d in DISTRIBUTIONS if d.floor is not None]
    out = [
        "**Intervals at a floor** (the floor rows, on the replications `floors.at_floor` calls at a floor: at least "
        "half of vanilla's seeds within 1 % of the floor, their share in each first line; coverage ± one Monte-Carlo "
        "standard error, √(p (1 − p) / m) over the m of them with an interval, m in parentheses; bold: under "
        f"{100 * stats.MIN_COVERAGE:.0f} %):",
        "",
        "| distribution | effect | interval | " + " | ".join(f"n = {n}" for n in SEEDS) + " |",
        "|---|---:|---|" + "---:|" * len(SEEDS),
    ]
    for dist in rows:
        for e in EFFECTS:
            cell = [by[dist.name, e, n] for n in SEEDS]
            shares = " | ".join(f"{_pct(x.detected)} of {reps:,}" for x in cell)
            out.append(f"| {dist.name} | {_effect(e)} | at a floor | {shares} |")
            for key, label in FLOOR_INTERVALS.items():
                texts = [f"{_with_error(*x.at_floor[key])} ({x.at_floor[key][1]:,})" for x in cell]
                out.append(f"| {dist.name} | {_effect(e)} | {label} | " + " | ".join(texts) + " |")
    out += [
        "",
        "**The least coverage at a floor**, over both floor rows and every effect, from the number of seeds at "
        "which the figure gets an interval, against `floors.FLOOR_COVERAGE` (what a floor row prints in place "
        f'of "95 %" where it is under {100 * stats.MIN_COVERAGE:.0f} %):',
        "",
        "| figure | interval | least coverage | where | `FLOOR_COVERAGE` | verdict |",
        "|---|---|---:|---|---:|---|",
    ]
    for key in floors.FLOOR_COVERAGE:
        measured, where = floor_coverage(cells, key)
        said = floors.FLOOR_COVERAGE[key]
        place = f"{where.distribution}, effect {_effect(where.effect)}, n = {where.n}" if where else "—"
        printed = "printed with it" if said < stats.MIN_COVERAGE else "95 % keeps its word"
        verdict = "holds" if floor_verdict(key, measured) else f"**measured {_pct(measured)}, says {_pct(said)}**"
        out.append(
            f"| {key} | {FLOOR_INTERVALS[key]} | {_pct(measured)} | {place} | {_pct(said)} ({printed}) | {verdict} |"
        )
    return out


READING = (
    "Reading it. The percentile bootstrap these intervals replace covered 75 % at 3 seeds and about 90 % at 10 "
    "(its gain: 0.75, 0.84, 0.90 and 0.93 at n = 3, 5, 10, 20 on normal seeds at effect 0.5, in a first look "
    "of 1,000 replications with 2,000 resamples each, made while choosing the rules). The paired gain's "
    "t-interval holds everywhere, because a difference of two "
    "runs of one shape is nearly symmetric. A single mean is the hard case: skewed seeds pull its t-interval "
    "under 93 % at every n here, so the tool gives a mean no interval and leads with the gain. I's Fieller "
    "interval needs 10 seeds (bimodal seeds at a large effect fail below), and is sometimes unbounded, which the "
    "tool reports as such. P(C > V)'s logit interval is wide at 3 seeds (a t quantile of 4.3) and covers; where "
    "every run of one kind beats every run of the other its variance is 0 and no interval is given. The "
    "lognormal of the rule has σ = 0.5. The σ = 1 stress row was printed, not judged: a single mean fails there "
    "at every n, I at 10 and P(C > V) at a large effect, so a user whose seeds are that skewed should read the "
    "gain and its p first. The sign-flip test holds its size (4.9-5.7 % at 10 and 20 seeds, and it cannot reject "
    "at all below 6 seeds: its smallest p is 2 / 2^n), and Holm brings the six-policy study's false wins from "
    "22 % of environments to 5 %. At a floor (the two floor rows, on the replications where half of vanilla's seeds "
    "sit at it) the paired gain's t-interval covers 91.7-99.7 %, under 93 % in vanilla-floor at 5 and 10 seeds: "
    "where the seeds drew none of vanilla's rare good runs, vanilla's mean looks lower than it is. The sign-flip "
    "interval of the same mean is no better (91.4 % there), since no interval of a mean can see runs the seeds "
    "did not draw. The sign-test interval of the median gain covers at least 95 % in every floor cell from 6 seeds, "
    "as it must at any shape of seeds; so a floor row prints it, named the median, beside the mean's t-interval, "
    "which carries its measured 91 % in place of 95 % (`floors.FLOOR_COVERAGE`). I's Fieller interval (87.8 % in "
    "the floor row at 10 seeds) carries 87 %; P(C > V)'s logit-DeLong interval covers 95.5 % or more at a floor "
    "and keeps its 95 %."
)
"""How to read the tables, written under them."""


def write_docs(result: dict, text: str, command: str, elapsed: float, path: Path) -> None:
    """Put the protocol, the tables and the command under "## Interval coverage" in ``path``."""
    reps, seed = result["reps"], result["seed"]
    se = math.sqrt(0.95 * 0.05 / reps)
    protocol = (
        "Written by `python -m benchmarks.coverage_bench` (`make coverage-bench`). It measures how often "
        "each 95 % interval of `engine/method/stats.py` contains the truth, by calling the product's "
        "functions directly (`mean_interval`, `fieller_improvement`, `logit_poi_interval`, `sign_flip_p`, "
        "`holm`), so n below `MIN_SEEDS` is measured too. Cells: n = 3, 5, 10 and 20 seeds; one run's reward "
        "across seeds is `normal` N(0, 1), `lognormal` exp(N(0, 0.5²)) (skewed) or `bimodal` "
        "(stall-or-solve: N(6, 1) with probability 0.3, else N(0, 1)); `lognormal-1` exp(N(0, 1)) and "
        "two floor rows are stress rows, printed but not part of the rule: `floor` (80 % of seeds exactly at the "
        "reward floor 0, the rest N(4, 1) above it, as the study's acrobot vanilla seeds sat at −500) and "
        "`vanilla-floor` (the case issue 33 names: vanilla 90 % at the floor, the rest N(4, 1); every curriculum "
        "seed N(4, 1), off the floor; T = 14, as acrobot's T is 450 above its floor, 3.6 times the 126 of its one "
        "vanilla seed off it). The curriculum's reward is a draw of the same distribution (vanilla-floor: its "
        "own) plus effect · sd (effect 0, 0.5, 1.5; sd that distribution's standard deviation), vanilla's an "
        "independent draw paired by seed index, and the target T = μ + 3 sd (vanilla-floor: 14). True values: "
        "the means, the gain effect · sd, I of the means (μ_C − μ_V) / (T − μ_V) = effect / 3 (vanilla-floor: "
        "the gain 3.6 + effect, I = gain / 13.6), and P(C > V) (Φ(effect / √2) for normal, ½ at effect 0 where "
        "C and V share a distribution, "
        f"otherwise a seeded Monte Carlo mean of the exact CDF over {TRUTH_DRAWS:,} draws). Each cell has "
        f"{reps:,} replications (seed {seed}, numpy `default_rng`), so a coverage of 95 % is measured to about "
        f"±{100 * se:.1f} points (one standard error). Coverage is the share of replications whose interval "
        "contains the truth; for I only over the replications where `compare` prints an interval (mean V "
        "short of T and Fieller's interval finite), and for P(C > V) only where its placement values vary "
        "(not every curriculum run above, or below, every vanilla run), each with the share printed. At a "
        "floor, on the replications `floors.at_floor` calls at a floor, the intervals a floor row prints are "
        "measured with their Monte-Carlo error: the t-interval of the mean gain, the sign-flip interval of "
        "the same mean (Hartigan's subset means, a candidate not chosen), the sign-test interval of the median "
        "gain against the true median of C − V (Monte Carlo where C − V is not symmetric), Fieller's and "
        "logit-DeLong's. A figure's interval is justified from the "
        f"smallest n from which every rule cell covers at least {100 * stats.MIN_COVERAGE:.0f} % "
        f"(`MIN_COVERAGE`), judged on the worst effect. The whole run took {elapsed:.0f} s on this machine."
    )
    section = "\n".join(
        [
            SECTION,
            "",
            "```",
            command,
            "```",
            "",
            textwrap.fill(protocol, 100),
            "",
            text,
            "",
            textwrap.fill(READING, 100),
        ]
    )
    replace_section(path, SECTION, section)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print its tables, and record them with ``--write`` (see ``--help``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.coverage_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--reps", type=int, default=2000, help="replications per cell (default 2000)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every draw (default 0)")
    parser.add_argument("--write", type=Path, help="record the tables under '## Interval coverage' in this file")
    args = parser.parse_args(argv)
    if args.reps < 1:
        parser.error(f"--reps: {args.reps} is not allowed; it must be at least 1")
    started = time.perf_counter()
    result = run_benchmark(args.reps, args.seed, log=lambda line: print(line, file=sys.stderr, flush=True))
    elapsed = time.perf_counter() - started
    text = tables(result)
    print(text)
    print(f"\nelapsed {elapsed:.0f} s ({args.reps} replications per cell, seed {args.seed})")
    if args.write:
        write_docs(result, text, command_line("benchmarks.coverage_bench", argv), elapsed, args.write)
        print(f"recorded in {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
