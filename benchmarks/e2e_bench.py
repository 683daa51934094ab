"""One whole experiment, sb3 against batched, side by side: ``python -m benchmarks.e2e_bench``.

A benchmark (a script, not a test). For each environment it builds the study's experiment
(``studies/thesis.yaml``, its 3 × 3 grid, its protocol, policy ``threshold``, 10 seeds) at
``--scale`` (default ``SCALES``: 0.05, and 1 for acrobot_continuous), and runs it twice with
``engine run`` on a fresh store each, one after the other: once with every stage on
stable-baselines3 (``trainer: sb3``) and once with every stage batched (``trainer: batched``:
the grid, the curriculum runs, the vanilla and domain-randomization runs).
It prints each stage's working time (the store's ``progress.worked``), the total wall time,
and the ratio sb3 / batched. The goals (issue 19): total wall time at least 5× faster on
pendulum and acrobot_continuous, at least 2× on lunar_lander.

``--envs`` picks environments (default: pendulum, acrobot_continuous, lunar_lander);
``--seeds N`` runs the first N seeds; ``--write docs/benchmarks.md`` records the table.
Each finished environment is kept in ``benchmarks/results/e2e.json``, so a long run can be
resumed environment by environment (``--resume``); ``--resume --rerun --envs E`` measures E again
and keeps the others.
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
SECTION = "## End to end: sb3 against batched"
RESULTS = ROOT / "benchmarks" / "results" / "e2e.json"
ENVIRONMENTS = ("pendulum", "acrobot_continuous", "lunar_lander")
GOALS = {"pendulum": 5.0, "acrobot_continuous": 5.0, "lunar_lander": 2.0}
SCALES = {"pendulum": 0.05, "acrobot_continuous": 1.0, "lunar_lander": 0.05}
"""Each environment's default scale. acrobot_continuous runs at its own budget: at 0.05 its grid trainings
would be 108 steps, under one 500-step episode, and the experiment refuses them (no training reward)."""
POLICY = "threshold"
TRAINERS = ("sb3", "batched")


def experiment(environment: str, scale: float, seeds: int | None) -> dict[str, Any]:
    """The study's experiment of ``environment`` with policy ``threshold`` at ``scale``, as a spec mapping."""
    study = StudySpec.parse(yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text()))
    counts = {environment: seeds} if seeds else None
    (planned,) = [
        p for p in expand(study, {environment: scale}, counts) if p.environment == environment and p.policy == POLICY
    ]
    return planned.spec.to_dict()


def run_once(spec: dict[str, Any], trainer: str, workers: int) -> dict[str, Any]:
    """``engine run`` of ``spec`` with ``trainer`` on a fresh store: wall seconds, and each stage's working seconds."""
    data = {**spec, "trainer": trainer, "name": f"{spec['name']} · {trainer}"[:120]}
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
    return {"wall": wall, "stages": stages, "improvement": summary["vs_vanilla"]["improvement"]["value"]}


def table(results: dict[str, dict[str, Any]]) -> str:
    lines = [
        "| environment | trainer | " + " | ".join(STAGES) + " | total wall | sb3 / batched | goal |",
        "|---|---|" + "---:|" * len(STAGES) + "---:|---:|---:|",
    ]
    for env, result in results.items():
        ratio = result["sb3"]["wall"] / result["batched"]["wall"]
        for trainer in TRAINERS:
            r = result[trainer]
            cells = [f"{r['stages'].get(s, 0.0):.0f} s" for s in STAGES]
            tail = [
                f"{ratio:.2f}×",
                f"≥ {GOALS.get(env, 1.0):g}× {'met' if ratio >= GOALS.get(env, 1.0) else 'missed'}",
            ]
            if trainer == "sb3":
                tail = ["", ""]
            lines.append(
                f"| {env} | {trainer} | " + " | ".join(cells) + f" | {r['wall']:.0f} s | " + " | ".join(tail) + " |"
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
    parser.add_argument("--write", type=Path, help=f"record the table under '{SECTION}' in this file")
    args = parser.parse_args(argv)
    results: dict[str, Any] = json.loads(RESULTS.read_text()) if args.resume and RESULTS.exists() else {}
    for env in args.envs:
        if env in results and not args.rerun:
            continue
        spec = experiment(env, args.scale or SCALES.get(env, 0.05), args.seeds)
        results[env] = {trainer: run_once(spec, trainer, args.workers) for trainer in TRAINERS}
        results[env]["seeds"] = len(spec["seeds"])
        results[env]["scale"] = args.scale or SCALES.get(env, 0.05)
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=1))
        print(f"{env}: sb3 {results[env]['sb3']['wall']:.0f} s, batched {results[env]['batched']['wall']:.0f} s")
    text = table(results)
    print(text)
    if args.write:
        seeds = sorted({r["seeds"] for r in results.values()})
        scales = ", ".join(f"{r.get('scale', 0.05):g} ({e})" for e, r in results.items())
        protocol = (
            f"Each environment's experiment of `studies/thesis.yaml` (its 3 × 3 grid and protocol, policy "
            f"`{POLICY}`, {'/'.join(map(str, seeds))} seeds) at scale {scales}, run whole by `engine run` "
            f"with {args.workers} workers on a fresh store, once with `trainer: sb3` and once with `trainer: "
            "batched`, one after the other on this 2-core machine. Stage times are the store's working "
            "seconds per stage; the ratio is of total wall times."
        )
        write_section(args.write, SECTION, "benchmarks.e2e_bench", argv, protocol, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
