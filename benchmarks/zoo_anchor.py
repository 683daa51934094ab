"""An outside reference: the product's trainers on unmodified gymnasium tasks, beside RL Baselines3 Zoo's scores.

A benchmark (a script, not a test): ``python -m benchmarks.zoo_anchor [--tasks cartpole] [--seeds 5]``
(``make zoo-anchor``). It answers one question a new user has: is the product's PPO PPO?

- **What trains.** Each task's family at its default combination, which is the gymnasium task
  itself (``currigraph/CartPole-v0`` at its defaults is ``CartPole-v1``'s dynamics; acrobot's is
  ``Acrobot-v1``'s), with the family's PPO settings: the zoo's, with its linear schedules taken at
  their start value. Both trainers: SB3 (``training.sb3.train_grid``, one job per seed) and the
  batched trainer (``training.batched.train_batch``, the seeds as one batch), seeds 0 … n − 1, at
  the zoo's budget.
- **How it is scored.** Each final model (the SB3 zip each trainer exports) is loaded by
  ``stable_baselines3.PPO.load`` and scored by SB3's own ``evaluate_policy``, deterministic, over
  ``--episodes`` episodes of gymnasium's own environment (``gym.make("CartPole-v1")``), reset
  seeds 10,000 on. Nothing of the product takes part in the scoring.
- **Beside** the zoo's published score (``benchmark.md`` of DLR-RM/rl-baselines3-zoo: one run,
  deterministic, about 150,000 evaluation steps): CartPole-v1 500.000 ± 0.000 at 100k steps;
  Acrobot-v1 −73.506 ± 18.201 at 1M.

Every seed is listed. Results go to ``benchmarks/results/zoo_anchor.json`` (one entry per task,
trainer and seed, so an interrupted run resumes) and, with ``--write``, to ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import io
import json
import os
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "zoo_anchor.json"
SECTION = "## An outside reference: RL Baselines3 Zoo"
TASKS = {
    # family, gymnasium id, the zoo's budget, the zoo's published mean ± std (benchmark.md, ppo)
    "cartpole": ("cartpole", "CartPole-v1", 100_000, (500.000, 0.000)),
    "acrobot": ("acrobot", "Acrobot-v1", 1_000_000, (-73.506, 18.201)),
}


def _settings(family_name: str) -> tuple[dict, int]:
    from engine.envs import get_family

    family = get_family(family_name)
    return dict(family.hyperparameters["PPO"]), family.n_envs


def train_sb3(task: str, seed: int) -> tuple[bytes, float]:
    """One seed with SB3, as the product trains a grid job; its model zip and the seconds it took."""
    from engine.running.executors import _init_worker
    from engine.training.jobs import TrainJob
    from engine.training.sb3 import train_grid

    _init_worker()
    family, _, budget, _ = TASKS[task]
    hyperparameters, n_envs = _settings(family)
    began = time.perf_counter()
    result = train_grid(TrainJob("zoo", family, {}, "PPO", hyperparameters, n_envs, budget, seed))
    return result.model, time.perf_counter() - began


def train_batched(task: str, seeds: list[int]) -> tuple[list[bytes], float]:
    """Every seed at once with the batched trainer; their model zips and the seconds the batch took."""
    from engine.running.executors import _init_worker
    from engine.training.batched import train_batch

    _init_worker()
    family, _, budget, _ = TASKS[task]
    hyperparameters, n_envs = _settings(family)
    began = time.perf_counter()
    out = train_batch(family, [{}] * len(seeds), seeds, hyperparameters, n_envs, budget)
    return [model for _, _, model, _ in out], time.perf_counter() - began


def score(task: str, model: bytes, episodes: int) -> list[float]:
    """SB3's ``evaluate_policy`` of the model on gymnasium's own task: each episode's return."""
    import gymnasium as gym
    from stable_baselines3 import PPO
    from stable_baselines3.common.evaluation import evaluate_policy

    env = gym.make(TASKS[task][1])
    env.reset(seed=10_000)
    agent = PPO.load(io.BytesIO(model), device="cpu")
    returns, _ = evaluate_policy(agent, env, n_eval_episodes=episodes, deterministic=True, return_episode_rewards=True)
    env.close()
    return [float(r) for r in returns]


def run(tasks: list[str], seeds: list[int], episodes: int) -> dict:
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}

    def save() -> None:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=1))

    for task in tasks:
        for seed in seeds:
            key = f"{task}/sb3/{seed}"
            if key not in results:
                model, seconds = train_sb3(task, seed)
                results[key] = {"returns": score(task, model, episodes), "seconds": seconds}
                save()
                print(key, np.mean(results[key]["returns"]), f"{seconds:.0f} s", flush=True)
        todo = [s for s in seeds if f"{task}/batched/{s}" not in results]
        if todo:
            models, seconds = train_batched(task, todo)
            for seed, model in zip(todo, models, strict=True):
                results[f"{task}/batched/{seed}"] = {"returns": score(task, model, episodes), "seconds": seconds}
            save()
            print(f"{task}/batched", [np.mean(results[f"{task}/batched/{s}"]["returns"]) for s in todo], flush=True)
    return results


def table(results: dict, tasks: list[str], seeds: list[int] | None, episodes: int) -> str:
    """The Markdown table: per task and trainer, every seed of ``seeds`` (None: every seed both trainers ran)."""
    lines = [
        "| task | steps | trainer | seeds | mean of the seeds' scores | each seed's score | wall time | the zoo's |",
        "|---|---:|---|---:|---:|---|---:|---:|",
    ]
    for task in tasks:
        _, gym_id, budget, (zoo_mean, zoo_std) = TASKS[task]
        ran = {int(k.rsplit("/", 1)[1]) for k in results if k.startswith(f"{task}/")}
        mine = [s for s in sorted(ran) if all(f"{task}/{t}/{s}" in results for t in ("sb3", "batched"))]
        for trainer in ("sb3", "batched"):
            rows = [results.get(f"{task}/{trainer}/{s}") for s in (mine if seeds is None else seeds)]
            if any(r is None for r in rows):
                continue
            means = [float(np.mean(r["returns"])) for r in rows]
            wall = sum(r["seconds"] for r in rows) if trainer == "sb3" else rows[0]["seconds"]
            each = ", ".join(f"{m:.1f}" for m in means)
            lines.append(
                f"| {gym_id} | {budget:,} | {trainer} | {len(rows)} | {np.mean(means):.1f} | {each} | {wall:,.0f} s | "
                f"{zoo_mean:.1f} ± {zoo_std:.1f} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tasks", nargs="+", default=["cartpole"], choices=sorted(TASKS))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--write", type=Path, default=None, help="record the table in this Markdown file")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    seeds = list(range(args.seeds))
    results = run(args.tasks, seeds, args.episodes)
    text = table(results, args.tasks, None, args.episodes)  # every seed each task has run, listed
    print(text)
    if args.write:
        from benchmarks.render_bench import write_section

        protocol = (
            "Each family at its default combination (the gymnasium task's own dynamics) with its PPO settings "
            "(the zoo's, linear schedules at their start value), trained by each trainer; every final model "
            f"loaded by `PPO.load` and scored by SB3's `evaluate_policy` (deterministic, {args.episodes} episodes, "
            "resets from seed 10,000) on gymnasium's own environment. A seed's score is the mean of its episodes. "
            "The zoo's score is its `benchmark.md` (one run, deterministic, about 150,000 evaluation steps). "
            "Wall time: SB3's seeds one after the other, the batched seeds as one batch, one process each."
        )
        write_section(args.write, SECTION, "benchmarks.zoo_anchor", None, protocol, text)


if __name__ == "__main__":
    main()
