"""The Graph page: the curriculum graph, its edge weights, the chosen path and how stable it is over seeds.

View in the URL: ``?experiment=<id>&seed=<seed>&alternatives=1&covering=1&max_weight=<w>&node=<label>``, and
``graph_section=<tab>``: the sections below the graph (Path, Edges, Transfer matrix, Paths over seeds) are drawn
one at a time, the one open.
A click on a node of the graph picks it in the node picker, in the same session (no reload).
"""

import math

import streamlit as st

from dashboard.access import can_edit
from dashboard.common import (
    chart,
    copy_link,
    drawn,
    get_store,
    query_value,
    report_in_view,
    require_router,
    set_query,
)
from dashboard.formatting import MISSING, format_columns, format_figure
from dashboard.graph_view import (
    NODE_CLICKS_JS,
    PHASE_FORMATS,
    GraphView,
    alternatives_table,
    edge_table,
    graph_height,
    graph_html,
    graph_nodes,
    path_counts,
    phases_table,
    seed_paths,
    shown_edges,
    transfer_matrix_chart,
)
from dashboard.report_data import planned_seeds, seed_entry, seeds
from engine.errors import StoreError
from engine.method import planning
from engine.spec import ExperimentSpec
from engine.spec.keys import training_key
from engine.training.videos import VideoUnavailable, grid_clip_name, record_grid

require_router()

NODE_PICKER = "graph_clip_node"
node_clicks = st.components.v2.component("currigraph_graph_node_clicks", js=NODE_CLICKS_JS)


def flag(raw: str) -> bool:
    """A switch in the URL: ``1`` is on."""
    return raw == "1"


st.title("Curriculum graph")
experiment, rep = report_in_view()
seed_list = seeds(rep)
planned = planned_seeds(rep)
st.caption(f"Status: **{rep['status']}** · edge rule {rep['spec'].get('edges')} · mode {rep['spec'].get('mode')}")
if not planned:
    st.info("No curriculum graph yet: it is planned once the grid is trained and evaluated.")
    st.stop()

wanted = query_value("seed", planned[0], int)
seed = st.selectbox("Seed", planned, index=planned.index(wanted) if wanted in planned else 0, key="graph_seed")
entry = seed_entry(rep, seed)
if rep["spec"].get("mode") == "pooled":
    st.caption("Pooled mode: one graph and path from the seed-averaged rewards serves every seed.")

edges = drawn(edge_table, experiment, seed)
nodes = graph_nodes(rep, seed)
node_labels = list(nodes["combination"])
n_nodes = len(nodes)
low, high = float(edges.weight.min()), float(edges.weight.max())
show_alternatives, show_covering, threshold = st.columns([1, 1, 2])
alternatives = show_alternatives.toggle(
    "Show alternative paths", query_value("alternatives", False, flag), key="graph_alternatives"
)
covering = show_covering.toggle(
    "Only covering edges + paths",
    query_value("covering", n_nodes > 25, flag),
    help="The transitive reduction (Hasse diagram) of the graph: the edges between neighbouring difficulties.",
    key="graph_covering",
)
max_weight = top = high
if high > low:
    # A round step about 1/100 of the range, and ends on its grid, so the right end keeps every edge.
    step = 10.0 ** math.floor(math.log10((high - low) / 100))
    bottom, top = math.floor(low / step) * step, math.ceil(high / step) * step
    max_weight = threshold.slider(
        "Hide edges heavier than W =",
        bottom,
        top,
        min(max(query_value("max_weight", top, float), bottom), top),
        step=step,
        format=f"%.{max(0, -round(math.log10(step)))}f",
        key="graph_max_weight",
        help="Paths drawn are always kept; the edge table below lists the edges drawn.",
    )
every_edge = max_weight >= min(high, top)
set_query(
    seed=seed,
    alternatives=int(alternatives),
    covering=int(covering),
    max_weight=None if every_edge else round(max_weight, 6),
)

view = GraphView(alternatives, covering, None if every_edge else max_weight)
st.iframe(drawn(graph_html, experiment, seed, view), height=graph_height(rep, seed) + 40)


def pick_clicked_node() -> None:
    """A node clicked in the graph becomes the node picker's choice (a callback may set a widget's value)."""
    clicked = st.session_state["graph_node_clicks"].get("node")
    if clicked in node_labels:
        st.session_state[NODE_PICKER] = clicked


node_clicks(key="graph_node_clicks", on_node_change=pick_clicked_node)
st.caption(
    "Easy → hard from left to right: a node's column is the sum of its index vector. Colour: the node's own "
    "evaluation Eval(M_a, a); edge width: W(a→b) = Eval(M_a, a) − Eval(M_a, b) normalised; hover for numbers, "
    "click a node to pick it below."
)
st.caption("A negative weight means the model trained on a scores higher on b than on a itself: b is easier for it.")

st.subheader("A node's agent")
wanted_node = query_value("node", node_labels[0], str)
node_label = st.selectbox(
    "Node",
    node_labels,
    index=node_labels.index(wanted_node) if wanted_node in node_labels else 0,
    key=NODE_PICKER,
)
set_query(node=None if node_label == node_labels[0] else node_label)
spec_obj = ExperimentSpec.parse(rep["spec"])
node = dict(zip(nodes["combination"], nodes["_combo"], strict=True))[node_label]
node_combination = planning.as_dict(spec_obj.names, node)
clip = get_store().video(grid_clip_name(training_key(spec_obj, node_combination, seed)))
if clip:
    st.image(clip, caption=f"seed {seed}'s grid model of ({node_label}), on its own combination")
elif can_edit():
    if st.button("Record its clip", icon=":material/videocam:", key="graph_record"):
        try:
            with st.spinner("Recording a few seconds of the grid model…"):
                record_grid(get_store(), spec_obj, seed, node_combination)
            st.rerun()
        except (VideoUnavailable, StoreError) as err:
            st.caption(f"No clip: {err}")
else:
    st.caption("No clip of this node's agent yet; an editor can record one.")

# The sections below the graph, one tab each, drawn only when open and named in the URL (?graph_section=...): the
# edge table and the transfer matrix (a 256 x 256 heatmap at 256 combinations) were most of a page change.
path_tab, edges_tab, matrix_tab, seeds_tab = st.tabs(
    ["Path", "Edges", "Transfer matrix", "Paths over seeds"], key="graph_section", bind="query-params"
)
if path_tab.open:
    with path_tab:
        phases = phases_table(rep, seed)
        st.markdown(f"**{len(phases)} phases**, total weight **{format_figure(entry['path_cost'])}**:")
        st.dataframe(
            format_columns(phases, PHASE_FORMATS),
            hide_index=True,
            key="phases_table",
            column_config={c: st.column_config.TextColumn(c, alignment="right") for c in PHASE_FORMATS},
            placeholder=MISSING,
        )
        if alternatives:
            st.markdown("The chosen path (rank 0) and the next-best ones, drawn dashed:")
            st.dataframe(alternatives_table(rep, seed), hide_index=True, key="alternatives_table", placeholder=MISSING)

if edges_tab.open:
    with edges_tab:
        listed = shown_edges(edges, view)
        hidden = len(edges) - len(listed)
        st.caption(
            f"{len(listed)} edges drawn"
            + (f" ({hidden} more hidden by the switches above)" if hidden else "")
            + "; click a column header to sort. A negative weight is a transfer for free: b is easier than a for the "
            "model trained on a."
        )
        longest = max((len(label) for label in (*listed.source, *listed.target)), default=0)
        label_width = min(7 * longest + 24, 265)  # all seven columns fit beside each other in a 1400-px window
        st.dataframe(
            format_columns(listed, {"alternative": "count"}),
            hide_index=True,
            key="edge_table",
            column_config={
                "source": st.column_config.TextColumn("source", width=label_width),
                "target": st.column_config.TextColumn("target", width=label_width),
                "weight": st.column_config.NumberColumn("weight", width=75, format="%.1f"),
                "normalised": st.column_config.ProgressColumn("normalised", min_value=0.0, max_value=1.0, width=110),
                "on path": st.column_config.CheckboxColumn("on path", width=70),
                "alternative": st.column_config.TextColumn("alternative", width=85, alignment="right"),
                "covering": st.column_config.CheckboxColumn("covering", width=75),
            },
            placeholder=MISSING,
        )

if matrix_tab.open:
    with matrix_tab:
        matrix_seed = None if rep["spec"].get("mode") == "pooled" else seed
        st.caption(
            "Eval(M_a, b). Rows: the model trained on a; columns: the combination b it is evaluated on; "
            "both easy → hard. Hover a cell for its pair and value; drag to zoom in, double-click to zoom out."
        )
        chart(
            drawn(transfer_matrix_chart, experiment, matrix_seed),
            "transfer_matrix",
            name=f"currigraph-{experiment}-transfer-matrix" + (f"-seed-{seed}" if matrix_seed is not None else ""),
        )

if seeds_tab.open:
    with seeds_tab:
        st.dataframe(
            format_columns(path_counts(rep), {"share": "share"}),
            hide_index=True,
            key="path_counts",
            column_config={"share": st.column_config.TextColumn("share", alignment="right")},
            placeholder=MISSING,
        )
        st.dataframe(seed_paths(rep), hide_index=True, key="seed_paths", placeholder=MISSING)

copy_link()
