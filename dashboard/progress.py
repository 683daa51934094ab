"""Behind the Experiments and Runs pages: how far each experiment and stage has come, and the time left.

No ``st.*`` calls; everything reads store rows.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd

from dashboard.formatting import combination_label, format_duration, format_number
from engine import lifecycle, planning
from engine.errors import SpecError
from engine.estimates import Estimate, Rate, estimate, measured_rate, run_rate
from engine.keys import environment_label
from engine.pipeline import STAGES
from engine.spec import ExperimentSpec
from engine.store import Store, worked_seconds

__all__ = [
    "current_stage",
    "elapsed",
    "experiment_rows",
    "overall_progress",
    "planned_work",
    "stage_rows",
    "status_grid",
    "time_left",
    "work",
    "work_left",
]


CALIBRATE_AFTER = 0.02
"""The share of the planned work done, and ``CALIBRATE_AFTER_SECONDS`` worked, after which the experiment's
own pace replaces the estimate's: before that, one slow process start would skew it."""
CALIBRATE_AFTER_SECONDS = 3.0


def work(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> tuple[float, float]:
    """(done, total) work of an experiment, each stage's env steps weighted by what a step of it costs.

    A stage's step costs ``planned.seconds / planned.steps`` of that stage (an evaluation step
    a tenth of a training step, a stage's parallelism included), so the shares add up in time.
    A stage that reported counts its own steps done and planned; one that has not, the plan's.
    """
    by_stage = {r["stage"]: r for r in progress}
    done = total = 0.0
    for stage in STAGES:
        steps = planned.steps.get(stage, 0)
        cost = planned.seconds.get(stage, 0.0) / steps if steps else 0.0
        row = by_stage.get(stage)
        free = 0  # reused grid trainings count in the grid's steps, and cost nothing now
        if stage == "grid" and planned.trainings > planned.reused_trainings:
            free = planned.reused_trainings * steps // (planned.trainings - planned.reused_trainings)
        if row is not None and row["steps_total"]:
            done += cost * max(min(row["steps_done"], row["steps_total"]) - free, 0)
            total += cost * max(row["steps_total"] - free, 0)
        elif row is not None and row["total"] and row["done"] >= row["total"]:
            continue  # finished with no steps to do (everything reused)
        else:
            total += planned.seconds.get(stage, 0.0)
    return done, total


def work_left(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> float:
    """The work left (as ``work`` counts it), never less than the longest unfinished job's alone.

    A stage's row says how many steps its longest unfinished job still has (``critical``):
    however many workers there are, that job runs on one, so the stage takes at least those
    steps at one worker's pace (the plan's cost of a step times the stage's parallelism).
    """
    done, total = work(progress, planned)
    left = total - done
    for row in progress:
        steps = planned.steps.get(row["stage"], 0)
        if not steps or not row.get("critical"):
            continue
        parallel = min(planned.workers, max(int(row["total"]), 1))
        stage_left = (planned.seconds[row["stage"]] / steps) * max(row["steps_total"] - row["steps_done"], 0)
        alone = (planned.seconds[row["stage"]] / steps) * parallel * row["critical"]
        left += max(alone - stage_left, 0.0)
    return left


def planned_work(store: Store, spec: ExperimentSpec, experiment_id: int) -> tuple[Estimate, Rate, int]:
    """The experiment's plan at this machine's pace: (estimate, the rate it used, grid trainings reused).

    The pace is this run's own grid trainings' throughput once it has one, else the store's.
    """
    reused = sum(t["state"] == "reused" for t in store.tasks(experiment_id, "grid"))
    rate = run_rate(store, spec, experiment_id) or measured_rate(store, spec.environment, spec.algorithm)
    return estimate(spec, rate.steps_per_second, reused=(reused, 0)), rate, reused


def overall_progress(progress: Sequence[Mapping[str, Any]], status: str, planned: Estimate | None = None) -> float:
    """How far an experiment has come, 0 to 1: its work done out of its work planned (``work``).

    Without a plan (a spec that no longer parses), the stages finished plus the share of jobs
    of the current one.
    """
    if status == "done":
        return 1.0
    if planned is not None:
        done, total = work(progress, planned)
        return min(done / total, 1.0) if total > 0 else 0.0
    done_share = 0.0
    for row in progress:
        if row["stage"] in STAGES and row["total"]:
            done_share = max(done_share, STAGES.index(row["stage"]) + row["done"] / row["total"])
    return min(done_share / len(STAGES), 1.0)


def _plan_of(store: Store, exp: Mapping[str, Any]) -> Estimate | None:
    """``planned_work``'s estimate of a stored experiment that is not done; None for a done or damaged one."""
    if exp["status"] == "done" or exp.get("damaged"):
        return None
    try:
        return planned_work(store, ExperimentSpec.parse(exp["spec"]), exp["id"])[0]
    except SpecError:
        return None


def experiment_rows(store: Store) -> pd.DataFrame:
    """The experiments table of the home page, newest first; both comparisons' headlines come early.

    ``same t`` and ``t + design cost`` are each comparison's headline (``stats.headline``,
    compact: I, or the gain where I is unstable, with its interval, p and seeds won); the
    numbers alone sort in ``I`` and ``I (t + design cost)``. Empty before the comparison.
    """
    from engine.comparison import SUMMARY_FORMAT, current_summary
    from engine.stats import headline

    rows = []
    for exp in store.experiments():
        spec = exp["spec"]
        summary = current_summary(exp["summary"], spec)
        texts, values = (
            {"vs_vanilla": "", "vs_vanilla_design_cost": ""},
            {"vs_vanilla": None, "vs_vanilla_design_cost": None},
        )
        if summary.get("format") == SUMMARY_FORMAT:
            for against in texts:
                comparison = summary[against]
                texts[against] = headline(comparison, summary["target_reward"], compact=True)
                values[against] = comparison["improvement"]["value"]
        params = spec.get("parameters") or {}
        n_combos = math.prod(len(v) for v in params.values()) if params else 0
        rows.append(
            {
                "id": exp["id"],
                "name": exp["name"],
                "status": lifecycle.shown_status(exp),
                "progress": overall_progress(store.progress(exp["id"]), exp["status"], _plan_of(store, exp)),
                "same t": texts["vs_vanilla"],
                "t + design cost": texts["vs_vanilla_design_cost"],
                "I": None if values["vs_vanilla"] is None else 100 * values["vs_vanilla"],
                "I (t + design cost)": None
                if values["vs_vanilla_design_cost"] is None
                else 100 * values["vs_vanilla_design_cost"],
                "environment": environment_label(spec.get("environment")),
                "grid": f"{n_combos} × {len(spec.get('seeds') or [])} seeds",
                "parameters": " · ".join(f"{n}: {', '.join(format_number(v) for v in vs)}" for n, vs in params.items()),
                "created": pd.Timestamp(exp["created"], unit="s", tz="UTC").tz_convert(None),
            }
        )
    columns = ["id", "name", "status", "progress", "same t", "t + design cost", "I", "I (t + design cost)"]
    columns += ["environment", "grid", "parameters", "created"]
    return pd.DataFrame(rows, columns=columns)


def stage_rows(progress: Sequence[Mapping[str, Any]], now: float | None = None) -> pd.DataFrame:
    """One row per pipeline stage: jobs done out of total, the share done, env steps, time spent working.

    The time counts only working seconds (``progress.worked``): a pause between a cancel and
    a resume is not in it. A running stage's goes on from its last report.
    """
    now = time.time() if now is None else now
    by_stage = {r["stage"]: r for r in progress}
    last = max((r["updated"] for r in progress), default=now)
    rows = []
    for stage in STAGES:
        r = by_stage.get(stage)
        if r is None:
            rows.append({"stage": stage, "jobs": "—", "share": 0.0, "steps": "", "time": ""})
            continue
        finished = r["total"] and r["done"] >= r["total"]
        running = not finished and r["updated"] >= last  # the stage reported last is the one at work
        rows.append(
            {
                "stage": stage,
                "jobs": f"{r['done']:,} / {r['total']:,}",
                "share": r["done"] / r["total"] if r["total"] else 0.0,
                "steps": f"{r['steps_done']:,} / {r['steps_total']:,}" if r["steps_total"] else "",
                "time": format_duration(worked_seconds(r) + (max(now - r["updated"], 0.0) if running else 0.0)),
            }
        )
    return pd.DataFrame(rows)


def elapsed(progress: Sequence[Mapping[str, Any]]) -> float | None:
    """Seconds worked over every stage and session, or None before any stage."""
    if not progress:
        return None
    return sum(worked_seconds(r) for r in progress)


def current_stage(progress: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The latest stage the pipeline has reported."""
    known = [r for r in progress if r["stage"] in STAGES]
    return max(known, key=lambda r: (STAGES.index(r["stage"]), r["started"])) if known else None


def time_left(
    progress: Sequence[Mapping[str, Any]], planned: Estimate | None, now: float | None = None
) -> float | None:
    """Seconds left: the work left (``work_left``) at the experiment's own pace, counted down since its last report.

    The pace is the seconds worked per unit of planned work done so far, over every stage: a
    cumulative ratio, so one fast or slow job moves it little. Until ``CALIBRATE_AFTER`` of
    the work is done the plan's own pace (the store's measured throughput) stands in. Between
    two reports the figure counts down with the clock, never up. None without a plan.
    """
    if planned is None:
        return None
    if not progress:
        return planned.total_seconds
    now = time.time() if now is None else now
    done, total = work(progress, planned)
    worked = sum(worked_seconds(r) for r in progress)
    pace = 1.0
    if total > 0 and done >= CALIBRATE_AFTER * total and worked >= CALIBRATE_AFTER_SECONDS and done > 0:
        pace = worked / done
    last = max(r["updated"] for r in progress)
    return max(pace * work_left(progress, planned) - max(now - last, 0.0), 0.0)


def status_grid(tasks: Sequence[Mapping[str, Any]], spec: ExperimentSpec) -> pd.DataFrame:
    """The state of every (combination, seed) grid training: one row per combination, one column per seed."""
    names = spec.names
    labels = [combination_label(names, c) for c in planning.combinations(spec.parameters)]
    columns = [f"seed {s}" for s in spec.seeds]
    states = {(combination_label(names, json.loads(t["combination"])), f"seed {t['seed']}"): t["state"] for t in tasks}
    # built as rows, not cell by cell: 512 .loc assignments took 0.1 s of every Runs run at 256 combinations
    rows = [[states.get((label, column), "—") for column in columns] for label in labels]
    return pd.DataFrame(rows, index=pd.Index(labels, name="combination"), columns=columns)
