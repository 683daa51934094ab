"""Behind the Compare page: several finished experiments side by side, with their confidence intervals.

Each experiment is an ``engine.results.experiment_overview`` (its summary and its runs),
so that comparing large grids stays fast. Every figure comes from the stored summaries;
nothing here recomputes them. Pure builders, no ``st.*`` calls; the charts are Vega-Lite specs.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import pandas as pd

from dashboard.curves_view import RUN_COLORS, RUN_LABELS, band
from dashboard.results_view import AGAINST, FIGURES, has_comparison
from dashboard.vega import SCHEMA, records, zero_rule
from engine.comparison import figure_cell, split_text
from engine.keys import environment_label
from engine.stats import format_estimate, format_p

__all__ = ["AGAINST", "comparable", "comparison_rows", "forest", "forest_figure", "forest_panel", "mean_curves_figure"]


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
            row[label] = figure_cell(comparison, key, how)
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
    chosen = comparable(overviews)
    labels = [_title(o) for o in chosen]
    panels = []
    for key, scale, title in (("gain", 1.0, "reward gain C − V"), ("improvement", 100.0, "improvement I (%)")):
        estimates = [o["summary"][against][key] for o in chosen]
        hover = [
            format_estimate(est, o["summary"][against]["seeds"], percent=key == "improvement", signed=True)
            for est, o in zip(estimates, chosen, strict=True)
        ]
        panels.append(forest_panel(labels, estimates, hover, title=title, scale=scale))
    return forest(panels, len(chosen))


def forest_panel(
    labels: Sequence[str],
    estimates: Sequence[Mapping | None],
    hover: Sequence[str],
    *,
    title: str,
    scale: float = 1.0,
    zero: float = 0.0,
    width: int = 330,
) -> dict:
    """One panel of a forest plot: a dot per row at its estimate × ``scale``, whiskers to its 95 % CI, and a
    dotted line at ``zero`` ("no difference"). A row whose estimate (or its value) is None has no dot; one
    without an interval has no whiskers. Rows keep the order of ``labels``; hovering a dot reads ``hover``."""
    rows = []
    for label, est, text in zip(labels, estimates, hover, strict=True):
        value = None if est is None else est["value"]
        low = None if value is None or est["low"] is None else scale * est["low"]
        high = None if value is None or est["high"] is None else scale * est["high"]
        rows.append(
            {"row": label, "value": None if value is None else scale * value, "low": low, "high": high, "figure": text}
        )
    y = {"field": "row", "type": "nominal", "sort": list(labels), "title": None, "axis": {"labelLimit": 320}}
    x = {"field": "value", "type": "quantitative", "title": title, "scale": {"zero": False}}
    data = {"values": records(rows)}
    red = RUN_COLORS["curriculum"]
    return {
        "width": width,
        "layer": [
            {
                "data": data,
                "mark": {"type": "rule", "strokeWidth": 2, "color": red},
                "encoding": {"y": y, "x": {**x, "field": "low"}, "x2": {"field": "high"}},
            },
            {
                "data": data,
                "mark": {"type": "point", "filled": True, "size": 90, "opacity": 1, "color": red},
                "encoding": {
                    "y": y,
                    "x": x,
                    "tooltip": [{"field": "row", "title": "row"}, {"field": "figure", "title": title}],
                },
            },
            zero_rule(zero),
        ],
    }


def forest(panels: Sequence[Mapping], rows: int) -> dict:
    """Forest panels side by side on one shared column of row labels (shown on the first panel only)."""
    shown = []
    for i, panel in enumerate(panels):
        if i:
            panel = {**panel, "layer": [_without_row_labels(lay) for lay in panel["layer"]]}
        shown.append({**panel, "height": {"step": 30 if rows > 8 else 44}})
    return {"$schema": SCHEMA, "hconcat": shown, "resolve": {"scale": {"y": "shared"}}, "spacing": 24}


def _without_row_labels(lay: Mapping) -> dict:
    encoding = lay.get("encoding") or {}
    if "y" not in encoding:
        return dict(lay)
    return {**lay, "encoding": {**encoding, "y": {**encoding["y"], "axis": None}}}


BAND_WORDS = "± std over seeds"
"""The band of the mean curves: a mean gets no CI (``stats.MIN_SEEDS``), so the spread over seeds."""


def mean_curves_figure(overviews: Sequence[Mapping], smoothing: float = 0.6, points: int = 120) -> dict:
    """Each experiment's mean curriculum and vanilla (same t) curves, one panel each, over the steps every seed has."""
    chosen = list(overviews)
    rows = []
    for o in chosen:
        for kind in ("curriculum", "vanilla"):
            b = band([e[kind]["curve"] for e in o["seeds"] if e.get(kind)], smoothing, points)
            name = f"{RUN_LABELS[kind]} (mean, {BAND_WORDS})"
            rows += records(
                {"experiment": _title(o), "run": name, "step": st, "reward": m, "low": m - sd, "high": m + sd}
                for st, m, sd in zip(b.step, b["mean"], b["std"], strict=True)
            )
    kinds = ("curriculum", "vanilla")
    color = {
        "field": "run",
        "type": "nominal",
        "scale": {
            "domain": [f"{RUN_LABELS[k]} (mean, {BAND_WORDS})" for k in kinds],
            "range": [RUN_COLORS[k] for k in kinds],
        },
        "legend": {"orient": "bottom", "title": None, "labelLimit": 400, "symbolType": "stroke", "symbolOpacity": 1},
    }
    x = {"field": "step", "type": "quantitative", "title": "env steps"}
    y = {"field": "reward", "type": "quantitative", "title": "training reward"}
    return {
        "$schema": SCHEMA,
        "data": {"values": rows},
        "facet": {
            "field": "experiment",
            "type": "nominal",
            "sort": [_title(o) for o in chosen],
            "title": None,
            "header": {"labelLimit": 360, "labelFontSize": 12},
        },
        "columns": min(3, max(1, len(chosen))),
        "spec": {
            "width": 300 if len(chosen) > 1 else 700,
            "height": 230,
            "layer": [
                {
                    "mark": {"type": "area", "opacity": 0.18},
                    "encoding": {"x": x, "y": {**y, "field": "high"}, "y2": {"field": "low"}, "color": color},
                },
                {
                    "mark": {"type": "line", "strokeWidth": 2},
                    "encoding": {
                        "x": x,
                        "y": y,
                        "color": color,
                        "tooltip": [
                            {"field": "run"},
                            {"field": "step", "type": "quantitative", "format": ",.0f"},
                            {"field": "reward", "type": "quantitative", "format": ".1f"},
                        ],
                    },
                },
            ],
        },
        "resolve": {"scale": {"y": "independent", "x": "independent"}},
    }
