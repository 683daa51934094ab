"""The Experiments page (home): every experiment in the store, what to do with one, and examples to start from."""

from __future__ import annotations

import streamlit as st
import yaml

from dashboard.access import READ_ONLY_HELP, can_edit, refusals_shown, viewer_note
from dashboard.common import PICKER_KEY, get_store, pick_experiment, query_value, require_router, set_query
from dashboard.formatting import MISSING, format_duration, plain
from dashboard.launching import EXAMPLES, annotate, delete, launch
from dashboard.live import show_live_curves
from dashboard.progress import experiment_rows, matching
from engine.errors import SpecError
from engine.running.estimates import machine_estimate
from engine.running.lifecycle import ACTIVE, is_active

require_router()

OPEN_PAGES = (
    ("pages/runs.py", "Runs", ":material/monitoring:"),
    ("pages/ordering.py", "Ordering", ":material/sort:"),
    ("pages/graph.py", "Graph", ":material/account_tree:"),
    ("pages/curves.py", "Curves", ":material/show_chart:"),
    ("pages/report.py", "Report", ":material/description:"),
)
CONFIRM = "experiments.confirm_delete"

store = get_store()
SEARCH_KEY = "experiments.search"


def show_examples() -> None:
    """One card per example experiment: what it is, what it costs, and a button that runs it."""
    viewer_note("run these examples")
    for example, column in zip(EXAMPLES, st.columns(len(EXAMPLES)), strict=True):
        spec = example.spec()
        cost, rate, _ = machine_estimate(store, spec)
        with column.container(border=True):
            st.markdown(f"**{example.title}**")
            st.write(example.blurb)
            st.caption(
                f"{cost.trainings} grid trainings, {cost.total_steps:,} env steps at most: about "
                f"{format_duration(cost.total_seconds)} here ({rate.source})."
            )
            left, right = st.columns(2)
            if left.button(
                "Run this example",
                key=f"example.run.{example.file}",
                type="primary",
                icon=":material/play_arrow:",
                disabled=not can_edit(),
                help=None if can_edit() else READ_ONLY_HELP,
            ):
                with refusals_shown():
                    experiment_id, _ = launch(store, spec)
                    st.switch_page("pages/runs.py", query_params={"experiment": str(experiment_id)})
            if right.button("Edit in Setup", key=f"example.edit.{example.file}", icon=":material/tune:"):
                st.session_state["setup.draft"] = spec.to_dict()
                st.switch_page("pages/setup.py")


def show_table(was_active: bool) -> None:
    """Every experiment; refreshed every few seconds while one is unfinished."""
    table = matching(experiment_rows(store), st.session_state.get(SEARCH_KEY) or "")
    if table.empty:
        st.caption("No experiment matches the search.")
    st.dataframe(
        table.assign(progress=100 * table["progress"]),  # whole percents, as Runs shows them
        hide_index=True,
        width="stretch",
        column_config={
            "id": st.column_config.NumberColumn("id", format="%d", width="small"),
            "progress": st.column_config.ProgressColumn("progress", max_value=100.0, format="%.0f%%", width="small"),
            "created": st.column_config.DatetimeColumn("created (UTC)", format="MM-DD HH:mm"),
            "same t": st.column_config.TextColumn(
                "vs vanilla (same t)",
                width="large",
                help="I of the mean rewards against vanilla with the same steps t (the reward gain C − V first where "
                "I is unstable), its 95 % interval where the seeds allow one, the paired sign-flip p and the seeds won",
            ),
            "t + design cost": st.column_config.TextColumn(
                "vs vanilla (t + design cost)",
                width="large",
                help="The same against vanilla given t plus the whole design cost",
            ),
            "vs domain randomization": st.column_config.TextColumn(
                "vs domain randomization",
                width="large",
                help="The same against an agent trained for t on combinations drawn uniformly from the grid's "
                "(blank for experiments without the baseline)",
            ),
            "I": st.column_config.NumberColumn(
                "I",
                format="%+.1f %%",
                width="small",
                help="I alone, for sorting; — where I is unstable (‡) or not yet measured",
            ),
            "tags": st.column_config.TextColumn("tags", width="small"),
            "note": st.column_config.TextColumn("note", width="medium"),
            "I (t + design cost)": st.column_config.NumberColumn(
                "I (t + dc)", format="%+.1f %%", width="small", help="I at t + design cost alone, for sorting"
            ),
        },
        key="experiments.table",
        placeholder=MISSING,
    )
    active = bool(table["status"].isin(ACTIVE).any())
    if active != was_active:
        st.rerun()  # start or stop polling
    st.caption("Refreshing every few seconds while an experiment is unfinished." if active else "Nothing is running.")


def show_actions(experiment_id: int) -> None:
    """Open, duplicate, download and delete the selected experiment."""
    exp = store.experiment(experiment_id)
    links = st.columns(len(OPEN_PAGES))
    for (page, label, icon), column in zip(OPEN_PAGES, links, strict=True):
        column.page_link(page, label=label, icon=icon, query_params={"experiment": str(experiment_id)})
    duplicate, download, delete = st.columns(3)
    if duplicate.button("Duplicate into a new setup", icon=":material/content_copy:", width="stretch"):
        st.session_state["setup.draft"] = {**exp["spec"], "name": f"{exp['name']} (copy)"}
        st.switch_page("pages/setup.py", query_params={"from": str(experiment_id)})
    download.download_button(
        "Download the spec (YAML)",
        data=yaml.safe_dump(exp["spec"], sort_keys=False),
        file_name=f"experiment-{experiment_id}.yaml",
        mime="application/x-yaml",
        icon=":material/download:",
        on_click="ignore",
        width="stretch",
    )
    show_annotation(exp)
    running = is_active(exp) and exp["status"] != "queued"
    if delete.button(
        "Delete…",
        icon=":material/delete:",
        disabled=running or not can_edit(),
        help="Cancel it on the Runs page first." if running else None if can_edit() else READ_ONLY_HELP,
        width="stretch",
    ):
        st.session_state[CONFIRM] = experiment_id
    if st.session_state.get(CONFIRM) == experiment_id:
        confirm_delete(exp)
    viewer_note("delete experiments")


def show_annotation(exp: dict) -> None:
    """The experiment's tags and note: shown to everyone, edited by editors, kept in the store."""
    if exp["tags"] or exp["note"]:
        st.markdown(" ".join(f":gray-badge[{plain(t)}]" for t in exp["tags"]) or "")
        if exp["note"]:
            st.caption(plain(exp["note"]))
    if not can_edit():
        return
    with st.expander("Tags and note", icon=":material/sell:"), st.form(f"experiments.note.{exp['id']}", border=False):
        tags = st.text_input("Tags (comma-separated)", value=", ".join(exp["tags"]), max_chars=1_000)
        note = st.text_area("Note", value=exp["note"], max_chars=5_000, placeholder="what this run tried, and why")
        if st.form_submit_button("Save", icon=":material/save:"):
            with refusals_shown():
                try:
                    annotate(store, exp["id"], tags, note)
                except SpecError as err:
                    st.error(plain(str(err)))
                else:
                    st.toast(f"Saved the tags and note of #{exp['id']}.")
                    st.rerun()


def confirm_delete(exp: dict) -> None:
    """Ask once more before an experiment is deleted."""
    with st.container(border=True):
        st.warning(
            f"Delete experiment #{exp['id']} “{plain(exp['name'])}”? Its plans, runs and progress go; "
            "the grid trainings stay in the store, so an identical spec reuses them."
        )
        yes, no = st.columns(2)
        if yes.button("Yes, delete it", type="primary", key="experiments.delete_yes"):
            with refusals_shown():
                delete(store, exp["id"])
                del st.session_state[CONFIRM]
                set_query(experiment=None)
                for key in [k for k in st.session_state if str(k).startswith(PICKER_KEY)]:
                    del st.session_state[key]
                st.toast(f"Deleted experiment #{exp['id']}.")
                st.rerun()
        if no.button("Keep it", key="experiments.delete_no"):
            del st.session_state[CONFIRM]
            st.rerun()


st.title("Experiments")
experiments = store.experiments()
if not experiments:
    st.subheader("Start with an example")
    st.write(
        "Currigraph trains an agent on every combination of the parameters you choose, orders them easy to hard, "
        "and finds the curriculum path to the hardest one. Run an example with one click: it trains in the "
        "background, so you can close the browser and come back."
    )
    show_examples()
    st.page_link("pages/setup.py", label="Or set up your own experiment", icon=":material/tune:")
else:
    active = any(is_active(e) for e in experiments)
    if SEARCH_KEY not in st.session_state:
        st.session_state[SEARCH_KEY] = query_value("q", "", str)
    st.text_input(
        "Search",
        key=SEARCH_KEY,
        placeholder="name, tag, note, environment or parameter; every word must match",
        label_visibility="collapsed",
        icon=":material/search:",
    )
    set_query(q=st.session_state[SEARCH_KEY] or None)
    st.fragment(show_table, run_every=3 if active else None)(active)
    st.subheader("Selected experiment")
    selected = pick_experiment()
    if selected is not None:
        show_actions(selected)
        if store.live(selected):  # its jobs in flight, their curves growing as they train
            with st.expander("Training now", expanded=True):
                show_live_curves(selected, key="experiments_live")
    with st.expander("Example experiments"):
        show_examples()
