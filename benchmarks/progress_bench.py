"""How far the Runs page's time left and progress are from the truth: ``python -m benchmarks.progress_bench``.

A benchmark (a script, not a test). It runs one real experiment twice (``engine run`` with 2
workers, a 3 × 2 Pendulum grid, 2 seeds), first on a fresh store, then with other seeds on the
same store, and, every ``--poll`` seconds while each runs, reads the store as the Runs page
does and computes, side by side:

- **now**: ``dashboard.progress.countdown`` and ``overall_progress`` (each stage's work left at
  its own measured pace, from its first report of steps and smoothed towards the plan's, counted
  down between reports, held where a rise is within 25 % of the figure shown, as the Runs page
  shows it; env steps weighted by cost);
- **before**: the estimator this one replaced (issue 21), kept below as ``_before_time_left``
  and ``_before_progress``: the current stage's jobs at its pace, later stages as planned,
  and progress as stages finished plus the current stage's share of jobs.

Once the run has ended, the true time left at each poll is known. The table gives, at 10, 25,
50 and 75 % of the run's wall time, each estimator's error (estimate − truth, in % of the
truth) and its progress figure against the share of time elapsed; then how many polls the
figure rose while the run was progressing, by how much at most, and how many of those rises were
within ``REVISION`` (25 %) of the figure before: jitter, which ``countdown`` holds. The goal (issue 21):
within ±25 % from a quarter of the way on, and never counting up. Every poll is written to
``benchmarks/results/progress_polls.json``; ``--write docs/benchmarks.md`` records the table.
``--replay POLLS`` computes the estimators again on a recording, which is how an estimator is
tuned without looking at the runs it is reported on.
"""

from __future__ import annotations

import argparse
import dataclasses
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

from benchmarks.render_bench import write_section
from dashboard.progress import REVISION, Shown, countdown, current_stage, overall_progress, planned_work, time_left
from engine.method.stats import format_figure
from engine.running.estimates import Estimate
from engine.running.pipeline import STAGES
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


def estimates(
    progress: Sequence[Mapping[str, Any]], planned: Estimate, now: float, shown: Shown | None = None
) -> dict[str, Any]:
    """Both estimators' time left and progress, from one poll's progress rows and plan.

    ``shown`` is what the previous poll showed (``dashboard.progress.countdown``, as the Runs page keeps it).
    """
    watched = countdown(progress, planned, shown, now)
    return {
        "now": watched.seconds if watched else None,
        "rough now": bool(watched and watched.rough),
        "shown": watched,
        "estimate now": time_left(progress, planned, now),
        "before": _before_time_left(progress, planned, now),
        "progress now": overall_progress(progress, "running", planned),
        "progress before": _before_progress(progress),
    }


def replay(path: Path) -> dict[str, dict]:
    """A recorded benchmark's runs, both estimators computed again from each poll's rows and plan (``--replay``)."""
    recorded = json.loads(path.read_text())
    runs = recorded.get("runs", {"fresh store": recorded})
    out = {}
    for name, run in runs.items():
        polls, shown, marks = [], None, {}
        for p in run["polls"]:
            rows = [_with_mark(r, marks) for r in p["rows"]]
            polls.append(
                {"t": p["t"], "rows": rows, "planned": p["planned"]}
                | estimates(rows, Estimate(**p["planned"]), p["t"], shown)
            )
            shown = polls[-1]["shown"]
        out[name] = run | {"polls": polls}
    return out


def _with_mark(row: Mapping[str, Any], marks: dict[Any, Any]) -> dict[str, Any]:
    """A recorded progress row with where its pace is measured from (schema 7's ``paced_worked`` and ``paced_steps``).

    A recording made before the store kept them gets them as the pipeline sets them: the stage's
    worked seconds and steps at the first poll that saw its steps grow (polls come oftener than reports).
    """
    if "paced_worked" in row:
        return dict(row)
    stage = row["stage"]
    marks.setdefault(("opening", stage), row["steps_done"])
    if stage not in marks and row["steps_done"] > marks[("opening", stage)] and row.get("worked") is not None:
        marks[stage] = (row["worked"], row["steps_done"])
    worked, steps = marks.get(stage, (None, None))
    return dict(row) | {"paced_worked": worked, "paced_steps": steps}


def record(poll: float, folder: Path, seeds: list[int]) -> dict[str, Any]:
    """Run the experiment (with ``seeds``) on the store in ``folder`` and poll it: its polls, start and end."""
    polls = []
    data = SPEC | {"seeds": seeds}
    spec_file = folder / f"spec-{'-'.join(map(str, seeds))}.yaml"
    spec_file.write_text(yaml.safe_dump(data))
    store_dir = folder / "store"
    Store(store_dir).close()
    spec = ExperimentSpec.parse(data)
    started = time.time()
    proc = subprocess.Popen(
        [sys.executable, "-m", "engine", "run", str(spec_file), "--store", str(store_dir), "--workers", "2"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    with Store(store_dir, create=False) as store:
        known = {e["id"] for e in store.experiments()}
        while proc.poll() is None:
            time.sleep(poll)
            mine = [e for e in store.experiments() if e["id"] not in known]
            if not mine:
                continue
            exp_id = mine[0]["id"]
            progress = store.progress(exp_id)
            planned, _, _ = planned_work(store, spec, exp_id)
            now = time.time()
            shown = polls[-1]["shown"] if polls else None
            polls.append(
                {"t": now, "rows": progress, "planned": dataclasses.asdict(planned)}
                | estimates(progress, planned, now, shown)
            )
    ended = time.time()
    if proc.returncode != 0:
        raise SystemExit(f"the benchmark's experiment failed (exit {proc.returncode})")
    return {"started": started, "ended": ended, "seeds": seeds, "polls": polls}


RUNS = {"fresh store": [0, 1], "store holding the first run": [2, 3]}
"""The two runs, one after the other on one store: the first has no measured pace to start from, the second
has the first's grid trainings and runs (other seeds, so nothing is reused)."""


def summarise(run: Mapping[str, Any]) -> dict:
    """Errors at each point of the run, and count-ups, for both estimators."""
    polls, started, ended = run["polls"], run["started"], run["ended"]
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
        shown = [(p[name], name == "now" and p.get("rough now", False)) for p in polls if p[name] is not None]
        pairs = [(a, b, rough) for (a, rough), (b, _) in itertools.pairwise(shown) if b > a + 0.5]
        rises = [b - a for a, b, _ in pairs]
        out["rises"][name] = {
            "count": len(rises),
            "largest": max(rises, default=0.0),
            "polls": len(shown),
            "within band": sum(b <= a * (1 + REVISION) for a, b, _ in pairs),  # jitter, not a revision
            "from rough": sum(rough for _, _, rough in pairs),  # the figure before was shown as rough
            "rough polls": sum(rough for _, rough in shown),
        }
    return out


def table(result: dict) -> str:
    lines = [
        "| point of the run | true time left | time left now | error now | before | error before "
        "| progress now | progress before |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for point, row in result["points"].items():
        err = {name: format_figure(row[name]["error"] / 100, percent=True, digits=0) for name in ("now", "before")}
        lines.append(
            f"| {100 * point:.0f} % (elapsed {100 * row['elapsed share']:.0f} %) | {row['truth']:.0f} s "
            f"| {row['now']['estimate']:.0f} s | {err['now']} | {row['before']['estimate']:.0f} s | {err['before']} "
            f"| {100 * row['progress now']:.0f} % | {100 * row['progress before']:.0f} % |"
        )
    rises = result["rises"]
    lines += [
        "",
        f"Counted up (rose by more than 0.5 s from one poll to the next) while the run progressed: now "
        f"{rises['now']['count']} of {rises['now']['polls']} polls (largest +{rises['now']['largest']:.0f} s); "
        f"before {rises['before']['count']} of {rises['before']['polls']} (largest "
        f"+{rises['before']['largest']:.0f} s). Of these, rises within {100 * REVISION:.0f} % of the figure "
        f"before (jitter, which `countdown` holds; a larger rise is a revision, shown): now "
        f"{rises['now']['within band']}, before {rises['before']['within band']}. Rises from a figure the "
        f"page showed as rough (priced at a default pace, nothing of that work measured on this machine yet; "
        f"{rises['now']['rough polls']} polls): {rises['now']['from rough']}; from a measured one: "
        f"{rises['now']['count'] - rises['now']['from rough']}.",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.progress_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--poll", type=float, default=0.5, help="seconds between polls (default 0.5)")
    parser.add_argument(
        "--replay",
        type=Path,
        metavar="POLLS",
        help="compute the estimators again on a recorded benchmark's polls (a progress_polls.json) "
        "instead of running; nothing is written",
    )
    parser.add_argument("--write", type=Path, help="record the table under '## Time left and progress' in this file")
    args = parser.parse_args(argv)
    if args.replay is not None:
        for name, run in replay(args.replay).items():
            print(f"### {name}\n\n{table(summarise(run))}\n")
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        runs = {name: record(args.poll, Path(tmp), seeds) for name, seeds in RUNS.items()}
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps({"runs": runs}, indent=1))
    texts = []
    for name, run in runs.items():
        result = summarise(run)
        texts.append(
            f"**{name.capitalize()}** (seeds {', '.join(map(str, run['seeds']))}; the run took "
            f"{result['wall']:.0f} s, {len(run['polls'])} polls):\n\n{table(result)}"
        )
    text = "\n\n".join(texts)
    print(text)
    print(f"\npolls in {RESULTS.relative_to(ROOT)}")
    if args.write:
        protocol = (
            "Two real `engine run`s of one spec (a 3 × 2 Pendulum grid, 2 seeds, 2 workers), one after the "
            "other on one store: the first on a fresh store, the second with other seeds, so it reuses "
            f"nothing but starts from the first's measured throughput. The store was read every {args.poll:g} s "
            'as the Runs page reads it. "Now" is `dashboard.progress.countdown` (the figure a viewer polling '
            "that often is shown: `time_left`, each stage's pace measured from its first report of steps and "
            "smoothed towards the plan's, a rise within 25 % of the figure shown held) / `overall_progress`; "
            '"before" is the estimator they replaced (the current stage\'s jobs at its pace, later stages as '
            "planned; progress by stages and jobs), kept in the benchmark. Error = (estimate − true time "
            "left) / true time left, at the poll nearest each point of the run's wall time. The estimator "
            "was tuned by replaying earlier recordings (`--replay`), not these runs."
        )
        write_section(args.write, SECTION, "benchmarks.progress_bench", argv, textwrap.fill(protocol, 100), text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
