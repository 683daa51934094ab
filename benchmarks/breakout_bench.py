"""Breakout's speed on one core: the raw environment, and PPO with ``CnnPolicy``.

Run: ``python -m benchmarks.breakout_bench`` (under a minute)
"""

from __future__ import annotations

import time

import torch

from engine.envs import get_family
from engine.training import TrainJob, train_grid


def main() -> None:
    torch.set_num_threads(1)
    family = get_family("breakout")
    env = family.make({})
    env.action_space.seed(0)
    env.reset(seed=0)
    n, began = 20_000, time.perf_counter()
    for _ in range(n):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    raw = n / (time.perf_counter() - began)
    hp = dict(family.hyperparameters["PPO"])
    steps = 2 * hp["n_steps"] * family.n_envs
    began = time.perf_counter()
    train_grid(TrainJob("bench", "breakout", {}, "PPO", hp, family.n_envs, steps, 0))
    ppo = steps / (time.perf_counter() - began)
    print(f"breakout raw env, random actions: {raw:,.0f} steps/s")
    print(f"breakout PPO CnnPolicy, {family.n_envs} envs, {steps:,} steps: {ppo:,.0f} steps/s")


if __name__ == "__main__":
    main()
