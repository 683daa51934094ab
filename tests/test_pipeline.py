"""The pipeline's pure parts: training reward, the per-seed comparison, the summary, and which pairs a stage
evaluates. The stages themselves run end to end in tests/test_cli.py on real tiny trainings."""

from __future__ import annotations

import json

import pytest

from engine.errors import CurrigraphError
from engine.method.comparison import BASELINES, RUN_KINDS, SUMMARY_FORMAT, compare_seed, design_cost_parts, summarize
from engine.running.pipeline import STAGES, training_reward


def test_stage_and_run_names():
    assert STAGES == ("grid", "evaluate", "plan", "curriculum", "vanilla", "compare")
    assert RUN_KINDS == ("curriculum", "vanilla", "vanilla_design_cost")
    assert BASELINES == ("domain_randomization",)


def test_training_reward_is_the_mean_of_the_last_episodes():
    curve = [[100, -900.0], [200, -700.0], [300, -400.0], [400, -200.0]]
    assert training_reward(curve, 2) == -300.0  # (-400 - 200) / 2, by hand
    assert training_reward(curve, 10) == -550.0  # fewer episodes than asked: all of them
    with pytest.raises(CurrigraphError, match=r"raise grid\.timesteps"):
        training_reward([], 2, "g=10")


def runs(cur: float, van: float, full: float, t: int = 1024) -> dict:
    return {
        "curriculum": {"eval_reward": cur, "timesteps": t},
        "vanilla": {"eval_reward": van},
        "vanilla_design_cost": {"eval_reward": full},
    }


def test_compare_seed_by_hand():
    # T = -200; vanilla at -600 is 400 short, the curriculum at -300 is 100 short: 3/4 of the gap closed
    row = compare_seed(
        3, runs(-300.0, -600.0, -400.0), grid_target=-350.0, target_reward=-200.0, design_cost={"total": 9000}
    )
    assert row == {
        "seed": 3,
        "curriculum": -300.0,
        "vanilla": -600.0,
        "vanilla_design_cost": -400.0,
        "grid_target": -350.0,
        "timesteps": 1024,
        "design_cost": 9000,
        "gain": 300.0,
        "gain_design_cost": 100.0,
        "improvement": 0.75,
        "improvement_design_cost": 0.5,  # (200 - 100) / 200
    }


def test_compare_seed_where_vanilla_passes_the_target_is_undefined_not_a_number():
    row = compare_seed(
        0, runs(-300.0, -150.0, -250.0), grid_target=-350.0, target_reward=-200.0, design_cost={"total": 1}
    )
    assert row["improvement"] is None
    assert row["improvement_design_cost"] == pytest.approx(-1.0)  # 50 short vs 100 short


def test_summarize_holds_every_seed_both_comparisons_and_the_plan():
    rows = [
        compare_seed(0, runs(-300.0, -600.0, -400.0), -350.0, -200.0, {"total": 4096}),
        compare_seed(1, runs(-250.0, -300.0, -300.0, t=2048), -320.0, -200.0, {"total": 4096}),
        compare_seed(2, runs(-300.0, -200.0, -200.0), -330.0, -200.0, {"total": 2048}),
    ]
    plan = {"start": {"g": 10.0}, "target": {"g": 14.0}, "ordering": {"g": [10.0, 14.0]}, "ordering_rule": "x"}
    summary = summarize(rows, -200.0, seed=5, plan=plan)
    assert summary["format"] == SUMMARY_FORMAT and summary["seeds"] == 3
    assert summary["per_seed"] == rows, "every seed listed, the undefined one too"
    assert summary["start"] == {"g": 10.0} and summary["target"] == {"g": 14.0}
    assert summary["vs_vanilla"]["curriculum"]["value"] == pytest.approx(-850 / 3)
    assert summary["vs_vanilla"]["vanilla"]["value"] == pytest.approx(-1100 / 3)
    assert summary["vs_vanilla_design_cost"]["vanilla"]["value"] == pytest.approx(-300.0)
    assert summary["timesteps"]["mean"] == pytest.approx(4096 / 3)
    assert summary["design_cost"] == {"mean": pytest.approx(10240 / 3)}
    json.dumps(summary, allow_nan=False)


def test_design_cost_parts_by_hand_under_each_rule():
    grid, evaluations, warm = {0: 1000, 1: 1200}, {0: 50, 1: 70}, {0: 300, 1: 0}
    experiment = design_cost_parts("experiment", grid, evaluations, warm)
    assert experiment[0] == {"own_grid": 1000, "other_grids": 1200, "evaluations": 50, "warm_start": 300, "total": 2250}
    assert experiment[1]["total"] == 1200 + 1000 + 70
    per_seed = design_cost_parts("per-seed", grid, evaluations, warm)
    assert per_seed[0]["total"] == 1050 and per_seed[1]["total"] == 1270 and per_seed[1]["other_grids"] == 0
    pooled = design_cost_parts("pooled", grid, evaluations, warm)
    assert pooled[0]["total"] == pooled[1]["total"] == 2200 + 120, "the one plan read every seed's grid and evaluations"
    with pytest.raises(ValueError, match="rule"):
        design_cost_parts("seed", grid, evaluations, warm)


# --- domain randomization ----------------------------------------------------------------


def test_every_seed_has_a_domain_randomization_run_for_its_t_compared_as_vanilla_is(finished_store):
    """The baseline beside vanilla: one run per seed, for the curriculum run's t, keyed by its draws, in the
    per-seed rows and in its own paired comparison."""
    import numpy as np

    from engine.spec import ExperimentSpec
    from engine.spec.keys import randomized_key, vanilla_key
    from engine.store import Store

    with Store(finished_store) as store:
        exp = store.experiment(1)
        runs = store.runs(1)
    spec = ExperimentSpec.parse(exp["spec"])
    summary = exp["summary"]
    target = summary["target"]
    rows = {r["seed"]: r for r in summary["per_seed"]}
    gains = []
    for seed in spec.seeds:
        randomized, curriculum = runs[(seed, "domain_randomization")], runs[(seed, "curriculum")]
        assert randomized["timesteps"] == curriculum["timesteps"], "the curriculum run's t"
        assert randomized["key"] == randomized_key(spec, target, seed, curriculum["timesteps"])
        assert randomized["key"] != vanilla_key(spec, target, seed, curriculum["timesteps"])
        assert rows[seed]["domain_randomization"] == randomized["eval_reward"]
        gains.append(curriculum["eval_reward"] - randomized["eval_reward"])
    assert summary["vs_domain_randomization"]["gain"]["value"] == pytest.approx(float(np.mean(gains)))
    assert summary["vs_domain_randomization"]["seeds"] == len(spec.seeds)


def test_the_baseline_is_on_by_default_and_a_spec_from_before_it_keeps_its_hash():
    from engine.spec import ExperimentSpec
    from tests.conftest import TINY_SPEC

    before = ExperimentSpec.parse(TINY_SPEC)
    assert before.domain_randomization is True
    assert ExperimentSpec.parse({**TINY_SPEC, "domain_randomization": True}).spec_hash == before.spec_hash
    assert ExperimentSpec.parse({**TINY_SPEC, "domain_randomization": False}).spec_hash != before.spec_hash


# --- experiments run together -----------------------------------------------------------------


def test_a_shared_batchs_report_gives_each_experiment_its_own_agents_steps():
    """Hand-numbered: one batch of four agents, seeds 0 and 1 of a cold policy A and of a policy B warm-started
    from 10,000-step grid models; 1,000 and 2,000 steps trained per seed, so A has 3,000 steps and B 23,000."""
    from engine.running.live import Fanout, LiveSteps

    a, b = LiveSteps(lambda extra, critical: None, {}), LiveSteps(lambda extra, critical: None, {})
    fan = Fanout([a, b])
    fan.assign({0: [(0, "seed 0"), (1, "seed 0"), (0, "seed 1"), (1, "seed 1")]}, {0: 40_000})
    fan.report(0, {"steps": 26_000, "agents": [1_000, 11_000, 2_000, 12_000], "curve": {1: [[11_000, -5.0]]}})
    assert (a.extra, b.extra) == (3_000, 23_000)
    assert b.curves == {"seed 0": [[11_000, -5.0]]} and a.curves == {}
    # a report that does not say each agent's steps is shared by agents, as before
    fan.report(0, {"steps": 26_000})
    assert (a.extra, b.extra) == (13_000, 13_000)


def test_a_cancel_of_one_experiment_run_with_others_stops_the_jobs_of_all(tmp_path):
    """``run_experiments`` puts every experiment it runs in each one's ``group``: any one's cancel is seen by all."""
    from engine.running.stages.state import StageRun
    from engine.spec import ExperimentSpec
    from engine.store import Store
    from tests.conftest import TINY_SPEC

    spec = ExperimentSpec.parse(TINY_SPEC)
    with Store(tmp_path) as store:
        first, second = (store.create_experiment(TINY_SPEC, f"h{i}", status="running") for i in (1, 2))
        alone, together = StageRun(spec, store, first, None, None), StageRun(spec, store, first, None, None)
        together.group = [first, second]
        store.set_status(second, "cancelling")
        assert together.should_stop() and not alone.should_stop()
        store.set_status(second, "cancelled")
        assert not together.should_stop()
