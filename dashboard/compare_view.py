"""Behind the Compare page: several finished experiments side by side, with their confidence intervals.

Each experiment is an ``engine.results.experiment_overview`` (its summary and its runs),
so that comparing large grids stays fast. Every figure comes from the stored summaries;
nothing here recomputes them. Pure builders, no ``st.*`` calls.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping, Sequence

import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dashboard.curves_view import RUN_COLORS, RUN_LABELS, band
from dashboard.formatting import rgba
from dashboard.results_view import AGAINST, FIGURES, has_comparison
from engine.keys import environment_label
from engine.stats import format_estimate

__all__ = ["AGAINST", "add_forest_panel", "comparable", "comparison_rows", "forest_figure", "mean_curves_figure"]


def comparable(overviews: Sequence[Mapping]) -> list[Mapping]:
    """The experiments whose summary holds the paired comparison, in the order given."""
    return [o for o in overviews if has_comparison(o)]


def _title(overview: Mapping) -> str:
    return f"#{overview['id']} {overview['name']}"


def comparison_rows(overviews: Sequence[Mapping], against: str = "vs_vanilla") -> pd.DataFrame:
    """One row per experiment: environment, seeds, target reward, and every figure with its 95 % CI, as text."""
    rows = []
    for o in comparable(overviews):
        summary = o["summary"]
        comparison = summary[against]
        row = {
            "experiment": _title(o),
            "environment": environment_label(o["spec"].get("environment")),
            "seeds": comparison["seeds"],
            "target reward T": summary["target_reward"],
        }
        for label, key, how in FIGURES:
            if key == "improvement" and comparison["vanilla_reached_target"]:
                row[label] = "undefined: vanilla reached the target"
            else:
                row[label] = format_estimate(comparison[key], comparison["seeds"], **how)
        rows.append(row)
    columns = ["experiment", "environment", "seeds", "target reward T", *(f[0] for f in FIGURES)]
    return pd.DataFrame(rows, columns=columns)


def forest_figure(overviews: Sequence[Mapping], against: str = "vs_vanilla") -> go.Figure:
    """A forest plot: the reward gain C − V and the improvement I, each with its 95 % CI, one row per experiment.

    A dot without whiskers has too few seeds for an interval; an experiment whose vanilla
    runs reached the target has no I. The dotted line at 0 is "no difference".
    """
    chosen = comparable(overviews)
    fig = make_subplots(rows=1, cols=2, shared_yaxes=True, subplot_titles=("reward gain C − V", "improvement I (%)"))
    labels = [_title(o) for o in chosen]
    for col, (key, scale) in enumerate((("gain", 1.0), ("improvement", 100.0)), start=1):
        estimates = [o["summary"][against][key] for o in chosen]
        hover = [
            format_estimate(est, o["summary"][against]["seeds"], percent=key == "improvement", signed=True)
            for est, o in zip(estimates, chosen, strict=True)
        ]
        add_forest_panel(fig, col, labels, estimates, hover, scale=scale, zero=0.0)
    fig.update_yaxes(autorange="reversed", type="category")
    fig.update_layout(
        height=140 + 46 * max(1, len(chosen)),
        margin={"t": 40, "l": 10},
    )
    return fig


def add_forest_panel(
    fig: go.Figure,
    col: int,
    labels: Sequence[str],
    estimates: Sequence[Mapping | None],
    hover: Sequence[str],
    *,
    scale: float = 1.0,
    zero: float = 0.0,
    size: int = 10,
) -> None:
    """One panel of a forest plot: a dot per row at its estimate × ``scale``, whiskers to its 95 % CI, and a
    dotted line at ``zero`` ("no difference"). A row whose estimate (or its value) is None has no dot; one
    without an interval has no whiskers. ``labels`` and ``hover`` are HTML-escaped here."""
    xs, lows, highs = [], [], []
    for est in estimates:
        value = None if est is None else est["value"]
        xs.append(math.nan if value is None else scale * value)
        lows.append(0.0 if value is None or est["low"] is None else scale * (value - est["low"]))
        highs.append(0.0 if value is None or est["high"] is None else scale * (est["high"] - value))
    fig.add_trace(
        go.Scatter(
            x=xs,
            y=[html.escape(label) for label in labels],
            mode="markers",
            marker={"size": size, "color": RUN_COLORS["curriculum"]},
            error_x={"type": "data", "symmetric": False, "array": highs, "arrayminus": lows, "thickness": 2},
            customdata=[html.escape(text) for text in hover],
            hovertemplate="%{y}: %{customdata}<extra></extra>",
            showlegend=False,
        ),
        row=1,
        col=col,
    )
    fig.add_vline(x=zero, line={"dash": "dot", "color": "#666"}, row=1, col=col)


def mean_curves_figure(overviews: Sequence[Mapping], smoothing: float = 0.6, points: int = 120) -> go.Figure:
    """Each experiment's mean curriculum and vanilla (same t) curves, one panel each, over the steps every seed has."""
    chosen = list(overviews)
    cols = min(3, max(1, len(chosen)))
    rows = math.ceil(max(1, len(chosen)) / cols)
    fig = make_subplots(rows=rows, cols=cols, subplot_titles=[html.escape(_title(o)) for o in chosen] or None)
    for i, o in enumerate(chosen):
        row, col = i // cols + 1, i % cols + 1
        for kind in ("curriculum", "vanilla"):
            curves = [e[kind]["curve"] for e in o["seeds"] if e.get(kind)]
            b = band(curves, smoothing, points)
            if b.empty:
                continue
            steps = list(b.step)
            if not b["low"].isna().all():
                fig.add_trace(
                    go.Scatter(
                        x=steps + steps[::-1],
                        y=list(b["high"]) + list(b["low"])[::-1],
                        fill="toself",
                        fillcolor=rgba(RUN_COLORS[kind], 0.18),
                        line={"width": 0},
                        hoverinfo="skip",
                        showlegend=False,
                    ),
                    row=row,
                    col=col,
                )
            fig.add_trace(
                go.Scatter(
                    x=steps,
                    y=b["mean"],
                    mode="lines",
                    line={"color": RUN_COLORS[kind], "width": 2},
                    name=f"{RUN_LABELS[kind]} (mean, 95 % CI band)",
                    legendgroup=kind,
                    showlegend=i == 0,
                    hovertemplate="step %{x:,.0f}: %{y:.1f}<extra></extra>",
                ),
                row=row,
                col=col,
            )
    fig.update_layout(height=300 * rows + 80, legend={"orientation": "h", "y": -0.12}, margin={"t": 40})
    return fig
