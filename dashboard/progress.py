"""Behind the Experiments and Runs pages: how far each experiment and stage has come, and the time left.

No ``st.*`` calls; everything reads store rows.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import pandas as pd

from dashboard.formatting import combination_label, format_duration, format_number
from engine.errors import SpecError
from engine.method import planning
from engine.running import lifecycle
from engine.running.estimates import Estimate, Rate, machine_estimate, run_rate
from engine.running.pipeline import STAGES
from engine.spec import ExperimentSpec
from engine.spec.keys import environment_label
from engine.store import Store, worked_seconds

__all__ = [
    "REVISION",
    "STALL_SECONDS",
    "Shown",
    "countdown",
    "current_stage",
    "elapsed",
    "experiment_rows",
    "is_rough",
    "matching",
    "overall_progress",
    "planned_work",
    "silence",
    "stage_paces",
    "stage_rows",
    "stage_work",
    "stage_work_left",
    "status_grid",
    "time_left",
    "work",
    "work_left",
]


CALIBRATE_AFTER = 0.02
"""The share of a stage's planned work done, and ``CALIBRATE_AFTER_SECONDS`` worked on it, after which its
own pace replaces the estimate's: before that, one slow process start would skew it."""
CALIBRATE_AFTER_SECONDS = 3.0
PRIOR_WORK = 3.0
"""Seconds of planned work that the plan's pace counts as, measured: a stage's pace is (seconds worked +
``PRIOR_WORK``) / (work done + ``PRIOR_WORK``), so its first seconds move the estimate a little and
a long stage's own pace soon rules (the smoothing issue 21 asks for)."""


def _step_cost(planned: Estimate, stage: str) -> float:
    """What one env step of ``stage`` costs in the plan's seconds (0 for a stage with no planned steps)."""
    steps = planned.steps.get(stage, 0)
    return planned.seconds.get(stage, 0.0) / steps if steps else 0.0


def stage_work(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> dict[str, tuple[float, float]]:
    """Each stage's (done, total) work, its env steps weighted by what a step of it costs.

    A stage's step costs ``planned.seconds / planned.steps`` of that stage (an evaluation step
    a tenth of a training step, a stage's parallelism included), so the shares add up in time.
    A stage that reported counts its own steps done and planned; one that has not, the plan's.
    A stage that finished with nothing to do (everything reused) is (0, 0).
    """
    by_stage = {r["stage"]: r for r in progress}
    out: dict[str, tuple[float, float]] = {}
    for stage in STAGES:
        steps, cost = planned.steps.get(stage, 0), _step_cost(planned, stage)
        row = by_stage.get(stage)
        free = 0  # reused grid trainings count in the grid's steps, and cost nothing now
        if stage == "grid" and planned.trainings > planned.reused_trainings:
            free = planned.reused_trainings * steps // (planned.trainings - planned.reused_trainings)
        if row is not None and row["steps_total"]:
            out[stage] = (
                cost * max(min(row["steps_done"], row["steps_total"]) - free, 0),
                cost * max(row["steps_total"] - free, 0),
            )
        elif row is not None and row["total"] and row["done"] >= row["total"]:
            out[stage] = (0.0, 0.0)
        else:
            out[stage] = (0.0, planned.seconds.get(stage, 0.0))
    return out


def work(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> tuple[float, float]:
    """(done, total) work of an experiment: ``stage_work`` summed over the stages."""
    parts = stage_work(progress, planned).values()
    return sum(d for d, _ in parts), sum(t for _, t in parts)


def stage_work_left(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> dict[str, float]:
    """Each stage's work left (as ``stage_work`` counts it), never less than its longest unfinished job's alone.

    A stage's row says how many steps its longest unfinished job still has (``critical``):
    however many workers there are, that job runs on one, so the stage takes at least those
    steps at one worker's pace (the plan's cost of a step times the stage's parallelism).
    """
    left = {stage: total - done for stage, (done, total) in stage_work(progress, planned).items()}
    for row in progress:
        steps = planned.steps.get(row["stage"], 0)
        if not steps or not row.get("critical") or row["stage"] not in left:
            continue
        cost = _step_cost(planned, row["stage"])
        parallel = min(planned.workers, max(int(row["total"]), 1))
        alone = cost * parallel * row["critical"]
        left[row["stage"]] = max(left[row["stage"]], alone)
    return left


def work_left(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> float:
    """The work left over every stage (``stage_work_left``)."""
    return sum(stage_work_left(progress, planned).values())


def planned_work(store: Store, spec: ExperimentSpec, experiment_id: int) -> tuple[Estimate, Rate, int]:
    """The experiment's plan at this machine's pace: (estimate, the rate it used, grid trainings reused).

    The pace is this run's own grid trainings' throughput once it has one, else the store's.
    """
    reused = sum(t["state"] == "reused" for t in store.tasks(experiment_id, "grid"))
    planned, rate, _ = machine_estimate(store, spec, reused=(reused, 0), rate=run_rate(store, spec, experiment_id))
    return planned, rate, reused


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
    numbers alone sort in ``I`` and ``I (t + design cost)``, empty where I is unstable
    (``stats.improvement_unstable``: its headline leads with the gain). Empty before the comparison.
    """
    from engine.method.comparison import BASELINE_LETTERS, SUMMARY_FORMAT, current_summary
    from engine.method.stats import headline, improvement_unstable

    rows = []
    for exp in store.experiments():
        spec = exp["spec"]
        summary = current_summary(exp["summary"], spec)
        texts, values = (
            {"vs_vanilla": "", "vs_vanilla_design_cost": "", "vs_domain_randomization": ""},
            {"vs_vanilla": None, "vs_vanilla_design_cost": None},
        )
        if summary.get("format") == SUMMARY_FORMAT:
            for against in [a for a in texts if a in summary]:
                comparison = summary[against]
                texts[against] = headline(
                    comparison, summary["target_reward"], compact=True, baseline=BASELINE_LETTERS[against]
                )
                if against in values and not improvement_unstable(comparison, summary["target_reward"]):
                    values[against] = comparison["improvement"]["value"]  # an unstable I sorts as empty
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
                "vs domain randomization": texts["vs_domain_randomization"],
                "I": None if values["vs_vanilla"] is None else 100 * values["vs_vanilla"],
                "I (t + design cost)": None
                if values["vs_vanilla_design_cost"] is None
                else 100 * values["vs_vanilla_design_cost"],
                "environment": environment_label(spec.get("environment")),
                "grid": f"{n_combos} × {len(spec.get('seeds') or [])} seeds",
                "parameters": " · ".join(f"{n}: {', '.join(format_number(v) for v in vs)}" for n, vs in params.items()),
                "created": pd.Timestamp(exp["created"], unit="s", tz="UTC").tz_convert(None),
                "tags": ", ".join(exp.get("tags") or []),
                "note": exp.get("note") or "",
            }
        )
    columns = ["id", "name", "status", "progress", "same t", "t + design cost", "vs domain randomization"]
    columns += ["I", "I (t + design cost)"]
    columns += ["environment", "grid", "parameters", "created", "tags", "note"]
    return pd.DataFrame(rows, columns=columns)


def matching(table: pd.DataFrame, query: str) -> pd.DataFrame:
    """The rows of ``experiment_rows`` whose id, name, status, environment, parameters, tags or note hold every
    word of ``query`` (any case, in any of them); all rows for an empty query.

    >>> t = pd.DataFrame({"id": [1, 2], "name": ["a", "b"], "status": ["done"] * 2, "environment": ["pendulum"] * 2,
    ...     "parameters": ["g: 10"] * 2, "tags": ["baseline", "wind, big"], "note": ["", "Try 2"]})
    >>> list(matching(t, "WIND try")["id"]), list(matching(t, "  ")["id"])
    ([2], [1, 2])
    """
    words = query.casefold().split()
    if not words:
        return table
    searched = ["id", "name", "status", "environment", "parameters", "tags", "note"]
    text = table[searched].astype(str).agg(" ".join, axis=1).str.casefold()
    keep = pd.Series(True, index=table.index)
    for word in words:
        keep &= text.str.contains(word, regex=False)
    return table[keep]


def _share(row: Mapping[str, Any]) -> float:
    """How much of a stage is done: its env steps where it counts them, else its jobs; under 1 while a job is left."""
    jobs = row["done"] / row["total"] if row["total"] else 0.0
    if not row["steps_total"] or (row["total"] and row["done"] >= row["total"]):
        return jobs  # all done: 100 %, though runs that ended early took fewer steps than their bound
    return max(jobs, min(row["steps_done"] / row["steps_total"], 0.99))


def stage_rows(progress: Sequence[Mapping[str, Any]], now: float | None = None) -> pd.DataFrame:
    """One row per pipeline stage: jobs done out of total, the share done, env steps, time spent working.

    The share is of the env steps where the stage counts them (a curriculum run's steps move long before
    its job ends), of the jobs elsewhere; under 100 % while a job is left, 100 % once none is.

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
                "share": _share(r),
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


SAME_PACE = {"curriculum": "vanilla", "vanilla": "curriculum"}
"""Stages whose jobs train alike (curriculum and vanilla runs): one's measured pace stands in for the other's."""


def stage_paces(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> dict[str, float]:
    """Seconds worked per second of planned work, for every stage: 1.0 where the plan is right.

    A stage that has done ``CALIBRATE_AFTER`` of its own work in ``CALIBRATE_AFTER_SECONDS``
    or more goes at its own measured pace, a cumulative ratio, so one fast or slow job moves it
    little. It is measured from the stage's first report of steps in this session (``paced_worked``,
    ``paced_steps``), where the store has it: the seconds before it were processes starting, a
    cost the steps left do not pay again, and counting them read as a pace several times too slow
    at a stage's first report. The measured pace is smoothed towards the plan's (``PRIOR_WORK``),
    unless the plan priced the stage at a rough default (``Estimate.rough``).
    A stage not measured yet takes the pace of a stage whose jobs train alike
    (``SAME_PACE``: curriculum and vanilla runs), else the plan's, which is the store's measured
    throughput of that kind of work. Not another kind's pace: a batched grid's first seconds are
    mostly process start, and runs train at another speed than the grid.
    """
    parts = stage_work(progress, planned)
    measured = _measured_paces(progress, planned, parts)
    return {stage: measured.get(stage, measured.get(SAME_PACE.get(stage, ""), 1.0)) for stage in parts}


def _measured_paces(
    progress: Sequence[Mapping[str, Any]], planned: Estimate, parts: Mapping[str, tuple[float, float]]
) -> dict[str, float]:
    """The paces ``stage_paces`` measured: only the stages that have one of their own."""
    by_stage = {r["stage"]: r for r in progress}
    measured = {}
    for stage, (done, total) in parts.items():
        row = by_stage.get(stage)
        if row is None:
            continue
        worked = worked_seconds(row)
        if row.get("paced_worked") is not None and row.get("paced_steps") is not None:
            # from this session's first report of steps on: the processes' start before it is paid already
            done = _step_cost(planned, stage) * max(
                min(row["steps_done"], row["steps_total"] or row["steps_done"]) - row["paced_steps"], 0
            )
            worked -= row["paced_worked"]
        if done > 0 and worked >= CALIBRATE_AFTER_SECONDS and done >= CALIBRATE_AFTER * total:
            prior = 0.0 if stage in planned.rough else PRIOR_WORK  # a rough default is nothing to lean on
            measured[stage] = (worked + prior) / (done + prior)
    return measured


def is_rough(progress: Sequence[Mapping[str, Any]], planned: Estimate) -> bool:
    """Whether the time left rests on a rough default: some stage with work left is priced at one
    (``Estimate.rough``: this machine has measured nothing of its kind) and has no measured pace of its
    own, or of a stage whose jobs train alike, yet. Such a figure may rise a lot once it is measured."""
    parts = stage_work(progress, planned)
    measured = _measured_paces(progress, planned, parts)
    left = stage_work_left(progress, planned)
    return any(
        left.get(stage, 0.0) > 0 and stage not in measured and SAME_PACE.get(stage) not in measured
        for stage in planned.rough
    )


def time_left(
    progress: Sequence[Mapping[str, Any]], planned: Estimate | None, now: float | None = None
) -> float | None:
    """Seconds left: each stage's work left (``stage_work_left``) at its pace (``stage_paces``),
    counted down since the last report.

    Between two reports the figure counts down with the clock, never up. None without a plan.
    """
    if planned is None:
        return None
    if not progress:
        return planned.total_seconds
    now = time.time() if now is None else now
    paces = stage_paces(progress, planned)
    left = sum(paces[stage] * seconds for stage, seconds in stage_work_left(progress, planned).items())
    last = max(r["updated"] for r in progress)
    return max(left - max(now - last, 0.0), 0.0)


class Shown(NamedTuple):
    """A time left as a viewer was shown it (``countdown``): the seconds, when, the latest report it read,
    and whether it rests on a rough default (``is_rough``), which the page says."""

    seconds: float
    at: float
    report: float
    rough: bool = False


STALL_SECONDS = 60.0
"""A run that reported nothing for this long is not progressing: its time left may rise once it reports again."""
REVISION = 0.25
"""A rise of more than this share of the figure shown is a revision, shown as it is; a smaller one is held.

The share is the accuracy goal's own band (±25 %): a rise inside it is the estimate's noise, one beyond
it is news (a stage's first measured pace far off the plan's, as on a machine busy with other work)."""


def silence(progress: Sequence[Mapping[str, Any]], now: float | None = None) -> float | None:
    """Seconds since any stage last reported (a job's step, episode, heartbeat or result); None before any."""
    if not progress:
        return None
    now = time.time() if now is None else now
    return max(now - max(float(r["updated"]) for r in progress), 0.0)


def countdown(
    progress: Sequence[Mapping[str, Any]], planned: Estimate | None, shown: Shown | None, now: float | None = None
) -> Shown | None:
    """``time_left`` as a viewer watches it: it does not count up while the run progresses.

    ``shown`` is what this viewer was shown last (None at first). While reports keep coming
    (none more than ``STALL_SECONDS`` apart), an estimate up to ``REVISION`` above the figure
    shown holds the figure where it was until the estimate comes down to it, instead of counting
    up. A larger rise is a revision (a stage's first measured pace far from the plan's), and
    holding it would keep a figure known to be wrong: it is shown as it is. So is the estimate
    after a stall (a cancel and a Resume, a queue behind another run).
    """
    now = time.time() if now is None else now
    left = time_left(progress, planned, now)
    if left is None:
        return None
    last = max((r["updated"] for r in progress), default=now)
    progressing = shown is not None and shown.report <= last <= shown.report + STALL_SECONDS
    if progressing and now - last <= STALL_SECONDS and left <= shown.seconds * (1 + REVISION):
        left = min(left, shown.seconds)
    return Shown(left, now, last, is_rough(progress, planned))


def status_grid(tasks: Sequence[Mapping[str, Any]], spec: ExperimentSpec) -> pd.DataFrame:
    """The state of every (combination, seed) grid training: one row per combination, one column per seed."""
    names = spec.names
    labels = [combination_label(names, c) for c in planning.combinations(spec.parameters)]
    columns = [f"seed {s}" for s in spec.seeds]
    states = {(combination_label(names, json.loads(t["combination"])), f"seed {t['seed']}"): t["state"] for t in tasks}
    # built as rows, not cell by cell: 512 .loc assignments took 0.1 s of every Runs run at 256 combinations
    rows = [[states.get((label, column), "—") for column in columns] for label in labels]
    return pd.DataFrame(rows, index=pd.Index(labels, name="combination"), columns=columns)
