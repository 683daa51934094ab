"""Behind the Curves page: training curves of the three runs over seeds, phase lines and the results table.

Pure builders, no ``st.*`` calls; the charts are plotly figures (``dashboard.plots``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from dashboard.formatting import PLASMA, combination_label, sample_colors
from dashboard.plots import RUN_STYLE, fade, figure, plain_list, shade, text
from dashboard.report_data import (
    Combo,
    combo_reader,
    parameter_names,
    seed_entry,
    seed_ordering,
    seeds,
)
from engine.method import planning
from engine.method.stats import mean_interval, no_interval_reason
from engine.training.metrics import ELAPSED, RETURN, metric_label, metric_series

__all__ = [
    "BANDS",
    "LABEL_GAP",
    "RUN_COLORS",
    "RUN_LABELS",
    "SECONDS_AXIS",
    "band",
    "band_tail",
    "clock",
    "curves_figure",
    "ema",
    "eval_spread_figure",
    "grid_curves_figure",
    "on_clock",
    "phase_lane",
    "untimed_runs",
]

RUN_KINDS = ("curriculum", "vanilla", "vanilla_design_cost", "domain_randomization")
"""The training runs of the comparison, by their key in a seed's report entry (domain randomization where
the experiment trained it)."""
RUN_LABELS = {kind: RUN_STYLE[kind]["label"] for kind in RUN_KINDS}
"""Each run's name on every page."""
RUN_COLORS = {kind: RUN_STYLE[kind]["color"] for kind in RUN_KINDS}
"""Each run's colour on every chart (``dashboard.plots.RUN_STYLE``)."""


def ema(values: Sequence[float], smoothing: float) -> np.ndarray:
    """TensorBoard's debiased exponential moving average; ``smoothing`` 0 returns the values.

    >>> ema([0.0, 10.0], 0.5).tolist()
    [0.0, 6.666666666666667]
    """
    if not 0 <= smoothing < 1:
        raise ValueError(f"smoothing: {smoothing} is not allowed; it must be in [0, 1)")
    out, last = np.empty(len(values)), 0.0
    for i, v in enumerate(values):
        last = smoothing * last + (1 - smoothing) * v
        out[i] = last / (1 - smoothing ** (i + 1))
    return out


def band(curves: Sequence[Sequence[Sequence[float]]], smoothing: float = 0.0, points: int = 200) -> pd.DataFrame:
    """Mean over seeds of curves given as [[step, value], ...], only where every curve has data.

    Each curve is smoothed (``ema``) in its own episode order, then linearly interpolated
    onto ``points`` evenly spaced steps from the latest first step to the earliest last
    step, the span every curve covers: seeds end their last episode at different steps,
    and a mean over fewer seeds at the edges would jump. ``n`` is the number of curves
    behind every point. Columns: ``step``, ``mean``, ``std`` (population std, ddof 0),
    ``low`` and ``high`` (the Student-t 95 % interval of the mean, ``stats.mean_interval``;
    NaN wherever ``stats.no_interval_reason("mean", n)`` gives a reason: its coverage is not shown) and ``n``.
    """
    columns = ["step", "mean", "std", "low", "high", "n"]
    curves = [c for c in curves if len(c)]
    if not curves:
        return pd.DataFrame(columns=columns)
    first = max(c[0][0] for c in curves)
    last = min(c[-1][0] for c in curves)
    if last < first:
        return pd.DataFrame(columns=columns)
    grid = np.linspace(first, last, points if last > first else 1)
    stack = np.array([np.interp(grid, [p[0] for p in c], ema([p[1] for p in c], smoothing)) for c in curves])
    n = len(curves)
    mean, std = stack.mean(axis=0), stack.std(axis=0)
    low = high = np.full(len(grid), np.nan)
    if no_interval_reason("mean", n) is None:
        low, high = mean_interval(stack, axis=0)
    return pd.DataFrame({"step": grid, "mean": mean, "std": std, "low": low, "high": high, "n": n})


def band_tail(curves: Sequence[Sequence[Sequence[float]]], smoothing: float = 0.0, points: int = 60) -> pd.DataFrame:
    """The mean of the curves that go on past the steps every curve covers, where ``band`` stops.

    Seeds of one experiment can train for different t (their paths differ in length), so
    ``band`` ends at the shortest seed's last step, and the longer seeds' last phase, the
    one a curriculum user cares about, would go undrawn. This is the mean, at each of
    ``points`` steps after that, of the curves that still have data there, and ``n``, how
    many. Columns ``step``, ``mean``, ``n``; empty when every curve ends at the same step.
    """
    curves = [c for c in curves if len(c)]
    if len(curves) < 2:
        return pd.DataFrame(columns=["step", "mean", "n"])
    common_end = min(c[-1][0] for c in curves)
    end = max(c[-1][0] for c in curves)
    if end <= common_end:
        return pd.DataFrame(columns=["step", "mean", "n"])
    grid = np.linspace(common_end, end, points)[1:]
    smoothed = [(np.array([p[0] for p in c]), ema([p[1] for p in c], smoothing)) for c in curves]
    rows = []
    for step in grid:
        values = [np.interp(step, xs, ys) for xs, ys in smoothed if xs[0] <= step <= xs[-1]]
        if values:
            rows.append({"step": float(step), "mean": float(np.mean(values)), "n": len(values)})
    return pd.DataFrame(rows, columns=["step", "mean", "n"])


BANDS = {"ci": "95 % CI of the mean", "std": "± std over seeds"}
"""The bands the Curves page offers, by their name in the URL."""
LABEL_GAP = 0.07
"""The least distance, as a share of the x axis, between two phase labels in one row: about a label's width."""
ROW_PX = 16
"""The height of one row of phase labels above the plot, in pixels."""
STEPS = "env steps"
SECONDS_AXIS = "wall-clock seconds of training"


def clock(run: Mapping) -> tuple[list[float], list[float], bool] | None:
    """A run's steps and the wall-clock seconds of training at them, and whether they were measured.

    Measured: each update's ``time/time_elapsed`` (its metric rows), counted on where a new training's
    count starts again (a warm start's run after its grid model's rows). A run stored before that tag
    goes at its own average pace, its ``seconds`` over its ``timesteps`` (not measured). None: neither.

    >>> clock({"metrics": [{"step": 100, "time/time_elapsed": 2.0}, {"step": 200, "time/time_elapsed": 3.0},
    ...                     {"step": 300, "time/time_elapsed": 0.5}]})
    ([0.0, 100, 200, 300], [0.0, 2.0, 3.0, 3.5], True)
    >>> clock({"timesteps": 400, "seconds": 8.0})
    ([0.0, 400.0], [0.0, 8.0], False)
    """
    rows = [(m["step"], m[ELAPSED]) for m in run.get("metrics") or [] if ELAPSED in m]
    if rows:
        steps, seconds, carried, last = [0.0], [0.0], 0.0, 0.0
        for step, elapsed in rows:
            if elapsed < last:  # a new training's count: it goes on from the one before
                carried += last
            last = elapsed
            steps.append(step)
            seconds.append(carried + elapsed)
        return steps, seconds, True
    if run.get("seconds") and run.get("timesteps"):
        return [0.0, float(run["timesteps"])], [0.0, float(run["seconds"])], False
    return None


def untimed_runs(report: Mapping) -> int:
    """How many of the report's runs have no timed updates: ``clock`` draws them at their average pace."""
    runs = [e[kind] for e in report["seeds"] for kind in RUN_KINDS if e.get(kind)]
    return sum(1 for r in runs if (c := clock(r)) is not None and not c[2])


def on_clock(run: Mapping, curve: Sequence[Sequence[float]], from_target: bool = False) -> list[list[float]]:
    """``curve``'s points at the wall-clock second of training they were reached (``clock``); with
    ``from_target``, only the target phase's, counted from the second it began (as ``on_target``)."""
    timed = clock(run)
    if timed is None or not curve:
        return []
    steps, seconds, _ = timed
    if from_target:
        start = (run.get("phase_starts") or [0])[-1]
        began = float(np.interp(start, steps, seconds))
        return [[float(np.interp(p[0], steps, seconds)) - began, p[1]] for p in curve if p[0] > start]
    return [[float(np.interp(p[0], steps, seconds)), p[1]] for p in curve]


def _seeds_word(n: int) -> str:
    return f"{n} seed{'s' if n != 1 else ''}"


def _y_span(traces: list[dict], x_max: float, pad: float = 0.05) -> list[float] | None:
    """The y range of every trace's points at x ≤ ``x_max`` (bands included), padded by ``pad`` of it; None if none."""
    ys = [
        float(y)
        for t in traces
        for x, y in zip(t.get("x") or [], t.get("y") or [], strict=False)
        if x is not None and y is not None and float(x) <= x_max and math.isfinite(float(y))
    ]
    if not ys:
        return None
    low, high = min(ys), max(ys)
    margin = pad * (high - low) or max(abs(high) * pad, 1.0)
    return [low - margin, high + margin]


def curves_figure(
    report: Mapping,
    smoothing: float = 0.0,
    show_seeds: bool = False,
    phase_seed: int | None = None,
    points: int = 200,
    whole_design_cost: bool = False,
    band_kind: str = "std",
    metric: str = RETURN,
    from_target: bool = False,
    log_y: bool = False,
    wall_clock: bool = False,
) -> dict:
    """Training reward (or another training ``metric``, by SB3 tag) against env steps for the three runs: the
    mean over seeds with a band, seeds on request.

    ``from_target`` is the target phase view: each curriculum run from the step its last phase (the
    target) began, counted from 0 there, beside the other runs from their own start, which train on
    the target from step 0. It asks how fast an agent that arrives through the curriculum learns the
    target, against one that starts there. Phase boundaries are not drawn in it. ``log_y`` draws the y axis
    on a log scale (TensorBoard's toggle, for a loss or an entropy; points at or below 0 are not drawn).
    ``wall_clock`` puts each run's points at the second of training they were reached (``on_clock``), as
    TensorBoard's relative axis does: a curriculum pays its phase switches and a batched run its batch there.

    The mean and its band are drawn over the steps every seed reached (``band``); where some
    seeds train longer (their paths have more phases), the mean of those that go on is drawn on,
    dotted, with their count in its name and hover (``band_tail``). ``band_kind`` ``ci`` draws
    the Student-t 95 % interval of the mean (where the coverage benchmark supports one), ``std``
    ± std over seeds, and the legend says which. With ``show_seeds`` every seed's own curve is
    drawn too, thin, in its run's colour (hover names the seed). Dashed verticals mark where
    the curriculum's phases begin (``phase_seed``'s, or every seed's), numbered in rows above
    the plot so that labels never cover the data or each other; hovering a number names the
    phase's combination. The vanilla run charged with the design cost is usually many times
    longer than t, so the x axis first spans the curriculum run; ``whole_design_cost`` shows
    all of it (drag to zoom, double-click to reset, either way).
    """
    if band_kind not in BANDS:
        raise ValueError(f"band_kind: {band_kind!r} is not allowed; it must be one of {', '.join(BANDS)}")
    at = "%{x:,.1f} s" if wall_clock else "step %{x:,.0f}"
    yfmt = ".1f" if metric == RETURN else ".4g"  # a return as every reward is written; a loss needs its digits
    short = "reward" if metric == RETURN else metric
    t = max((e["curriculum"]["timesteps"] for e in report["seeds"] if e.get("curriculum")), default=None)
    x_range = [0, 1.03 * t] if t and not whole_design_cost and not wall_clock else None
    label_of = {kind: RUN_STYLE[kind]["label"] for kind in RUN_KINDS}
    if from_target:
        label_of["curriculum"] = f"{label_of['curriculum']}, on the target from its last phase"
    traces: list[dict] = []
    no_band = False
    # drawn last-to-first, so that the curriculum lies on top
    for kind in reversed(RUN_KINDS):
        style = RUN_STYLE[kind]
        runs = [(e["seed"], e[kind]) for e in report["seeds"] if e.get(kind)]
        curves = [metric_series(r, metric) for _, r in runs]
        if wall_clock:  # each point at its second of training; the target phase's from its own start
            curves = [
                on_clock(r, curve, from_target and kind == "curriculum")
                for (_, r), curve in zip(runs, curves, strict=True)
            ]
        elif from_target and kind == "curriculum":  # the target phase's own steps, from 0
            curves = [on_target(r, curve) for (_, r), curve in zip(runs, curves, strict=True)]
        style = {**style, "label": label_of[kind]}
        b = band(curves, smoothing, points) if runs else pd.DataFrame()
        if b.empty:
            continue
        upper, lower = (b["high"], b["low"]) if band_kind == "ci" else (b["mean"] + b["std"], b["mean"] - b["std"])
        has_band = not upper.isna().all()
        no_band |= not has_band
        group = kind
        if has_band:
            traces += shade(b.step, upper, lower, style["color"], legendgroup=group, name=f"{style['label']} band")
        has_ci = not b["low"].isna().all()
        interval = "95 % CI %{customdata[0]:.4g} … %{customdata[1]:.4g}<br>" if has_ci else ""
        mean = _line(b.step, b["mean"], group, width=2.5, color=style["color"])
        mean |= {
            "name": f"{style['label']} (mean of {_seeds_word(len(runs))})",
            "showlegend": True,
            "customdata": [plain_list(row) for row in zip(b["low"], b["high"], b["std"], b["n"], strict=True)],
            "hovertemplate": f"<b>{style['label']}</b><br>{at}<br>mean {short} %{{y:{yfmt}}}<br>{interval}"
            "std %{customdata[2]:.3g} · %{customdata[3]} seeds<extra></extra>",
        }
        traces.append(mean)
        tail = band_tail(curves, smoothing)
        if not tail.empty:
            traces.append(
                _line(tail.step, tail["mean"], group, width=2, color=style["color"])
                | {
                    "name": f"{style['label']}: mean of the seeds that train on (fewer than {len(runs)})",
                    "showlegend": True,
                    "line": {"color": style["color"], "width": 2, "dash": "dot"},
                    "customdata": plain_list(tail.n),
                    "hovertemplate": f"<b>{style['label']}</b><br>{at}<br>mean {short} %{{y:{yfmt}}}"
                    f"<br>%{{customdata}} of {len(runs)} seeds still training<extra></extra>",
                }
            )
        if show_seeds:
            for i, ((seed, _), curve) in enumerate(zip(runs, curves, strict=True)):
                if not curve:
                    continue
                traces.append(
                    _line([p[0] for p in curve], ema([p[1] for p in curve], smoothing), f"{kind} seeds", width=1)
                    | {
                        "name": f"{style['label']}, one line per seed",
                        "showlegend": i == 0,
                        "opacity": 0.55,
                        "line": {"color": style["color"], "width": 1, "dash": style["dash"]},
                        "hovertemplate": f"{style['label']}<br>seed {seed}<br>{at}<br>"
                        f"{short} %{{y:{yfmt}}}<extra></extra>",
                    }
                )
    lane = [] if from_target or wall_clock else phase_lane(report, phase_seed, x_range)
    rows = 1 + max((m["row"] for m in lane), default=-1)
    legend_title = f"mean over seeds; band: {BANDS[band_kind]}" + ("; no CI of a mean (see below)" if no_band else "")
    x_axis: dict = {"title": {"text": SECONDS_AXIS if wall_clock else STEPS}, "rangemode": "tozero"}
    y_axis: dict = {"title": {"text": metric_label(metric)}}
    if log_y:
        y_axis["type"] = "log"
    if x_range:
        x_axis["range"] = x_range
        shown = None if log_y else _y_span(traces, x_range[1])  # a log axis takes its own range
        if shown is not None:  # scaled by what is in view, not by the hidden tail
            y_axis["range"] = shown
    return figure(
        traces,
        480,
        xaxis=x_axis,
        yaxis=y_axis,
        hovermode="closest",
        legend={
            "orientation": "h",
            "y": -0.24,
            "yanchor": "top",
            "traceorder": "reversed",
            "title": {"text": legend_title, "side": "top"},
        },
        margin={"l": 10, "r": 10, "t": 24 + ROW_PX * rows, "b": 10},
        shapes=_lane_shapes(lane),
        annotations=_lane_labels(lane),
    )


def on_target(run: Mapping, curve: Sequence[Sequence[float]]) -> list[list[float]]:
    """A curriculum run's points from the step its last phase (the target's) began, their steps counted from
    there: the target phase as if it were a run of its own.

    >>> on_target({"phase_starts": [0, 300, 700]}, [[100, -9.0], [650, -5.0], [800, -3.0], [900, -2.0]])
    [[100, -3.0], [200, -2.0]]
    """
    starts = run.get("phase_starts") or [0]
    start = starts[-1]
    return [[p[0] - start, p[1]] for p in curve if p[0] > start]


def _line(
    x: Sequence[float],
    y: Sequence[float],
    group: str,
    *,
    width: float,
    color: str | None = None,
    name: str = "",
) -> dict:
    """One line trace of a legend group (not in the legend unless the caller says so)."""
    return {
        "type": "scatter",
        "mode": "lines",
        "x": plain_list(x),
        "y": plain_list(y),
        "legendgroup": group,
        "showlegend": False,
        "name": name,
        "line": {"width": width, **({"color": color} if color else {})},
    }


def phase_lane(report: Mapping, phase_seed: int | None, x_domain: Sequence[float] | None) -> list[dict]:
    """Where phases begin (``phase_seed``'s, or every seed's), each with its label and row above the plot.

    Labels are laid left to right into the first row where the previous label is at least
    ``LABEL_GAP`` of the x axis away, so no two in a row overlap. Each mark: ``step``,
    ``text`` (``P2``, or ``s1·P2`` for every seed's), ``hover`` (the seed, the phase, its start
    and its combination) and ``row`` (0 nearest the plot).
    """
    names = parameter_names(report)
    entries = report["seeds"] if phase_seed is None else [seed_entry(report, phase_seed)]
    marks = []
    for e in entries:
        run = e.get("curriculum") or {}
        for i, (start, phase) in enumerate(zip(run.get("phase_starts") or [], run.get("phases") or [], strict=False)):
            marks.append((float(start), i + 1, e["seed"], text(combination_label(names, phase, escape=False))))
    if not marks:
        return []
    span = (x_domain[1] - x_domain[0]) if x_domain else max(m[0] for m in marks) or 1.0
    last_in_row: list[float] = []
    out = []
    for step, phase, seed, label in sorted(marks):
        row = next((r for r, at in enumerate(last_in_row) if step - at >= LABEL_GAP * span), len(last_in_row))
        if row == len(last_in_row):
            last_in_row.append(step)
        last_in_row[row] = step
        out.append(
            {
                "step": step,
                "text": f"P{phase}" if phase_seed is not None else f"s{seed}·P{phase}",
                "hover": f"seed {seed}, phase {phase} from step {step:,.0f}: {label}",
                "row": row,
            }
        )
    return out


def _lane_shapes(lane: Sequence[Mapping]) -> list[dict]:
    """A dashed vertical line across the plot where each phase begins."""
    red = RUN_COLORS["curriculum"]
    return [
        {
            "type": "line",
            "xref": "x",
            "yref": "paper",
            "x0": m["step"],
            "x1": m["step"],
            "y0": 0,
            "y1": 1,
            "line": {"color": red, "width": 1, "dash": "dash"},
            "opacity": 0.7,
        }
        for m in lane
    ]


def _lane_labels(lane: Sequence[Mapping]) -> list[dict]:
    """Each phase's number just above the plot, its row ``ROW_PX`` higher per row; hovering it names the phase."""
    red = RUN_COLORS["curriculum"]
    return [
        {
            "x": m["step"],
            "xref": "x",
            "y": 1,
            "yref": "paper",
            "yshift": 2 + ROW_PX * m["row"],
            "text": m["text"],
            "hovertext": m["hover"],
            "showarrow": False,
            "xanchor": "left",
            "yanchor": "bottom",
            "font": {"size": 10, "color": red},
        }
        for m in lane
    ]


def grid_curves_figure(
    report: Mapping, seed: int | None = None, smoothing: float = 0.0, points: int = 100, metric: str = RETURN
) -> dict:
    """The grid's training curves (or another training ``metric``), one line per combination (``seed``'s, or the
    mean over seeds), easy to hard.

    Combinations are sorted by their level (the sum of their values' ranks in the ordering),
    and each has a colour of its own along the plasma scale, dark for the easiest; the title
    says which seed is drawn.
    """
    names = parameter_names(report)
    entry = seed_entry(report, seed if seed is not None else seeds(report)[0])
    ordering = seed_ordering(report, entry)
    combo = combo_reader(names)
    curves: dict[Combo, list] = {}
    for e in report["seeds"] if seed is None else [entry]:
        for g in e["grid_curves"]:
            curves.setdefault(combo(g["combination"]), []).append(metric_series(g, metric))
    levels = {c: sum(planning.index_vector(c, ordering)) for c in curves}
    shown = [c for c in sorted(curves, key=lambda c: (levels[c], planning.index_vector(c, ordering)))]
    bands = {c: band(curves[c], smoothing, points) for c in shown}
    shown = [c for c in shown if not bands[c].empty]
    colors = sample_colors(PLASMA, [0.88 * i / max(1, len(shown) - 1) for i in range(len(shown))])
    traces = []
    for c, color in zip(shown, colors, strict=True):
        b = bands[c]
        name = text(combination_label(names, c, escape=False))
        traces.append(
            _line(b.step, b["mean"], name, width=1.5, color=color)
            | {
                "name": name,
                "showlegend": True,
                "hovertemplate": f"{name} (level {levels[c]})<br>step %{{x:,.0f}}<br>%{{y:.4g}}<extra></extra>",
            }
        )
    which = f"seed {seed}" if seed is not None else f"mean over {_seeds_word(len(report['seeds']))}"
    return figure(
        traces,
        460,
        title={"text": f"Grid trainings, {which}", "font": {"size": 14}, "x": 0, "xanchor": "left"},
        xaxis={"title": {"text": STEPS}},
        yaxis={"title": {"text": metric_label(metric)}},
        legend={"title": {"text": "combination (easy → hard)"}, "font": {"size": 11}},
    )


def eval_spread_figure(report: Mapping) -> dict:
    """Every evaluation episode on the target, by seed and run, beside its mean: a box with all its points.

    The means in the tables are of these returns; the spread shows whether a difference in
    means is a few lucky episodes or all of them. The dashed line in a box is its mean; the
    dotted line is the target reward T.
    """
    order = [f"seed {s}" for s in seeds(report)]  # the report's order: text would put seed 10 before seed 2
    traces = []
    for kind in RUN_KINDS:
        style = RUN_STYLE[kind]
        xs, ys = [], []
        for entry in report["seeds"]:
            for r in (entry.get(kind) or {}).get("eval_returns") or []:
                xs.append(f"seed {entry['seed']}")
                ys.append(float(r))
        if not ys:
            continue
        traces.append(
            {
                "type": "box",
                "name": style["label"],
                "x": xs,
                "y": ys,
                "offsetgroup": kind,
                "legendgroup": kind,
                "boxpoints": "all",
                "jitter": 0.35,
                "pointpos": 0,
                "boxmean": True,
                "marker": {"color": style["color"], "size": 5, "opacity": 0.75},
                "line": {"color": style["color"], "width": 1.2},
                "fillcolor": fade(style["color"], 0.15),
                "hovertemplate": f"{style['label']}<br>%{{x}}<br>return %{{y:.1f}}<extra></extra>",
            }
        )
    target = (report.get("summary") or {}).get("target_reward")
    shapes, notes = [], []
    if target is not None:
        shapes.append(
            {
                "type": "line",
                "xref": "paper",
                "yref": "y",
                "x0": 0,
                "x1": 1,
                "y0": target,
                "y1": target,
                "line": {"color": "#666", "width": 1, "dash": "dot"},
            }
        )
        notes.append(
            {
                "x": 1,
                "xref": "paper",
                "y": target,
                "yref": "y",
                "text": f"T = {target:g}",
                "showarrow": False,
                "xanchor": "right",
                "yanchor": "bottom",
                "font": {"size": 11, "color": "#666"},
            }
        )
    return figure(
        traces,
        360,
        boxmode="group",
        xaxis={"categoryorder": "array", "categoryarray": order, "type": "category"},
        yaxis={"title": {"text": "return of one evaluation episode"}},
        legend={"orientation": "h", "y": -0.12, "yanchor": "top"},
        shapes=shapes,
        annotations=notes,
    )
