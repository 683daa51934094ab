"""How long an experiment's statistics take: ``python -m benchmarks.stats_bench [--seeds 10] [--repeat 20]``.

Times ``engine.running.pipeline.summarize`` (both comparisons: the t, Fieller and logit-DeLong intervals
and the sign-flip tests) on invented per-seed rows, and one curve band of the Curves page, side by
side in one run. Prints the median and the worst of ``--repeat`` runs against the 200 ms
target; the dashboard reads the stored summary, so a page pays this only when a
comparison is computed.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from dashboard.curves_view import band
from engine.method.comparison import compare_seed, summarize

TARGET_SECONDS = 0.2


def rows(n: int) -> list[dict]:
    rng = np.random.default_rng(0)
    out = []
    for s in range(n):
        runs = {
            "curriculum": {"eval_reward": float(rng.normal(-300, 60)), "timesteps": 40_960},
            "vanilla": {"eval_reward": float(rng.normal(-350, 60))},
            "vanilla_design_cost": {"eval_reward": float(rng.normal(-250, 60))},
        }
        out.append(compare_seed(s, runs, -320.0, -200.0, {"total": 300_000}))
    return out


def timed(fn, repeat: int) -> list[float]:
    times = []
    for _ in range(repeat):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def main() -> None:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.stats_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    per_seed = rows(args.seeds)
    plan = {"start": {}, "target": {}, "ordering": {}, "ordering_rule": "experiment"}
    summarize(per_seed, -200.0, seed=0, plan=plan)  # warm: imports scipy
    summary = timed(lambda: summarize(per_seed, -200.0, seed=0, plan=plan), args.repeat)
    rng = np.random.default_rng(1)
    curves = [
        [[int(x), float(v)] for x, v in zip(np.sort(rng.integers(0, 200_000, 400)), rng.normal(0, 1, 400), strict=True)]
        for _ in range(args.seeds)
    ]
    curve = timed(lambda: band(curves, 0.6, 200), args.repeat)
    print(f"{'what':<48} {'median ms':>10} {'max ms':>8} {'target ms':>10} {'median / target':>16}")
    for what, t in (
        (f"summary of {args.seeds} seeds (intervals and sign-flip tests)", summary),
        (f"one curve band, {args.seeds} seeds × 200 points", curve),
    ):
        med = statistics.median(t)
        ms = f"{1000 * med:>10.1f} {1000 * max(t):>8.1f} {1000 * TARGET_SECONDS:>10.0f}"
        print(f"{what:<48} {ms} {med / TARGET_SECONDS:>16.2f}")


if __name__ == "__main__":
    main()
