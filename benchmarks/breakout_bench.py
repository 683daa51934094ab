"""Breakout's speed on one core: the raw environment, and PPO with ``CnnPolicy`` (the engine's sb3 trainer).

Both rows are ``benchmarks.batched_bench``'s own measurements (``measure``), with its budget:
whole rollouts, at least 8,192 steps.

Run: ``python -m benchmarks.breakout_bench`` (about a minute)
"""

from __future__ import annotations

from benchmarks.batched_bench import _budget, measure
from engine.envs import get_family


def main() -> None:
    raw = measure("raw env", "breakout")["steps_per_s"]
    ppo = measure("engine sb3", "breakout")["steps_per_s"]
    print(f"breakout raw env, random actions: {raw:,.0f} steps/s")
    n_envs = get_family("breakout").n_envs
    print(f"breakout PPO CnnPolicy, {n_envs} envs, {_budget('breakout'):,} steps: {ppo:,.0f} steps/s")


if __name__ == "__main__":
    main()
