"""Behind the Curves page: training curves of the three runs over seeds, phase lines and the results table.

Pure builders, no ``st.*`` calls.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.colors import sample_colorscale

from dashboard.formatting import combination_label, rgba
from dashboard.report_data import (
    Combo,
    combo_reader,
    parameter_names,
    seed_entry,
    seed_ordering,
    seeds,
)
from engine import planning
from engine.stats import MIN_SEEDS_FOR_INTERVAL

__all__ = [
    "BANDS",
    "BAND_RESAMPLES",
    "RUN_COLORS",
    "RUN_DASHES",
    "RUN_LABELS",
    "SEED_COLORS",
    "band",
    "curves_figure",
    "ema",
    "eval_spread_figure",
    "grid_curves_figure",
]

RUN_LABELS = {
    "curriculum": "curriculum run",
    "vanilla": "vanilla run (same t)",
    "vanilla_design_cost": "vanilla run (t + design cost)",
}
"""The three training runs of the comparison, by their key in a seed's report entry."""


RUN_COLORS = {"curriculum": "#d62728", "vanilla": "#1f77b4", "vanilla_design_cost": "#7f7f7f"}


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


BAND_RESAMPLES = 2_000
"""Bootstrap resamples of the seeds behind each point of a curve's 95 % CI band (the summary's figures use 10,000)."""
SEED_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#2ca02c", "#ff7f0e", "#393b79")
"""One colour per seed when individual seeds are drawn, repeated past eight."""


def band(
    curves: Sequence[Sequence[Sequence[float]]], smoothing: float = 0.0, points: int = 200, seed: int = 0
) -> pd.DataFrame:
    """Mean over seeds of curves given as [[step, value], ...], only where every curve has data.

    Each curve is smoothed (``ema``) in its own episode order, then linearly interpolated
    onto ``points`` evenly spaced steps from the latest first step to the earliest last
    step, the span every curve covers: seeds end their last episode at different steps,
    and a mean over fewer seeds at the edges would jump. ``n`` is the number of curves
    behind every point. Columns: ``step``, ``mean``, ``std`` (population std, ddof 0),
    ``low`` and ``high`` (the 95 % percentile-bootstrap CI of the mean, resampling the
    curves, ``BAND_RESAMPLES`` times with ``seed``; NaN below 3 curves) and ``n``.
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
    if n >= MIN_SEEDS_FOR_INTERVAL:
        draws = np.random.default_rng(seed).integers(0, n, size=(BAND_RESAMPLES, n))
        means = stack[draws].mean(axis=1)  # (resamples, points)
        low, high = np.percentile(means, [2.5, 97.5], axis=0)
    return pd.DataFrame({"step": grid, "mean": mean, "std": std, "low": low, "high": high, "n": n})


RUN_DASHES = {"curriculum": "solid", "vanilla": "dot", "vanilla_design_cost": "dashdot"}
"""How each run's line is drawn for one seed, when individual seeds have their own colours."""
BANDS = {"ci": "95 % CI of the mean", "std": "± std over seeds"}
"""The bands the Curves page offers, by their name in the URL."""


def curves_figure(
    report: Mapping,
    smoothing: float = 0.0,
    show_seeds: bool = False,
    phase_seed: int | None = None,
    points: int = 200,
    whole_design_cost: bool = False,
    band_kind: str = "ci",
) -> go.Figure:
    """Training reward against env steps for the three runs: the mean over seeds with a band, seeds on request.

    The mean and its band are drawn only over the steps every seed reached (``band``);
    ``band_kind`` ``ci`` draws the 95 % bootstrap CI of the mean (none below 3 seeds),
    ``std`` ± std over seeds, and the legend says which. With ``show_seeds`` each seed has
    a colour of its own and each run a line style. Dashed verticals mark where the
    curriculum's phases begin (``phase_seed``'s, or every seed's), numbered in a lane above
    the plot so that labels never cover the data or each other; hovering a number names
    the phase's combination. The vanilla run charged with the design cost is usually many
    times longer than t, so the x axis first spans the curriculum run; ``whole_design_cost``
    shows all of it.
    """
    if band_kind not in BANDS:
        raise ValueError(f"band_kind: {band_kind!r} is not allowed; it must be one of {', '.join(BANDS)}")
    fig = go.Figure()
    colors = {s: SEED_COLORS[i % len(SEED_COLORS)] for i, s in enumerate(seeds(report))}
    # drawn last-to-first so the curriculum lies on top; legendrank keeps the legend in RUN_LABELS order
    for rank, (kind, label) in reversed(list(enumerate(RUN_LABELS.items()))):
        runs = [(e["seed"], e[kind]) for e in report["seeds"] if e.get(kind)]
        if not runs:
            continue
        color = RUN_COLORS[kind]
        b = band([r["curve"] for _, r in runs], smoothing, points)
        if b.empty:
            continue
        steps = list(b.step)
        upper, lower = (b["high"], b["low"]) if band_kind == "ci" else (b["mean"] + b["std"], b["mean"] - b["std"])
        if not upper.isna().all():
            fig.add_trace(
                go.Scatter(
                    x=steps + steps[::-1],
                    y=list(upper) + list(lower)[::-1],
                    fill="toself",
                    fillcolor=rgba(color, 0.18),
                    line={"width": 0},
                    hoverinfo="skip",
                    legendgroup=kind,
                    legendrank=100 * rank + 1,
                    name=f"{label}: {BANDS[band_kind]}",
                )
            )
        seeds_text = f"{len(runs)} seed{'s' if len(runs) > 1 else ''}"
        no_band = "; no CI below 3 seeds" if upper.isna().all() else ""
        fig.add_trace(
            go.Scatter(
                x=steps,
                y=b["mean"],
                mode="lines",
                line={"color": color, "width": 2.5},
                legendgroup=kind,
                legendrank=100 * rank,
                name=f"{label} (mean of {seeds_text}{no_band})",
                customdata=np.stack([b["low"], b["high"], b["std"], b["n"]], axis=1),
                hovertemplate="step %{x:,.0f}<br>mean %{y:.1f}, 95 % CI [%{customdata[0]:.1f}, %{customdata[1]:.1f}]"
                ", std %{customdata[2]:.1f} (%{customdata[3]} seeds)<extra></extra>",
            )
        )
        if show_seeds:
            for seed, run in runs:
                if not run["curve"]:
                    continue
                fig.add_trace(
                    go.Scatter(
                        x=[p[0] for p in run["curve"]],
                        y=ema([p[1] for p in run["curve"]], smoothing),
                        mode="lines",
                        line={"color": colors[seed], "width": 1.2, "dash": RUN_DASHES[kind]},
                        opacity=0.8,
                        legendgroup=kind,
                        legendrank=100 * rank + 2 + seeds(report).index(seed),
                        name=f"{label}, seed {seed}",
                        hovertemplate=f"seed {seed}, step %{{x:,.0f}}: %{{y:.1f}}<extra>{label}</extra>",
                    )
                )
    t = max((e["curriculum"]["timesteps"] for e in report["seeds"] if e.get("curriculum")), default=None)
    x_range = [0, 1.03 * t] if t and not whole_design_cost else None
    rows = _phase_lane(fig, report, phase_seed, x_range)
    if x_range:
        fig.update_xaxes(range=x_range)
    fig.update_layout(
        xaxis_title="env steps",
        yaxis_title="training reward (episode return)",
        height=520,
        legend={"orientation": "h", "y": -0.18},
        margin={"t": 30 + 22 * rows},
        hovermode="closest",
    )
    return fig


def _phase_lane(fig: go.Figure, report: Mapping, phase_seed: int | None, x_range: list[float] | None) -> int:
    """Dashed lines where phases begin, numbered in rows above the plot; the rows used."""
    names = parameter_names(report)
    entries = report["seeds"] if phase_seed is None else [seed_entry(report, phase_seed)]
    marks = []
    for e in entries:
        run = e.get("curriculum") or {}
        for i, (start, phase) in enumerate(zip(run.get("phase_starts") or [], run.get("phases") or [], strict=False)):
            marks.append((float(start), i + 1, e["seed"], combination_label(names, phase)))
    if not marks:
        return 0
    span = (x_range[1] - x_range[0]) if x_range else max(m[0] for m in marks) or 1.0
    gap = 0.07 * span  # about the width of a label
    last_in_row: list[float] = []
    for step, phase, seed, label in sorted(marks):
        row = next((r for r, x in enumerate(last_in_row) if step - x >= gap), len(last_in_row))
        if row == len(last_in_row):
            last_in_row.append(step)
        last_in_row[row] = step
        fig.add_vline(x=step, line={"color": RUN_COLORS["curriculum"], "dash": "dash", "width": 1})
        text = f"P{phase}" if phase_seed is not None else f"s{seed}·P{phase}"
        fig.add_annotation(
            x=step,
            y=1.0,
            yref="paper",
            yshift=8 + 20 * row,
            text=text,
            showarrow=False,
            font={"size": 10, "color": RUN_COLORS["curriculum"]},
            hovertext=f"seed {seed}, phase {phase} from step {step:,.0f}: {label}",
            xanchor="left",
        )
    return len(last_in_row)


def grid_curves_figure(
    report: Mapping, seed: int | None = None, smoothing: float = 0.0, points: int = 100
) -> go.Figure:
    """The grid's training curves, one line per combination (``seed``'s, or the mean over seeds), coloured by level."""
    names = parameter_names(report)
    entry = seed_entry(report, seed if seed is not None else seeds(report)[0])
    ordering = seed_ordering(report, entry)
    combo = combo_reader(names)
    curves: dict[Combo, list] = {}
    for e in report["seeds"] if seed is None else [entry]:
        for g in e["grid_curves"]:
            curves.setdefault(combo(g["combination"]), []).append(g["curve"])
    levels = {c: sum(planning.index_vector(c, ordering)) for c in curves}
    top = max(levels.values(), default=0) or 1
    fig = go.Figure()
    for c in sorted(curves, key=lambda c: (levels[c], planning.index_vector(c, ordering))):
        b = band(curves[c], smoothing, points)
        if b.empty:
            continue
        fig.add_trace(
            go.Scatter(
                x=b.step,
                y=b["mean"],
                mode="lines",
                line={"color": sample_colorscale("Plasma", [0.85 * levels[c] / top])[0], "width": 1.5},
                name=combination_label(names, c),
            )
        )
    fig.update_layout(
        xaxis_title="env steps",
        yaxis_title="training reward (episode return)",
        height=460,
        margin={"t": 30},
        legend={"title": {"text": "combination (easy → hard)"}},
    )
    return fig


def eval_spread_figure(report: Mapping) -> go.Figure:
    """Every evaluation episode on the target, by seed and run, beside its mean: a box with all its points.

    The means in the tables are of these returns; the spread shows whether a difference in
    means is a few lucky episodes or all of them. The dotted line is the target reward T.
    """
    fig = go.Figure()
    for kind, label in RUN_LABELS.items():
        xs, ys = [], []
        for entry in report["seeds"]:
            run = entry.get(kind)
            if run and run.get("eval_returns"):
                xs += [f"seed {entry['seed']}"] * len(run["eval_returns"])
                ys += list(run["eval_returns"])
        if ys:
            fig.add_trace(
                go.Box(
                    x=xs,
                    y=ys,
                    name=label,
                    marker={"color": RUN_COLORS[kind], "size": 5},
                    boxpoints="all",
                    jitter=0.4,
                    pointpos=0,
                    boxmean=True,
                    hovertemplate="%{x}: %{y:.1f}<extra>" + label + "</extra>",
                )
            )
    target = (report.get("summary") or {}).get("target_reward")
    if target is not None:
        fig.add_hline(y=target, line={"dash": "dot", "color": "#666"}, annotation_text=f"T = {target:g}")
    fig.update_layout(
        boxmode="group",
        height=360,
        yaxis_title="return of one evaluation episode",
        legend={"orientation": "h", "y": -0.2},
        margin={"t": 30},
    )
    return fig
