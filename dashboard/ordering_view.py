"""Behind the Ordering page: marginal means, effect sizes and training-reward heatmaps.

Pure builders, no ``st.*`` calls: each takes a report and returns a DataFrame or a plotly figure.
"""

from __future__ import annotations

import html
import math
from collections.abc import Mapping

import numpy as np
import pandas as pd
import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dashboard.formatting import COLORSCALE, format_number
from dashboard.report_data import (
    marginal_means_by_seed,
    mean_ordering,
    parameter_names,
    seed_entry,
)

__all__ = [
    "effect_sizes",
    "effect_sizes_figure",
    "marginal_means_figure",
    "marginal_means_table",
    "ordering_disagreements",
    "reward_grid",
    "reward_heatmap",
]


def marginal_means_table(report: Mapping) -> pd.DataFrame:
    """Each parameter value's marginal mean training reward: mean and std over seeds, and per seed.

    Columns: ``parameter``, ``value``, ``rank`` (0 = easiest, by the mean over seeds; ties
    keep the spec's order), ``mean``, ``std`` (population std over seeds, as the summary's),
    ``seeds`` (how many seeds have it) and one ``seed <s>`` column per seed. Rows go
    parameter by parameter in spec order, each easy to hard. Empty before any seed's
    grid is complete.
    """
    by_seed = marginal_means_by_seed(report)
    ordering = mean_ordering(report)
    seed_columns = sorted({s for by_value in by_seed.values() for got in by_value.values() for s in got})
    rows = []
    for name in parameter_names(report):
        for rank, v in enumerate(ordering[name]):
            got = by_seed[name][v]
            if not got:
                continue
            values = list(got.values())
            rows.append(
                {
                    "parameter": name,
                    "value": v,
                    "rank": rank,
                    "mean": math.fsum(values) / len(values),
                    "std": float(np.std(values)),
                    "seeds": len(values),
                    **{f"seed {s}": m for s, m in got.items()},
                }
            )
    columns = ["parameter", "value", "rank", "mean", "std", "seeds", *[f"seed {s}" for s in seed_columns]]
    return pd.DataFrame(rows, columns=columns)


def ordering_disagreements(report: Mapping) -> dict[str, dict[int, list[float]]]:
    """The parameters that the seeds' own training rewards order differently, with each seed's own ordering.

    A diagnostic: with the experiment's ordering every seed's graph follows one ordering
    anyway; this says how much the seeds agree on it ("the seeds order ``g`` differently").
    """
    orderings = {e["seed"]: e.get("own_ordering") or e["ordering"] for e in report["seeds"] if e.get("ordering")}
    out = {}
    for name in parameter_names(report):
        by_seed = {s: [float(v) for v in o[name]] for s, o in orderings.items()}
        if len({tuple(v) for v in by_seed.values()}) > 1:
            out[name] = by_seed
    return out


def effect_sizes(report: Mapping) -> pd.DataFrame:
    """Each parameter's effect size: the spread (max − min) of its marginal means.

    Columns: ``parameter``, ``effect size`` (spread of the means over seeds), ``std``
    (population std over seeds of each seed's own spread), ``relative`` (share of the
    largest effect size: near 0 means the parameter hardly matters), ``easiest`` and
    ``hardest`` value. Largest effect first.
    """
    table = marginal_means_table(report)
    rows = []
    for name in parameter_names(report):
        block = table[table.parameter == name].sort_values("rank")
        if block.empty:
            continue
        seed_cols = [c for c in table.columns if c.startswith("seed ")]
        spreads = [float(block[c].max() - block[c].min()) for c in seed_cols if block[c].notna().all()]
        rows.append(
            {
                "parameter": name,
                "effect size": float(block["mean"].max() - block["mean"].min()),
                "std": float(np.std(spreads)) if spreads else math.nan,
                "easiest": float(block.value.iloc[0]),
                "hardest": float(block.value.iloc[-1]),
            }
        )
    out = pd.DataFrame(rows, columns=["parameter", "effect size", "std", "relative", "easiest", "hardest"])
    if not out.empty:
        largest = out["effect size"].max()
        out["relative"] = out["effect size"] / largest if largest > 0 else 0.0
        out = out.sort_values("effect size", ascending=False, kind="stable").reset_index(drop=True)
    return out


def marginal_means_figure(report: Mapping) -> go.Figure:
    """One panel per parameter: its values easy → hard against their marginal mean, error bars ± std over seeds."""
    table = marginal_means_table(report)
    effects = effect_sizes(report).set_index("parameter")
    names = [n for n in parameter_names(report) if n in set(table.parameter)]
    titles = [f"{html.escape(n)} · effect {effects.loc[n, 'effect size']:.4g}" for n in names]
    fig = make_subplots(rows=1, cols=max(1, len(names)), shared_yaxes=True, subplot_titles=titles or None)
    for i, name in enumerate(names, start=1):
        block = table[table.parameter == name].sort_values("rank")
        labels = [html.escape(format_number(v)) for v in block.value]
        fig.add_trace(
            go.Scatter(
                x=labels,
                y=block["mean"],
                error_y={"type": "data", "array": block["std"], "visible": True},
                mode="lines+markers",
                name=html.escape(name),
                hovertemplate=f"{html.escape(name)}=%{{x}}<br>marginal mean %{{y:.4g}}<extra></extra>",
            ),
            row=1,
            col=i,
        )
        fig.update_xaxes(title_text=f"{html.escape(name)} (easy → hard)", type="category", row=1, col=i)
    fig.update_yaxes(title_text="marginal mean training reward", row=1, col=1)
    fig.update_layout(showlegend=False, height=360, margin={"t": 50, "b": 40})
    return fig


def effect_sizes_figure(report: Mapping) -> go.Figure:
    """Effect sizes as horizontal bars with their std over seeds, largest on top."""
    effects = effect_sizes(report)
    fig = go.Figure(
        go.Bar(
            x=effects["effect size"],
            y=[html.escape(n) for n in effects.parameter],
            error_x={"type": "data", "array": effects["std"].fillna(0), "visible": True},
            orientation="h",
            marker_color="#636efa",
            hovertemplate="%{y}: effect size %{x:.4g}<extra></extra>",
        )
    )
    fig.update_layout(
        xaxis_title="effect size (max − min of marginal means)",
        yaxis={"autorange": "reversed"},
        height=120 + 40 * len(effects),
        margin={"t": 20, "b": 40},
    )
    return fig


def reward_grid(
    report: Mapping,
    x: str,
    y: str,
    fixed: Mapping[str, float] | None = None,
    seed: int | None = None,
) -> pd.DataFrame:
    """Training rewards over two parameters: rows ``y``, columns ``x``, each easy → hard.

    Parameters ``fixed`` maps are held at their value; every other parameter is averaged
    over, as are the seeds unless ``seed`` picks one. Index and columns are the values
    as text.
    """
    names = parameter_names(report)
    if x == y or x not in names or y not in names:
        raise ValueError(f"x and y must be two different parameters of {names}, got {x!r} and {y!r}")
    entries = report["seeds"] if seed is None else [seed_entry(report, seed)]
    rows = [{**r["combination"], "reward": r["reward"]} for e in entries for r in e["train_rewards"]]
    data = pd.DataFrame(rows, columns=[*names, "reward"])
    for name, value in (fixed or {}).items():
        if name in (x, y):
            continue
        data = data[np.isclose(data[name].astype(float), float(value))]
    ordering = mean_ordering(report)
    grid = data.groupby([y, x])["reward"].mean().unstack(x)
    grid = grid.reindex(index=ordering[y], columns=ordering[x])
    grid.index = [format_number(v) for v in grid.index]
    grid.columns = [format_number(v) for v in grid.columns]
    grid.index.name, grid.columns.name = y, x
    return grid


def reward_heatmap(grid: pd.DataFrame, title: str = "") -> go.Figure:
    """A training-reward grid from ``reward_grid`` as a heatmap, easiest in the top-left corner."""
    x, y = grid.columns.name, grid.index.name
    fig = go.Figure(
        go.Heatmap(
            z=grid.to_numpy(dtype=float),
            x=[html.escape(str(c)) for c in grid.columns],
            y=[html.escape(str(i)) for i in grid.index],
            colorscale=COLORSCALE,
            colorbar={"title": {"text": "training reward"}},
            texttemplate="%{z:.4g}",
            hovertemplate=f"{html.escape(str(x))}=%{{x}}, {html.escape(str(y))}=%{{y}}<br>"
            "training reward %{z:.4g}<extra></extra>",
        )
    )
    fig.update_layout(
        title=html.escape(title) if title else None,
        margin={"t": 50 if title else 20},
        xaxis={"title": f"{html.escape(str(x))} (easy → hard)", "type": "category"},
        yaxis={"title": f"{html.escape(str(y))} (easy → hard)", "type": "category", "autorange": "reversed"},
        height=460,
    )
    return fig
