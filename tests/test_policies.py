"""Curriculum policies: how long each phase lasts, and the warm start from a grid model.

The switching rule is ``curriculum.phase_over``, checked on scripted reward sequences; each
policy's thresholds come from ``planning.phase_thresholds``; and one tiny experiment runs
``grid-matched`` with a warm start end to end, checked against what the store holds.
"""

from __future__ import annotations

import io

import pytest
from stable_baselines3 import PPO

from engine.errors import SpecError
from engine.method import planning
from engine.method.phases import phase_over
from engine.spec import ExperimentSpec
from engine.spec.keys import grid_keys
from engine.store import Store
from engine.training.evaluation import evaluate_policy_on
from engine.training.jobs import CurriculumJob, TrainJob
from engine.training.sb3 import train_curriculum, train_grid
from tests.conftest import PINNED_SPEC, TINY_SPEC, run_here, write_spec

A, B, C = (0, 0), (1, 0), (1, 1)
SELF = {A: -300.0, B: -450.0, C: -700.0}  # Eval(M_a, a) of each node's grid model


def over(returns, threshold, used=1000, run_steps=1000, last=False, total=None, k=4096, window=3, min_episodes=2):
    return phase_over(
        used=used,
        run_steps=run_steps,
        last=last,
        returns=returns,
        phase_timesteps=k,
        threshold=threshold,
        window=window,
        min_episodes=min_episodes,
        total_timesteps=total,
    )


def test_each_policy_sets_its_phase_thresholds():
    path = [A, B, C]
    assert planning.phase_thresholds("fixed", path, None, SELF) == [None, None, None]
    assert planning.phase_thresholds("threshold", path, -200.0, SELF) == [-200.0, -200.0, -200.0]
    # the grid model's own reward on each node; the target trains its k steps (or the rest of B)
    assert planning.phase_thresholds("grid-matched", path, None, SELF) == [-300.0, -450.0, None]
    with pytest.raises(ValueError, match="unknown curriculum policy"):
        planning.phase_thresholds("bogus", path, None, SELF)


def test_a_phase_ends_at_k_steps_whatever_the_rewards():
    assert over([-900.0] * 10, threshold=None, used=4096)
    assert over([-900.0] * 10, threshold=-100.0, used=4096)
    assert not over([-900.0] * 10, threshold=None, used=4095)  # fixed: nothing else ends it


def test_a_phase_ends_early_once_the_smoothed_reward_reaches_its_threshold():
    # the mean of the last 3 of (-500, -320, -290, -280) is -296.7: above -300, so the phase is over
    assert over([-500.0, -320.0, -290.0, -280.0], threshold=-300.0)
    # the last 3 of (-500, -320, -290, -310) average -306.7: not yet
    assert not over([-500.0, -320.0, -290.0, -310.0], threshold=-300.0)
    # one episode at -100 is fewer than min_episodes = 2: not yet, however good
    assert not over([-100.0], threshold=-300.0)
    # grid-matched on node B: its threshold is Eval(M_B, B) = -450
    threshold = planning.phase_thresholds("grid-matched", [A, B, C], None, SELF)[1]
    assert over([-480.0, -440.0, -430.0], threshold=threshold) and not over([-480.0, -470.0], threshold=threshold)


def test_with_a_budget_the_target_phase_runs_to_b_counting_a_warm_starts_steps():
    assert not over([0.0] * 20, threshold=-300.0, last=True, total=10_000, used=9_000, run_steps=9_000)
    assert over([-900.0], threshold=None, last=True, total=10_000, used=5_000, run_steps=10_000)
    # a warm start's 4,096 grid steps are part of the run: 6,000 more reach B = 10,000
    assert over([-900.0], threshold=None, last=True, total=10_000, used=6_000, run_steps=4_096 + 6_000)


@pytest.mark.parametrize("policy", ["fixed", "grid-matched"])
def test_a_policy_without_r_refuses_an_r(policy):
    with pytest.raises(SpecError) as err:
        ExperimentSpec.parse({**TINY_SPEC, "curriculum": {"policy": policy, "reward_threshold": -200.0}})
    assert [f for f, _ in err.value.issues] == ["curriculum.reward_threshold"]
    assert "only policy threshold uses it" in err.value.issues[0][1]


def test_the_new_fields_at_their_defaults_keep_a_specs_hash():
    plain = ExperimentSpec.parse(PINNED_SPEC)
    same = ExperimentSpec.parse({**PINNED_SPEC, "curriculum": {**PINNED_SPEC["curriculum"], "policy": "threshold"}})
    other = ExperimentSpec.parse({**PINNED_SPEC, "curriculum": {**PINNED_SPEC["curriculum"], "policy": "fixed"}})
    assert plain.spec_hash == same.spec_hash == "85039e4b980c707a"  # the hash before these fields existed
    assert other.spec_hash != plain.spec_hash


def test_grid_matched_with_a_warm_start_begins_from_the_grid_model_and_counts_its_steps(tmp_path):
    spec = {
        **TINY_SPEC,
        "name": "warm, grid-matched",
        "seeds": [0],
        "curriculum": {"phase_timesteps": 256, "policy": "grid-matched", "warm_start": "grid", "min_episodes": 1},
    }
    store = tmp_path / "store"
    run_here("run", str(write_spec(tmp_path, spec)), "--store", str(store), "--workers", "1")
    parsed = ExperimentSpec.parse(spec)
    keys = grid_keys(parsed)
    with Store(store) as s:
        exp = s.experiment(1)
        assert exp["status"] == "done"
        runs = s.runs(1)
        cur, van = runs[(0, "curriculum")], runs[(0, "vanilla")]
        start = planning.as_tuple(parsed.names, cur["phases"][0])
        grid = s.trainings([keys[(0, start)]])[keys[(0, start)]]
    g = grid["timesteps"]
    assert g == 256
    assert cur["curve"][: len(grid["curve"])] == grid["curve"]  # the run begins as the grid training ran
    assert all(step > g for step, _ in cur["curve"][len(grid["curve"]) :])
    # every phase lasts one rollout (128 steps) at least and k = 256 at most, after the grid's g steps
    phases = len(cur["phases"])
    assert cur["phase_starts"][0] == 0 and cur["phase_starts"][1] >= g + 128
    assert g + 128 * phases <= cur["timesteps"] <= g + 256 * phases  # t includes the grid steps
    assert van["timesteps"] == cur["timesteps"]  # vanilla gets them too
    # the warm start is in the grid already, so vanilla at t + design cost does not get its g steps twice
    (row,) = exp["summary"]["per_seed"]
    assert row["design_cost_parts"]["warm_start"] == g
    whole = cur["timesteps"] - g + row["design_cost"]
    assert whole <= runs[(0, "vanilla_design_cost")]["timesteps"] < whole + 128


def test_a_warm_start_acts_as_the_grid_model_it_loads():
    """With a learning rate of 0 nothing trains, so the warm-started run must act exactly as the grid
    model (trained with another seed, so a fresh agent would not)."""
    hp = {**TINY_SPEC["hyperparameters"], "learning_rate": 0.0}
    grid = train_grid(TrainJob("k", "pendulum", {"g": 10.0}, "PPO", hp, 1, 256, seed=5))
    job = dict(
        environment="pendulum",
        phases=[{"g": 10.0}, {"g": 14.0}],
        algorithm="PPO",
        hyperparameters=hp,
        n_envs=1,
        seed=0,
        phase_timesteps=128,
        reward_threshold=None,
        window=2,
        min_episodes=1,
        total_timesteps=None,
        eval_episodes=3,
        eval_seed=100,
    )
    expected = evaluate_policy_on(PPO.load(io.BytesIO(grid.model)), "pendulum", {"g": 14.0}, 3, 100)
    warm = train_curriculum(CurriculumJob(**job, initial_model=grid.model, initial_timesteps=grid.timesteps))
    fresh = train_curriculum(CurriculumJob(**job))
    assert warm.eval_returns == expected != fresh.eval_returns
    assert warm.timesteps == fresh.timesteps + grid.timesteps == 256 + 256
