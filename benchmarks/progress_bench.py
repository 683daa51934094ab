"""How far the Runs page's time left and progress are from the truth: ``python -m benchmarks.progress_bench``.

A benchmark (a script, not a test). It runs one real experiment (``engine run`` with 2
workers, a 3 × 2 Pendulum grid, 2 seeds, on a fresh store) and, every ``--poll`` seconds
while it runs, reads the store as the Runs page does and computes, side by side:

- **now**: ``dashboard.progress.time_left`` and ``overall_progress`` (the work left at the
  experiment's own measured pace, counted down between reports; env steps weighted by cost);
- **before**: the estimator this one replaced (issue 21), kept below as ``_before_time_left``
  and ``_before_progress``: the current stage's jobs at its pace, later stages as planned,
  and progress as stages finished plus the current stage's share of jobs.

Once the run has ended, the true time left at each poll is known. The table gives, at 10, 25,
50 and 75 % of the run's wall time, each estimator's error (estimate − truth, in % of the
truth) and its progress figure against the share of time elapsed; then how many polls the
figure rose while the run was progressing and by how much at most. The goal (issue 21):
within ±25 % from a quarter of the way on, and never counting up. Every poll is written to
``benchmarks/results/progress_polls.json``; ``--write docs/benchmarks.md`` records the table.
"""

from __future__ import annotations

import argparse
import itertools
import json
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml

from benchmarks.render_bench import command_line, replace_section
from dashboard.progress import current_stage, overall_progress, planned_work, time_left
from engine.estimates import Estimate
from engine.pipeline import STAGES
from engine.spec import ExperimentSpec
from engine.store import Store

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Time left and progress"
RESULTS = ROOT / "benchmarks" / "results" / "progress_polls.json"
SPEC = {
    "name": "progress benchmark",
    "environment": "pendulum",
    "parameters": {"g": [10.0, 12.0, 14.0], "m": [1.0, 1.4]},
    "n_envs": 1,
    "hyperparameters": {"n_steps": 256, "batch_size": 64, "n_epochs": 2, "use_sde": False,
                        "policy_kwargs": {"net_arch": [16]}},
    "grid": {"timesteps": 4096, "last_episodes": 2},
    "evaluation": {"episodes": 3, "seed": 100},
    "curriculum": {"phase_timesteps": 2048},
    "seeds": [0, 1],
}  # fmt: skip
"""The experiment the benchmark runs: about a minute or two of work on 2 cores."""
POINTS = (0.10, 0.25, 0.50, 0.75)


def _before_time_left(progress: Sequence[Mapping[str, Any]], planned: Estimate, now: float) -> float | None:
    """The estimator before issue 21: the current stage's jobs at its pace, later stages as planned."""
    stage = current_stage(progress)
    if stage is None:
        return planned.total_seconds
    index = STAGES.index(stage["stage"])
    later = sum(planned.seconds.get(s, 0.0) for s in STAGES[index + 1 :])
    done, total = stage["done"], stage["total"]
    if total and done >= total:
        return later
    elapsed = now - stage["started"]
    if done > 0 and elapsed > 0:
        return (total - done) * elapsed / done + later
    return max(planned.seconds.get(stage["stage"], 0.0) - elapsed, 0.0) + later


def _before_progress(progress: Sequence[Mapping[str, Any]]) -> float:
    """The progress figure before issue 21: stages finished plus the current stage's share of its jobs."""
    share = 0.0
    for row in progress:
        if row["stage"] in STAGES and row["total"]:
            share = max(share, STAGES.index(row["stage"]) + row["done"] / row["total"])
    return min(share / len(STAGES), 1.0)


def record(poll: float) -> tuple[list[dict], float, float]:
    """Run the experiment and poll it; (polls, start time, end time)."""
    polls = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        (folder / "spec.yaml").write_text(yaml.safe_dump(SPEC))
        store_dir = folder / "store"
        Store(store_dir).close()
        spec = ExperimentSpec.parse(SPEC)
        started = time.time()
        proc = subprocess.Popen(
            [sys.executable, "-m", "engine", "run", str(folder / "spec.yaml"), "--store", str(store_dir),
             "--workers", "2"],
            cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        with Store(store_dir, create=False) as store:
            while proc.poll() is None:
                time.sleep(poll)
                experiments = store.experiments()
                if not experiments:
                    continue
                exp_id = experiments[0]["id"]
                progress = store.progress(exp_id)
                planned, _, _ = planned_work(store, spec, exp_id)
                now = time.time()
                polls.append(
                    {
                        "t": now,
                        "rows": progress,
                        "now": time_left(progress, planned, now),
                        "before": _before_time_left(progress, planned, now),
                        "progress now": overall_progress(progress, "running", planned),
                        "progress before": _before_progress(progress),
                    }
                )
        ended = time.time()
        if proc.returncode != 0:
            raise SystemExit(f"the benchmark's experiment failed (exit {proc.returncode})")
    return polls, started, ended


def summarise(polls: list[dict], started: float, ended: float) -> dict:
    """Errors at each point of the run, and count-ups, for both estimators."""
    wall = ended - started
    out: dict[str, Any] = {"wall": wall, "points": {}, "rises": {}}
    for point in POINTS:
        at = started + point * wall
        nearest = min(polls, key=lambda p: abs(p["t"] - at))
        truth = ended - nearest["t"]
        out["points"][point] = {
            "truth": truth,
            "elapsed share": (nearest["t"] - started) / wall,
            **{
                name: {"estimate": nearest[name], "error": 100 * (nearest[name] - truth) / truth}
                for name in ("now", "before")
            },
            "progress now": nearest["progress now"],
            "progress before": nearest["progress before"],
        }
    for name in ("now", "before"):
        values = [p[name] for p in polls if p[name] is not None]
        rises = [b - a for a, b in itertools.pairwise(values) if b > a + 0.5]
        out["rises"][name] = {"count": len(rises), "largest": max(rises, default=0.0), "polls": len(values)}
    return out


def table(result: dict) -> str:
    lines = [
        "| point of the run | true time left | time left now | error now | before | error before "
        "| progress now | progress before |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for point, row in result["points"].items():
        lines.append(
            f"| {100 * point:.0f} % (elapsed {100 * row['elapsed share']:.0f} %) | {row['truth']:.0f} s "
            f"| {row['now']['estimate']:.0f} s | {row['now']['error']:+.0f} % "
            f"| {row['before']['estimate']:.0f} s | {row['before']['error']:+.0f} % "
            f"| {100 * row['progress now']:.0f} % | {100 * row['progress before']:.0f} % |"
        )
    rises = result["rises"]
    lines += [
        "",
        f"Counted up (rose by more than 0.5 s from one poll to the next) while the run progressed: now "
        f"{rises['now']['count']} of {rises['now']['polls']} polls (largest +{rises['now']['largest']:.0f} s); "
        f"before {rises['before']['count']} of {rises['before']['polls']} (largest "
        f"+{rises['before']['largest']:.0f} s).",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.progress_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--poll", type=float, default=0.5, help="seconds between polls (default 0.5)")
    parser.add_argument("--write", type=Path, help="record the table under '## Time left and progress' in this file")
    args = parser.parse_args(argv)
    polls, started, ended = record(args.poll)
    result = summarise(polls, started, ended)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"started": started, "ended": ended, "polls": polls}, indent=1))
    text = table(result)
    print(text)
    print(f"\nthe run took {result['wall']:.0f} s; {len(polls)} polls in {RESULTS.relative_to(ROOT)}")
    if args.write:
        protocol = (
            f"One real `engine run` (a 3 × 2 Pendulum grid, 2 seeds, 2 workers, a fresh store) took "
            f"{result['wall']:.0f} s; the store was read every {args.poll:g} s as the Runs page reads it. "
            '"Now" is `dashboard.progress.time_left` / `overall_progress`; "before" is the estimator they '
            "replaced (the current stage's jobs at its pace, later stages as planned; progress by stages and "
            "jobs), kept in the benchmark. Error = (estimate − true time left) / true time left, at the poll "
            "nearest each point of the run's wall time. A fresh store has no throughput yet: until the "
            "first grid trainings are stored, both start from the rough default rate."
        )
        section = "\n".join(
            [SECTION, "", "```", command_line("benchmarks.progress_bench", argv), "```", "",
             textwrap.fill(protocol, 100), "", text]
        )  # fmt: skip
        replace_section(args.write, SECTION, section)
        print(f"recorded in {args.write}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
