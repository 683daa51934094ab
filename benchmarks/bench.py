"""Throughput benchmark: ``python -m benchmarks.bench [--quick]``.

Prints, side by side in one run on this machine, for each classic-control environment:

- the raw env steps per second under random actions (the ceiling);
- plain stable-baselines3 PPO's training steps per second, one combination after the
  other in one process with one torch thread;
- the engine's grid stage with 1 worker and with 2 workers (into a temporary store,
  with everything it does besides training: curves, model files, SQLite rows), worker
  start-up reported apart;
- evaluation steps per second, batched (``engine.training.evaluation.evaluate_policy_on``) against
  stable-baselines3's ``evaluate_policy``, on the same model and episodes;
- the peak resident memory of a worker process that ran one grid training.

and the ratios that have targets: engine / plain SB3 (>= 0.95), 2 workers / 1 (>= 1.8),
batched / evaluate_policy (>= 3), peak memory per worker (< 600 MB).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import resource
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from engine.method import planning
from engine.running.executors import make_executor
from engine.spec import ExperimentSpec
from engine.store import Store

__all__ = ["main"]

CASES = {
    "pendulum": {"g": [10.0, 12.0], "m": [1.0, 1.2]},
    "acrobot": {"torque_multiplier": [1.0, 1.5], "link_mass": [1.0, 1.2]},
    "cartpole": {"gravity": [9.8, 12.0], "length": [0.5, 0.8]},
}


def raw_env_steps_per_second(spec: ExperimentSpec, steps: int) -> float:
    """Env steps per second under random actions on the spec's first combination, resetting at episode ends."""
    return random_steps_per_second(
        spec.family.make(planning.as_dict(spec.names, planning.combinations(spec.parameters)[0])), steps
    )


def random_steps_per_second(env, steps: int) -> float:
    """Steps per second of ``env`` under seeded random actions, resetting at episode ends."""
    env.reset(seed=0)
    env.action_space.seed(0)
    began = time.perf_counter()
    for _ in range(steps):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - began)


def plain_sb3_seconds(spec: ExperimentSpec) -> float:
    """Seconds a plain SB3 script takes to train every combination of the spec's first seed."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    import engine.envs  # noqa: F401  (registers the gymnasium ids)

    torch.set_num_threads(1)
    hp = spec.resolved_hyperparameters()
    policy_kwargs = hp.pop("policy_kwargs", None)
    began = time.perf_counter()
    for combo in planning.combinations(spec.parameters):
        values = planning.as_dict(spec.names, combo)
        env = make_vec_env(spec.family.gym_id, n_envs=spec.resolved_n_envs(), seed=spec.seeds[0], env_kwargs=values)
        model = PPO("MlpPolicy", env, seed=spec.seeds[0], device="cpu", policy_kwargs=policy_kwargs, **hp)
        model.learn(total_timesteps=spec.grid.timesteps)
        env.close()
    return time.perf_counter() - began


def engine_grid_seconds(spec: ExperimentSpec, workers: int) -> tuple[float, float]:
    """(start-up, grid) seconds of the engine's grid stage from a fresh store with ``workers`` workers.

    Start-up is the time to get every worker process up and warm (torch imported, one tiny
    training run, as the in-process single worker is); the grid time is measured after
    it, so the two can be read apart.
    """
    from engine.running.stages import grid  # a benchmark times the grid stage alone
    from engine.running.stages.state import StageRun

    with tempfile.TemporaryDirectory() as tmp, Store(Path(tmp)) as store:
        experiment_id = store.create_experiment(spec.to_dict(), spec.spec_hash)
        began = time.perf_counter()
        executor = make_executor(workers)
        try:
            list(executor.run(_warm_worker, [0.5] * workers))  # one job per worker: all are up and warm
            ready = time.perf_counter()
            grid.grid(StageRun(spec, store, experiment_id, executor, None))
            return ready - began, time.perf_counter() - ready
        finally:
            executor.close()


def evaluation_steps_per_second(spec: ExperimentSpec, episodes: int) -> tuple[float, float]:
    """(batched, evaluate_policy) env steps per second on one model and the same episodes."""
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from engine.training.evaluation import evaluate_episodes
    from engine.training.sb3 import build_model, make_vec_env

    combo = planning.as_dict(spec.names, planning.combinations(spec.parameters)[0])
    model = build_model(spec.algorithm, make_vec_env(spec.environment, combo, 1, 0), spec.resolved_hyperparameters(), 0)
    began = time.perf_counter()
    _, batched_lengths = evaluate_episodes(model, spec.environment, combo, episodes, seed=0)
    batched_seconds = time.perf_counter() - began
    env = DummyVecEnv([lambda: Monitor(spec.family.make(combo))])
    env.seed(0)
    began = time.perf_counter()
    _, lengths = evaluate_policy(model, env, n_eval_episodes=episodes, deterministic=True, return_episode_rewards=True)
    sb3_seconds = time.perf_counter() - began
    return sum(batched_lengths) / batched_seconds, sum(lengths) / sb3_seconds


def _peak_memory_of_one_training(spec_data: dict) -> float:
    """Run in a fresh worker: one grid training, then the process's peak resident MB."""
    from engine.spec.keys import training_key
    from engine.training.jobs import TrainJob
    from engine.training.sb3 import set_single_thread, train_grid

    set_single_thread()
    spec = ExperimentSpec.parse(spec_data)
    combo = planning.as_dict(spec.names, planning.combinations(spec.parameters)[0])
    train_grid(
        TrainJob(
            key=training_key(spec, combo, 0),
            environment=spec.environment,
            combination=combo,
            algorithm=spec.algorithm,
            hyperparameters=spec.resolved_hyperparameters(),
            n_envs=spec.resolved_n_envs(),
            timesteps=spec.grid.timesteps,
            seed=0,
        )
    )
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def peak_worker_memory_mb(spec: ExperimentSpec) -> float:
    """Peak resident memory (MB) of a spawned worker that ran one grid training."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(_peak_memory_of_one_training, spec.to_dict()).result()


def _warm_worker(seconds: float) -> None:
    """Pay a worker's one-off costs (imports, torch's first calls) and hold it, so each worker gets one."""
    _warm_up()
    time.sleep(seconds)


def _warm_up() -> None:
    """Import and run torch and SB3 once, so the first timed run pays no one-off costs."""
    from engine.training.jobs import TrainJob
    from engine.training.sb3 import set_single_thread, train_grid

    set_single_thread()
    train_grid(TrainJob("warm", "pendulum", {"g": 10.0}, "PPO", {"n_steps": 64, "batch_size": 64}, 1, 64, 0))


def bench_environment(environment: str, parameters: dict, timesteps: int, episodes: int) -> dict:
    """Every figure for one environment."""
    spec = ExperimentSpec.parse(
        {
            "name": "bench",
            "environment": environment,
            "parameters": parameters,
            "grid": {"timesteps": timesteps},
            "seeds": [0],
        }
    )
    steps = spec.n_combinations * spec.grid.timesteps
    plain = plain_sb3_seconds(spec)
    start1, one = engine_grid_seconds(spec, 1)
    start2, two = engine_grid_seconds(spec, 2)
    batched, sb3_eval = evaluation_steps_per_second(spec, episodes)
    return {
        "environment": environment,
        "combinations": spec.n_combinations,
        "timesteps_per_training": timesteps,
        "n_envs": spec.resolved_n_envs(),
        "hyperparameters": spec.resolved_hyperparameters(),
        "raw_random_steps_per_second": raw_env_steps_per_second(spec, 20_000),
        "plain_sb3_steps_per_second": steps / plain,
        "engine_1_worker_steps_per_second": steps / one,
        "engine_2_workers_steps_per_second": steps / two,
        "worker_startup_seconds": {"1": start1, "2": start2},
        "eval_batched_steps_per_second": batched,
        "eval_sb3_evaluate_policy_steps_per_second": sb3_eval,
        "peak_worker_memory_mb": peak_worker_memory_mb(spec),
        "ratios": {
            "engine_over_plain_sb3": plain / one,
            "two_workers_over_one": one / two,
            "batched_eval_over_evaluate_policy": batched / sb3_eval,
        },
    }


def sweep_settings(timesteps: int) -> list[dict]:
    """PPO steps per second on Pendulum across torch threads, n_envs and batch size.

    Threads change only how fast the same numbers come (the same learning); n_envs and
    batch size change what is learned (rollout shape, gradient noise, updates per step).
    """
    import torch

    from engine.training.jobs import TrainJob
    from engine.training.sb3 import train_grid

    base = ExperimentSpec.parse({"name": "s", "environment": "pendulum", "parameters": {"g": [10.0]}})
    rows = []
    for threads in (1, 2):
        torch.set_num_threads(threads)
        for n_envs in (1, 4, 8):
            for batch_size in (64, 256):
                hp = {**base.resolved_hyperparameters(), "n_steps": 4096 // n_envs, "batch_size": batch_size}
                job = TrainJob("s", "pendulum", {"g": 10.0}, "PPO", hp, n_envs, timesteps, 0)
                began = time.perf_counter()
                train_grid(job)
                seconds = time.perf_counter() - began
                rows.append(
                    {
                        "threads": threads,
                        "n_envs": n_envs,
                        "batch_size": batch_size,
                        "steps_per_second": timesteps / seconds,
                    }
                )
                print(json.dumps(rows[-1]), flush=True)
    torch.set_num_threads(1)
    return rows


def print_table(rows: list[dict]) -> None:
    head = (
        f"{'environment':<10} {'raw env':>9} {'plain SB3':>9} {'engine 1w':>9} {'engine 2w':>9} "
        f"{'eval batch':>10} {'eval SB3':>9} {'peak MB':>8} | {'eng/SB3':>7} {'2w/1w':>6} {'batch/SB3':>9}"
    )
    print("\nenv steps per second (higher is better); peak resident memory of one worker\n" + head)
    print("-" * len(head))
    for r in rows:
        q = r["ratios"]
        print(
            f"{r['environment']:<10} {r['raw_random_steps_per_second']:9.0f} {r['plain_sb3_steps_per_second']:9.0f} "
            f"{r['engine_1_worker_steps_per_second']:9.0f} {r['engine_2_workers_steps_per_second']:9.0f} "
            f"{r['eval_batched_steps_per_second']:10.0f} {r['eval_sb3_evaluate_policy_steps_per_second']:9.0f} "
            f"{r['peak_worker_memory_mb']:8.0f} | {q['engine_over_plain_sb3']:7.3f} {q['two_workers_over_one']:6.2f} "
            f"{q['batched_eval_over_evaluate_policy']:9.2f}"
        )
    print("targets: eng/SB3 >= 0.95, 2w/1w >= 1.8, batch/SB3 >= 3, peak MB < 600")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--environments", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--timesteps", type=int, default=16384, help="steps per grid training")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per evaluation measurement")
    parser.add_argument("--quick", action="store_true", help="small budgets, to check the script runs")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this file")
    parser.add_argument("--sweep", action="store_true", help="PPO steps/s across threads, n_envs and batch size")
    args = parser.parse_args(argv)
    if args.sweep:
        _warm_up()
        rows = sweep_settings(2048 if args.quick else args.timesteps)
        if args.json:
            args.json.write_text(json.dumps(rows, indent=2))
        return 0
    timesteps, episodes = (2048, 4) if args.quick else (args.timesteps, args.episodes)
    _warm_up()
    rows = []
    for environment in args.environments:
        rows.append(bench_environment(environment, CASES[environment], timesteps, episodes))
        print(json.dumps(rows[-1]))
    print_table(rows)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
