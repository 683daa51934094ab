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

__all__ = [
    "RUN_COLORS",
    "RUN_LABELS",
    "band",
    "curves_figure",
    "ema",
    "grid_curves_figure",
    "phase_boundaries",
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


def band(curves: Sequence[Sequence[Sequence[float]]], smoothing: float = 0.0, points: int = 200) -> pd.DataFrame:
    """Mean ± std over seeds of curves given as [[step, value], ...] on a common step grid.

    Each curve is smoothed (``ema``) in its own episode order, then linearly interpolated
    onto ``points`` evenly spaced steps from the earliest first step to the latest last
    step. A curve counts only inside its own step range (no extrapolation); ``n`` says how
    many curves cover each step. ``std`` is the population std (ddof 0), as in the summary.
    Columns: ``step``, ``mean``, ``std``, ``n``.
    """
    curves = [c for c in curves if len(c)]
    if not curves:
        return pd.DataFrame(columns=["step", "mean", "std", "n"])
    first = min(c[0][0] for c in curves)
    last = max(c[-1][0] for c in curves)
    grid = np.linspace(first, last, points if last > first else 1)
    stack = np.array(
        [
            np.interp(grid, [p[0] for p in c], ema([p[1] for p in c], smoothing), left=np.nan, right=np.nan)
            for c in curves
        ]
    )
    valid = ~np.isnan(stack)
    n = valid.sum(axis=0)
    covered = np.maximum(n, 1)
    mean = np.where(valid, stack, 0.0).sum(axis=0) / covered
    std = np.sqrt(np.where(valid, (stack - mean) ** 2, 0.0).sum(axis=0) / covered)
    mean, std = np.where(n > 0, mean, np.nan), np.where(n > 0, std, np.nan)
    return pd.DataFrame({"step": grid, "mean": mean, "std": std, "n": n})


def phase_boundaries(report: Mapping, seed: int | None = None, sep: str = "; ") -> list[tuple[float, str]]:
    """The steps where curriculum phases begin, each with its label: the phase's combination.

    With ``seed`` None, every seed's boundaries; phases shared by several seeds at one step
    are named once with their seeds, and different phases at one step are joined by ``sep``.
    """
    names = parameter_names(report)
    entries = report["seeds"] if seed is None else [seed_entry(report, seed)]
    at: dict[float, dict[str, list[int]]] = {}
    for e in entries:
        run = e.get("curriculum") or {}
        for start, phase in zip(run.get("phase_starts") or [], run.get("phases") or [], strict=False):
            at.setdefault(float(start), {}).setdefault(combination_label(names, phase), []).append(e["seed"])
    out = []
    for step in sorted(at):
        parts = []
        for label, which in at[step].items():
            if seed is not None:
                parts.append(label)
            else:
                parts.append(f"{label} (seed{'s' if len(which) > 1 else ''} {', '.join(map(str, which))})")
        out.append((step, sep.join(parts)))
    return out


def curves_figure(
    report: Mapping,
    smoothing: float = 0.0,
    show_seeds: bool = False,
    phase_seed: int | None = None,
    points: int = 200,
    whole_design_cost: bool = False,
) -> go.Figure:
    """Training reward against env steps for the three runs: mean ± std over seeds, seeds on request.

    Vertical lines mark where the curriculum's phases begin (``phase_seed``'s, or every seed's).
    The vanilla run charged with the design cost is usually many times longer than t, so the
    x axis first shows the steps of the curriculum run; ``whole_design_cost`` shows all of it.
    """
    fig = go.Figure()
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
        fig.add_trace(
            go.Scatter(
                x=steps + steps[::-1],
                y=list(b["mean"] + b["std"]) + list(b["mean"] - b["std"])[::-1],
                fill="toself",
                fillcolor=rgba(color, 0.18),
                line={"width": 0},
                hoverinfo="skip",
                legendgroup=kind,
                showlegend=False,
                name=f"{label} ± std",
            )
        )
        fig.add_trace(
            go.Scatter(
                x=steps,
                y=b["mean"],
                mode="lines",
                line={"color": color, "width": 2.5},
                legendgroup=kind,
                legendrank=100 * rank,
                name=f"{label} (mean of {len(runs)} seed{'s' if len(runs) > 1 else ''})",
                customdata=np.stack([b["std"], b["n"]], axis=1),
                hovertemplate="step %{x:.0f}<br>mean %{y:.4g} ± %{customdata[0]:.3g}"
                " (n=%{customdata[1]})<extra></extra>",
            )
        )
        if show_seeds:
            for i, (seed, run) in enumerate(runs):
                if not run["curve"]:
                    continue
                fig.add_trace(
                    go.Scatter(
                        x=[p[0] for p in run["curve"]],
                        y=ema([p[1] for p in run["curve"]], smoothing),
                        mode="lines",
                        line={"color": color, "width": 1, "dash": "dot"},
                        opacity=0.6,
                        legendgroup=kind,
                        legendrank=100 * rank + 1 + i,
                        name=f"{label}, seed {seed}",
                    )
                )
    # one line per phase: rotated, the lines stand side by side, and the plot is made tall enough for the longest
    boundaries = phase_boundaries(report, phase_seed, sep="<br>")
    longest = max((len(line) for _, label in boundaries for line in label.split("<br>")), default=0)
    for step, label in boundaries:
        fig.add_vline(
            x=step,
            line={"color": RUN_COLORS["curriculum"], "dash": "dash", "width": 1},
            annotation={"text": label, "textangle": -90, "font": {"size": 10}, "xanchor": "left", "yanchor": "top"},
            annotation_position="top right",
        )
    t = max((e["curriculum"]["timesteps"] for e in report["seeds"] if e.get("curriculum")), default=None)
    if t and not whole_design_cost:
        fig.update_xaxes(range=[0, 1.03 * t])
    fig.update_layout(
        xaxis_title="env steps",
        yaxis_title="training reward (episode return)",
        height=max(520, 160 + 6 * longest),
        legend={"orientation": "h", "y": -0.18},
        margin={"t": 30},
        hovermode="closest",
    )
    return fig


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
