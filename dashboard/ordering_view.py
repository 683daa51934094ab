"""Behind the Ordering page: marginal means, effect sizes and training-reward heatmaps.

Pure builders, no ``st.*`` calls: each takes a report and returns a DataFrame or a Vega-Lite spec.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
import pandas as pd

from dashboard.formatting import COLORSCALE, format_number
from dashboard.report_data import (
    marginal_means_by_seed,
    mean_ordering,
    parameter_names,
    seed_entry,
)
from dashboard.vega import SCHEMA, heatmap, layer, records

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


def marginal_means_figure(report: Mapping) -> dict:
    """One panel per parameter: its values easy → hard against their marginal mean, error bars ± std over seeds."""
    table = marginal_means_table(report)
    effects = effect_sizes(report).set_index("parameter")
    names = [n for n in parameter_names(report) if n in set(table.parameter)]
    panels = []
    for i, name in enumerate(names):
        block = table[table.parameter == name].sort_values("rank")
        labels = [format_number(v) for v in block.value]
        rows = records(
            {"value": label, "mean": m, "low": m - (s if s == s else 0), "high": m + (s if s == s else 0), "std": s}
            for label, m, s in zip(labels, block["mean"], block["std"], strict=True)
        )
        x = {
            "field": "value",
            "type": "nominal",
            "sort": labels,
            "title": f"{name} (easy → hard)",
            "axis": {"labelAngle": 0},
        }
        y = {
            "field": "mean",
            "type": "quantitative",
            "title": "marginal mean training reward" if i == 0 else None,
            "scale": {"zero": False},
        }
        tooltip = [
            {"field": "value", "type": "nominal", "title": name},
            {"field": "mean", "type": "quantitative", "format": ".4g", "title": "marginal mean"},
            {"field": "std", "type": "quantitative", "format": ".4g", "title": "std over seeds"},
        ]
        panels.append(
            {
                "title": {"text": f"{name} · effect {effects.loc[name, 'effect size']:.4g}", "fontSize": 13},
                "width": 260,
                "height": 280,
                "data": {"values": rows},
                "layer": [
                    {
                        "mark": {"type": "rule", "color": "#636efa"},
                        "encoding": {"x": x, "y": {**y, "field": "low"}, "y2": {"field": "high"}},
                    },
                    {
                        "mark": {"type": "line", "point": {"color": "#636efa"}, "color": "#636efa"},
                        "encoding": {"x": x, "y": y, "tooltip": tooltip},
                    },
                ],
            }
        )
    if not panels:  # no training rewards yet: a note, not an empty concatenation
        note = {"data": {"values": [{"text": "No marginal means yet."}]}, "mark": {"type": "text", "fontSize": 13}}
        return layer({**note, "encoding": {"text": {"field": "text"}}}, height=40)
    return {"$schema": SCHEMA, "hconcat": panels, "resolve": {"scale": {"y": "shared"}}}


def effect_sizes_figure(report: Mapping) -> dict:
    """Effect sizes as horizontal bars with their std over seeds, largest on top."""
    effects = effect_sizes(report)
    rows = records(
        {
            "parameter": p,
            "effect": e,
            "std": s,
            "low": max(e - (s if s == s else 0), 0.0),
            "high": e + (s if s == s else 0),
        }
        for p, e, s in zip(effects.parameter, effects["effect size"], effects["std"], strict=True)
    )
    y = {"field": "parameter", "type": "nominal", "sort": list(effects.parameter), "title": None}
    x = {"field": "effect", "type": "quantitative", "title": "effect size (max − min of marginal means)"}
    tooltip = [
        {"field": "parameter", "type": "nominal"},
        {"field": "effect", "type": "quantitative", "format": ".4g", "title": "effect size"},
        {"field": "std", "type": "quantitative", "format": ".4g", "title": "std over seeds"},
    ]
    data = {"values": rows}
    return layer(
        {"data": data, "mark": {"type": "bar", "color": "#636efa"}, "encoding": {"x": x, "y": y, "tooltip": tooltip}},
        {
            "data": data,
            "mark": {"type": "rule", "color": "#333"},
            "encoding": {"x": {**x, "field": "low"}, "x2": {"field": "high"}, "y": y},
        },
        height=40 * max(1, len(effects)) + 20,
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
        y_title=f"{y} (easy → hard)",
        scale=COLORSCALE,
        height=min(460, 60 + 40 * len(grid)),
    )
    return {**chart, "title": title} if title else chart
