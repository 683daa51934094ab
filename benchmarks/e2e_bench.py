"""One whole experiment, sb3 against the defaults, side by side: ``python -m benchmarks.e2e_bench``.

A benchmark (a script, not a test). For each environment it builds the study's experiment
(``studies/thesis.yaml``, its 3 × 3 grid, its protocol, policy ``threshold``, 10 seeds) at
``--scale`` (default ``SCALES``: 0.05, and 1 for acrobot_continuous), and runs it twice with
``engine run`` on a fresh store each, one after the other: once with every stage on
stable-baselines3 (``trainer: sb3``) and once with **no trainer named** (``--against default``,
the default), as a user's spec runs: the family's default grid trainer, and batched runs only where
the family's TOST pass holds (``ExperimentSpec.resolved_run_trainer``). ``--against batched`` runs
the second with every stage batched instead (``trainer: batched``), the comparison of issue 19.
It prints each stage's working time (the store's ``progress.worked``), the total wall time,
and the ratio sb3 / the other. The goals (issue 32 #4, with the defaults): total wall time at least
5× faster on classic control (pendulum, acrobot_continuous), at least 2.5× on Box2D (lunar_lander).

``--envs`` picks environments (default: pendulum, acrobot_continuous, lunar_lander);
``--seeds N`` runs the first N seeds; ``--write docs/benchmarks.md`` records the table.
Each finished environment is kept in ``benchmarks/results/e2e_defaults.json`` (``e2e.json`` with
``--against batched``), so a long run can be resumed environment by environment (``--resume``);
``--resume --rerun --envs E`` measures E again and keeps the others.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from benchmarks.render_bench import write_section
from engine.running.pipeline import STAGES
from engine.running.study import StudySpec, expand
from engine.store import Store, worked_seconds

ROOT = Path(__file__).resolve().parent.parent
SECTIONS = {"default": "## End to end: sb3 against the defaults", "batched": "## End to end: sb3 against batched"}
RESULTS = {
    "default": ROOT / "benchmarks" / "results" / "e2e_defaults.json",
    "batched": ROOT / "benchmarks" / "results" / "e2e.json",
}
ENVIRONMENTS = ("pendulum", "acrobot_continuous", "lunar_lander")
GOALS = {
    "default": {"pendulum": 5.0, "acrobot_continuous": 5.0, "lunar_lander": 2.5},
    "batched": {"pendulum": 5.0, "acrobot_continuous": 5.0, "lunar_lander": 2.0},
}
SCALES = {"pendulum": 0.05, "acrobot_continuous": 1.0, "lunar_lander": 0.05}
"""Each environment's default scale. acrobot_continuous runs at its own budget: at 0.05 its grid trainings
would be 108 steps, under one 500-step episode, and the experiment refuses them (no training reward)."""
POLICY = "threshold"


def experiment(environment: str, scale: float, seeds: int | None) -> dict[str, Any]:
    """The study's experiment of ``environment`` with policy ``threshold`` at ``scale``, as a spec mapping."""
    study = StudySpec.parse(yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text()))
    counts = {environment: seeds} if seeds else None
    (planned,) = [
        p for p in expand(study, {environment: scale}, counts) if p.environment == environment and p.policy == POLICY
    ]
    return planned.spec.to_dict()


def run_once(spec: dict[str, Any], trainer: str, workers: int) -> dict[str, Any]:
    """``engine run`` of ``spec`` with ``trainer`` (``default``: none named) on a fresh store: wall seconds, each
    stage's working seconds, and the trainers the grid and the runs resolved to."""
    from engine.spec import ExperimentSpec

    data = {k: v for k, v in spec.items() if k != "trainer"}
    if trainer != "default":
        data["trainer"] = trainer
    data["name"] = f"{spec['name']} · {trainer}"[:120]
    parsed = ExperimentSpec.parse(data)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "spec.yaml").write_text(yaml.safe_dump(data))
        began = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-m", "engine", "run", str(folder / "spec.yaml"), "--store", str(folder / "store"),
             "--workers", str(workers)],
            cwd=ROOT, capture_output=True, text=True,
        )  # fmt: skip
        wall = time.perf_counter() - began
        if proc.returncode != 0:
            raise SystemExit(f"{trainer} run failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
        with Store(folder / "store", create=False) as store:
            rows = {r["stage"]: r for r in store.progress(1)}
            summary = store.experiment(1)["summary"]
    stages = {s: worked_seconds(rows[s]) for s in STAGES if s in rows}
    return {
        "wall": wall,
        "stages": stages,
        "improvement": summary["vs_vanilla"]["improvement"]["value"],
        "trainers": [parsed.resolved_trainer(), parsed.resolved_run_trainer()],
    }


def table(results: dict[str, dict[str, Any]], against: str) -> str:
    lines = [
        "| environment | trainer | grid / runs trained by | "
        + " | ".join(STAGES)
        + f" | total wall | sb3 / {against} | goal |",
        "|---|---|---|" + "---:|" * len(STAGES) + "---:|---:|---:|",
    ]
    goals = GOALS[against]
    for env, result in results.items():
        ratio = result["sb3"]["wall"] / result[against]["wall"]
        for trainer in ("sb3", against):
            r = result[trainer]
            cells = [f"{r['stages'].get(s, 0.0):.0f} s" for s in STAGES]
            by = " / ".join(r.get("trainers", [trainer, trainer]))
            tail = [
                f"{ratio:.2f}×",
                f"≥ {goals.get(env, 1.0):g}× {'met' if ratio >= goals.get(env, 1.0) else 'missed'}",
            ]
            if trainer == "sb3":
                tail = ["", ""]
            lines.append(
                f"| {env} | {trainer} | {by} | "
                + " | ".join(cells)
                + f" | {r['wall']:.0f} s | "
                + " | ".join(tail)
                + " |"
            )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.e2e_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=list(ENVIRONMENTS), help="environments of studies/thesis.yaml")
    parser.add_argument("--scale", type=float, help="one scale for every environment (default: SCALES)")
    parser.add_argument("--seeds", type=int, help="the first N of the study's 10 seeds (default all)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    parser.add_argument("--resume", action="store_true", help="keep the environments benchmarks/results/e2e.json has")
    parser.add_argument(
        "--rerun", action="store_true", help="with --resume: run the --envs again, and keep the others' results"
    )
    parser.add_argument(
        "--against",
        choices=("default", "batched"),
        default="default",
        help="the second run: no trainer named (default), or trainer: batched",
    )
    parser.add_argument("--write", type=Path, help="record the table in this file, under the comparison's heading")
    args = parser.parse_args(argv)
    against, results_file = args.against, RESULTS[args.against]
    results: dict[str, Any] = json.loads(results_file.read_text()) if args.resume and results_file.exists() else {}
    for env in args.envs:
        if env in results and not args.rerun:
            continue
        spec = experiment(env, args.scale or SCALES.get(env, 0.05), args.seeds)
        results[env] = {trainer: run_once(spec, trainer, args.workers) for trainer in ("sb3", against)}
        results[env]["seeds"] = len(spec["seeds"])
        results[env]["scale"] = args.scale or SCALES.get(env, 0.05)
        results_file.parent.mkdir(parents=True, exist_ok=True)
        results_file.write_text(json.dumps(results, indent=1))
        print(f"{env}: sb3 {results[env]['sb3']['wall']:.0f} s, {against} {results[env][against]['wall']:.0f} s")
    text = table(results, against)
    print(text)
    if args.write:
        seeds = sorted({r["seeds"] for r in results.values()})
        scales = ", ".join(f"{r.get('scale', 0.05):g} ({e})" for e, r in results.items())
        second = "with no trainer named (each family's defaults)" if against == "default" else "with `trainer: batched`"
        protocol = (
            f"Each environment's experiment of `studies/thesis.yaml` (its 3 × 3 grid and protocol, policy "
            f"`{POLICY}`, {'/'.join(map(str, seeds))} seeds) at scale {scales}, run whole by `engine run` "
            f"with {args.workers} workers on a fresh store, once with `trainer: sb3` and once {second}, one after "
            "the other on this 2-core machine. Stage times are the store's working seconds per stage; the ratio "
            "is of total wall times."
        )
        write_section(args.write, SECTIONS[against], "benchmarks.e2e_bench", argv, protocol, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
