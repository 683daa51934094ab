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
                "progress": overall_progress(store.progress(exp["id"]), exp["status"]),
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
