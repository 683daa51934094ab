"""Behind the Ordering page: marginal means, effect sizes and training-reward heatmaps.

Pure builders, no ``st.*`` calls: each takes a report and returns a DataFrame or a plotly figure.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from dashboard.formatting import COLORSCALE, format_figure, format_number
from dashboard.plots import figure, heatmap, plain, plain_list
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
    largest effect size: near 0 means the parameter hardly matters), ``noise`` (the largest
    std over seeds of one of its values' means), ``within noise`` (the effect size is below
    that noise: another draw of seeds could order the parameter otherwise), ``easiest`` and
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
        effect = float(block["mean"].max() - block["mean"].min())
        noise = float(block["std"].max()) if block["std"].notna().any() else math.nan
        rows.append(
            {
                "parameter": name,
                "effect size": effect,
                "std": float(np.std(spreads)) if spreads else math.nan,
                "noise": noise,
                "within noise": bool(noise == noise and effect < noise),
                "easiest": float(block.value.iloc[0]),
                "hardest": float(block.value.iloc[-1]),
            }
        )
    columns = ["parameter", "effect size", "std", "relative", "noise", "within noise", "easiest", "hardest"]
    out = pd.DataFrame(rows, columns=columns)
    if not out.empty:
        largest = out["effect size"].max()
        out["relative"] = out["effect size"] / largest if largest > 0 else 0.0
        out = out.sort_values("effect size", ascending=False, kind="stable").reset_index(drop=True)
    return out


BLUE = "#636efa"
"""The one colour of the ordering's charts: they show parameters, not runs."""


def marginal_means_figure(report: Mapping) -> dict:
    """One panel per parameter: its values easy → hard against their marginal mean, error bars ± std over seeds.

    The panels share the y axis (the reward), so their slopes compare: a steep panel is a parameter that matters.
    """
    table = marginal_means_table(report)
    effects = effect_sizes(report).set_index("parameter")
    names = [n for n in parameter_names(report) if n in set(table.parameter)]
    if not names:  # no training rewards yet: a note, not empty axes
        return figure(
            [],
            80,
            xaxis={"visible": False},
            yaxis={"visible": False},
            annotations=[{"text": "No marginal means yet.", "showarrow": False, "xref": "paper", "yref": "paper"}],
        )
    gap = 0.06 if len(names) > 1 else 0.0
    width = (1 - gap * (len(names) - 1)) / len(names)
    traces, axes, titles = [], {}, []
    for i, name in enumerate(names):
        block = table[table.parameter == name].sort_values("rank")
        labels = [format_number(v) for v in block.value]
        suffix = "" if i == 0 else str(i + 1)
        traces.append(
            {
                "type": "scatter",
                "mode": "lines+markers",
                "name": name,
                "x": labels,
                "y": plain_list(block["mean"]),
                "xaxis": f"x{suffix}",
                "yaxis": "y",
                "showlegend": False,
                "marker": {"color": BLUE, "size": 8},
                "line": {"color": BLUE},
                "error_y": {"type": "data", "array": [plain(s) or 0.0 for s in block["std"]], "color": BLUE},
                "customdata": plain_list(block["std"]),
                "hovertemplate": f"{name} = %{{x}}<br>marginal mean %{{y:.1f}}<br>"
                "std over seeds %{customdata:.1f}<extra></extra>",
            }
        )
        left = i * (width + gap)
        axes[f"xaxis{suffix}"] = {
            "domain": [left, left + width],
            "type": "category",
            "title": {"text": f"{name} (easy → hard)"},
            "anchor": "y",
        }
        titles.append(
            {
                # 2 lines: narrow panels
                "text": f"<b>{name}</b><br>effect {format_figure(effects.loc[name, 'effect size'])}",
                "x": left + width / 2,
                "xref": "paper",
                "y": 1,
                "yref": "paper",
                "yanchor": "bottom",
                "showarrow": False,
                "font": {"size": 13},
            }
        )
    return figure(
        traces,
        340,
        yaxis={"title": {"text": "marginal mean training reward"}},
        annotations=titles,
        margin={"l": 10, "r": 10, "t": 52, "b": 10},
        **axes,
    )


def effect_sizes_figure(report: Mapping) -> dict:
    """Effect sizes as horizontal bars with their std over seeds, largest on top; a whisker never goes below 0.

    An effect size is a spread (max − min), never negative, so the whisker's lower end is clipped at 0.
    """
    effects = effect_sizes(report)
    values = [float(e) for e in effects["effect size"]]
    stds = [s if s == s else 0.0 for s in effects["std"]]
    trace = {
        "type": "bar",
        "orientation": "h",
        "x": values,
        "y": list(effects.parameter),
        "marker": {"color": BLUE},
        "error_x": {
            "type": "data",
            "symmetric": False,
            "array": stds,
            "arrayminus": [min(s, e) for s, e in zip(stds, values, strict=True)],
            "color": "#333",
        },
        "customdata": plain_list(effects["std"]),
        "hovertemplate": "%{y}<br>effect size %{x:.1f}<br>std over seeds %{customdata:.1f}<extra></extra>",
    }
    return figure(
        [trace],
        60 + 44 * max(1, len(effects)),
        xaxis={"title": {"text": "effect size (max − min of marginal means)"}, "rangemode": "nonnegative"},
        yaxis={"autorange": "reversed", "type": "category"},
        margin={"l": 10, "r": 10, "t": 10, "b": 10},
    )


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


def reward_heatmap(grid: pd.DataFrame, title: str = "") -> dict:
    """A training-reward grid from ``reward_grid`` as a heatmap, easiest in the top-left corner."""
    x, y = grid.columns.name, grid.index.name
    chart = heatmap(
        grid,
        value="training reward",
        x_title=f"{x} (easy → hard)",
        y_title=f"{y} (easy at the top)",
        scale=COLORSCALE,
        height=min(480, 120 + 44 * len(grid)),
    )
    if title:
        chart["layout"]["title"] = {"text": title, "x": 0, "xanchor": "left", "font": {"size": 14}}
    return chart
