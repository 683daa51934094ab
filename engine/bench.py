"""Benchmark of the grid stage: ``python -m engine.bench``.

Measures, side by side in one run on this machine:

- plain stable-baselines3 PPO, one combination after the other in one process, with
  the same combinations, hyperparameters, steps and one torch thread;
- the engine's grid stage with 1 worker and with 2 workers, into a temporary store,
  including everything it does besides training (curves, model files, SQLite rows,
  worker start-up).

It prints env steps per second for each and the two ratios that have targets:
engine (1 worker) / plain SB3 (target: overhead at most 5 %), and 2 workers / 1 worker
(target: at least 1.8x).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from engine import planning
from engine.executors import make_executor
from engine.spec import ExperimentSpec
from engine.store import Store

__all__ = ["main", "plain_sb3_seconds"]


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

    Start-up is the time to get every worker process up with torch imported; the grid
    time is measured after it, so the two can be read apart.
    """
    from engine.pipeline import _Run

    with tempfile.TemporaryDirectory() as tmp, Store(Path(tmp)) as store:
        experiment_id = store.create_experiment(spec.to_dict(), spec.spec_hash)
        began = time.perf_counter()
        executor = make_executor(workers)
        try:
            list(executor.run(_pause, [0.5] * workers))  # one job per worker: all are up and imported
            ready = time.perf_counter()
            _Run(spec, store, experiment_id, executor, None).grid()
            return ready - began, time.perf_counter() - ready
        finally:
            executor.close()


def _pause(seconds: float) -> None:
    time.sleep(seconds)


def _warm_up() -> None:
    """Import and run torch and SB3 once, so the first timed run pays no one-off costs."""
    from engine.training import TrainJob, set_single_thread, train_grid

    set_single_thread()
    train_grid(TrainJob("warm", "pendulum", {"g": 10.0}, "PPO", {"n_steps": 64, "batch_size": 64}, 1, 64, 0))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m engine.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--environment", default="pendulum")
    parser.add_argument("--parameters", default='{"g": [10.0, 12.0], "m": [1.0, 1.2]}', help="JSON name -> values")
    parser.add_argument("--timesteps", type=int, default=16384, help="steps per grid training")
    parser.add_argument("--json", type=Path, default=None, help="also write the figures to this file")
    args = parser.parse_args(argv)
    spec = ExperimentSpec.parse(
        {
            "name": "bench",
            "environment": args.environment,
            "parameters": json.loads(args.parameters),
            "grid": {"timesteps": args.timesteps},
            "seeds": [0],
        }
    )
    steps = spec.n_combinations * spec.grid.timesteps
    print(
        f"{spec.environment}: {spec.n_combinations} combinations x {spec.grid.timesteps} steps, "
        f"n_envs {spec.resolved_n_envs()}, hyperparameters {spec.resolved_hyperparameters()}"
    )
    _warm_up()
    figures = {}
    seconds = plain_sb3_seconds(spec)
    figures["plain SB3 (1 process)"] = {"seconds": seconds, "steps_per_second": steps / seconds}
    for workers in (1, 2):
        startup, seconds = engine_grid_seconds(spec, workers)
        label = f"engine grid, {workers} worker{'s' if workers > 1 else ''}"
        figures[label] = {"seconds": seconds, "startup_seconds": startup, "steps_per_second": steps / seconds}
    for label, f in figures.items():
        startup = f" (+{f['startup_seconds']:.2f} s worker start-up)" if "startup_seconds" in f else ""
        print(f"  {label:<24} {f['seconds']:8.2f} s  {f['steps_per_second']:10.0f} env steps/s{startup}")
    plain, one, two = (f["steps_per_second"] for f in figures.values())
    ratios = {"engine_1_worker_over_plain_sb3": one / plain, "speedup_2_workers_over_1": two / one}
    print(f"  engine / plain SB3: {ratios['engine_1_worker_over_plain_sb3']:.3f}  (target >= 0.95)")
    print(f"  2 workers / 1 worker: {ratios['speedup_2_workers_over_1']:.2f}x  (target >= 1.8x)")
    if args.json:
        args.json.write_text(json.dumps({"figures": figures, "ratios": ratios}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
