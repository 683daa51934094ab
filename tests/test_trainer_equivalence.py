"""The equivalence test's statistics and its runs (``benchmarks.trainer_equivalence``, issue 32)."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from scipy import stats

from benchmarks import trainer_equivalence as te
from tests.conftest import ROOT, full_history


def test_tost_agrees_with_two_shifted_welch_tests_from_scipy():
    rng = np.random.default_rng(7)
    for _ in range(20):
        a = rng.normal(0.0, rng.uniform(0.5, 3), int(rng.integers(5, 30)))
        b = rng.normal(rng.uniform(-2, 2), rng.uniform(0.5, 3), int(rng.integers(5, 30)))
        margin = rng.uniform(0.2, 3)
        got = te.tost(a, b, margin)
        lower = stats.ttest_ind(b + margin, a, equal_var=False, alternative="greater").pvalue
        upper = stats.ttest_ind(b - margin, a, equal_var=False, alternative="less").pvalue
        assert got["p"] == pytest.approx(max(lower, upper), rel=1e-9)
        # The 90 % interval lies inside the margin exactly when both one-sided tests reject at 5 %.
        inside = -margin < got["low90"] and got["high90"] < margin
        assert inside == (got["p"] < 0.05)
        ci = stats.ttest_ind(b, a, equal_var=False).confidence_interval(0.95)
        assert (got["low95"], got["high95"]) == pytest.approx((ci.low, ci.high), rel=1e-9)


def test_tost_on_constant_samples_compares_the_exact_difference_with_the_margin():
    assert te.tost([500.0] * 20, [500.0] * 20, 46.1)["p"] == 0.0
    assert te.tost([500.0] * 20, [400.0] * 20, 46.1)["p"] == 1.0


def test_the_seed_count_follows_the_normal_approximation_and_its_bounds():
    # At a true difference of 0 both one-sided tests must reject, so 80 % power takes z at 1 − 0.2 / 2.
    z = stats.norm.ppf(0.95) + stats.norm.ppf(0.90)
    assert pytest.approx(2 * z**2, abs=0.01) == te.POWER_FACTOR
    # σ = δ: 1.2² × 17.13 = 24.67 seeds, rounded up.
    assert te.seeds_needed(10.0, 10.0) == 25
    assert te.seeds_needed(0.0, 10.0) == te.MIN_SEEDS
    assert te.seeds_needed(1.0, 10.0) == te.MIN_SEEDS
    assert te.seeds_needed(100.0, 10.0) == te.MAX_SEEDS


def test_tost_at_the_planned_seed_count_has_its_power_and_its_size():
    """Simulated: at n = 17.13 (σ/δ)² per trainer, a true difference of 0 passes about 80 % of the
    time; a true difference at the margin passes at most 5 % of the time."""
    rng = np.random.default_rng(0)
    n, sigma = 30, 1.0
    margin = sigma * math.sqrt(te.POWER_FACTOR / n)
    reps = 1000
    equal = np.mean(
        [te.tost(rng.normal(0, sigma, n), rng.normal(0, sigma, n), margin)["p"] < 0.05 for _ in range(reps)]
    )
    edge = np.mean(
        [te.tost(rng.normal(0, sigma, n), rng.normal(margin, sigma, n), margin)["p"] < 0.05 for _ in range(reps)]
    )
    assert 0.72 <= equal <= 0.86, equal
    assert edge <= 0.065, edge


def test_tenths_and_the_area_leave_out_tenths_where_no_episode_ended():
    curve = [[50, 1.0], [90, 3.0], [350, 10.0], [1000, 20.0], [1100, 30.0]]
    parts = te.tenths(curve, 1000)
    # Tenths of 100 steps: (0, 100] holds 1 and 3; (300, 400] holds 10; the last takes 20 and the 30 past B.
    assert parts == [2.0, None, None, 10.0, None, None, None, None, None, 25.0]
    assert te.area(parts) == pytest.approx((2.0 + 10.0 + 25.0) / 3)
    assert math.isnan(te.area([None] * 10))


def test_learning_is_a_quarter_of_the_way_from_random_to_the_target():
    # Random −500, target −50: a quarter of the way is −387.5.
    assert te.learns([-500, -400, -380, -300, -200], -500.0, -50.0)
    assert not te.learns([-500, -500, -390, -300, -200], -500.0, -50.0)


def test_the_families_settings_come_from_the_study_and_the_protocol():
    spec = te.spec_of("pendulum")
    assert spec.resolved_hyperparameters()["use_sde"] is False and spec.resolved_n_envs() == 4
    # pendulum's values are amendment 1's, as the protocol writes them, not the study entry's
    amendment = (ROOT / "docs" / "trainer-equivalence-protocol.md").read_text().split("## Amendment 1")[1]
    assert "g 8, 11, 14 and m 0.8, 1.1, 1.4" in " ".join(amendment.split())
    assert te.path_of(spec) == [{"g": 8.0, "m": 0.8}, {"g": 11.0, "m": 1.1}, {"g": 14.0, "m": 1.4}]
    assert te.path_of(te.spec_of("cartpole"))[-1] == {"gravity": 19.6, "length": 0.25}


@pytest.mark.parametrize("trainer", te.TRAINERS)
def test_every_run_kind_trains_and_scores_under_both_trainers(trainer):
    budget = 1024  # 4 rollouts of cartpole's 8 × 32 steps
    for kind in te.KINDS:
        (out,) = [o for _, o in te._work((trainer, "cartpole", kind, budget, (3,)))]
        assert len(out["eval_returns"]) == te.EVAL_EPISODES
        assert 8 <= out["final"] <= 500  # a CartPole episode lasts at least 8 steps
        assert out["timesteps"] >= budget
        if kind == "curriculum":
            assert len(out["phase_starts"]) == 3 and out["phase_starts"][0] == 0


def test_a_family_switches_only_on_a_complete_powered_pass_that_holds_everywhere():
    """``verdict`` on rows written by hand, one per (run kind, outcome): the 8 of them holding and powered switch
    the family; one missing, one not holding, or one underpowered keep sb3, and a missing one is named."""
    every = [
        {"kind": k, "outcome": o, "holds": True, "underpowered": False}
        for k in ("grid", "curriculum", "vanilla", "randomized")
        for o in ("final", "auc")
    ]
    assert len(every) == 8 and te.verdict(every) == "batched"
    assert te.verdict([r for r in every if (r["kind"], r["outcome"]) != ("randomized", "auc")]) == (
        "sb3 (incomplete: no randomized auc test)"
    )
    assert te.verdict(every[:2]).startswith("sb3 (incomplete: no curriculum final, curriculum auc, vanilla final")
    assert te.verdict([{**every[0], "holds": False}, *every[1:]]) == "sb3"
    assert te.verdict([*every[:-1], {**every[-1], "underpowered": True}]) == "sb3"
    assert te.verdict([]) == "sb3 (does not learn at a testable budget)"


def test_amendment_2_climbs_the_ladder_until_no_row_is_underpowered():
    """``climb`` on tuning rows written by hand for each budget: under the ladder it stops at the first budget whose
    rows leave none underpowered, and at the last budget (2 M) where none does; without it, at the first learning
    budget whatever its rows say. The families it governs are those whose tuning pass had not run: none of them
    has an entry in the committed tuning file."""
    import json

    def rows(*weak):
        return {k: {"underpowered": k in weak, "n": 60 if k in weak else 20} for k in te.KINDS}

    # 500 k leaves no row underpowered but SB3 no longer learns there (both at the floor): the climb goes on
    at = {
        100_000: (rows("vanilla", "grid"), -300.0, True),
        200_000: (rows("vanilla"), -250.0, True),
        500_000: (rows(), -500.0, False),
        1_000_000: (rows(), -200.0, True),
    }
    tried = []

    def rows_at(b):
        tried.append(b)
        return at.get(b, (rows("curriculum"), -100.0, True))

    budget, chosen, climbed = te.climb(100_000, rows_at, True)
    assert (budget, chosen, tried) == (1_000_000, at[1_000_000][0], [100_000, 200_000, 500_000, 1_000_000])
    assert climbed == [
        {"budget": 100_000, "median_final": -300.0, "learns": True, "underpowered": ["grid", "vanilla"]},
        {"budget": 200_000, "median_final": -250.0, "learns": True, "underpowered": ["vanilla"]},
        {"budget": 500_000, "median_final": -500.0, "learns": False, "underpowered": []},
        {"budget": 1_000_000, "median_final": -200.0, "learns": True, "underpowered": []},
    ]
    tried.clear()
    assert te.climb(100_000, rows_at, False)[:2] == (100_000, at[100_000][0]) and tried == [100_000]
    tried.clear()
    budget, chosen, climbed = te.climb(1_000_000, lambda b: tried.append(b) or (rows("randomized"), 0.0, True), True)
    assert budget == 2_000_000 == te.BUDGETS[-1] and tried == [1_000_000, 2_000_000] and chosen["randomized"]
    tuned = json.loads(te.TUNING.read_text())
    assert set(te.POWER_LADDER) == set(te.FAMILIES) - {"cartpole", "acrobot", "pendulum"}
    assert not set(te.POWER_LADDER) & set(tuned), "amendment 2 governs only passes that had not run"


def oldest_commit_time(text: str, path: str) -> int | None:
    """When (epoch seconds) the first commit that added ``text`` to ``path`` was made; None where none has."""
    log = ["git", "-C", str(ROOT), "log", "-S", text, "--format=%ct", "--", path]
    times = subprocess.run(log, capture_output=True, text=True, check=True).stdout.split()
    return min(map(int, times)) if times else None


def test_amendment_3s_second_passes_test_their_family_on_seeds_of_their_own_at_half_the_alpha():
    """A second pass trains its family's experiment as the first did (the same spec), on tuning and reported seeds
    no first pass used, from the budget above the first pass's B, climbing the ladder, and holds at α / 2. Once it
    has rows it decides the family's default; until then the first pass does."""
    import json

    tuned = json.loads(te.TUNING.read_text())
    for name, (family, first_budget) in te.SECOND_PASSES.items():
        assert te.family_of(name) == family and te.spec_of(name).spec_hash == te.spec_of(family).spec_hash
        assert first_budget == tuned[family]["budget"], "it starts above the budget its first pass ran at"
        assert te.ladder_from(name) == min(b for b in te.BUDGETS if b > first_budget) > te.ladder_from(family)
        # every environment reset seed: job seed + its index (n_envs of them) + 1,000 a phase (3 phases)
        from engine.training.batched import PHASE_SEED_STRIDE

        n_envs = te.spec_of(family).resolved_n_envs()

        def resets(seeds, n_envs=n_envs):
            return {s + j + PHASE_SEED_STRIDE * p for s in seeds for j in range(n_envs) for p in range(3)}

        first = resets([*te.reported_seeds(family, te.MAX_SEEDS), *te.TUNING_SEEDS])
        ours = resets([*te.tuning_seeds(name), *te.reported_seeds(name, te.MAX_SEEDS)])
        elsewhere = set(range(te.EVAL_SEED, te.EVAL_SEED + te.EVAL_EPISODES))
        elsewhere |= set(range(te.RANDOM_SEED, te.RANDOM_SEED + te.RANDOM_EPISODES))
        assert not ours & (first | elsewhere), "no reset seed a first pass, an evaluation or the random policy used"
        assert te.alpha_of(name) == te.ALPHA / 2 and te.alpha_of(family) == te.ALPHA
        if name in tuned and full_history():  # run since: amendment 3 was committed before its first record
            amended = oldest_commit_time("## Amendment 3", "docs/trainer-equivalence-protocol.md")
            recorded = oldest_commit_time(f'"family": "{name}"', str(te.TUNING.relative_to(ROOT)))
            assert amended is not None, "the amendment is in the protocol's history"
            assert recorded is None or amended < recorded, (name, amended, recorded)
    first = [{"family": "cartpole", "kind": "grid", "outcome": "final", "holds": False, "underpowered": True}]
    second = [{**r, "family": "cartpole-2", "holds": True, "underpowered": False} for r in first]
    assert te.deciding_rows({"cartpole": first}, "cartpole") == first
    assert te.deciding_rows({"cartpole": first, "cartpole-2": second}, "cartpole") == second
    assert te.deciding_rows({"cartpole": first, "cartpole-2": []}, "cartpole") == first


def test_the_recorded_tables_seed_header_names_the_seeds_each_row_was_run_on():
    """docs/benchmarks.md lists every seed's return under a header that says which seeds they are: checked against
    the seeds the committed record stores for each row, a first pass's from 0 and a second pass's from 40,000."""
    import json
    import re

    summary = json.loads(te.SUMMARY.read_text())
    text = (ROOT / "docs" / "benchmarks.md").read_text()
    (head,) = re.findall(r"^\| family \| run \| trainer \| (seeds [^|]*) \|$", text, flags=re.M)
    starts = [int(m.replace(",", "")) for m in re.findall(r"([\d,]+) … (?:[\d,]+ \+ )?n − 1", head)]
    first_start, second_start = starts[0], starts[1] if len(starts) > 1 else None
    for name, rows in summary.items():
        for r in rows:
            begin = second_start if name in te.SECOND_PASSES else first_start
            assert r["seeds"] == list(range(begin, begin + len(r["seeds"]))), (name, r["kind"], r["outcome"])
