"""The batched trainer's speed, side by side with plain stable-baselines3 and the engine's sb3 trainer.

For pendulum (without gSDE), cartpole and acrobot, with each family's PPO hyperparameters,
each row is measured in a fresh process on one core (one torch thread), one after the
other, in this one run:

- ``raw env``: random actions through one gymnasium environment (the Python loop the SB3
  trainer pays), and through the family's vectorised step for 81 × n_envs instances;
- ``plain SB3``: ``PPO("MlpPolicy", …).learn`` on one combination;
- ``engine sb3``: ``training.train_grid``, today's grid training;
- ``batched 3×3`` and ``batched 9×9``: ``batched.train_batch`` with 9 and 81 agents.

Steps/s are env steps per second per core, summed over the agents. Every training runs
whole rollouts, at least ``ROLLOUTS`` and ``MIN_STEPS`` steps per agent; the clock starts
after the imports, and includes building the agents and, batched, exporting every agent as
an SB3 zip. Peak memory is the process's peak RSS.

The machine is shared and noisy, so each row runs ``--repeat`` times (default 3), in rounds
over all rows, and the best is shown (peak memory: the largest).

Run: ``python -m benchmarks.batched_bench`` (about 15 minutes)
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import time

import numpy as np

from engine.envs import get_family

FAMILIES = ("pendulum", "cartpole", "acrobot")
ROLLOUTS = 2
MIN_STEPS = 8192


def _hp(environment: str) -> dict:
    return {**get_family(environment).hyperparameters["PPO"], "use_sde": False}


def _budget(environment: str) -> int:
    """Whole rollouts, at least ``ROLLOUTS`` of them and ``MIN_STEPS`` steps, per agent."""
    rollout = _hp(environment).get("n_steps", 2048) * get_family(environment).n_envs
    return max(ROLLOUTS, -(-MIN_STEPS // rollout)) * rollout


def _grid(environment: str, side: int) -> list[dict]:
    """``side`` values of each of the first two parameters, spread over the middle of their ranges."""
    p0, p1 = get_family(environment).parameters[:2]

    def values(p):
        lo, hi = p.default, p.default + 0.5 * (p.high - p.default)
        return [lo + (hi - lo) * k / max(side - 1, 1) for k in range(side)]

    return [{p0.name: a, p1.name: b} for a in values(p0) for b in values(p1)]


def measure(what: str, environment: str) -> dict:
    """One row (``ROWS``) for ``environment``: its steps/s and this process's peak memory."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env

    from benchmarks.bench import random_steps_per_second
    from engine.training.batched import train_batch
    from engine.training.jobs import TrainJob
    from engine.training.sb3 import train_grid

    torch.set_num_threads(1)
    family = get_family(environment)
    hp, steps = _hp(environment), _budget(environment)

    def peak_mb() -> float:
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024

    if what == "raw env":
        return {"steps_per_s": random_steps_per_second(family.make({}), 20_000), "peak_mb": peak_mb()}
    began = time.perf_counter()
    if what == "engine sb3":
        train_grid(TrainJob("bench", environment, _grid(environment, 1)[0], "PPO", hp, family.n_envs, steps, 0))
        total = steps
    elif what == "raw vectorised":
        combos = [c for c in _grid(environment, 9) for _ in range(family.n_envs)]
        env = family.batch_env(combos)
        env.reset(list(range(len(combos))))
        rng = np.random.default_rng(0)
        space = env.single_action_space
        n = 500
        for _ in range(n):
            if family.continuous:
                a = rng.uniform(space.low, space.high, (len(combos), *space.shape)).astype(np.float32)
            else:
                a = rng.integers(0, space.n, len(combos))
            env.step(a)
        total = n * len(combos)
    elif what == "plain SB3":
        vec = make_vec_env(lambda: family.make({}), n_envs=family.n_envs, seed=0)
        PPO("MlpPolicy", vec, seed=0, device="cpu", **hp).learn(steps)
        total = steps
    else:
        side = int(what.split()[-1][0])
        combos = _grid(environment, side)
        train_batch(environment, combos, list(range(len(combos))), hp, family.n_envs, steps)
        total = steps * len(combos)
    return {"steps_per_s": total / (time.perf_counter() - began), "peak_mb": peak_mb()}


ROWS = ("raw env", "raw vectorised", "plain SB3", "engine sb3", "batched 3×3", "batched 9×9")


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--families", nargs="*", default=list(FAMILIES))
    parser.add_argument("--repeat", type=int, default=3, help="rounds over every row; each row's best is shown")
    args = parser.parse_args(argv)
    context = multiprocessing.get_context("spawn")
    print(f"{'family':<9} {'row':<15} {'steps/s':>9} {'× plain SB3':>11} {'÷ raw env':>9} {'peak MB':>8}")
    for environment in args.families:
        results: dict[str, dict] = {}
        for _ in range(args.repeat):  # rounds over all rows, so that a noisy minute hits every row alike
            for what in ROWS:
                with context.Pool(1) as pool:  # a fresh process per row: its own peak memory
                    r = pool.apply(measure, (what, environment))
                best = results.get(what)
                if best is None or r["steps_per_s"] > best["steps_per_s"]:
                    results[what] = {**r, "peak_mb": max(r["peak_mb"], best["peak_mb"] if best else 0)}
        sb3, raw = results["plain SB3"]["steps_per_s"], results["raw env"]["steps_per_s"]
        for what in ROWS:
            r = results[what]
            print(
                f"{environment:<9} {what:<15} {r['steps_per_s']:>9,.0f} {r['steps_per_s'] / sb3:>10.2f}× "
                f"{r['steps_per_s'] / raw:>8.2f}  {r['peak_mb']:>7,.0f}",
                flush=True,
            )


if __name__ == "__main__":
    main()
