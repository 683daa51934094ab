"""Does the batched trainer learn what stable-baselines3 learns? 10 seeds of each, side by side.

For pendulum (without gSDE), cartpole and acrobot, with each family's PPO hyperparameters,
train seeds 0..9 with SB3 (one agent per job) and with the batched trainer (the 10 seeds
as one batch), on the family's default combination, at a fixed budget per family. The
protocol was fixed before any run; nothing here was tuned on these seeds.

Compared, per family:
- the final training reward (the mean return of the last 10 episodes): the difference of
  means (batched − SB3) with a 95 % bootstrap CI (two independent samples, 10,000
  resamples), Welch's t-test and the Mann-Whitney U test;
- the learning curves: the mean return of the episodes that end in each tenth of the
  budget, the same difference and CI per tenth.

``batched`` may become a family's default only where the final reward's CI includes 0 and
is narrow: its half-width at most 10 % of the distance from a random policy's return to
the family's target. Results go to ``benchmarks/results/grid_equivalence.json``, one
entry per (family, trainer, seed), so an interrupted run resumes where it stopped.

Run: ``python -m benchmarks.grid_equivalence [--seeds 10] [--workers 2]``
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
from pathlib import Path

import numpy as np

from engine.envs import get_family

RESULTS = Path(__file__).parent / "results" / "grid_equivalence.json"
BUDGETS = {"cartpole": 40_000, "acrobot": 60_000, "pendulum": 100_000}
LAST = 10
BINS = 10
HALF_WIDTH_SHARE = 0.10


def hyperparameters(environment: str) -> dict:
    return {**get_family(environment).hyperparameters["PPO"], "use_sde": False}


def _sb3(args) -> tuple[str, list]:
    environment, seed = args
    from engine.running.executors import _init_worker
    from engine.training.jobs import TrainJob
    from engine.training.sb3 import train_grid

    _init_worker()
    family = get_family(environment)
    job = TrainJob(
        "equivalence", environment, {}, "PPO", hyperparameters(environment), family.n_envs, BUDGETS[environment], seed
    )
    return f"{environment}/sb3/{seed}", train_grid(job).curve


def _batched(args) -> list[tuple[str, list]]:
    environment, seeds = args
    from engine.running.executors import _init_worker
    from engine.training.batched import train_batch

    _init_worker()
    family = get_family(environment)
    out = train_batch(
        environment,
        [{}] * len(seeds),
        seeds,
        hyperparameters(environment),
        family.n_envs,
        BUDGETS[environment],
        export=False,
    )
    return [(f"{environment}/batched/{s}", curve) for s, (_, curve, _, _) in zip(seeds, out, strict=True)]


def random_return(environment: str, episodes: int = 20) -> float:
    """The mean return of uniformly random actions (the floor of the scale)."""
    env = get_family(environment).make({})
    env.action_space.seed(0)
    total = 0.0
    for i in range(episodes):
        env.reset(seed=i)
        done = False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            total += float(r)
            done = term or trunc
    return total / episodes


def difference(a: list[float], b: list[float], seed: int = 0) -> dict:
    """mean(b) − mean(a) with a 95 % percentile-bootstrap CI (independent samples), Welch and Mann-Whitney p."""
    from scipy import stats

    a_, b_ = np.asarray(a, float), np.asarray(b, float)
    res = stats.bootstrap(
        (a_, b_),
        lambda x, y, axis=-1: np.mean(y, axis=axis) - np.mean(x, axis=axis),
        n_resamples=10_000,
        confidence_level=0.95,
        method="percentile",
        rng=np.random.default_rng(seed),
    )
    return {
        "sb3": float(a_.mean()),
        "batched": float(b_.mean()),
        "difference": float(b_.mean() - a_.mean()),
        "low": float(res.confidence_interval.low),
        "high": float(res.confidence_interval.high),
        "welch_p": float(stats.ttest_ind(a_, b_, equal_var=False).pvalue),
        "mannwhitney_p": float(stats.mannwhitneyu(a_, b_).pvalue),
    }


def final_reward(curve: list) -> float:
    return float(np.mean([r for _, r in curve[-LAST:]]))


def binned(curve: list, budget: int) -> list[float]:
    """The mean return of the episodes that end in each tenth of the budget (NaN where none ends)."""
    out = []
    for k in range(BINS):
        lo, hi = budget * k / BINS, budget * (k + 1) / BINS
        rs = [r for s, r in curve if lo < s <= hi]
        out.append(float(np.mean(rs)) if rs else math.nan)
    return out


def report(results: dict, seeds: list[int]) -> list[dict]:
    rows = []
    for environment, budget in BUDGETS.items():
        have = {t: [results.get(f"{environment}/{t}/{s}") for s in seeds] for t in ("sb3", "batched")}
        if any(c is None for cs in have.values() for c in cs):
            continue
        final = difference([final_reward(c) for c in have["sb3"]], [final_reward(c) for c in have["batched"]])
        family = get_family(environment)
        scale = abs(family.target_reward - random_return(environment))
        curve_rows = []
        for k in range(BINS):
            a = [binned(c, budget)[k] for c in have["sb3"]]
            b = [binned(c, budget)[k] for c in have["batched"]]
            a, b = [x for x in a if not math.isnan(x)], [x for x in b if not math.isnan(x)]
            curve_rows.append(difference(a, b, seed=k + 1) if len(a) > 1 and len(b) > 1 else None)
        half = (final["high"] - final["low"]) / 2
        rows.append(
            {
                "environment": environment,
                "budget": budget,
                "seeds": len(seeds),
                "final": final,
                "scale": scale,
                "half_width": half,
                "includes_zero": final["low"] <= 0 <= final["high"],
                "narrow": half <= HALF_WIDTH_SHARE * scale,
                "curve": curve_rows,
                "curve_bins_excluding_zero": sum(1 for r in curve_rows if r and not r["low"] <= 0 <= r["high"]),
            }
        )
    return rows


def default(row: dict) -> str:
    """The trainer a family may default to, by the rule in the module docstring."""
    return "batched" if row["includes_zero"] and row["narrow"] else "sb3"


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args(argv)
    seeds = list(range(args.seeds))
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)

    def save(key: str, curve: list) -> None:
        results[key] = curve
        tmp = RESULTS.with_suffix(".tmp")
        tmp.write_text(json.dumps(results))
        os.replace(tmp, RESULTS)

    batched_jobs = [(e, seeds) for e in BUDGETS if any(f"{e}/batched/{s}" not in results for s in seeds)]
    sb3_jobs = [(e, s) for e in BUDGETS for s in seeds if f"{e}/sb3/{s}" not in results]
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        pending = [pool.apply_async(_batched, (j,)) for j in batched_jobs]
        for key, curve in pool.imap_unordered(_sb3, sb3_jobs):
            save(key, curve)
            print(f"done {key}: final {final_reward(curve):.1f}", flush=True)
        for p in pending:
            for key, curve in p.get():
                save(key, curve)
            print(f"done {key.rsplit('/', 1)[0]}", flush=True)
    rows = report(results, seeds)
    (RESULTS.parent / "grid_equivalence_summary.json").write_text(json.dumps(rows, indent=1))
    print(
        f"\n{'family':<9} {'budget':>7}  {'SB3':>8} {'batched':>8}  {'difference [95% CI]':<26} "
        f"{'Welch p':>7} {'MWU p':>6}  {'±half/scale':>11}  curve tenths ≠0"
    )
    for r in rows:
        f = r["final"]
        print(
            f"{r['environment']:<9} {r['budget']:>7}  {f['sb3']:>8.1f} {f['batched']:>8.1f}  "
            f"{f['difference']:>+7.1f} [{f['low']:+7.1f}, {f['high']:+7.1f}]   {f['welch_p']:>7.2f} "
            f"{f['mannwhitney_p']:>6.2f}  {r['half_width']:>5.1f}/{r['scale']:<5.0f}  "
            f"{r['curve_bins_excluding_zero']}/{BINS}   default: {default(r)}"
        )


if __name__ == "__main__":
    main()
