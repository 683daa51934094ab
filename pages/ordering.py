"""The Ordering page: which values of each parameter are easy, which are hard, and which parameters matter.

View in the URL: ``?experiment=<id>&x=<parameter>&y=<parameter>&seed=<seed>&at_<parameter>=<value>``, and
``ordering_section=<tab>``: the page's three sections are drawn one at a time, the one open.
"""

import streamlit as st

from dashboard.common import chart, copy_link, query_value, report_in_view, require_router, set_query
from dashboard.formatting import MISSING, format_figure, format_number
from dashboard.ordering_view import (
    effect_sizes,
    effect_sizes_figure,
    marginal_means_figure,
    marginal_means_table,
    ordering_disagreements,
    reward_grid,
    reward_heatmap,
)
from dashboard.report_data import mean_ordering, parameter_names, seeds

require_router()

MEAN = "mean over seeds"
AVERAGE = "average"

st.title("Ordering")
experiment, rep = report_in_view()
names = parameter_names(rep)
table = marginal_means_table(rep)
st.caption(f"Status: **{rep['status']}** · {len(rep['seeds'])} seed(s) · parameters: {', '.join(names)}")
if table.empty:
    st.info("No marginal means yet: they appear once a seed's grid trainings are all done.")
    st.stop()

effects = effect_sizes(rep)
reward = st.column_config.NumberColumn(format="%.1f")
# what the ordering cannot be trusted on stays above the sections, whichever is open
for _, noisy in effects[effects["within noise"]].iterrows():
    st.warning(
        f"**{noisy.parameter}**'s ordering is within noise: its effect size {format_figure(noisy['effect size'])} is "
        f"smaller than its spread over seeds ({format_figure(noisy['noise'])}), so another draw of seeds could "
        "order it otherwise."
    )
top = effects.iloc[0]
for _, weak in effects[effects.relative < 0.1].iterrows():
    st.warning(
        f"**{weak.parameter}** hardly matters: its effect size {format_figure(weak['effect size'])} is "
        f"{weak.relative:.0%} of {top.parameter}'s {format_figure(top['effect size'])}."
    )

# One section at a time, drawn only when open and named in the URL (?ordering_section=...): at 256 combinations
# the three charts and two tables mounted on every visit.
means_tab, effects_tab, heat_tab = st.tabs(
    ["Marginal means", "Effect sizes", "Over two parameters"],
    key="ordering_section",
    bind="query-params",
)
if means_tab.open:
    with means_tab:
        st.caption(
            "Easy → hard. For each parameter value, the mean training reward over every combination with that value; "
            "error bars are ± std over seeds. Values are ordered by their mean over seeds, highest (easiest) first."
        )
        chart(marginal_means_figure(rep), "marginal_means_chart", name=f"experiment-{experiment}-marginal-means")
        for name, by_seed in ordering_disagreements(rep).items():
            orders = "; ".join(f"seed {s}: {', '.join(map(format_number, o))}" for s, o in by_seed.items())
            st.warning(f"The seeds order **{name}** differently ({orders}); the chart uses the mean over seeds.")
        st.dataframe(
            table,
            hide_index=True,
            key="marginal_means_table",
            column_config={c: reward for c in table.columns if c in ("mean", "std") or c.startswith("seed ")},
            placeholder=MISSING,
        )

if effects_tab.open:
    with effects_tab:
        left, right = st.columns([3, 2])
        chart(effect_sizes_figure(rep), "effect_sizes_chart", left, name=f"experiment-{experiment}-effect-sizes")
        right.dataframe(
            effects,
            hide_index=True,
            key="effect_sizes_table",
            column_config={
                "relative": st.column_config.ProgressColumn("relative", min_value=0.0, max_value=1.0),
                "effect size": reward,
                "std": reward,
                "noise": reward,
            },
            placeholder=MISSING,
        )
        right.caption(
            "Effect size: max − min of the parameter's marginal means (never below 0, nor its bar); std is over each "
            "seed's own spread; noise is the largest std over seeds of one of its values' means."
        )

if heat_tab.open:
    with heat_tab:
        if len(names) < 2:
            st.info("With one parameter, the marginal means are the whole grid.")
        else:
            pick_x, pick_y, pick_seed = st.columns(3)
            wanted_x = query_value("x", names[0], str)
            x = pick_x.selectbox("x axis", names, index=names.index(wanted_x) if wanted_x in names else 0, key="heat_x")
            others = [n for n in names if n != x]
            wanted_y = query_value("y", others[0], str)
            y = pick_y.selectbox(
                "y axis", others, index=others.index(wanted_y) if wanted_y in others else 0, key="heat_y"
            )
            seed_options = [MEAN, *seeds(rep)]
            wanted_seed = query_value("seed", MEAN, int)
            seed = pick_seed.selectbox(
                "Seed",
                seed_options,
                index=seed_options.index(wanted_seed) if wanted_seed in seed_options else 0,
                key="heat_seed",
            )
            rest = [n for n in names if n not in (x, y)]
            fixed: dict[str, float] = {}
            if rest:
                ordering = mean_ordering(rep)
                for column, name in zip(st.columns(len(rest)), rest, strict=True):
                    options = [AVERAGE, *ordering[name]]
                    wanted = query_value(f"at_{name}", AVERAGE, float)
                    chosen = column.selectbox(
                        f"{name} at",
                        options,
                        index=options.index(wanted) if wanted in options else 0,
                        format_func=lambda v: v if v == AVERAGE else format_number(v),
                        key=f"heat_at_{name}",
                    )
                    if chosen != AVERAGE:
                        fixed[name] = chosen
            averaged = [n for n in rest if n not in fixed]
            held = ", ".join(f"{n} = {format_number(v)}" for n, v in fixed.items())
            st.caption(
                " · ".join(
                    part
                    for part in (
                        f"held fixed: {held}" if held else "",
                        f"averaged over: {', '.join(averaged)}" if averaged else "",
                        "averaged over seeds" if seed == MEAN else f"seed {seed}",
                    )
                    if part
                )
            )
            grid = reward_grid(rep, x, y, fixed, None if seed == MEAN else seed)
            chart(reward_heatmap(grid), "reward_heatmap", name=f"experiment-{experiment}-training-rewards")
            set_query(x=x, y=y, seed=None if seed == MEAN else seed, **{f"at_{n}": fixed.get(n) for n in names})

if not heat_tab.open:  # the seed in view still goes with the sidebar to the next page while the heatmap is closed
    carried = query_value("seed", MEAN, int)
    if carried in seeds(rep):
        set_query(seed=carried)

copy_link()
