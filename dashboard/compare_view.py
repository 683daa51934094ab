"""Behind the Compare page: several finished experiments side by side, with their confidence intervals.

Each experiment is an ``engine.reports.experiment.experiment_overview`` (its summary and its runs),
so that comparing large grids stays fast. Every figure comes from the stored summaries;
nothing here recomputes them. Pure builders, no ``st.*`` calls; the charts are plotly figures.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from dashboard.curves_view import RUN_COLORS, RUN_LABELS, band
from dashboard.plots import figure, plain_list, shade, text
from dashboard.results_view import AGAINST, FIGURES, has_comparison
from engine.method.comparison import BASELINE_LETTERS, figure_cell, split_text
from engine.method.stats import UNSTABLE_MARK, format_estimate, format_p, improvement_unstable
from engine.spec.keys import environment_label

__all__ = [
    "AGAINST",
    "comparable",
    "comparison_rows",
    "forest",
    "forest_figure",
    "forest_panel",
    "mean_curves_figure",
    "overlay_figure",
]


def comparable(overviews: Sequence[Mapping], against: str = "vs_vanilla") -> list[Mapping]:
    """The experiments whose summary holds the paired comparison ``against``, in the order given."""
    return [o for o in overviews if has_comparison(o) and against in o["summary"]]


def _title(overview: Mapping) -> str:
    return f"#{overview['id']} {overview['name']}"


def comparison_rows(overviews: Sequence[Mapping], against: str = "vs_vanilla") -> pd.DataFrame:
    """One row per experiment: environment, seeds, target reward, and every figure with its 95 % CI, as text."""
    rows = []
    for o in comparable(overviews, against):
        summary = o["summary"]
        comparison = summary[against]
        row = {
            "experiment": _title(o),
            "environment": environment_label(o["spec"].get("environment")),
            "seeds": comparison["seeds"],
            "target reward T": summary["target_reward"],
        }
        for label, key, how in FIGURES:
            row[label] = figure_cell(comparison, key, how, summary["target_reward"])
        row["seeds won"] = f"{comparison['seeds_won']} of {comparison['seeds']}"
        row["p"] = format_p(comparison["p_value"])
        parts = summary["design_cost"].get("parts")
        row["design cost"] = (
            f"{parts['total']:,.0f}: {split_text(parts)}"
            if parts
            else f"{summary['design_cost']['mean']:,.0f} (not split)"
        )
        rows.append(row)
    extra = ["seeds won", "p", "design cost"]
    columns = ["experiment", "environment", "seeds", "target reward T", *(f[0] for f in FIGURES), *extra]
    return pd.DataFrame(rows, columns=columns)


def forest_figure(overviews: Sequence[Mapping], against: str = "vs_vanilla") -> dict:
    """A forest plot: the reward gain C − V and the improvement I, each with its 95 % CI, one row per experiment.

    A dot without whiskers has too few seeds for an interval; an experiment whose vanilla
    runs reached the target has no I. The dotted line at 0 is "no difference".
    """
    chosen = comparable(overviews, against)
    labels = [text(_title(o)) for o in chosen]
    panels = []
    gain_title = f"reward gain C − {BASELINE_LETTERS[against]}"
    for key, scale, title in (("gain", 1.0, gain_title), ("improvement", 100.0, "improvement I (%)")):
        estimates = [o["summary"][against][key] for o in chosen]
        hover = [
            format_estimate(est, o["summary"][against]["seeds"], percent=key == "improvement", signed=True)
            for est, o in zip(estimates, chosen, strict=True)
        ]
        unstable = [
            key == "improvement" and improvement_unstable(o["summary"][against], o["summary"]["target_reward"])
            for o in chosen
        ]
        panels.append(forest_panel(labels, estimates, hover, title=title, scale=scale, unstable=unstable))
    return forest(panels, len(chosen))


def forest_panel(
    labels: Sequence[str],
    estimates: Sequence[Mapping | None],
    hover: Sequence[str],
    *,
    title: str,
    scale: float = 1.0,
    zero: float = 0.0,
    unstable: Sequence[bool] | None = None,
) -> dict:
    """One panel of a forest plot: a dot per row at its estimate × ``scale``, whiskers to its 95 % CI, and a
    dotted line at ``zero`` ("no difference"). A row whose estimate (or its value) is None has no dot; one
    without an interval has no whiskers. Rows keep the order of ``labels``; hovering a dot reads ``hover``.

    A row marked ``unstable`` (an I that divides by a shortfall near 0, ``stats.improvement_unstable``)
    does not set the axis: it is drawn as a ‡ triangle clipped at the axis's edge on its side (``clipped``),
    so that one I of −11,000 % does not squash every other row into a line."""
    marked = list(unstable) if unstable is not None else [False] * len(labels)
    values, plus, minus, clipped = [], [], [], []
    for est, bad in zip(estimates, marked, strict=True):
        value = None if est is None or est["value"] is None else scale * est["value"]
        has = value is not None and est["low"] is not None and est["high"] is not None and not bad
        values.append(None if bad else value)
        clipped.append(value if bad else None)
        plus.append(scale * est["high"] - value if has else None)
        minus.append(value - scale * est["low"] if has else None)
    span = None
    if any(v is not None for v in clipped):  # the axis the stable rows set, with the clipped marks at its edges
        ends = [zero] + [
            end
            for v, p, m in zip(values, plus, minus, strict=True)
            if v is not None
            for end in (v + (p or 0.0), v - (m or 0.0))
        ]
        low, high = min(ends), max(ends)
        pad = 0.08 * (high - low) or 1.0
        span = [low - pad, high + pad]
        clipped = [None if v is None else span[1] if v > high else span[0] if v < low else v for v in clipped]
    return {
        "labels": list(labels),
        "values": values,
        "plus": plus,
        "minus": minus,
        "hover": list(hover),
        "title": title,
        "zero": zero,
        "clipped": clipped,
        "range": span,
    }


def forest(panels: Sequence[Mapping], rows: int) -> dict:
    """Forest panels side by side on one shared column of row labels (the first row on top)."""
    red = RUN_COLORS["curriculum"]
    gap = 0.05
    width = (1 - gap * (len(panels) - 1)) / max(1, len(panels))
    traces, axes, shapes = [], {}, []
    for i, panel in enumerate(panels):
        suffix = "" if i == 0 else str(i + 1)
        traces.append(
            {
                "type": "scatter",
                "mode": "markers",
                "name": panel["title"],
                "x": plain_list(panel["values"]),
                "y": panel["labels"],
                "xaxis": f"x{suffix}",
                "yaxis": "y",
                "showlegend": False,
                "marker": {"color": red, "size": 10},
                "error_x": {
                    "type": "data",
                    "symmetric": False,
                    "array": [v if v is not None else 0 for v in panel["plus"]],
                    "arrayminus": [v if v is not None else 0 for v in panel["minus"]],
                    "color": red,
                    "thickness": 2,
                    "width": 0,
                },
                "text": panel["hover"],
                "hovertemplate": f"%{{y}}<br>{panel['title']}: %{{text}}<extra></extra>",
            }
        )
        clipped = panel.get("clipped") or []
        if any(v is not None for v in clipped):
            right = [v is not None and v >= panel["range"][1] for v in clipped]
            left = [v is not None and v <= panel["range"][0] for v in clipped]
            # a triangle at the edge it is clipped to; an open circle where it lies inside the axis anyway
            symbols = [
                "triangle-right" if r else "triangle-left" if lf else "circle-open"
                for r, lf in zip(right, left, strict=True)
            ]
            traces.append(
                {
                    "type": "scatter",
                    "mode": "markers+text",
                    "name": f"{panel['title']} (unstable)",
                    "x": plain_list(clipped),
                    "y": panel["labels"],
                    "xaxis": f"x{suffix}",
                    "yaxis": "y",
                    "showlegend": False,
                    "cliponaxis": False,
                    "marker": {
                        "color": "#999",
                        "size": 12,
                        "symbol": symbols,
                    },
                    "text": [UNSTABLE_MARK if v is not None else "" for v in clipped],
                    "textposition": ["middle left" if r else "middle right" for r in right],
                    "customdata": panel["hover"],
                    "hovertemplate": f"%{{y}}<br>{panel['title']}: %{{customdata}}<br>{UNSTABLE_MARK} unstable "
                    "(vanilla's shortfall from T is near 0); it does not set the axis<extra></extra>",
                }
            )
        left = i * (width + gap)
        axes[f"xaxis{suffix}"] = {
            "domain": [left, left + width],
            "title": {"text": panel["title"]},
            "anchor": "y",
            "zeroline": False,
            **({"range": panel["range"]} if panel.get("range") else {}),
        }
        shapes.append(
            {
                "type": "line",
                "xref": f"x{suffix}",
                "yref": "paper",
                "x0": panel["zero"],
                "x1": panel["zero"],
                "y0": 0,
                "y1": 1,
                "line": {"color": "#666", "width": 1, "dash": "dot"},
            }
        )
    labels = panels[0]["labels"] if panels else []
    step = 30 if rows > 8 else 44
    return figure(
        traces,
        90 + step * max(1, rows),
        yaxis={"type": "category", "categoryorder": "array", "categoryarray": labels, "autorange": "reversed"},
        shapes=shapes,
        margin={"l": 10, "r": 10, "t": 10, "b": 10},
        **axes,
    )


BAND_WORDS = "± std over seeds"
"""The band of the mean curves: a mean gets no CI (``stats.MIN_SEEDS``), so the spread over seeds."""


OVERLAY_COLORS = ["#d62728", "#1f77b4", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#7f7f7f"]
"""One colour per experiment on the overlaid curves: its curriculum solid, its baseline dashed."""


def overlay_figure(
    overviews: Sequence[Mapping], smoothing: float = 0.6, points: int = 120, against: str = "vs_vanilla"
) -> dict:
    """Every experiment's mean curriculum curve (solid) and the baseline it is compared ``against`` (dashed) on
    one axis, a colour per experiment: runs of different experiments side by side, as TensorBoard overlays runs.
    Only rewards on one scale compare this way (one environment); bands are left out so the lines stay legible.
    """
    baseline = against.removeprefix("vs_")
    traces = []
    for i, o in enumerate(overviews):
        color = OVERLAY_COLORS[i % len(OVERLAY_COLORS)]
        for kind, dash in (("curriculum", "solid"), (baseline, "dash")):
            b = band([e[kind]["curve"] for e in o["seeds"] if e.get(kind)], smoothing, points)
            if b.empty:
                continue
            name = f"{text(_title(o))} · {RUN_LABELS[kind]}"
            traces.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": plain_list(b.step),
                    "y": plain_list(b["mean"]),
                    "name": name,
                    "line": {"color": color, "width": 2, "dash": dash},
                    "hovertemplate": f"{name}<br>step %{{x:,.0f}}<br>mean reward %{{y:.1f}}<extra></extra>",
                }
            )
    return figure(
        traces,
        420,
        xaxis={"title": {"text": "env steps"}, "rangemode": "tozero"},
        yaxis={"title": {"text": "training reward (mean over seeds)"}},
        legend={"orientation": "h", "y": -0.2, "yanchor": "top"},
        margin={"l": 10, "r": 10, "t": 10, "b": 10},
    )


def mean_curves_figure(
    overviews: Sequence[Mapping], smoothing: float = 0.6, points: int = 120, against: str = "vs_vanilla"
) -> dict:
    """Each experiment's mean curriculum curve and the baseline it is compared ``against`` (a key of
    ``AGAINST``: vanilla at t, vanilla at t + design cost, or domain randomization), one panel each, over the
    steps every seed has.

    Panels sit three to a row, each with axes of its own (the experiments' rewards and budgets differ), inside
    the page's width however many there are.
    """
    chosen = list(overviews)
    columns = min(3, max(1, len(chosen)))
    rows = max(1, -(-len(chosen) // columns))
    gap_x, gap_y = 0.07, 0.16 if rows > 1 else 0.0
    width = (1 - gap_x * (columns - 1)) / columns
    height = (1 - gap_y * (rows - 1)) / rows
    traces, axes, titles = [], {}, []
    legend: set[str] = set()  # each run kind once in the legend
    for i, o in enumerate(chosen):
        suffix = "" if i == 0 else str(i + 1)
        row, column = divmod(i, columns)
        left, top = column * (width + gap_x), 1 - row * (height + gap_y)
        axes[f"xaxis{suffix}"] = {
            "domain": [left, left + width],
            "anchor": f"y{suffix}",
            "title": {"text": "env steps"},
        }
        axes[f"yaxis{suffix}"] = {
            "domain": [top - height, top],
            "anchor": f"x{suffix}",
            "title": {"text": "training reward" if column == 0 else ""},
        }
        titles.append(
            {
                "text": f"<b>{text(_title(o))}</b>",
                "x": left + width / 2,
                "y": top,
                "xref": "paper",
                "yref": "paper",
                "yanchor": "bottom",
                "showarrow": False,
                "font": {"size": 12},
            }
        )
        for kind in ("curriculum", against.removeprefix("vs_")):
            b = band([e[kind]["curve"] for e in o["seeds"] if e.get(kind)], smoothing, points)
            if b.empty:
                continue
            color = RUN_COLORS[kind]
            where = {"xaxis": f"x{suffix}", "yaxis": f"y{suffix}", "legendgroup": kind}
            traces += shade(b.step, b["mean"] + b["std"], b["mean"] - b["std"], color, **where)
            traces.append(
                {
                    "type": "scatter",
                    "mode": "lines",
                    "x": plain_list(b.step),
                    "y": plain_list(b["mean"]),
                    "name": f"{RUN_LABELS[kind]} (mean, {BAND_WORDS})",
                    "showlegend": kind not in legend,
                    "line": {"color": color, "width": 2},
                    "hovertemplate": f"{text(_title(o))}<br>{RUN_LABELS[kind]}<br>step %{{x:,.0f}}<br>"
                    "reward %{y:.1f}<extra></extra>",
                }
                | where
            )
            legend.add(kind)
    return figure(
        traces,
        60 + 300 * rows,
        legend={"orientation": "h", "y": -0.12 if rows > 1 else -0.34, "yanchor": "top"},
        annotations=titles,
        margin={"l": 10, "r": 10, "t": 30, "b": 10},
        **axes,
    )
