"""What the cheaper-design options save, and whether they change the answer: ``python -m benchmarks.savings``.

For each case (Pendulum g×m, Acrobot torque×mass, CartPole 2×3) over several seeds it
runs the design stages (grid, evaluation, planning) of the full method and of each
option, and prints the env steps each spends and how often it picks the full method's
path:

- ``edges``: ``evaluation.scope: edges``, only the pairs the graph's edges need;
- ``early stop``: grid trainings end once their smoothed reward plateaus;
- ``reuse``: an experiment with one value fewer of the first parameter ran before, so the
  full grid trains only the new combinations.

Curriculum and vanilla runs are left out: they do not depend on the design options
except through the path, which is what the agreement column compares.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from engine.running.executors import make_executor
from engine.spec import ExperimentSpec
from engine.spec.keys import grid_keys
from engine.store import Store, combo_key

__all__ = ["CASES", "design", "main"]

CASES: dict[str, dict] = {
    "pendulum g×m": {
        "environment": "pendulum",
        "parameters": {"g": [8.0, 12.0, 16.0], "m": [0.8, 1.4]},
        "grid": {"timesteps": 24576},
        "early_stop": {"patience": 2, "min_timesteps": 12288, "min_delta": 5.0},
    },
    "acrobot torque×mass": {
        "environment": "acrobot",
        "parameters": {"torque_multiplier": [1.5, 1.0], "link_mass": [1.0, 1.5]},
        "grid": {"timesteps": 24576},
        "early_stop": {"patience": 2, "min_timesteps": 12288, "min_delta": 2.0},
    },
    "cartpole 2×3": {
        "environment": "cartpole",
        "parameters": {"masspole": [0.1, 0.5], "length": [0.5, 1.0, 2.0]},
        "grid": {"timesteps": 16384},
        "early_stop": {"patience": 8, "min_timesteps": 4096, "min_delta": 5.0},
    },
}


def design(spec: ExperimentSpec, store: Store, executor) -> dict:
    """Run the design stages of ``spec`` in ``store``; the env steps they need and each seed's path.

    ``*_needed`` counts every training and evaluation the design uses; ``*_spent`` only
    the work this run did, that the store did not hold before (what reuse saves).
    """
    from engine.running.stages import evaluate, grid, plan  # a benchmark times single stages
    from engine.running.stages.state import StageRun

    keys = list(grid_keys(spec).values())
    ev = spec.evaluation
    had = store.training_keys(keys)
    had_evals = set(store.evaluation_steps(keys, ev.episodes, ev.seed))
    experiment_id = store.create_experiment(spec.to_dict(), spec.spec_hash)
    run = StageRun(spec, store, experiment_id, executor, None)
    grid.grid(run)
    rewards = grid.train_rewards(run)
    needed = plan.needed_evaluations(run, rewards)
    evaluate.evaluate(run, needed)
    plans = plan.plan(run, rewards)
    trainings = store.trainings(keys)
    pairs = {(run.keys[(s, a)], combo_key(run.combination(b))) for s, ps in needed.items() for a, b in ps}
    steps = store.evaluation_steps(keys, ev.episodes, ev.seed)
    return {
        "grid_steps_needed": sum(row["timesteps"] for row in trainings.values()),
        "grid_steps_spent": sum(row["timesteps"] for k, row in trainings.items() if k not in had),
        "eval_steps_needed": sum(steps[p] for p in pairs),
        "eval_steps_spent": sum(steps[p] for p in pairs if p not in had_evals),
        "paths": {s: [run.combination(c) for c in plans[s].path] for s in spec.seeds},
    }


def measure_case(name: str, case: dict, seeds: list[int], workers: int) -> dict:
    """Full method and every option for one case."""
    base = {
        "name": name,
        "environment": case["environment"],
        "parameters": case["parameters"],
        "grid": case["grid"],
        "seeds": seeds,
        "evaluation": {"episodes": 5},
    }
    first = next(iter(case["parameters"]))
    smaller = {**base, "parameters": {**case["parameters"], first: case["parameters"][first][:-1]}}
    edges_only = {**base, "evaluation": {"episodes": 5, "scope": "edges"}}
    early_stop = {**base, "grid": {**case["grid"], **case["early_stop"]}}
    executor = make_executor(workers)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            with Store(Path(tmp) / "a") as store:
                full = design(ExperimentSpec.parse(base), store, executor)
                edges = design(ExperimentSpec.parse(edges_only), store, executor)  # same trainings, fewer pairs
                early = design(ExperimentSpec.parse(early_stop), store, executor)  # its own trainings
            with Store(Path(tmp) / "b") as store:
                design(ExperimentSpec.parse(smaller), store, executor)
                reuse = design(ExperimentSpec.parse(base), store, executor)
    finally:
        executor.close()
    total = full["grid_steps_needed"] + full["eval_steps_needed"]
    out: dict = {
        "case": name,
        "seeds": seeds,
        "full": {"grid_steps": full["grid_steps_needed"], "eval_steps": full["eval_steps_needed"]},
    }
    for label, result, kind in (("edges", edges, "needed"), ("early stop", early, "needed"), ("reuse", reuse, "spent")):
        grid_steps, eval_steps = result[f"grid_steps_{kind}"], result[f"eval_steps_{kind}"]
        same = sum(result["paths"][s] == full["paths"][s] for s in seeds)
        out[label] = {
            "grid_steps": grid_steps,
            "eval_steps": eval_steps,
            "steps_saved": total - grid_steps - eval_steps,
            "saved_fraction": (total - grid_steps - eval_steps) / total,
            "same_path": f"{same}/{len(seeds)}",
        }
    out["paths"] = {"full": full["paths"], "early stop": early["paths"]}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.savings", description=__doc__.split("\n\n")[0])
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    rows = []
    for name in args.cases:
        rows.append(measure_case(name, CASES[name], args.seeds, args.workers))
        print(json.dumps(rows[-1]), flush=True)
    header = ("case", "option", "grid steps", "eval steps", "saved", "saved %", "same path")
    print("\n{:<22} {:<11} {:>11} {:>11} {:>11} {:>8} {:>9}".format(*header))
    for r in rows:
        f = r["full"]
        print(f"{r['case']:<22} {'full':<11} {f['grid_steps']:>11,} {f['eval_steps']:>11,} {'':>11} {'':>8} {'':>9}")
        for label in ("edges", "early stop", "reuse"):
            o = r[label]
            print(
                f"{'':<22} {label:<11} {o['grid_steps']:>11,} {o['eval_steps']:>11,} {o['steps_saved']:>11,} "
                f"{100 * o['saved_fraction']:>7.1f}% {o['same_path']:>9}"
            )
    if args.json:
        args.json.write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
