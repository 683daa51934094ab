"""The Curves page: does the curriculum learn faster than vanilla, and by how much does it end ahead?

View in the URL: ``?experiment=<id>&smooth=<0..0.99>&seeds=1&whole=1&seed=<seed>&grid=1&metric=<SB3 tag>``.
"""

import streamlit as st

from dashboard.access import can_edit
from dashboard.common import chart, copy_link, drawn, get_store, query_value, report_in_view, require_router, set_query
from dashboard.curves_view import (
    BANDS,
    RUN_LABELS,
    curves_figure,
    eval_spread_figure,
    grid_curves_figure,
    untimed_runs,
)
from dashboard.formatting import MISSING, format_columns, plain
from dashboard.live import show_live_curves
from dashboard.report_data import seeds
from dashboard.results_view import (
    PER_SEED_FORMATS,
    comparison_table,
    design_cost_text,
    has_comparison,
    headline,
    how_to_read,
    per_seed_table,
    plan_text,
)
from engine.method.comparison import interval_reasons
from engine.method.stats import no_interval_reason
from engine.training.metrics import RETURN, metric_label, metric_tags
from engine.training.videos import SECONDS, clip_name, record_runs

require_router()

ALL_SEEDS = "all seeds"


def flag(raw: str) -> bool:
    """A switch in the URL: ``1`` is on."""
    return raw == "1"


st.title("Curves")
experiment, rep = report_in_view()
seed_list = seeds(rep)
st.caption(f"Status: **{rep['status']}** · {len(seed_list)} seed(s)")
if not any(e.get("curriculum") for e in rep["seeds"]):
    if get_store().live(experiment):  # the jobs training now, their curves as they grow
        st.subheader("Training now")
        show_live_curves(experiment, key="curves_live")
    else:
        st.info("No curriculum run yet: it starts once the path is planned.")
    st.stop()
if get_store().live(experiment):  # some runs are stored, others train now: theirs grow here as they train
    with st.expander("Training now", expanded=True):
        show_live_curves(experiment, key="curves_live")

pick_smoothing, pick_seeds, pick_phases = st.columns([2, 1, 1])
smoothing = pick_smoothing.slider(
    "EMA smoothing",
    0.0,
    0.99,
    min(max(query_value("smooth", 0.6, float), 0.0), 0.99),
    0.01,
    key="curves_smooth",
    help="TensorBoard's debiased exponential moving average over each seed's episodes, before averaging.",
)
show_seeds = pick_seeds.toggle("Show individual seeds", query_value("seeds", False, flag), key="curves_seeds")
whole = pick_seeds.toggle(
    "Whole t + design cost run",
    query_value("whole", False, flag),
    key="curves_whole",
    help="The x axis first spans the curriculum's steps t; the vanilla run charged with the design cost goes on.",
)
from_target = pick_seeds.toggle(
    "From the target phase",
    query_value("target", False, flag),
    key="curves_target",
    help="Each curriculum run from the step its last phase, the target, began, counted from 0 there, beside "
    "the vanilla runs from their start: how fast an agent that arrives through the curriculum learns the "
    "target, against one that starts on it.",
)
log_y = pick_seeds.toggle(
    "Log scale (y)",
    query_value("log", False, flag),
    key="curves_log",
    help="For a loss, an entropy or a KL: values at or below 0 (most episode returns of pendulum) are not drawn.",
)
wall_clock = pick_seeds.toggle(
    "Wall-clock time (x)",
    query_value("clock", False, flag),
    key="curves_clock",
    help="Each point at the second of training it was reached, as TensorBoard's relative axis: what a phase "
    "switch or a batch costs in time. Runs stored before their updates were timed go at their average pace.",
)
options = [ALL_SEEDS, *seed_list]
wanted = query_value("seed", ALL_SEEDS, int)
phase_seed = pick_phases.selectbox(
    "Phase boundaries of", options, index=options.index(wanted) if wanted in options else 0, key="curves_seed"
)
chosen = None if phase_seed == ALL_SEEDS else phase_seed
# a CI band of the mean only where the coverage benchmark supports one for this many seeds
offered = [b for b in BANDS if b != "ci" or no_interval_reason("mean", len(seed_list)) is None]
wanted_band = query_value("band", offered[0], str)
if len(offered) > 1:
    band_kind = pick_phases.radio(
        "Band",
        offered,
        index=offered.index(wanted_band) if wanted_band in offered else 0,
        format_func=BANDS.get,
        horizontal=True,
        key="curves_band",
    )
else:  # one band on offer: said, not a choice of one
    band_kind = offered[0]
    pick_phases.caption(f"Band: {BANDS[band_kind]}. No CI band: {no_interval_reason('mean', len(seed_list))}.")

tags = metric_tags(
    [e[kind].get("metrics") or [] for e in rep["seeds"] for kind in RUN_LABELS if e.get(kind)]
    + [g.get("metrics") or [] for e in rep["seeds"] for g in e["grid_curves"]]
)
metrics = [RETURN, *tags]
wanted_metric = query_value("metric", RETURN, str)
metric = pick_smoothing.selectbox(
    "Metric",
    metrics,
    index=metrics.index(wanted_metric) if wanted_metric in metrics else 0,
    format_func=metric_label,
    key="curves_metric",
    help="The episode return, or what SB3's logger records at each update (under its own tag), for every run.",
)
if len(metrics) == 1:
    pick_smoothing.caption("This experiment's runs predate the training metrics: resume a new one to record them.")
figure = drawn(
    curves_figure,
    experiment,
    smoothing,
    show_seeds,
    chosen,
    whole_design_cost=whole,
    band_kind=band_kind,
    metric=metric,
    from_target=from_target,
    log_y=log_y,
    wall_clock=wall_clock,
)
chart(figure, "curves_chart", name=f"experiment-{experiment}-{metric.replace('/', '-')}")
st.caption(
    ("Training reward (episode return)" if metric == RETURN else f"{metric_label(metric)}, at every update,")
    + (" against wall-clock seconds of training" if wall_clock else " against env steps")
    + ". Lines: the mean over seeds, each seed smoothed and then "
    f"interpolated onto a common grid of {'seconds' if wall_clock else 'steps'}, drawn only where every seed has "
    f"data; bands: {BANDS[band_kind]}. "
    + (
        "Each run's seconds are its own training's, from its first step (a warm start's grid seconds first); "
        + (
            f"{unmeasured} run(s) stored before their updates were timed are drawn at their average pace. "
            if (unmeasured := untimed_runs(rep))
            else ""
        )
        if wall_clock
        else "Dashed verticals: where a curriculum phase begins; P2 is phase 2 (s1·P2: seed 1's), and hovering it "
        "names the combination. "
    )
    + "The vanilla run charged with the design cost trains t plus the grid and evaluation steps."
    + ("" if "ci" in offered else f" No CI band: {no_interval_reason('mean', len(seed_list))}.")
)

st.subheader("Final evaluation on the target")
if has_comparison(rep):
    summary = rep["summary"]
    st.markdown("\n".join(f"- **{plain(line)}**" for line in headline(rep)))
    st.caption(plain(plan_text(rep)) + f" · target reward T = {summary['target_reward']:g}")
    st.dataframe(comparison_table(rep), key="comparison_table", placeholder=MISSING)
    if reasons := interval_reasons(rep["summary"]):  # the sentence behind each "no CI" cell
        st.caption("No interval: " + "; ".join(reasons) + ".")
    st.caption(how_to_read(rep))
    st.dataframe(
        format_columns(per_seed_table(rep), PER_SEED_FORMATS),
        key="results_table",
        column_config={c: st.column_config.TextColumn(alignment="right") for c in PER_SEED_FORMATS},
        placeholder=MISSING,
    )
    st.caption(
        "Every seed, none left out; I is blank where vanilla reached the target (then it is undefined). The runs are "
        'scored on held-out episodes; "grid on target" is the grid model on the design\'s own evaluation episodes.'
    )
    st.caption(design_cost_text(rep))
    chart(eval_spread_figure(rep), "eval_spread_chart", name=f"experiment-{experiment}-evaluations")
    st.caption(
        "Every evaluation episode behind those means, by seed and run (a dot each; the box spans them, its "
        "dashed line is their mean, the dotted line is T): a gain that rests on a few lucky episodes shows here."
    )
elif rep.get("summary"):
    st.info("This experiment's summary predates the confidence intervals: resume it to recompute the comparison.")
else:
    st.info("The comparison is not done yet.")
    if get_store().live(experiment):  # the vanilla runs (or the rest of the curriculum runs) training now
        st.subheader("Training now")
        show_live_curves(experiment, key="curves_live")

st.subheader("What the agents do")
clip_seed = chosen if chosen is not None else seed_list[0]
clips = {kind: get_store().video(clip_name(experiment, clip_seed, kind)) for kind in RUN_LABELS}
if any(clips.values()):
    for column, (kind, label) in zip(st.columns(len(RUN_LABELS)), RUN_LABELS.items(), strict=True):
        if clips[kind]:
            column.image(clips[kind], caption=label)
        else:
            column.caption(f"{label}: no clip")
    st.caption(
        f"Seed {clip_seed}'s agents on the target: {SECONDS} s from evaluation seed "
        f"{rep['spec']['evaluation']['seed']}, deterministic actions (pick another seed above, under phase boundaries)."
    )
elif rep["status"] == "done" and can_edit():
    if st.button(f"Record seed {clip_seed}'s clips", icon=":material/videocam:", key="curves_record"):
        with st.spinner("Recording a few seconds of each run's agent…"):
            st.session_state["curves_clip_notes"] = record_runs(get_store(), experiment, [clip_seed])
        st.rerun()
elif rep["status"] == "done":  # a viewer: say who can
    st.caption("No clips yet: an editor can record them here (this dashboard is read-only for viewers).")
else:
    st.caption("No clips yet: they can be recorded once the run is done, or by a spec with `videos: true`.")
for note in st.session_state.get("curves_clip_notes", []) + (rep.get("summary") or {}).get("video_notes", []):
    st.caption(f"No clip for {note}")

show_grid = st.toggle("Show the grid's training curves", query_value("grid", False, flag), key="curves_grid")
if show_grid:
    chart(
        grid_curves_figure(rep, chosen, smoothing, metric=metric),
        "grid_curves_chart",
        name=f"experiment-{experiment}-grid-curves",
    )
    st.caption("One line per combination (" + ("the mean over seeds" if chosen is None else f"seed {chosen}") + ").")
set_query(
    smooth=round(smoothing, 2),
    seeds=int(show_seeds),
    whole=int(whole),
    target=int(from_target),
    log=int(log_y),
    clock=int(wall_clock),
    seed=chosen,
    grid=int(show_grid),
    band=band_kind,
    metric=None if metric == RETURN else metric,
)

copy_link()
