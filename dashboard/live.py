"""The curves of the jobs in flight, as the head stores them while they train (``Store.live``).

``live_frame`` is pure (rows in, a long table out); ``show_live_curves`` draws it on Runs and
Curves inside a fragment that reruns itself every few seconds while the experiment is active,
so the curve grows without the page reloading. A job's rows leave the store with its result,
so what is shown is always unfinished work; after a stopped run, it is marked partial.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import pandas as pd
import streamlit as st

from dashboard.formatting import MISSING
from engine.running.lifecycle import is_active

__all__ = ["LIVE_SECONDS", "live_chart", "live_frame", "show_live_curves"]

LIVE_SECONDS = 3.0
"""How often an active experiment's live curves are read again."""


def live_frame(rows: Iterable[Mapping[str, Any]], stages: Iterable[str] | None = None) -> pd.DataFrame:
    """One row per episode of every job in flight: ``run`` (stage · label), ``env steps``, ``episode return``."""
    wanted = set(stages) if stages is not None else None
    records = [
        {"run": f"{row['stage']} · {row['label']}", "env steps": int(step), "episode return": float(value)}
        for row in rows
        if wanted is None or row["stage"] in wanted
        for step, value in row["curve"]
    ]
    return pd.DataFrame(records, columns=["run", "env steps", "episode return"])


def live_chart(frame: pd.DataFrame) -> dict:
    """A line per job in flight: episode return over env steps (a plotly figure, drawn by ``common.chart``).

    Episodes of a job's environments often end at the same step count (its environments step together):
    each step count is one point, their mean, so the line runs left to right instead of zig-zagging
    up and down at one step."""
    from dashboard.plots import figure, plain_list, text

    frame = frame.groupby(["run", "env steps"], sort=False, as_index=False)["episode return"].mean()
    frame = frame.sort_values(["run", "env steps"], kind="stable")
    traces = [
        {
            "type": "scatter",
            "mode": "lines+markers",
            "name": text(run),
            "x": plain_list(rows["env steps"]),
            "y": plain_list(rows["episode return"]),
            "marker": {"size": 4},
            "hovertemplate": f"{text(run)}<br>step %{{x:,}}<br>return %{{y:.1f}}<extra></extra>",
        }
        for run, rows in frame.groupby("run", sort=False)
    ]
    return figure(
        traces,
        300,
        xaxis={"title": {"text": "env steps"}},
        yaxis={"title": {"text": "episode return"}},
        legend={"title": {"text": "job"}},
    )


def show_live_curves(
    experiment_id: int, stages: Iterable[str] | None = None, key: str = "live", poll: bool = True
) -> bool:
    """Draw the live curves of an experiment's unfinished jobs (of ``stages``); whether there were any.

    With ``poll`` it reruns itself every ``LIVE_SECONDS`` while the experiment is active (a
    fragment); a caller that is a polling fragment already passes False.
    """
    from dashboard.common import chart, get_store

    store = get_store()
    active = is_active(store.experiment(experiment_id))
    stages = list(stages) if stages is not None else None

    def draw() -> None:
        rows = [r for r in store.live(experiment_id) if stages is None or r["stage"] in stages]
        frame = live_frame(rows)
        if not rows:
            st.caption("No job is training right now." if active else "")
            return
        if active:
            st.caption(
                f"Live: {len(rows)} training(s) in flight have reported, {len(frame):,} episodes so far, read every "
                f"{LIVE_SECONDS:g} s (one that has just started shows once it reports its first steps). Each curve is "
                "replaced by the stored one when its job ends; a point is the mean of the episodes that ended at "
                "its step."
            )
        else:
            st.caption(
                f"Partial: {len(rows)} job(s) were unfinished when the run stopped; these episodes are all they "
                "left. A resume trains them again from the start."
            )
        from dashboard.formatting import format_columns

        jobs = pd.DataFrame(
            [
                {
                    "run": f"{r['stage']} · {r['label']}",
                    "env steps": r["steps"],
                    "episodes": len(r["curve"]),
                    "last return": r["curve"][-1][1] if r["curve"] else None,
                }
                for r in rows
            ],
            columns=["run", "env steps", "episodes", "last return"],
        )
        st.dataframe(
            format_columns(jobs, {"last return": "reward"}),  # blank before a job's first episode ends
            hide_index=True,
            key=f"{key}_jobs",
            column_config={"last return": st.column_config.TextColumn("last return", alignment="right")},
            placeholder=MISSING,
        )
        if len(frame):
            chart(live_chart(frame), f"{key}_chart")

    if poll:
        st.fragment(draw, run_every=LIVE_SECONDS if active else None)()
    else:
        draw()
    return bool(store.live(experiment_id))
