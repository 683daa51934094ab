"""The Compare page: several finished experiments side by side, to decide whether a curriculum pays.

View in the URL: ``?experiments=<id>,<id>&against=vs_vanilla|vs_vanilla_design_cost&overlay=1``, and
``compare_section=<tab>``: the comparison and the mean curves are drawn one at a time, the one open.
"""

from __future__ import annotations

import streamlit as st

from dashboard.common import chart, copy_link, get_store, overview, query_value, require_router, set_query
from dashboard.compare_view import (
    AGAINST,
    comparable,
    comparison_rows,
    forest_figure,
    mean_curves_figure,
    overlay_figure,
)
from dashboard.formatting import MISSING
from engine.method.stats import HOW_TO_READ

require_router()

st.title("Compare")
store = get_store()
finished = [e for e in store.experiments() if e["status"] == "done"]
if not finished:
    st.info("No finished experiment yet: compare them once two are done.")
    st.stop()
names = {e["id"]: f"#{e['id']} {e['name']}" for e in finished}
wanted = [int(x) for x in query_value("experiments", "", str).split(",") if x.strip().isdigit()]
default = [i for i in wanted if i in names] or list(names)[:2]
chosen = st.multiselect("Experiments", list(names), default=default, format_func=names.__getitem__, key="compare_pick")
against = st.radio(
    "Against",
    list(AGAINST),
    index=list(AGAINST).index(query_value("against", "vs_vanilla", str))
    if query_value("against", "vs_vanilla", str) in AGAINST
    else 0,
    format_func=AGAINST.get,
    horizontal=True,
    key="compare_against",
)
set_query(experiments=",".join(map(str, chosen)) or None, against=against)
if not chosen:
    st.info("Pick one or more finished experiments.")
    st.stop()

overviews = [overview(i) for i in chosen]
missing = [o for o in overviews if o not in comparable(overviews)]
for o in missing:
    st.warning(f"#{o['id']}'s summary predates the confidence intervals: resume it to recompute the comparison.")
for o in comparable(overviews):
    if o not in comparable(overviews, against):
        st.warning(
            f"#{o['id']} has no {AGAINST[against].removeprefix('vs ')} run (made before the baseline, or without it)."
        )

# Two sections, each drawn only when open and named in the URL (?compare_section=...): the comparison (its table
# and forest plot) opens with the page; the mean curves, a chart of every run, one click away.
rewards_tab, curves_tab = st.tabs(
    ["Rewards and forest plot", "Mean curves"], key="compare_section", bind="query-params"
)
if rewards_tab.open:
    with rewards_tab:
        st.subheader("Rewards on each experiment's target")
        st.dataframe(comparison_rows(overviews, against), hide_index=True, key="compare_table", placeholder=MISSING)
        st.caption(
            HOW_TO_READ.format(n="experiment's")
            + " Rewards are on each environment's own scale: compare gains and I within a row, and signs across rows."
        )
        st.subheader("Forest plot")
        chart(forest_figure(overviews, against), "compare_forest")

if curves_tab.open:
    with curves_tab:
        environments = {o["spec"].get("environment") for o in overviews}
        overlay = st.toggle(
            "On one axis",
            query_value("overlay", False, lambda v: v == "1"),
            key="compare_overlay",
            help="Every experiment's curves overlaid, a colour each (curriculum solid, baseline dashed); "
            "rewards compare this way within one environment only.",
        )
        set_query(overlay=int(overlay) or None)
        if overlay:
            if len(environments) > 1:
                st.caption("These experiments train different environments: their rewards are on different scales.")
            chart(overlay_figure(overviews, against=against), "compare_overlay_chart")
        else:
            chart(mean_curves_figure(overviews, against=against), "compare_curves")
copy_link()
