"""The comparison statistics against values computed by hand, from printed tables, or by brute force.

The t quantiles come from a printed Student-t table (two-sided 95 %): 4.303 at 2 degrees of
freedom, 2.262 at 9, 2.093 at 19. A wrong confidence level (0.999, say) changes every interval
here, and the small coverage simulation at n = 3 fails outright.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from engine.method.stats import (
    MIN_SEEDS,
    compare,
    fieller_improvement,
    format_estimate,
    gain_leads,
    headline,
    holm,
    iqm,
    logit_poi_interval,
    mean_interval,
    probability_of_improvement,
    sign_flip_p,
)

T = -200.0
C = [-300.0, -250.0, -420.0]
V = [-400.0, -380.0, -290.0]
T_TABLE = {3: 4.302653, 10: 2.262157, 20: 2.093024}
"""Two-sided 95 % Student-t quantiles by number of seeds (n − 1 degrees of freedom), from a printed table."""


def ten_seeds(shift: float = 30.0, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(-300 + shift, 40, 10), rng.normal(-330, 40, 10)


def test_the_paired_gain_interval_is_the_t_interval_by_hand_at_three_seeds():
    got = compare(T, C, V, seed=0)
    # gains 100, 130, -130: mean 33.33, sd sqrt(((66.67)² + (96.67)² + (163.33)²) / 2) = 142.24
    sd = math.sqrt((66.67**2 + 96.67**2 + 163.33**2) / 2)
    half = T_TABLE[3] * sd / math.sqrt(3)
    assert got["gain"]["value"] == pytest.approx(100 / 3)
    assert got["gain"]["low"] == pytest.approx(100 / 3 - half, abs=0.05)
    assert got["gain"]["high"] == pytest.approx(100 / 3 + half, abs=0.05)


def test_a_mean_reward_gets_no_interval_since_none_covers_skewed_seeds_but_the_t_interval_is_right():
    rng = np.random.default_rng(3)
    c20, v20 = rng.normal(-280, 40, 20), rng.normal(-330, 40, 20)
    got = compare(T, c20, v20, seed=0)["curriculum"]
    assert got["low"] is None and "none reached 93 % coverage on skewed seeds" in got["note"]
    low, high = mean_interval(c20)
    half = T_TABLE[20] * float(np.std(c20, ddof=1)) / math.sqrt(20)
    assert (low, high) == (pytest.approx(c20.mean() - half), pytest.approx(c20.mean() + half))


def test_probability_of_improvement_has_no_interval_when_every_run_beats_every_other():
    got = compare(T, [5.0 + i for i in range(10)], [float(-i) for i in range(10)], seed=0)
    assert got["probability_of_improvement"]["value"] == 1.0
    assert got["probability_of_improvement"]["low"] is None
    assert "every curriculum run beats every vanilla run" in got["probability_of_improvement"]["note"]


def test_below_the_measured_number_of_seeds_a_figure_gets_its_value_and_the_reason():
    got = compare(T, C, V, seed=0)
    assert got["improvement"]["low"] is None and got["improvement"]["high"] is None
    assert f"it needs {MIN_SEEDS['improvement']}" in got["improvement"]["note"]
    assert got["probability_of_improvement"]["low"] is not None, "3 unseparated seeds give P(C > V) an interval"
    assert format_estimate(got["improvement"], 3, percent=True).endswith(
        "(3 seeds cannot give a 95 % interval of I of the means (it needs 10))"
    )
    two = compare(T, C[:2], V[:2], seed=0)
    assert two["gain"]["low"] is None and "2 seeds cannot give" in two["gain"]["note"]
    assert two["iqm_curriculum"] is None


def test_fieller_interval_is_where_the_paired_t_test_does_not_reject():
    c, v = ten_seeds()
    low, high = fieller_improvement(T, c, v)
    a, b = c - v, T - v

    def accepted(theta: float) -> bool:  # the t-test of mean(a − θ b) = 0 at the table's quantile
        z = a - theta * b
        return abs(z.mean()) <= T_TABLE[10] * z.std(ddof=1) / math.sqrt(10)

    grid = np.linspace(-1.0, 1.0, 200_001)
    inside = grid[[accepted(x) for x in grid]]
    assert low == pytest.approx(inside.min(), abs=2e-5) and high == pytest.approx(inside.max(), abs=2e-5)
    got = compare(T, c, v, seed=0)["improvement"]
    assert (got["low"], got["high"]) == (pytest.approx(low), pytest.approx(high))
    assert low < got["value"] < high


def test_fieller_gives_no_finite_interval_when_vanilla_is_within_noise_of_the_target():
    rng = np.random.default_rng(5)
    v = rng.normal(-205, 40, 10)  # mean shortfall ~5 against a spread of 40
    c = v + rng.normal(3, 5, 10)
    assert fieller_improvement(T, c, v) is None
    got = compare(T, c, v, seed=0)
    if not got["vanilla_reached_target"]:
        assert got["improvement"]["low"] is None and "no finite interval" in got["improvement"]["note"]
        assert gain_leads(got, T)


def test_probability_of_improvement_and_its_logit_delong_interval_by_hand():
    # pairs (C_i > V_j): -300 beats -400, -380; -250 beats all three; -420 beats none -> 5 of 9
    assert probability_of_improvement(C, V) == pytest.approx(5 / 9)
    assert probability_of_improvement([1.0, 2.0], [2.0, 0.0]) == pytest.approx((0 + 1 + 0.5 + 1) / 4)
    c, v = ten_seeds()
    wins = [[1.0 if ci > vj else 0.5 if ci == vj else 0.0 for vj in v] for ci in c]
    p = sum(map(sum, wins)) / 100
    rows = [sum(r) / 10 for r in wins]
    cols = [sum(wins[i][j] for i in range(10)) / 10 for j in range(10)]
    var = np.var(rows, ddof=1) / 10 + np.var(cols, ddof=1) / 10
    half = T_TABLE[10] * math.sqrt(var) / (p * (1 - p))
    logit = math.log(p / (1 - p))
    low, high = logit_poi_interval(c, v)
    assert low == pytest.approx(1 / (1 + math.exp(-(logit - half))))
    assert high == pytest.approx(1 / (1 + math.exp(-(logit + half))))


def test_sign_flip_p_by_brute_force_and_its_draws_near_the_exact_value():
    d = [100.0, 130.0, -130.0, 20.0, 55.0]
    exact = np.mean(
        [
            abs(sum(s * x for s, x in zip(signs, d, strict=True))) >= abs(sum(d)) - 1e-9
            for signs in itertools.product((1, -1), repeat=5)
        ]
    )
    assert sign_flip_p(d) == pytest.approx(exact)
    assert sign_flip_p([1.0, 2.0, 3.0]) == pytest.approx(2 / 8)  # three seeds can never reach p < 0.05
    rng = np.random.default_rng(0)
    d17 = rng.normal(0.4, 1, 17)
    sums = np.abs(np.array(list(itertools.product((1.0, -1.0), repeat=17))) @ d17)
    assert sign_flip_p(d17, seed=3) == pytest.approx(float(np.mean(sums >= abs(d17.sum()) - 1e-9)), abs=0.01)


def test_holm_against_a_worked_example():
    # sorted: 0.005·4 = 0.02; 0.01·3 = 0.03; 0.03·2 = 0.06; max(0.06, 0.04·1) = 0.06; in the input order
    assert holm([0.03, 0.005, 0.04, 0.01]) == pytest.approx([0.06, 0.02, 0.06, 0.03])
    assert holm([0.9, 0.8]) == pytest.approx([1.0, 1.0])


def test_the_gain_interval_covers_95_percent_at_three_seeds():
    # A level other than 95 % (0.999, or 0.9) moves coverage far outside this band.
    rng = np.random.default_rng(11)
    gains = rng.normal(2.0, 3.0, size=(4000, 3))
    low, high = mean_interval(gains, axis=1)
    coverage = float(np.mean((low <= 2.0) & (high >= 2.0)))
    assert 0.935 <= coverage <= 0.965


def test_passing_the_target_is_reaching_it():
    # the review's CartPole seed: T = 475, vanilla 500 passed it
    got = compare(475.0, [417.4, 430.0, 460.0], [500.0, 480.0, 490.0], seed=0)
    assert got["vanilla_reached_target"] is True
    assert got["improvement"]["value"] is None
    assert gain_leads(got, 475.0)
    one = compare(475.0, [475.0, 500.0, 400.0], [375.0, 375.0, 375.0], seed=0)
    # shortfalls: C 0, 0, 75 -> mean C = 458.33 is 16.67 short; V 100 short: I = 83.3 %, not more for passing T
    assert one["improvement"]["value"] == pytest.approx((100 - 50 / 3) / 100)


def test_seeds_won_counts_matched_pairs_and_the_headline_gives_both():
    got = compare(T, C, V, seed=0)
    assert got["seeds_won"] == 2  # -300 > -400, -250 > -380, -420 < -290
    text = headline(got, T)
    # every one of the 8 sign flips of 100, 130, −130 reaches |sum| ≥ 100 (the smallest is 100 + 130 − 130): p = 1
    assert text.startswith("C − V = +33.3 [") and " · I = +" in text and text.endswith("p = 1.00 · seeds won 2 of 3")
    assert gain_leads(got, T), "I has no interval at 3 seeds: the gain leads"
    c, v = ten_seeds()
    ten = compare(T, c, v, seed=0)
    assert ten["improvement"]["low"] is not None and not gain_leads(ten, T)
    assert headline(ten, T).startswith("I = ")


def test_the_same_seed_gives_the_same_figures_and_json_has_no_nan():
    c, v = ten_seeds()
    first, again = compare(T, c, v, seed=7), compare(T, c, v, seed=7)
    assert first == again
    json.dumps(first, allow_nan=False)


def test_iqm_by_hand():
    assert iqm([1.0, 2.0, 3.0, 100.0]) == 2.5  # the middle two of four
    assert iqm([5.0, 1.0, 3.0, 2.0, 4.0, 100.0, -50.0, 6.0]) == pytest.approx((2 + 3 + 4 + 5) / 4)
    # ten seeds: two trimmed from each end, the middle six averaged
    assert iqm([float(x) for x in range(10)]) == pytest.approx((2 + 3 + 4 + 5 + 6 + 7) / 6)
    assert iqm([1.0, 2.0, 3.0]) is None


def test_format_estimate_writes_the_issues_example():
    text = format_estimate({"value": -0.355, "low": -0.801, "high": 0.12}, 10, percent=True)
    assert text == "−35.5 % [−80.1, +12.0] (95 % CI, 10 seeds)"
    assert format_estimate({"value": None, "low": None, "high": None}, 3) == "undefined"


@pytest.mark.parametrize(("c", "v"), [([1.0], [1.0, 2.0]), ([], []), ([1.0, math.nan], [1.0, 2.0])])
def test_bad_inputs_are_refused(c, v):
    with pytest.raises(ValueError, match="curriculum and vanilla"):
        compare(T, c, v, seed=0)


def test_a_gain_against_domain_randomization_is_written_c_minus_dr_not_c_minus_v():
    from engine.method.comparison import headlines
    from engine.method.stats import compare

    c = compare(-200.0, [-300.0, -250.0, -320.0], [-400.0, -380.0, -290.0], seed=0)
    lines = headlines({"target_reward": -200.0, "vs_vanilla": c, "vs_domain_randomization": c})
    assert "C − V = " in lines[0], lines[0]
    assert "C − DR = " in lines[1] and "C − V" not in lines[1], lines[1]


# Intervals at a floor (docs/study-protocol.md, "Intervals at a floor"). The acrobot_continuous row of the
# study, fixed policy, at equal t: 9 of 10 vanilla seeds at the floor −500.
ACROBOT_T, ACROBOT_FLOOR = -50.0, -500.0
ACROBOT_V = [-500.0] * 9 + [-374.3]
ACROBOT_C = [-374.0, -296.6, -500.0, -303.3, -382.2, -493.6, -491.7, -456.2, -454.2, -500.0]


def test_a_row_is_at_a_floor_where_half_its_vanilla_seeds_are_within_one_percent_of_it():
    from engine.method.floors import at_floor

    assert at_floor([-500.0] * 5 + [-120.0] * 5, -500.0), "5 of 10: at least half"
    assert not at_floor([-500.0] * 4 + [-120.0] * 6, -500.0), "4 of 10: fewer than half"
    # 1 % of |−500| is 5: −505 and −495 are at it, −494.9 is not
    assert at_floor([-505.0, -495.0, -300.0, -300.0], -500.0)
    assert not at_floor([-494.9, -494.9, -300.0], -500.0)
    assert at_floor([0.0, 0.0, 3.0], 0.0) and not at_floor([0.001, 0.0, 3.0], 0.0), "at a floor of 0: exactly 0"
    assert not at_floor(ACROBOT_V, None), "a family without a floor"
    for bad in (math.nan, math.inf, "−500", True):
        with pytest.raises(ValueError, match="floor"):
            at_floor(ACROBOT_V, bad)
    with pytest.raises(ValueError, match="baseline"):
        at_floor([], -500.0)


def test_the_sign_test_interval_is_scipys_sign_test_inverted():
    from scipy.stats import binom, binomtest

    from engine.method.floors import sign_test_interval, sign_test_rank

    for n in (6, 10, 20):
        k, level = sign_test_rank(n)
        assert level == pytest.approx(1 - 2 * binom.cdf(k - 1, n, 0.5))
        assert level >= 0.95 > 1 - 2 * binom.cdf(k, n, 0.5), "the largest rank that keeps 95 %"
        d = np.sort(np.random.default_rng(n).normal(1.0, 2.0, n))
        low, high = sign_test_interval(d)
        # between each pair of neighbouring differences, scipy's two-sided sign test accepts θ or not
        for theta in [d[0] - 1.0, *((d[:-1] + d[1:]) / 2), d[-1] + 1.0]:
            accepted = binomtest(int(np.sum(d > theta)), n, 0.5).pvalue > 0.05
            assert accepted == (low < theta < high), (n, theta)
    assert sign_test_rank(5) is None and sign_test_interval([1.0, 2.0, 3.0, 4.0, 5.0]) is None, "93.75 % at most"


def test_the_sign_test_interval_covers_the_median_of_vanilla_floor_seeds_at_its_level():
    from engine.method.floors import sign_test_interval

    # vanilla 90 % at the floor 0, else N(4, 1); the curriculum N(4, 1): C − V has median 4 − ε, found here
    # from a million draws; 10 seeds give [d(2), d(9)], sure of 1 − 2 · 11 / 1024 = 97.85 % at any shape
    rng = np.random.default_rng(2)

    def draw(shape):
        c = rng.normal(4.0, 1.0, shape)
        return c - np.where(rng.random(shape) < 0.9, 0.0, rng.normal(4.0, 1.0, shape))

    median = float(np.median(draw(1_000_000)))
    d = draw((3000, 10))
    covered = np.mean([low <= median <= high for low, high in map(sign_test_interval, d)])
    assert 0.97 <= covered <= 0.99, covered  # ± 0.26 points per standard error; rank 3 would give 89 %


def test_at_a_floor_the_gain_gets_its_median_with_a_sign_test_interval_and_no_95_label_that_fails():
    from engine.method.floors import FLOOR_COVERAGE

    got = compare(ACROBOT_T, ACROBOT_C, ACROBOT_V, seed=0, floor=ACROBOT_FLOOR)
    assert got["at_floor"]
    # d = C − V: 126.0, 203.4, 0.0, 196.7, 117.8, 6.4, 8.3, 43.8, 45.8, −125.7; sorted, the middle two are
    # 43.8 and 45.8, and the 2nd smallest and 2nd largest 0.0 and 196.7
    median = got["median_gain"]
    assert median["value"] == pytest.approx(44.8)
    assert (median["low"], median["high"]) == (pytest.approx(0.0), pytest.approx(196.7))
    assert median["label"] == "95 % sign-test CI of the median"
    # the mean's t-interval stays, named by the coverage measured at a floor
    plain = compare(ACROBOT_T, ACROBOT_C, ACROBOT_V, seed=0)
    assert (got["gain"]["low"], got["gain"]["high"]) == (plain["gain"]["low"], plain["gain"]["high"])
    assert got["gain"]["label"] == f"CI covering {100 * FLOOR_COVERAGE['gain']:.0f} % at a floor"
    assert format_estimate(got["gain"], 10, signed=True).endswith(
        f"(CI covering {100 * FLOOR_COVERAGE['gain']:.0f} % at a floor, 10 seeds)"
    )
    assert "label" in got["improvement"] and "label" not in got["probability_of_improvement"], "P keeps its 95 %"
    line = headline(got, ACROBOT_T)
    assert "median C − V = +44.8 [+0.0, +196.7] (95 % sign-test CI of the median, 10 seeds)" in line
    assert line.count("95 %") == 1, "the only 95 % on a floor row is the median's"
    assert "at a floor" in headline(got, ACROBOT_T, compact=True)
    # the same seeds without a floor, or with only 4 of 10 at it: a row as before
    assert not plain["at_floor"] and "median_gain" not in plain and "label" not in plain["gain"]
    four = compare(ACROBOT_T, ACROBOT_C, [-500.0] * 4 + [-374.3] * 6, seed=0, floor=ACROBOT_FLOOR)
    assert not four["at_floor"] and "median_gain" not in four
    few = compare(ACROBOT_T, ACROBOT_C[:5], ACROBOT_V[:5], seed=0, floor=ACROBOT_FLOOR)
    assert few["median_gain"]["low"] is None and "it needs 6" in few["median_gain"]["note"]


def test_the_benchs_sign_flip_candidate_is_the_sign_flip_test_inverted_by_brute_force():
    from benchmarks.coverage_bench import sign_flip_interval

    d = np.random.default_rng(4).normal(0.5, 1.0, 10)
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=10)))
    low, high = sign_flip_interval(d, np.random.default_rng(0))

    def accepted(theta: float) -> bool:  # neither one-sided sign-flip p of mean(d − θ) at or under 2.5 %
        sums, observed = signs @ (d - theta), (d - theta).sum()  # the identity's sum, to rounding
        return np.mean(sums >= observed - 1e-9) > 0.025 and np.mean(sums <= observed + 1e-9) > 0.025

    step = 1e-4
    for end, outward in ((low, -1.0), (high, 1.0)):  # accepted just inside each end, rejected just outside
        assert accepted(end - outward * step) and not accepted(end + outward * step), end


def test_an_experiments_summary_keeps_its_familys_floor_and_says_which_comparisons_sit_at_it():
    from engine.method.comparison import current_summary, figure_cell, summarize

    rows = [
        {"seed": i, "curriculum": c, "vanilla": v, "vanilla_design_cost": -300.0 - i, "timesteps": 1, "design_cost": 1}
        for i, (c, v) in enumerate(zip(ACROBOT_C, ACROBOT_V, strict=True))
    ]
    plan = {"start": None, "target": {}, "ordering": {}, "ordering_rule": "experiment"}
    summary = summarize(rows, ACROBOT_T, seed=0, plan=plan, floor=ACROBOT_FLOOR)
    assert summary["reward_floor"] == ACROBOT_FLOOR
    assert summary["vs_vanilla"]["at_floor"] and not summary["vs_vanilla_design_cost"]["at_floor"]
    assert "at a floor" in figure_cell(summary["vs_vanilla"], "gain", {"signed": True})
    assert "95 % CI" in figure_cell(summary["vs_vanilla_design_cost"], "gain", {"signed": True})
    # a format-2 summary is recomputed with the floor it kept
    again = current_summary({**summary, "format": 2}, {"evaluation": {"seed": 0}})
    assert again["vs_vanilla"]["median_gain"] == summary["vs_vanilla"]["median_gain"]
