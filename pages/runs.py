"""The Runs page: live progress of one experiment, its grid of trainings, cancel and resume.

The page only reads the store (polled every few seconds while the experiment is
unfinished); the training runs in a background worker that outlives the dashboard.
"""

from __future__ import annotations

import re

import streamlit as st

from dashboard.access import READ_ONLY_HELP, can_edit, refusals_shown, viewer_note
from dashboard.common import copy_link, design_cost, get_store, pick_experiment, require_router, spec_refused
from dashboard.formatting import MISSING, format_compact, format_duration, plain
from dashboard.launching import cancel, resume, serve_queue
from dashboard.live import show_live_curves
from dashboard.progress import (
    STALL_SECONDS,
    countdown,
    current_stage,
    elapsed,
    planned_work,
    silence,
    stage_rows,
    status_grid,
)
from engine.errors import SpecError
from engine.method.comparison import current_summary
from engine.running.executors import stall_seconds
from engine.running.launcher import LOG_NAME, worker_pid
from engine.running.lifecycle import ACTIVE, INTERRUPTED, is_active, owner_gone, shown_status
from engine.spec import ExperimentSpec

require_router()

POLL_SECONDS = 2.0
STATE_COLOURS = {
    "done": "#d3f2dc",
    "reused": "#e8f5d0",
    "waiting": "#fff3c4",
    "running": "#d6e6ff",
    "queued": "#f1f1f1",
    "failed": "#ffd9d6",
}
STATUS_ICONS = {
    "queued": ":material/schedule:",
    "running": ":material/autorenew:",
    "cancelling": ":material/hourglass_top:",
    "cancelled": ":material/cancel:",
    "done": ":material/check_circle:",
    "failed": ":material/error:",
    INTERRUPTED: ":material/link_off:",
}

store = get_store()


def stall_limit() -> str:
    """What the head does with a silent job, as this dashboard's workers are told (one sentence)."""
    try:
        seconds = stall_seconds()
    except SpecError as err:
        return f"CURRIGRAPH_STALL_SECONDS is refused: {err.issues[0][1]}."
    if not seconds:
        return "No job is stopped however long it is silent (CURRIGRAPH_STALL_SECONDS=0)."
    return (
        f"A job silent for {seconds:,.0f} s is stopped, and the run fails naming it "
        "(CURRIGRAPH_STALL_SECONDS, engine run --stall-seconds)."
    )


def show_live(experiment_id: int, first_status: str) -> None:
    """Status, stage, counts, time left, the per-stage table and the grid, from the store."""
    exp = store.experiment(experiment_id)
    status = shown_status(exp)  # "interrupted" when the process that ran it is gone
    if status != first_status:
        st.rerun()  # the whole page: start or stop polling, relabel the experiment picker
    try:
        spec = ExperimentSpec.parse(exp["spec"])
    except SpecError as err:
        spec_refused(err)
        return
    progress = store.progress(experiment_id)
    grid_tasks = store.tasks(experiment_id, "grid")
    planned, rate, reused = planned_work(store, spec, experiment_id)
    stage = current_stage(progress)

    st.markdown(f"### {STATUS_ICONS.get(status, '')} #{experiment_id} {plain(exp['name'])}")
    status_col, stage_col, combos_col, steps_col, left_col = st.columns(5)
    status_col.metric("Status", status)
    stage_col.metric("Stage", stage["stage"] if stage else "—")
    trained = sum(t["state"] == "done" for t in grid_tasks)
    combos_col.metric(
        "Trained",
        f"{trained + reused} / {planned.trainings}",
        help=f"(combination, seed) grid trainings done: {trained} trained by this run, {reused} reused from the store",
    )
    steps_col.metric(
        "Env steps",
        format_compact(sum(r["steps_done"] for r in progress)),
        help="every stage: "
        + "; ".join(f"{r['stage']} {r['steps_done']:,}" for r in progress if r["stage"] != "plan")
        + (f" (reused trainings count {reused} × {spec.grid.timesteps:,} in the grid's)" if reused else ""),
    )
    if status == "done":
        left_col.metric("Took", format_duration(elapsed(progress)))
    else:
        left, rough = None, False
        if status in ("queued", "running"):  # what this viewer saw last: small rises are held while it runs
            seen = f"runs.shown_left.{experiment_id}"
            shown = countdown(progress, planned, st.session_state.get(seen))
            st.session_state[seen] = shown
            left, rough = (shown.seconds, shown.rough) if shown else (None, False)
        why = (
            f" Rough for now: the {' and '.join(filter(None, [', '.join(planned.rough[:-1]), planned.rough[-1]]))}"
            " stages are priced at a default pace until "
            f"this machine has measured some of that work, and the figure can rise a lot once it has."
            if rough
            else ""
        )
        left_col.metric(
            "Time left (rough)" if rough else "Time left",
            format_duration(left),
            help="The work left at this run's own pace so far (each stage's seconds worked per step done since "
            "its first report of steps, every stage weighted by its cost), counted down between reports; "
            f"before that, at the pace {rate.source}. While the run progresses, a rise of up to 25 % holds "
            "the figure until the estimate comes down to it; a larger one is a revision (a stage's first "
            "measured pace far from the plan's) and is shown as it is." + why,
        )

    if status == "failed":
        st.error("This run failed. Its error:", icon=":material/error:")
        error = exp["error"] or "(no error text was recorded)"
        if can_edit():
            st.code(error, language=None)
        else:  # a viewer gets the one line that says what failed: no traceback, no server paths
            lines = error.strip().splitlines() or ["(no error text was recorded)"]
            st.code(re.sub(r"(?:/[\w.+-]+){2,}", "<path>", lines[-1]), language=None)
            st.caption("Editors see the whole error and the worker's log.")
    elif status == "queued" and worker_pid(store.root) is None:
        st.warning("Queued, but no worker serves this store. Press Resume to start one.")
    elif owner_gone(exp):
        st.warning(
            f"The process that ran this experiment (pid {exp['worker_pid']}) is gone. "
            "Resume continues from what is stored."
        )
    elif status == "running" and (quiet := silence(progress)) is not None and quiet >= STALL_SECONDS:
        st.warning(
            f"No progress for {quiet:,.0f} s: no job has reported a step, an episode or a result since. An "
            "environment whose step() hangs does this, and so does waiting for another run's trainings. "
            + stall_limit(),
            icon=":material/hourglass_disabled:",
        )

    st.markdown("#### Stages")
    stages = stage_rows(progress)
    if spec.domain_randomization:  # the vanilla stage trains the domain-randomization baseline too: say so
        stages["stage"] = stages["stage"].replace({"vanilla": "vanilla + domain randomization"})
    st.dataframe(
        stages.assign(share=100 * stages["share"]),  # whole percents, as Experiments shows them
        hide_index=True,
        width="stretch",
        column_config={"share": st.column_config.ProgressColumn("progress", max_value=100.0, format="%.0f%%")},
        placeholder=MISSING,
    )
    if store.live(experiment_id):
        st.markdown("#### Training now")
        show_live_curves(experiment_id, key="runs_live", poll=False)  # this fragment polls already
    st.markdown("#### Grid trainings")
    if grid_tasks:
        table = status_grid(grid_tasks, spec)
        st.dataframe(
            table.style.map(lambda state: f"background-color: {STATE_COLOURS.get(state, 'white')}"),
            width="stretch",
            placeholder=MISSING,
        )
        st.caption(" · ".join(f"{s}: {(table == s).to_numpy().sum()}" for s in STATE_COLOURS))
    else:
        st.caption("The grid stage has not started yet.")
    summary = current_summary(exp["summary"], exp["spec"])
    if summary.get("per_seed"):
        design_cost({"summary": summary}, "runs_design_cost")
    if status in ACTIVE:
        st.caption(f"Updated every {POLL_SECONDS:g} s from the store. Estimates use {rate.source}.")
    show_actions(exp)
    show_worker()


def show_actions(exp: dict) -> None:
    """Cancel a queued or running experiment; resume a cancelled, failed or orphaned one."""
    status, experiment_id = exp["status"], exp["id"]
    orphaned = owner_gone(exp)
    waiting = status == "queued" and worker_pid(store.root) is None
    can_cancel = status in ("queued", "running") and not orphaned
    can_resume = status in ("cancelled", "failed") or orphaned or waiting
    row = st.container(horizontal=True)
    locked = {"disabled": not can_edit(), "help": None if can_edit() else READ_ONLY_HELP}
    if can_cancel and row.button("Cancel", icon=":material/stop_circle:", key="runs.cancel", **locked):
        with refusals_shown():
            cancel(store, experiment_id)
            st.rerun()
    if can_resume and row.button("Resume", type="primary", icon=":material/play_arrow:", key="runs.resume", **locked):
        with refusals_shown():
            if waiting:
                serve_queue(store)
            else:
                resume(store, experiment_id)
            st.rerun()
    if can_cancel or can_resume:
        viewer_note("cancel or resume this run")
    if status == "done":
        query = {"experiment": str(experiment_id)}
        row.page_link("pages/ordering.py", label="Ordering", icon=":material/sort:", query_params=query)
        row.page_link("pages/graph.py", label="Graph", icon=":material/account_tree:", query_params=query)
        row.page_link("pages/curves.py", label="Curves", icon=":material/show_chart:", query_params=query)


def show_worker() -> None:
    """Which worker serves the store, and the end of its log."""
    pid = worker_pid(store.root)
    if pid is None:
        st.caption("Worker: none running (one starts on launch and on resume).")
    else:
        st.caption(f"Worker: pid {pid} serves this store." if pid > 0 else "Worker: starting.")
    log = store.root / LOG_NAME
    if log.exists() and can_edit():  # a viewer sees no worker log (it names paths and processes)
        with st.expander("Worker log (last lines)"):
            lines = log.read_text(errors="replace").splitlines()[-40:]
            st.code("\n".join(lines) or "(empty)", language=None)


st.title("Runs")
experiment_id = pick_experiment()
if experiment_id is not None:
    exp = store.experiment(experiment_id)
    status = shown_status(exp)
    st.fragment(show_live, run_every=POLL_SECONDS if is_active(exp) else None)(experiment_id, status)
    copy_link()
