"""SB3 training with tiny real budgets: phase switching, budgets, seeding and evaluation."""

from __future__ import annotations

import io
import itertools

import numpy as np
import pytest
import torch
from stable_baselines3 import PPO

from engine.envs import get_family
from engine.training.evaluation import (
    deterministic_actions,
    evaluate_combinations,
    evaluate_episodes,
    evaluate_policy_on,
)
from engine.training.jobs import CurriculumJob, TrainJob
from engine.training.sb3 import (
    build_model,
    make_vec_env,
    set_single_thread,
    train_curriculum,
    train_grid,
    train_vanilla,
)

set_single_thread()

HP = {"n_steps": 128, "batch_size": 64, "n_epochs": 1, "use_sde": False, "policy_kwargs": {"net_arch": [8]}}
PHASES = [{"g": 10.0, "m": 1.0}, {"g": 12.0, "m": 1.0}, {"g": 14.0, "m": 1.2}]


def job(**changes) -> CurriculumJob:
    base = {
        "environment": "pendulum",
        "phases": PHASES,
        "algorithm": "PPO",
        "hyperparameters": HP,
        "n_envs": 1,
        "seed": 0,
        "phase_timesteps": 256,
        "reward_threshold": None,
        "window": 1,
        "min_episodes": 1,
        "total_timesteps": None,
        "eval_episodes": 1,
        "eval_seed": 7,
    }
    return CurriculumJob(**{**base, **changes})


def test_phases_switch_after_k_steps_rounded_up_to_whole_rollouts():
    result = train_curriculum(job(phase_timesteps=300))  # rollouts of 128 steps: 300 -> 384
    assert result.phase_starts == [0, 384, 768]
    assert result.timesteps == 3 * 384
    assert len(result.eval_returns) == 1


def test_threshold_ends_a_phase_once_enough_episodes_reach_it():
    # Pendulum episodes last 200 steps: the first finishes in the second rollout (steps 129-256).
    result = train_curriculum(job(phase_timesteps=10_000, reward_threshold=-1e9, min_episodes=1))
    assert result.phase_starts == [0, 256, 512]
    assert result.timesteps == 768


def test_threshold_out_of_reach_falls_back_to_k():
    result = train_curriculum(job(phase_timesteps=256, reward_threshold=1e9))
    assert result.phase_starts == [0, 256, 512] and result.timesteps == 768


def test_total_budget_makes_the_target_phase_spend_the_rest():
    result = train_curriculum(job(phase_timesteps=256, total_timesteps=1280))
    assert result.phase_starts == [0, 256, 512]
    assert result.timesteps == 1280
    assert max(step for step, _ in result.curve) <= 1280


def test_the_curve_records_every_finished_episode():
    result = train_grid(TrainJob("k", "pendulum", PHASES[0], "PPO", HP, 2, 1024, seed=3))
    assert result.timesteps == 1024
    assert [s for s, _ in result.curve] == [400, 400, 800, 800]  # 2 envs, 200-step episodes
    assert all(-2000 < r < 0 for _, r in result.curve)


def test_same_seed_same_numbers_other_seed_other_numbers():
    a = train_grid(TrainJob("k", "pendulum", PHASES[1], "PPO", HP, 1, 512, seed=5))
    b = train_grid(TrainJob("k", "pendulum", PHASES[1], "PPO", HP, 1, 512, seed=5))
    c = train_grid(TrainJob("k", "pendulum", PHASES[1], "PPO", HP, 1, 512, seed=6))
    assert a.curve == b.curve
    weights = [PPO.load(io.BytesIO(r.model)).policy.state_dict() for r in (a, b)]
    assert all(torch.equal(weights[0][k], weights[1][k]) for k in weights[0])
    assert a.curve != c.curve


def test_vanilla_trains_on_the_target_for_exactly_t():
    result = train_vanilla(job(), 640)
    assert result.timesteps == 640 and len(result.eval_returns) == 1


def test_evaluation_is_deterministic_and_sees_the_parameters():
    env = make_vec_env("pendulum", PHASES[0], 1, 0)
    model = build_model("PPO", env, HP, 0)
    first = evaluate_policy_on(model, "pendulum", {"g": 10.0, "m": 1.0}, 2, seed=11)
    assert first == evaluate_policy_on(model, "pendulum", {"g": 10.0, "m": 1.0}, 2, seed=11)
    assert first != evaluate_policy_on(model, "pendulum", {"g": 20.0, "m": 3.0}, 2, seed=11)
    assert first[0] != pytest.approx(first[1])  # each episode has its own reset seed


def test_off_policy_algorithms_switch_phases_too():
    hp = {"learning_starts": 50, "buffer_size": 2000, "batch_size": 32, "policy_kwargs": {"net_arch": [8]}}
    result = train_curriculum(job(algorithm="TD3", hyperparameters=hp, phase_timesteps=100, phases=PHASES[:2]))
    assert result.phase_starts == [0, 100] and result.timesteps == 200


def test_batched_evaluation_matches_one_episode_at_a_time():
    env = make_vec_env("cartpole", {"gravity": 9.8}, 1, 0)
    model = build_model("PPO", env, {"n_steps": 64, "batch_size": 64, "policy_kwargs": {"net_arch": [8]}}, 0)
    model.learn(256)
    family_env = get_family("cartpole").make({"gravity": 9.8})
    one_at_a_time = []
    for i in range(4):
        obs, _ = family_env.reset(seed=50 + i)
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = family_env.step(action)
            total += float(reward)
            done = terminated or truncated
        one_at_a_time.append(total)
    assert evaluate_policy_on(model, "cartpole", {"gravity": 9.8}, 4, seed=50) == one_at_a_time


@pytest.mark.parametrize(
    ("environment", "algorithm", "hp"),
    [
        ("pendulum", "PPO", HP),  # a Gaussian head, clipped to the torque limit
        ("cartpole", "PPO", {"n_steps": 64, "batch_size": 64, "policy_kwargs": {"net_arch": [8]}}),  # categorical
        ("lunar_lander_continuous", "PPO", {"n_steps": 64, "batch_size": 64, "policy_kwargs": {"net_arch": [16]}}),
        ("pendulum", "PPO", {**HP, "use_sde": True}),  # gSDE: through predict
        ("pendulum", "SAC", {"learning_starts": 32, "buffer_size": 500, "policy_kwargs": {"net_arch": [8]}}),
    ],
)
def test_deterministic_actions_are_sb3s_predict_bit_for_bit(environment, algorithm, hp):
    """The evaluations' forward pass gives exactly ``model.predict(obs, deterministic=True)``'s actions, on a trained
    model (its head sharpened) and observations well outside its training, so that the torque limit clips; one
    at a time and in batches."""
    env = make_vec_env(environment, {}, 1, 0)
    model = build_model(algorithm, env, hp, 0)
    model.learn(128)
    if algorithm == "PPO":  # a fresh head's outputs are near 0: sharpen them, so that the limits clip
        with torch.no_grad():
            model.policy.action_net.weight.mul_(300.0)
    space = get_family(environment).make({}).observation_space
    rng = np.random.default_rng(3)
    observations = (rng.normal(size=(300, *space.shape)) * 3).astype(space.dtype)
    act = deterministic_actions(model)
    lean = algorithm == "PPO" and not hp.get("use_sde")
    assert (act.__name__ == "act") == lean, "SB3's layers for a Gaussian or categorical head, predict otherwise"
    for batch in (observations[:1], observations[:7], observations):
        expected, _ = model.predict(batch, deterministic=True)
        got = act(batch)
        assert got.dtype == expected.dtype and got.shape == expected.shape
        assert np.array_equal(got, expected)
    if environment == "pendulum" and not hp.get("use_sde") and algorithm == "PPO":
        assert (np.abs(act(observations)) == 2.0).any(), "some actions clipped at the torque limit"


@pytest.mark.parametrize(
    "environment, combinations",
    [
        ("pendulum", [{"g": 10.0}, {"g": 14.0, "m": 1.4, "l": 0.7}, {"g": 6.0, "l": 1.3}]),  # truncated at 200
        ("cartpole", [{}, {"gravity": 15.0, "length": 1.0}]),  # ends early, at different steps
        ("acrobot_continuous", [{}, {"torque_multiplier": 1.5, "link_mass": 0.8}]),  # chaotic: an ulp would show
    ],
)
def test_evaluating_several_combinations_at_once_gives_gymnasiums_numbers_to_the_bit(environment, combinations):
    """The reference is gymnasium's own environments, one per episode, acted on by ``model.predict``
    on each combination's running episodes at once (SB3's own forward pass, the same batches)."""
    env = make_vec_env(environment, combinations[0], 1, 0)
    model = build_model("PPO", env, {"n_steps": 64, "batch_size": 32, "policy_kwargs": {"net_arch": [16]}}, 0)
    model.learn(64)
    if get_family(environment).continuous:  # sharpen a fresh head, so that actions reach the limits
        with torch.no_grad():
            model.policy.action_net.weight.mul_(30.0)
    episodes, seed = 4, 11
    family = get_family(environment)
    expected = []
    for combination in combinations:
        envs = [family.make(combination) for _ in range(episodes)]
        obs = [e.reset(seed=seed + i)[0] for i, e in enumerate(envs)]
        returns, lengths, running = [0.0] * episodes, [0] * episodes, list(range(episodes))
        while running:
            actions, _ = model.predict(np.stack([obs[i] for i in running]), deterministic=True)
            still = []
            for i, action in zip(running, actions, strict=True):
                obs[i], reward, terminated, truncated, _ = envs[i].step(action)
                returns[i], lengths[i] = returns[i] + float(reward), lengths[i] + 1
                if not (terminated or truncated):
                    still.append(i)
            running = still
        expected.append((returns, lengths))
    got = evaluate_combinations(model, environment, combinations, episodes, seed)
    assert got == expected
    assert [evaluate_episodes(model, environment, c, episodes, seed) for c in combinations] == expected
    if environment == "cartpole":  # episodes that end at different steps leave the batch one by one
        assert len({n for _, ns in expected for n in ns}) > 2


@pytest.mark.parametrize("environment", ["pendulum", "cartpole"])
def test_a_diverged_policy_is_refused_by_the_evaluations_as_by_predict(environment):
    model = build_model("PPO", make_vec_env(environment, {}, 1, 0), {"policy_kwargs": {"net_arch": [8]}}, 0)
    with torch.no_grad():
        model.policy.action_net.bias.fill_(float("nan"))
    observations = np.zeros((3, *model.observation_space.shape), dtype=np.float32)
    with pytest.raises(ValueError):
        model.predict(observations, deterministic=True)
    with pytest.raises(ValueError, match="not all finite"):
        deterministic_actions(model)(observations)


def test_early_stop_ends_a_plateaued_training_but_not_before_min_timesteps():
    # net_arch [8] with learning_rate 0 never improves: the smoothed reward plateaus at once
    hp = {**HP, "learning_rate": 0.0}
    full = train_grid(TrainJob("k", "pendulum", PHASES[0], "PPO", hp, 1, 4096, seed=1))
    early = train_grid(
        TrainJob(
            "k", "pendulum", PHASES[0], "PPO", hp, 1, 4096, seed=1, patience=2, min_timesteps=1024, last_episodes=2
        )
    )
    assert full.timesteps == 4096
    assert 1024 <= early.timesteps < 4096
    assert early.curve == full.curve[: len(early.curve)]


def test_training_metrics_are_what_sb3s_own_logger_writes(tmp_path):
    """Every update's train/* values equal the progress.csv that SB3's CSV logger writes for the same seed."""
    import csv

    from stable_baselines3.common.logger import configure

    result = train_grid(TrainJob("k", "pendulum", PHASES[0], "PPO", HP, 2, 1024, seed=3))
    assert [m["step"] for m in result.metrics] == [256.0 * i for i in range(1, 5)], "one row per update"
    env = make_vec_env("pendulum", PHASES[0], 2, 3)
    model = build_model("PPO", env, HP, 3, get_family("pendulum").policy)
    model.set_logger(configure(str(tmp_path), ["csv"]))
    model.learn(total_timesteps=1024)
    with open(tmp_path / "progress.csv") as f:
        logged = [row for row in csv.DictReader(f) if row.get("train/value_loss")]
    assert len(logged) == len(result.metrics) - 1, "SB3 dumps an update's values at the next rollout; the last: never"
    tags = ["train/policy_gradient_loss", "train/value_loss", "train/entropy_loss", "train/approx_kl"]
    tags += ["train/clip_fraction", "train/explained_variance", "train/loss", "train/std"]
    for ours, theirs in zip(result.metrics, logged, strict=False):
        # ours: the step of the update; SB3 writes it at the step of its next dump, a rollout (256 steps) later
        assert ours["step"] + 256 == float(theirs["time/total_timesteps"])
        for tag in tags:
            assert ours[tag] == pytest.approx(float(theirs[tag]), rel=1e-6), tag
        assert ours["time/fps"] > 0
    # the wall clock of each update, as SB3's logger keeps it (time/time_elapsed): rising, within the training's
    elapsed = [m["time/time_elapsed"] for m in result.metrics]
    assert all(0 < a < b for a, b in itertools.pairwise(elapsed)) and elapsed[-1] <= result.seconds, elapsed
    fps = [m["time/fps"] for m in result.metrics]
    assert [m["step"] / f for m, f in zip(result.metrics, fps, strict=True)] == pytest.approx(elapsed, rel=1e-6)


def test_a_curriculum_run_keeps_its_metrics_across_phases():
    result = train_curriculum(job())
    steps = [m["step"] for m in result.metrics]
    assert steps == sorted(steps) and steps[-1] == result.timesteps, "one row per update, the last at t"
    assert all("train/value_loss" in m and "train/approx_kl" in m for m in result.metrics)


def test_no_training_leaves_a_folder_in_the_systems_temporary_folder(tmp_path, monkeypatch):
    """SB3 configures its own logger at each ``learn`` unless given one, and that makes an empty
    ``SB3-<date>`` folder in the temporary folder even at verbose 0. Every kind of training is run
    here with the temporary folder moved to an empty one, which must stay empty."""
    import tempfile

    temporary = tmp_path / "tmp"
    temporary.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temporary))
    grid = train_grid(TrainJob("k", "pendulum", PHASES[0], "PPO", HP, 1, 256, seed=3))
    train_vanilla(job(), 256)
    train_vanilla(job(), 256, randomize=PHASES)
    warm = train_curriculum(job(initial_model=grid.model, initial_timesteps=grid.timesteps))
    assert warm.metrics and all("train/value_loss" in m for m in warm.metrics[1:]), "the updates' values are kept"
    assert list(temporary.iterdir()) == []
