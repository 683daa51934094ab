"""Behind the Curves page: training curves of the three runs over seeds, phase lines and the results table.

Pure builders, no ``st.*`` calls; the charts are Vega-Lite specs (``dashboard.vega``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pandas as pd

from dashboard.formatting import PLASMA, combination_label, sample_colors
from dashboard.report_data import (
    Combo,
    combo_reader,
    parameter_names,
    seed_entry,
    seed_ordering,
    seeds,
)
from dashboard.vega import ZOOM, layer, records
from engine import planning
from engine.stats import mean_interval, no_interval_reason

__all__ = [
    "BANDS",
    "LABEL_GAP",
    "RUN_COLORS",
    "RUN_DASHES",
    "RUN_LABELS",
    "SEED_COLORS",
    "band",
    "curves_figure",
    "ema",
    "eval_spread_figure",
    "grid_curves_figure",
    "phase_lane",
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


SEED_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22", "#2ca02c", "#ff7f0e", "#393b79")
"""One colour per seed when individual seeds are drawn, repeated past eight."""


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


RUN_DASHES = {"curriculum": [1, 0], "vanilla": [2, 2], "vanilla_design_cost": [6, 3, 2, 3]}
"""How each run's line is drawn for one seed (a Vega stroke dash), when individual seeds have their own colours."""
BANDS = {"ci": "95 % CI of the mean", "std": "± std over seeds"}
"""The bands the Curves page offers, by their name in the URL."""
LABEL_GAP = 0.07
"""The least distance, as a share of the x axis, between two phase labels in one row: about a label's width."""


def curves_figure(
    report: Mapping,
    smoothing: float = 0.0,
    show_seeds: bool = False,
    phase_seed: int | None = None,
    points: int = 200,
    whole_design_cost: bool = False,
    band_kind: str = "std",
) -> dict:
    """Training reward against env steps for the three runs: the mean over seeds with a band, seeds on request.

    The mean and its band are drawn only over the steps every seed reached (``band``);
    ``band_kind`` ``ci`` draws the Student-t 95 % interval of the mean (where the coverage benchmark supports one),
    ``std`` ± std over seeds, and the legend says which. With ``show_seeds`` each seed has
    a colour of its own and each run a line style. Dashed verticals mark where the
    curriculum's phases begin (``phase_seed``'s, or every seed's), numbered in rows above
    the plot so that labels never cover the data or each other; hovering a number names
    the phase's combination. The vanilla run charged with the design cost is usually many
    times longer than t, so the x axis first spans the curriculum run; ``whole_design_cost``
    shows all of it (and drag or scroll pans and zooms either way).
    """
    if band_kind not in BANDS:
        raise ValueError(f"band_kind: {band_kind!r} is not allowed; it must be one of {', '.join(BANDS)}")
    t = max((e["curriculum"]["timesteps"] for e in report["seeds"] if e.get("curriculum")), default=None)
    x_domain = [0, 1.03 * t] if t and not whole_design_cost else None
    x = {"field": "step", "type": "quantitative", "title": "env steps", "scale": {"domain": x_domain}}
    if x_domain is None:
        del x["scale"]
    y = {"field": "reward", "type": "quantitative", "title": "training reward (episode return)"}
    names, colors, means, seed_rows = [], [], [], []
    no_band = False
    for kind, label in RUN_LABELS.items():
        runs = [(e["seed"], e[kind]) for e in report["seeds"] if e.get(kind)]
        b = band([r["curve"] for _, r in runs], smoothing, points) if runs else pd.DataFrame()
        if b.empty:
            continue
        upper, lower = (b["high"], b["low"]) if band_kind == "ci" else (b["mean"] + b["std"], b["mean"] - b["std"])
        no_band |= bool(upper.isna().all())
        name = f"{label} (mean of {len(runs)} seed{'s' if len(runs) > 1 else ''})"
        names.append(name)
        colors.append(RUN_COLORS[kind])
        frame = pd.DataFrame(
            {"run": name, "step": b.step, "reward": b["mean"], "upper": upper, "lower": lower}
            | {"low": b["low"], "high": b["high"], "std": b["std"], "seeds": b["n"]}
        )
        has_ci = not b["low"].isna().all()
        means.insert(0, (records(frame), has_ci))  # drawn last-to-first, so the curriculum lies on top
        if show_seeds:
            for seed, run in runs:
                if run["curve"]:
                    curve = run["curve"]
                    smoothed = ema([p[1] for p in curve], smoothing)
                    seed_rows += [
                        {"run": label, "seed": f"seed {seed}", "step": p[0], "reward": float(r)}
                        for p, r in zip(curve, smoothed, strict=True)
                    ]
    title = f"mean over seeds; band: {BANDS[band_kind]}" + ("; no CI of a mean (see below)" if no_band else "")
    color = {
        "field": "run",
        "type": "nominal",
        "scale": {"domain": names, "range": colors},
        "legend": {
            "title": title,
            "orient": "bottom",
            "direction": "vertical",
            "labelLimit": 600,
            "titleLimit": 600,
            "symbolType": "stroke",
            "symbolStrokeWidth": 3,
            "symbolOpacity": 1,
        },
    }
    # one dataset per run, not a filter: Streamlit's Vega interprets a filter for every row
    datasets = {f"mean {i}": rows for i, (rows, _) in enumerate(means)}
    layers: list[dict] = []
    for i in range(len(means)):
        encoding = {"x": x, "y": {**y, "field": "upper"}, "y2": {"field": "lower"}, "color": color}
        layers.append(
            {
                "data": {"name": f"mean {i}"},
                "mark": {"type": "area", "opacity": 0.18, "clip": True},
                "encoding": encoding,
            }
        )
    for i, (_, has_ci) in enumerate(means):
        # a formatted tooltip writes null as 0.0: a run without a CI of its mean shows none
        interval = [
            {"field": "low", "type": "quantitative", "format": ".1f", "title": "95 % CI low"},
            {"field": "high", "type": "quantitative", "format": ".1f", "title": "95 % CI high"},
        ]
        tooltip = [
            {"field": "run", "type": "nominal"},
            {"field": "step", "type": "quantitative", "format": ",.0f"},
            {"field": "reward", "type": "quantitative", "format": ".1f", "title": "mean"},
            *(interval if has_ci else []),
            {"field": "std", "type": "quantitative", "format": ".1f"},
            {"field": "seeds", "type": "quantitative"},
        ]
        layers.append(
            {
                "data": {"name": f"mean {i}"},
                "mark": {"type": "line", "strokeWidth": 2.5, "clip": True},
                "encoding": {"x": x, "y": y, "color": color},
            }
        )
        layers.append(  # invisible points on the line, so that hovering anywhere along it reads its values
            {
                "data": {"name": f"mean {i}"},
                "mark": {"type": "point", "opacity": 0, "size": 80, "clip": True},
                "encoding": {"x": x, "y": y, "tooltip": tooltip},
            }
        )
    if seed_rows:
        seed_names = [f"seed {s}" for s in seeds(report)]
        datasets["seeds"] = seed_rows
        seed_layer = (
            {
                "data": {"name": "seeds"},
                "mark": {"type": "line", "strokeWidth": 1.2, "opacity": 0.8, "clip": True},
                "encoding": {
                    "x": x,
                    "y": y,
                    "detail": {"field": "run", "type": "nominal"},
                    "color": {
                        "field": "seed",
                        "type": "nominal",
                        "scale": {
                            "domain": seed_names,
                            "range": [SEED_COLORS[i % len(SEED_COLORS)] for i in range(len(seed_names))],
                        },
                        "legend": {"title": "seed", "orient": "right"},
                    },
                    "strokeDash": {
                        "field": "run",
                        "type": "nominal",
                        "scale": {"domain": list(RUN_LABELS.values()), "range": list(RUN_DASHES.values())},
                        "legend": {"title": "run (one seed)", "orient": "right", "symbolStrokeColor": "#444"},
                    },
                    "tooltip": [
                        {"field": "run", "type": "nominal"},
                        {"field": "seed", "type": "nominal"},
                        {"field": "step", "type": "quantitative", "format": ",.0f"},
                        {"field": "reward", "type": "quantitative", "format": ".1f"},
                    ],
                },
            },
        )
    if layers:
        layers[0]["params"] = [ZOOM]
    lane = phase_lane(report, phase_seed, x_domain)
    groups = [{"layer": layers}] if layers else []  # the runs' colours, apart from the seeds' own
    if seed_rows:
        groups.append({"layer": list(seed_layer)})
    return layer(
        *groups,
        *_lane_layers(lane, x),
        height=440,
        resolve={"scale": {"color": "independent"}},
        datasets=datasets,
    )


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
            marks.append((float(start), i + 1, e["seed"], combination_label(names, phase, escape=False)))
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


def _lane_layers(lane: Sequence[Mapping], x: Mapping) -> list[dict]:
    """The phase lane drawn: a dashed line per phase start, and each row of labels just above the plot."""
    if not lane:
        return []
    red = RUN_COLORS["curriculum"]
    out = [
        {
            "data": {"values": list(lane)},
            "mark": {"type": "rule", "strokeDash": [5, 4], "strokeWidth": 1, "color": red, "clip": True},
            "encoding": {"x": x, "tooltip": {"field": "hover", "type": "nominal"}},
        }
    ]
    for row in sorted({m["row"] for m in lane}):
        out.append(
            {
                "data": {"values": [m for m in lane if m["row"] == row]},
                "mark": {
                    "type": "text",
                    "align": "left",
                    "baseline": "bottom",
                    "dx": 2,
                    "fontSize": 10,
                    "color": red,
                    "y": -4 - 20 * row,
                    "clip": False,
                },
                "encoding": {
                    "x": x,
                    "text": {"field": "text", "type": "nominal"},
                    "tooltip": {"field": "hover", "type": "nominal"},
                },
            }
        )
    return out


def grid_curves_figure(report: Mapping, seed: int | None = None, smoothing: float = 0.0, points: int = 100) -> dict:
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
    domain, colors, rows = [], [], []
    for c in sorted(curves, key=lambda c: (levels[c], planning.index_vector(c, ordering))):
        b = band(curves[c], smoothing, points)
        if b.empty:
            continue
        name = combination_label(names, c, escape=False)
        domain.append(name)
        colors += sample_colors(PLASMA, [0.85 * levels[c] / top])
        rows += records({"combination": name, "step": s, "reward": r} for s, r in zip(b.step, b["mean"], strict=True))
    x = {"field": "step", "type": "quantitative", "title": "env steps"}
    y = {"field": "reward", "type": "quantitative", "title": "training reward (episode return)"}
    color = {
        "field": "combination",
        "type": "nominal",
        "scale": {"domain": domain, "range": colors},
        "legend": {"title": "combination (easy → hard)", "labelLimit": 300, "columns": 1 if len(domain) <= 24 else 2},
    }
    tooltip = [
        {"field": "combination", "type": "nominal"},
        {"field": "step", "type": "quantitative", "format": ",.0f"},
        {"field": "reward", "type": "quantitative", "format": ".1f"},
    ]
    return layer(
        {
            "params": [ZOOM],
            "mark": {"type": "line", "strokeWidth": 1.5},
            "encoding": {"x": x, "y": y, "color": color, "tooltip": tooltip},
        },
        height=420,
        data={"values": rows},
    )


def eval_spread_figure(report: Mapping) -> dict:
    """Every evaluation episode on the target, by seed and run, beside its mean: a box with all its points.

    The means in the tables are of these returns; the spread shows whether a difference in
    means is a few lucky episodes or all of them. The white tick is the mean; the dotted line
    is the target reward T.
    """
    rows = []
    for kind, label in RUN_LABELS.items():
        for entry in report["seeds"]:
            run = entry.get(kind)
            for r in (run or {}).get("eval_returns") or []:
                rows.append({"run": label, "seed": f"seed {entry['seed']}", "return": float(r)})
    shown = [label for kind, label in RUN_LABELS.items() if any(r["run"] == label for r in rows)]
    order = [f"seed {s}" for s in seeds(report)]  # the report's order: text would put seed 10 before seed 2
    x = {"field": "seed", "type": "nominal", "title": None, "sort": order, "axis": {"labelAngle": 0}}
    y = {
        "field": "return",
        "type": "quantitative",
        "title": "return of one evaluation episode",
        "scale": {"zero": False},
    }
    offset = {"field": "run", "type": "nominal", "scale": {"domain": shown}}
    color = {
        "field": "run",
        "type": "nominal",
        "scale": {"domain": shown, "range": [RUN_COLORS[k] for k, v in RUN_LABELS.items() if v in shown]},
        "legend": {"orient": "bottom", "title": None, "symbolOpacity": 1},
    }
    data = {"values": rows}
    layers = [
        {
            "data": data,
            "mark": {"type": "boxplot", "extent": "min-max", "opacity": 0.35, "size": 26},
            "encoding": {"x": x, "xOffset": offset, "y": y, "color": color},
        },
        {
            "data": data,
            "mark": {"type": "point", "filled": True, "size": 22, "opacity": 0.8},
            "encoding": {
                "x": x,
                "xOffset": offset,
                "y": y,
                "color": color,
                "tooltip": [
                    {"field": "run", "type": "nominal"},
                    {"field": "seed", "type": "nominal"},
                    {"field": "return", "type": "quantitative", "format": ".1f"},
                ],
            },
        },
        {
            "data": data,
            "mark": {"type": "tick", "color": "white", "thickness": 2, "size": 22},
            "encoding": {"x": x, "xOffset": offset, "y": {**y, "aggregate": "mean"}},
        },
    ]
    target = (report.get("summary") or {}).get("target_reward")
    if target is not None:
        mark = {"values": [{"return": target, "text": f"T = {target:g}"}]}
        layers.append(
            {
                "data": mark,
                "mark": {"type": "rule", "strokeDash": [2, 3], "color": "#666"},
                "encoding": {"y": {"field": "return", "type": "quantitative"}},
            }
        )
        layers.append(
            {
                "data": mark,
                "mark": {
                    "type": "text",
                    "align": "right",
                    "baseline": "bottom",
                    "x": "width",
                    "dy": -2,
                    "color": "#666",
                },
                "encoding": {"y": {"field": "return", "type": "quantitative"}, "text": {"field": "text"}},
            }
        )
    return layer(*layers, height=340)
