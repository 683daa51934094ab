"""The comparison statistics against values computed by hand or by brute force over every resample.

With 3 seeds a bootstrap resample is one of 3³ = 27 equally likely ordered draws, and every
distinct value it can give has probability at least 1/27 ≈ 3.7 % > 2.5 %. So the 95 %
percentile interval of any statistic is exactly [min, max] of that statistic over the 27
draws, which a loop computes without the bootstrap.
"""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from engine.planning import improvement
from engine.stats import compare, format_estimate, iqm, probability_of_improvement

T = -200.0
C = [-300.0, -250.0, -420.0]
V = [-400.0, -380.0, -290.0]


def over_every_resample(statistic) -> tuple[float, float]:
    values = [statistic([C[i] for i in draw], [V[i] for i in draw]) for draw in itertools.product(range(3), repeat=3)]
    return min(values), max(values)


def test_the_means_and_their_intervals_are_the_extremes_of_the_27_resamples():
    got = compare(T, C, V, seed=0)
    assert got["seeds"] == 3
    assert got["curriculum"] == {"value": pytest.approx(-970 / 3), "low": -420.0, "high": -250.0}
    assert got["vanilla"] == {"value": pytest.approx(-1070 / 3), "low": -400.0, "high": -290.0}
    gains = [c - v for c, v in zip(C, V, strict=True)]  # 100, 130, -130
    assert got["gain"] == {"value": pytest.approx(100 / 3), "low": -130.0, "high": 130.0}
    assert min(gains) == -130.0


def test_the_improvement_of_the_means_by_hand_and_its_interval_by_brute_force():
    got = compare(T, C, V, seed=0)["improvement"]
    # mean V = -356.67 is 156.67 short of T, mean C = -323.33 is 123.33 short: (156.67 - 123.33) / 156.67
    assert got["value"] == pytest.approx((470 / 3 - 370 / 3) / (470 / 3))
    low, high = over_every_resample(lambda c, v: improvement(T, np.mean(v), np.mean(c)))
    assert (got["low"], got["high"]) == (pytest.approx(low), pytest.approx(high))


def test_probability_of_improvement_by_hand_and_by_brute_force():
    # pairs (C_i > V_j): -300 beats -400, -380; -250 beats all three; -420 beats none -> 5 of 9
    assert probability_of_improvement(C, V) == pytest.approx(5 / 9)
    # 1 vs 2: 0, 1 vs 0: 1, 2 vs 2: a tie, ½, 2 vs 0: 1
    assert probability_of_improvement([1.0, 2.0], [2.0, 0.0]) == pytest.approx((0 + 1 + 0.5 + 1) / 4)
    got = compare(T, C, V, seed=0)["probability_of_improvement"]
    low, high = over_every_resample(probability_of_improvement)
    assert got == {"value": pytest.approx(5 / 9), "low": pytest.approx(low), "high": pytest.approx(high)}


def test_passing_the_target_is_reaching_it():
    # the review's CartPole seed: T = 475, vanilla 500 passed it
    got = compare(475.0, [417.4, 430.0, 460.0], [500.0, 480.0, 490.0], seed=0)
    assert got["vanilla_reached_target"] is True
    assert got["improvement"]["value"] is None
    one = compare(475.0, [475.0, 500.0, 400.0], [375.0, 375.0, 375.0], seed=0)
    # shortfalls: C 0, 0, 75 -> mean C = 458.33 is 16.67 short; V 100 short: I = 83.3 %, not more for passing T
    assert one["improvement"]["value"] == pytest.approx((100 - 50 / 3) / 100)


def test_resamples_where_vanilla_reaches_the_target_leave_the_bound_undefined_without_a_warning(recwarn):
    # Mean V = -150 is short of T = -100, but the resample of seed 0 alone (V = 0) reaches T: that
    # resample has no I, so the interval's bounds are undefined; scipy's "BCa" warning is not shown.
    got = compare(-100.0, [-50.0, -200.0, -100.0], [0.0, -250.0, -200.0], seed=0)["improvement"]
    assert got["value"] == pytest.approx((50 - 50 / 3) / 50)  # shortfalls: V 50, C 16.67
    assert got["low"] is None or got["high"] is None
    assert not [w for w in recwarn if "confidence interval" in str(w.message)]


def test_too_few_seeds_give_values_and_no_interval():
    got = compare(T, C[:2], V[:2], seed=0)
    assert got["gain"] == {"value": pytest.approx(115.0), "low": None, "high": None}
    assert format_estimate(got["gain"], 2, signed=True) == "+115.0 (2 seeds: too few for a CI)"
    assert got["iqm_curriculum"] is None


def test_the_same_seed_gives_the_same_interval_and_json_has_no_nan():
    rng = np.random.default_rng(1)
    c, v = rng.normal(-300, 40, 10), rng.normal(-330, 40, 10)
    first, again = compare(T, c, v, seed=7), compare(T, c, v, seed=7)
    assert first == again
    json.dumps(first, allow_nan=False)
    assert compare(T, c, v, seed=8)["gain"]["low"] != first["gain"]["low"], "the seed does drive the resampling"


def test_iqm_by_hand():
    assert iqm([1.0, 2.0, 3.0, 100.0]) == 2.5  # the middle two of four
    assert iqm([5.0, 1.0, 3.0, 2.0, 4.0, 100.0, -50.0, 6.0]) == pytest.approx((2 + 3 + 4 + 5) / 4)
    assert iqm([1.0, 2.0, 3.0]) is None


def test_format_estimate_writes_the_issues_example():
    text = format_estimate({"value": -0.355, "low": -0.801, "high": 0.12}, 3, percent=True)
    assert text == "−35.5 % [−80.1, +12.0] (95 % CI, 3 seeds)"
    assert format_estimate({"value": None, "low": None, "high": None}, 3) == "undefined"
    assert not math.isnan(compare(T, C, V, seed=0)["curriculum"]["low"])


@pytest.mark.parametrize(("c", "v"), [([1.0], [1.0, 2.0]), ([], []), ([1.0, math.nan], [1.0, 2.0])])
def test_bad_inputs_are_refused(c, v):
    with pytest.raises(ValueError, match="curriculum and vanilla"):
        compare(T, c, v, seed=0)
