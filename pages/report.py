"""The Report page: one experiment on one page, and its export as a standalone HTML file and data files.

View in the URL: ``?experiment=<id>&seed=<seed>``.
"""

import json

import streamlit as st
import yaml

from dashboard import charts
from dashboard.common import (
    copy_link,
    get_store,
    query_value,
    report,
    report_in_view,
    require_router,
    set_query,
)

require_router()


@st.cache_data(max_entries=8, show_spinner="Building the report…")
def standalone_html(experiment_id: int, updated: float, seed: int) -> str:
    """The export, built when the button is pressed and cached until the experiment changes."""
    return charts.report_html(report(experiment_id), seed)


st.title("Report")
experiment, rep = report_in_view()
seeds = charts.seeds(rep)
planned = charts.planned_seeds(rep)
spec = rep["spec"]
st.caption(
    f"Status: **{rep['status']}** · environment {spec['environment']} · "
    f"{len(charts.graph_nodes(rep, seeds[0]))} combinations · seeds {', '.join(map(str, seeds))}"
)
if rep["status"] != "done":
    st.warning("This experiment is not finished: the report shows what is stored so far.")

summary = rep.get("summary") or {}
if summary.get("per_seed"):
    improvement = summary["improvement"]
    st.metric("Improvement I (mean ± std over seeds)", f"{improvement['mean']:+.1%} ± {improvement['std']:.1%}")

st.header("Spec")
parameters = " · ".join(
    f"{name}: {', '.join(map(charts.value_text, values))}" for name, values in spec["parameters"].items()
)
st.markdown(
    f"**{spec['environment']}** with {parameters}; {spec['algorithm']}, seeds {spec['seeds']}, mode {spec['mode']}."
)
with st.expander("The whole spec (YAML)"):
    st.code(yaml.safe_dump(spec, sort_keys=False), language="yaml")

st.header("Ordering")
if charts.marginal_means_table(rep).empty:
    st.info("No marginal means yet.")
else:
    st.plotly_chart(charts.marginal_means_figure(rep), key="report_marginal_means")
    st.dataframe(charts.effect_sizes(rep), hide_index=True, key="report_effect_sizes")

st.header("Curriculum graph and path")
seed = seeds[0]
if planned:
    wanted = query_value("seed", planned[0], int)
    seed = st.selectbox("Seed", planned, index=planned.index(wanted) if wanted in planned else 0, key="report_seed")
    set_query(seed=seed)
    view = charts.GraphView(covering_only=len(charts.graph_nodes(rep, seed)) > 25)
    st.iframe(charts.graph_html(rep, seed, view), height=charts.graph_height(rep, seed) + 40)
    st.dataframe(charts.phases_table(rep, seed), hide_index=True, key="report_phases")
    st.dataframe(charts.path_counts(rep), hide_index=True, key="report_path_counts")
else:
    st.info("No curriculum graph yet.")

st.header("Curves")
if any(e.get("curriculum") for e in rep["seeds"]):
    st.plotly_chart(charts.curves_figure(rep, 0.6, False, seed), key="report_curves")
else:
    st.info("No curriculum run yet.")

st.header("Results")
percent = st.column_config.NumberColumn(format="percent")
st.dataframe(
    charts.results_table(rep),
    key="report_results",
    column_config={"improvement I": percent, "I vs t + design": percent},
)

st.header("Export")
updated = get_store().experiment(experiment)["updated"]
stem = f"currigraph-{experiment}"
html_column, json_column = st.columns(2)
html_column.download_button(
    "Export standalone HTML (works offline)",
    data=lambda: standalone_html(experiment, updated, seed),
    file_name=f"{stem}-report.html",
    mime="text/html",
    on_click="ignore",
    type="primary",
    icon=":material/download:",
    key="export_html",
)
json_column.download_button(
    "Everything as JSON",
    data=lambda: json.dumps(rep, indent=1, default=str),
    file_name=f"{stem}.json",
    mime="application/json",
    on_click="ignore",
    key="export_json",
)
st.caption("Every table, as CSV or JSON:")
for name, table in charts.report_tables(rep).items():
    label, as_csv, as_json = st.columns([2, 1, 1])
    label.markdown(f"`{name}` · {len(table)} rows")
    as_csv.download_button(
        "CSV",
        data=lambda table=table: table.to_csv(index=False),
        file_name=f"{stem}-{name}.csv",
        mime="text/csv",
        on_click="ignore",
        key=f"csv_{name}",
    )
    as_json.download_button(
        "JSON",
        data=lambda table=table: table.to_json(orient="records", indent=1),
        file_name=f"{stem}-{name}.json",
        mime="application/json",
        on_click="ignore",
        key=f"json_{name}",
    )

copy_link()
