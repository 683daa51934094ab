"""The Report page: one experiment on one page, and its export as a standalone HTML file and data files.

View in the URL: ``?experiment=<id>&seed=<seed>&section=<tab>&model=<label>&table=<name>``. One section is drawn
at a time, the one open (``section``, bound to the tabs), so a visit mounts only what it shows.
"""

import json

import streamlit as st
import yaml

from dashboard.access import can_edit
from dashboard.common import (
    chart,
    copy_link,
    design_cost,
    drawn,
    get_store,
    query_value,
    report,
    report_in_view,
    require_router,
    set_query,
)
from dashboard.curves_view import RUN_LABELS, curves_figure
from dashboard.export import (
    load_snippet,
    model_choices,
    model_file,
    report_html,
    report_tables,
    table_csv,
    table_json,
    tables_zip,
    tensorboard_zip,
)
from dashboard.formatting import MISSING, format_columns, format_number, plain
from dashboard.graph_view import (
    PHASE_FORMATS,
    GraphView,
    graph_height,
    graph_html,
    graph_nodes,
    path_counts,
    phases_table,
)
from dashboard.ordering_view import effect_sizes, marginal_means_figure, marginal_means_table
from dashboard.report_data import planned_seeds, seeds
from dashboard.results_view import (
    PER_SEED_FORMATS,
    comparison_table,
    has_comparison,
    headline,
    how_to_read,
    per_seed_table,
    plan_text,
)
from engine.errors import StoreError
from engine.method.comparison import interval_reasons
from engine.spec.keys import environment_label
from engine.training.videos import clip_name

require_router()


@st.cache_data(max_entries=8, show_spinner="Building the report…")
def standalone_html(experiment_id: int, updated: float, seed: int) -> str:
    """The export, built when the button is pressed and cached until the experiment changes; with the seed's clips."""
    clips = {label: get_store().video(clip_name(experiment_id, seed, kind)) for kind, label in RUN_LABELS.items()}
    return report_html(report(experiment_id), seed, {label: data for label, data in clips.items() if data})


@st.cache_data(max_entries=8, show_spinner=False)
def tables(experiment_id: int, updated: float) -> dict:
    """The report's tables (every seed's edges among them), built once per change of the experiment."""
    return report_tables(report(experiment_id))


def stored_models(rep: dict) -> dict:
    """``export.model_choices`` of the report, for ``drawn`` (which keeps it while the experiment is unchanged)."""
    return model_choices(rep, get_store())


# The page's sections, one tab each: the first opens with the page, each other one click away. (A comment: a
# string here would be drawn, by Streamlit's magic.)
SECTIONS = ["Ordering", "Graph and path", "Curves", "Results", "Models", "Export"]


def models_section(experiment: int, spec: dict, seed: int) -> None:
    """Every stored model, one to download: the picker starts on ``seed``'s first (``?model=`` in the URL)."""
    models = drawn(stored_models, experiment)
    if models:
        labels = list(models)
        # a new Seed in view moves the picker to that seed's first model (it stayed on seed 0's), unless the
        # URL names a model of that seed; any seed's model can still be picked
        mine = [m for m in labels if m.startswith(f"seed {seed} · ")] or labels
        fresh = st.session_state.get("report_model") not in labels  # a first visit, or a view link: the URL's
        if fresh or st.session_state.get("report_model.seed") != seed:
            wanted = query_value("model", mine[0], str) if fresh else mine[0]
            st.session_state["report_model"] = wanted if wanted in labels else mine[0]
            st.session_state["report_model.seed"] = seed
        chosen_model = st.selectbox("Model", labels, key="report_model")
        set_query(model=chosen_model)
        model_name = f"currigraph-{experiment}-" + "-".join(
            "".join(ch if ch.isalnum() or ch in ".=" else "-" for ch in part) for part in chosen_model.split(" · ")
        )
        try:  # checked here, not when clicked: a refused file must say so, not download nothing
            model_bytes = model_file(get_store(), models[chosen_model])
            refused = None
        except StoreError as err:
            model_bytes, refused = b"", str(err)
        if refused:
            st.error(f"{chosen_model} is not offered for download: {refused}. `engine check` lists what is damaged.")
        st.download_button(
            "Download its stable-baselines3 zip",
            data=model_bytes,
            file_name=f"{model_name}.zip",
            mime="application/zip",
            on_click="ignore",
            icon=":material/download:",
            key="report_model_download",
            disabled=refused is not None,
        )
        st.code(load_snippet(spec["algorithm"], f"{model_name}.zip"), language="python")
        st.caption("Every grid model, and every curriculum and vanilla run's final model, as SB3 saved it.")
    else:
        st.info("No stored model yet.")


def export_section(experiment: int, rep: dict, seed: int) -> None:
    """The standalone HTML, the JSON, the TensorBoard files, and every table as CSV or JSON (``?table=``)."""
    updated = get_store().experiment(experiment)["updated"]
    stem = f"currigraph-{experiment}"
    exports = st.container(horizontal=True)
    exports.download_button(
        "Export standalone HTML (works offline)",
        data=lambda: standalone_html(experiment, updated, seed),
        file_name=f"{stem}-report.html",
        mime="text/html",
        on_click="ignore",
        type="primary",
        icon=":material/download:",
        key="export_html",
    )
    exports.download_button(
        "Everything as JSON",
        data=lambda: json.dumps(rep, indent=1, default=str),
        file_name=f"{stem}.json",
        mime="application/json",
        on_click="ignore",
        key="export_json",
    )
    if can_edit():
        exports.download_button(
            "TensorBoard event files (zip)",
            data=lambda: tensorboard_zip(get_store(), experiment),
            file_name=f"{stem}-tensorboard.zip",
            mime="application/zip",
            on_click="ignore",
            icon=":material/monitoring:",
            key="export_tensorboard",
            help="Every run's and grid training's episode returns and training metrics, under SB3's own tag names: "
            "unzip, then `tensorboard --logdir currigraph-" + str(experiment) + "` (as `engine export --tensorboard`).",
        )
    else:
        st.caption("An editor can export the runs to TensorBoard here (this dashboard is read-only for viewers).")
    every_table = tables(experiment, updated)
    st.caption(f"Every table, as CSV or JSON: pick one, or take all {len(every_table)} in one zip.")
    pick, buttons = st.columns([2, 3], vertical_alignment="bottom")
    wanted_table = query_value("table", next(iter(every_table)), str)
    chosen = pick.selectbox(
        "Table",
        list(every_table),
        index=list(every_table).index(wanted_table) if wanted_table in every_table else 0,
        format_func=lambda n: f"{n} · {len(every_table[n]):,} rows",
        key="report_table",
    )
    set_query(table=chosen)
    row = buttons.container(horizontal=True)
    row.download_button(
        "CSV",
        data=lambda: table_csv(every_table[chosen]),
        file_name=f"{stem}-{chosen}.csv",
        mime="text/csv",
        on_click="ignore",
        key="table_csv",
    )
    row.download_button(
        "JSON",
        data=lambda: table_json(every_table[chosen]),
        file_name=f"{stem}-{chosen}.json",
        mime="application/json",
        on_click="ignore",
        key="table_json",
    )
    row.download_button(
        "All tables (zip)",
        data=lambda: tables_zip(every_table, stem),
        file_name=f"{stem}-tables.zip",
        mime="application/zip",
        on_click="ignore",
        icon=":material/folder_zip:",
        key="tables_zip",
    )


st.title("Report")
experiment, rep = report_in_view()
seed_list = seeds(rep)
planned = planned_seeds(rep)
spec = rep["spec"]
st.caption(
    f"Status: **{rep['status']}** · environment {environment_label(spec['environment'])} · "
    f"{len(drawn(graph_nodes, experiment, seed_list[0]))} combinations · seeds {', '.join(map(str, seed_list))}"
)
if rep["status"] != "done":
    st.warning("This experiment is not finished: the report shows what is stored so far.")

if has_comparison(rep):
    st.markdown("\n".join(f"- **{plain(line)}**" for line in headline(rep)))
    st.caption(plain(plan_text(rep)))

parameters = " · ".join(
    f"{name}: {', '.join(map(format_number, values))}" for name, values in spec["parameters"].items()
)
st.markdown(
    f"**{environment_label(spec['environment'])}** with {parameters}; {spec['algorithm']}, "
    f"seeds {spec['seeds']}, mode {spec['mode']}."
)
# drawn when opened: st.code loads a syntax highlighter, about 0.2 s of a page change
whole_spec = st.expander("The whole spec (YAML)", on_change="rerun", key="report_spec_yaml")
if whole_spec.open:
    whole_spec.code(yaml.safe_dump(spec, sort_keys=False), language="yaml")

seed = seed_list[0]
if planned:  # the seed every section below shows: its graph and path, its phases on the curves, its models
    wanted = query_value("seed", planned[0], int)
    seed = st.selectbox("Seed", planned, index=planned.index(wanted) if wanted in planned else 0, key="report_seed")
    set_query(seed=seed)

# One section at a time, drawn only when open, and named in the URL (?section=...), so a page change mounts
# one section's elements, not all of them (docs/benchmarks.md, "Where the page time goes").
ordering, graph, curves, results, models_tab, exports_tab = st.tabs(SECTIONS, key="section", bind="query-params")

if ordering.open:
    with ordering:
        if drawn(marginal_means_table, experiment).empty:
            st.info("No marginal means yet.")
        else:
            chart(drawn(marginal_means_figure, experiment), "report_marginal_means")
            st.dataframe(
                drawn(effect_sizes, experiment), hide_index=True, key="report_effect_sizes", placeholder=MISSING
            )

if graph.open:
    with graph:
        if planned:
            view = GraphView(covering_only=len(drawn(graph_nodes, experiment, seed)) > 25)
            st.iframe(drawn(graph_html, experiment, seed, view), height=drawn(graph_height, experiment, seed) + 40)
            st.dataframe(
                format_columns(drawn(phases_table, experiment, seed), PHASE_FORMATS),
                hide_index=True,
                key="report_phases",
                column_config={c: st.column_config.TextColumn(c, alignment="right") for c in PHASE_FORMATS},
                placeholder=MISSING,
            )
            st.dataframe(
                format_columns(drawn(path_counts, experiment), {"share": "share"}),
                hide_index=True,
                key="report_path_counts",
                column_config={"share": st.column_config.TextColumn("share", alignment="right")},
                placeholder=MISSING,
            )
        else:
            st.info("No curriculum graph yet.")

if curves.open:
    with curves:
        if any(e.get("curriculum") for e in rep["seeds"]):
            chart(drawn(curves_figure, experiment, 0.6, False, phase_seed=seed), "report_curves")
        else:
            st.info("No curriculum run yet.")

if results.open:
    with results:
        if has_comparison(rep):
            st.dataframe(comparison_table(rep), key="report_comparison", placeholder=MISSING)
            if reasons := interval_reasons(rep["summary"]):  # the sentence behind each "no CI" cell
                st.caption("No interval: " + "; ".join(reasons) + ".")
            st.caption(how_to_read(rep))
            design_cost(rep, "report_design_cost")
        st.dataframe(
            format_columns(per_seed_table(rep), PER_SEED_FORMATS),
            key="report_results",
            column_config={c: st.column_config.TextColumn(alignment="right") for c in PER_SEED_FORMATS},
            placeholder=MISSING,
        )

if models_tab.open:
    with models_tab:
        models_section(experiment, spec, seed)

if exports_tab.open:
    with exports_tab:
        export_section(experiment, rep, seed)

copy_link()
