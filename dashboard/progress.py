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
from engine.estimates import Estimate
from engine.keys import environment_label
from engine.pipeline import STAGES
from engine.spec import ExperimentSpec
from engine.store import Store

__all__ = [
    "current_stage",
    "elapsed",
    "experiment_rows",
    "overall_progress",
    "stage_rows",
    "status_grid",
    "time_left",
]


def overall_progress(progress: Sequence[Mapping[str, Any]], status: str) -> float:
    """How far an experiment has come, 0 to 1: finished stages plus the share of the current one."""
    if status == "done":
        return 1.0
    done_share = 0.0
    for row in progress:
        if row["stage"] in STAGES and row["total"]:
            done_share = max(done_share, STAGES.index(row["stage"]) + row["done"] / row["total"])
    return min(done_share / len(STAGES), 1.0)


def experiment_rows(store: Store) -> pd.DataFrame:
    """The experiments table of the home page, newest first; the headline I with its CI comes early.

    ``improvement`` is I of the mean rewards against vanilla with the same t, with its 95 %
    CI, as text (the number alone sorts in ``I``); empty before the comparison.
    """
    from engine.comparison import SUMMARY_FORMAT, current_summary
    from engine.stats import format_estimate

    rows = []
    for exp in store.experiments():
        spec = exp["spec"]
        summary = current_summary(exp["summary"])
        text, value = "", None
        if summary.get("format") == SUMMARY_FORMAT:
            comparison = summary["vs_vanilla"]
            if comparison["vanilla_reached_target"]:
                text = "undefined: vanilla reached the target"
            else:
                value = comparison["improvement"]["value"]
                text = format_estimate(comparison["improvement"], comparison["seeds"], percent=True)
        params = spec.get("parameters") or {}
        n_combos = math.prod(len(v) for v in params.values()) if params else 0
        rows.append(
            {
                "id": exp["id"],
                "name": exp["name"],
                "status": lifecycle.shown_status(exp),
                "progress": overall_progress(store.progress(exp["id"]), exp["status"]),
                "improvement": text,
                "I": None if value is None else 100 * value,
                "environment": environment_label(spec.get("environment")),
                "grid": f"{n_combos} × {len(spec.get('seeds') or [])} seeds",
                "parameters": " · ".join(f"{n}: {', '.join(format_number(v) for v in vs)}" for n, vs in params.items()),
                "created": pd.Timestamp(exp["created"], unit="s", tz="UTC").tz_convert(None),
            }
        )
    columns = ["id", "name", "status", "progress", "improvement", "I", "environment", "grid", "parameters", "created"]
    return pd.DataFrame(rows, columns=columns)


def stage_rows(progress: Sequence[Mapping[str, Any]], now: float | None = None) -> pd.DataFrame:
    """One row per pipeline stage: jobs done out of total, the share done, env steps, time spent."""
    now = time.time() if now is None else now
    by_stage = {r["stage"]: r for r in progress}
    rows = []
    for stage in STAGES:
        r = by_stage.get(stage)
        if r is None:
            rows.append({"stage": stage, "jobs": "—", "share": 0.0, "steps": "", "time": ""})
            continue
        finished = r["total"] and r["done"] >= r["total"]
        rows.append(
            {
                "stage": stage,
                "jobs": f"{r['done']:,} / {r['total']:,}",
                "share": r["done"] / r["total"] if r["total"] else 0.0,
                "steps": f"{r['steps_done']:,} / {r['steps_total']:,}" if r["steps_total"] else "",
                "time": format_duration((r["updated"] if finished else now) - r["started"]),
            }
        )
    return pd.DataFrame(rows)


def elapsed(progress: Sequence[Mapping[str, Any]]) -> float | None:
    """Seconds from the first stage's start to the last update, or None before any stage."""
    if not progress:
        return None
    return max(r["updated"] for r in progress) - min(r["started"] for r in progress)


def current_stage(progress: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The latest stage the pipeline has reported."""
    known = [r for r in progress if r["stage"] in STAGES]
    return max(known, key=lambda r: (STAGES.index(r["stage"]), r["started"])) if known else None


def time_left(
    progress: Sequence[Mapping[str, Any]], planned: Estimate | None, now: float | None = None
) -> float | None:
    """Seconds left: the current stage at the pace its progress rows show, later stages as estimated.

    None when nothing is known yet (no stage has reported and there is no estimate).
    """
    now = time.time() if now is None else now
    stage = current_stage(progress)
    if stage is None:
        return planned.total_seconds if planned else None
    index = STAGES.index(stage["stage"])
    later = sum(planned.seconds.get(s, 0.0) for s in STAGES[index + 1 :]) if planned else 0.0
    done, total = stage["done"], stage["total"]
    if total and done >= total:
        return later
    elapsed = now - stage["started"]
    if done > 0 and elapsed > 0:
        current = (total - done) * elapsed / done
    elif planned is not None:
        current = max(planned.seconds.get(stage["stage"], 0.0) - elapsed, 0.0)
    else:
        return None
    return current + later


def status_grid(tasks: Sequence[Mapping[str, Any]], spec: ExperimentSpec) -> pd.DataFrame:
    """The state of every (combination, seed) grid training: one row per combination, one column per seed."""
    names = spec.names
    labels = [combination_label(names, c) for c in planning.combinations(spec.parameters)]
    grid = pd.DataFrame("—", index=pd.Index(labels, name="combination"), columns=[f"seed {s}" for s in spec.seeds])
    for t in tasks:
        label, column = combination_label(names, json.loads(t["combination"])), f"seed {t['seed']}"
        if label in grid.index and column in grid.columns:
            grid.loc[label, column] = t["state"]
    return grid
