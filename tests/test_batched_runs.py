"""Curriculum and vanilla runs in the batched trainer (``batched.train_runs``), against the sb3 path's rules.

The batched trainer is not SB3 to the bit, so these tests check what must be the same
exactly: when phases switch (the rule is ``curriculum.phase_over`` in both), what a warm
start begins from, and that an agent's numbers do not depend on what shares its batch.
"""

from __future__ import annotations

import dataclasses
import io

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from engine.training import batched
from engine.training.evaluation import evaluate_policy_on
from engine.training.jobs import CurriculumJob, TrainJob
from engine.training.sb3 import train_curriculum, train_grid
from tests.conftest import without_clock
from tests.fixtures import scripted

HP = {"n_steps": 32, "batch_size": 32, "n_epochs": 2, "use_sde": False, "policy_kwargs": {"net_arch": [8]}}
"""Rollouts of 32 steps on each of 2 environments: 64 env steps, 8 scripted episodes of 8 steps."""


def scripted_job(seed: int, levels=(1.0, 2.0, 3.0), thresholds=(20.0, 70.0, None), **kw) -> CurriculumJob:
    return CurriculumJob(
        environment=scripted.ENVIRONMENT,
        phases=[{"level": v} for v in levels],
        algorithm="PPO",
        hyperparameters=HP,
        n_envs=2,
        seed=seed,
        phase_timesteps=256,
        reward_threshold=None,
        window=3,
        min_episodes=3,
        total_timesteps=None,
        eval_episodes=2,
        eval_seed=100,
        phase_thresholds=thresholds,
        **kw,
    )


def test_a_scripted_curriculum_switches_where_the_rule_says_and_where_the_sb3_path_switches():
    """Returns are scripted (episode k of an instance returns level · 8 · (0, 1, 2, 3, 4, 5)[k mod 6]), so the
    switch steps follow from the rule by hand. Phase 1 (level 1, threshold 20): after one rollout the last three
    returns are 16, 24, 24, mean 21.3: it ends at 64. Phase 2 (level 2, threshold 70): its rollouts end with
    (32, 48, 48), (0, 16, 16), then (64, 80, 80), mean 74.7: it ends 192 steps later, at 256. The target phase has
    no threshold and ends after its 256 steps: t = 512."""
    job = scripted_job(0)
    (got,) = batched.train_runs([(job, None, None)])
    assert got.phase_starts == [0, 64, 256]
    assert got.timesteps == 512
    sb3 = train_curriculum(job)
    assert (sb3.phase_starts, sb3.timesteps) == (got.phase_starts, got.timesteps)
    # the curve's episodes are the scripted returns, at the steps they end: 4 per environment in each rollout
    assert [r for s, r in got.curve[:8]] == [0.0, 0.0, 8.0, 8.0, 16.0, 16.0, 24.0, 24.0]
    assert [s for s, _ in got.curve[:8]] == [16, 16, 32, 32, 48, 48, 64, 64], "env steps of both environments"
    assert [r for _, r in got.curve] == [r for _, r in sb3.curve]


def test_target_episodes_mixed_in_do_not_count_towards_a_phase_threshold():
    """With one of the 2 environments playing the target (level 3), phase 1 counts only environment 0's
    episodes, 4 a rollout: its last three are 8, 16, 24 (mean 16 < 20), then 40, 0, 8 (16), then 24, 32, 40 (32):
    it ends at 192. Had the target's episodes counted, the last three after one rollout (48, 24, 72) would have
    ended it at 64."""
    job = scripted_job(1, target_envs=1)
    (got,) = batched.train_runs([(job, None, None)])
    assert got.phase_starts[:2] == [0, 192]
    sb3 = train_curriculum(job)
    assert (sb3.phase_starts, sb3.timesteps) == (got.phase_starts, got.timesteps)


def test_an_agent_trains_the_same_whatever_shares_its_batch():
    """A curriculum run and a vanilla run, alone and among others (other seeds, paths and budgets): the same
    curve, switches, metrics, steps and evaluation, to the bit."""
    a = scripted_job(3)
    b = scripted_job(4, levels=(2.0, 3.0), thresholds=(30.0, None))
    c = scripted_job(5, levels=(0.5, 1.0, 2.0, 3.0), thresholds=(5.0, 20.0, 40.0, None))

    def record(result) -> dict:
        return without_clock(
            {
                "t": result.timesteps,
                "curve": result.curve,
                "starts": result.phase_starts,
                "eval": result.eval_returns,
                "metrics": result.metrics,
            }
        )

    alone = [record(r) for r in batched.train_runs([(a, None, None)]) + batched.train_runs([(b, 320, None)])]
    together = batched.train_runs([(c, None, None), (b, 320, None), (c, 128, None), (a, None, None)])
    assert [record(together[3]), record(together[1])] == alone
    assert together[2].timesteps == 128 and together[1].timesteps == 320, "each agent stops at its own budget"
    assert together[0].timesteps > 320, "while the others go on"


def test_a_vanilla_run_trains_on_the_target_for_its_budget_in_whole_rollouts():
    job = scripted_job(2)
    (got,) = batched.train_runs([(job, 150, None)])  # 150 steps: three rollouts of 64
    assert got.timesteps == 192 and got.phase_starts == []
    levels = {r / s for s, r in ((8 * scripted.SCRIPT[k % 6], r) for k, (_, r) in enumerate(got.curve[::2])) if s}
    assert levels == {3.0}, "every episode on the target, level 3"
    assert len(got.eval_returns) == job.eval_episodes


def test_a_warm_started_agent_at_learning_rate_0_evaluates_exactly_as_its_grid_model():
    """The grid model's weights open the run: with a learning rate of 0 they never move, so the run's agent
    scores on the target exactly as the grid model does, episode by episode."""
    hp = {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "use_sde": False, "policy_kwargs": {"net_arch": [8]}}
    grid = train_grid(TrainJob("k", "pendulum", {"g": 10.0}, "PPO", hp, 2, 256, seed=7))
    job = CurriculumJob(
        environment="pendulum",
        phases=[{"g": 10.0}, {"g": 14.0}],
        algorithm="PPO",
        hyperparameters={**hp, "learning_rate": 0.0},
        n_envs=2,
        seed=7,
        phase_timesteps=128,
        reward_threshold=None,
        window=3,
        min_episodes=3,
        total_timesteps=None,
        eval_episodes=3,
        eval_seed=50,
        initial_model=grid.model,
        initial_timesteps=grid.timesteps,
        initial_curve=tuple(tuple(p) for p in grid.curve),
        initial_metrics=tuple(grid.metrics),
    )
    (run,) = batched.train_runs([(job, None, None)])
    model = PPO.load(io.BytesIO(grid.model), device="cpu")
    expected = evaluate_policy_on(model, "pendulum", {"g": 14.0}, 3, 50)
    assert run.eval_returns == expected
    assert run.curve[: len(grid.curve)] == grid.curve, "the grid model's curve opens the run's"
    assert run.timesteps == grid.timesteps + 256 and run.phase_starts == [0, grid.timesteps + 128]
    assert [m["step"] for m in run.metrics[: len(grid.metrics)]] == [m["step"] for m in grid.metrics]
    assert run.metrics[len(grid.metrics)]["step"] == grid.timesteps + 128, "the run's first update, after the grid's"
    assert not np.isnan(run.eval_returns).any()


def test_runs_with_other_settings_cannot_share_a_batch():
    with pytest.raises(ValueError, match="shares n_envs"):
        batched.train_runs(
            [(scripted_job(0), None, None), (dataclasses.replace(scripted_job(1), n_envs=4), None, None)]
        )


def test_agents_that_leave_the_batch_take_nothing_of_the_others_with_them():
    """``BatchedAgents.keep`` and the envs' ``keep``: the rows left act, learn and step as they did."""
    from engine.envs import get_family
    from engine.spec.ppo import PPOSettings

    settings = PPOSettings.parse(HP)
    family = get_family("pendulum")
    env = family.batch_env([{"g": g} for g in (10.0, 12.0, 14.0) for _ in range(2)])
    obs = env.reset(range(6))
    agents = batched.BatchedAgents(settings, 3, env.single_action_space, [0, 1, 2])
    x = torch.from_numpy(obs.reshape(3, 2, 3))
    head, values = agents.forward(x)
    agents.keep([0, 2])
    env.keep([0, 1, 4, 5])
    kept_head, kept_values = agents.forward(x[[0, 2]])
    assert torch.equal(kept_head, head[[0, 2]]) and torch.equal(kept_values, values[[0, 2]])
    assert env.num_envs == 4 and list(env.params["g"]) == [10.0, 10.0, 14.0, 14.0]
    assert agents.flat.shape[0] == 2 and agents.flat_grad.shape == agents.flat.shape


# --- domain randomization ---------------------------------------------------------------


def scripted_returns(levels, seed: int, n_envs: int, episodes: int) -> list[float]:
    """By hand from the draw stream: slot j draws (combination, reset seed) per episode (``Draws`` seeded
    seed + j); each combination's own environment counts its episodes; the return is level · 8 · SCRIPT[count]."""
    from engine.envs.randomized import Draws

    slots = [Draws([{"level": v} for v in levels], seed + j) for j in range(n_envs)]
    counts = [dict.fromkeys(range(len(levels)), 0) for _ in range(n_envs)]
    out = []
    for _ in range(episodes):  # every slot ends an episode at the same steps: slot 0's first, then slot 1's
        for j, slot in enumerate(slots):
            index, _ = slot.next()
            k = counts[j][index]
            counts[j][index] += 1
            out.append(levels[index] * scripted.LENGTH * scripted.SCRIPT[k % len(scripted.SCRIPT)])
    return out


def test_domain_randomization_plays_each_episode_on_a_combination_drawn_from_its_stream():
    """Returns are scripted, so the curve says which combination each episode played: both trainers draw
    exactly what the stream ``Draws`` gives, and the agent is scored on the target."""
    from engine.training.sb3 import train_vanilla

    levels = (0.5, 1.0, 2.0, 3.0)
    job = scripted_job(6)
    combos = tuple({"level": v} for v in levels)
    sb3 = train_vanilla(job, 192, combos)
    (got,) = batched.train_runs([(job, 192, combos)])
    expected = scripted_returns(levels, 6, 2, 12)  # 192 steps: 12 episodes of 8 steps on each of 2 slots
    assert [r for _, r in sb3.curve] == pytest.approx(expected)
    assert [r for _, r in got.curve] == pytest.approx(expected)
    assert sb3.curve != train_vanilla(job, 192).curve, "not the target alone"
    # scored on the target (level 3): an episode of the target returns 3 · 8 · SCRIPT[k]
    assert set(sb3.eval_returns) <= {3.0 * 8 * s for s in scripted.SCRIPT}
    assert sb3.timesteps == got.timesteps == 192


def test_a_randomized_slot_is_reproducible_and_draws_every_combination_about_equally():
    from engine.envs import get_family
    from engine.envs.randomized import RandomizedEnv

    combos = [{"g": g} for g in (10.0, 12.0, 14.0, 16.0)]
    family = get_family("pendulum")

    def played(seed: int, episodes: int) -> list[float]:
        env = RandomizedEnv(family.make, combos)
        out = [env.reset(seed=seed)[1]["combination"]["g"]]
        out += [env.reset()[1]["combination"]["g"] for _ in range(episodes - 1)]
        env.close()
        return out

    first = played(3, 400)
    assert first == played(3, 400), "the same seed, the same combinations"
    assert first != played(4, 400)
    counts = [first.count(c["g"]) for c in combos]
    assert min(counts) > 70, counts  # 100 expected each; 70 is more than 5 standard deviations below
    assert len(envs := set(first)) == 4 and envs == {10.0, 12.0, 14.0, 16.0}
