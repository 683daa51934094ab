"""The dashboard's figures, graphs and tables, built from an experiment report.

Pure builders: no ``st.*`` calls. Each takes the dict of ``engine.results.experiment_report``
(the shape of ``python -m engine show --json``) and returns a plotly figure, a pyvis HTML
document, a pandas DataFrame or the standalone report HTML, so the pages read like a
description of the UI and everything drawn here is unit-tested without a browser.

Every label drawn into HTML goes through ``html.escape``, although validation already
restricts parameter names to identifiers and values to numbers.
"""

from __future__ import annotations

import html
import itertools
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd
import plotly.graph_objects as go
import yaml
from plotly.colors import sample_colorscale
from plotly.subplots import make_subplots
from pyvis.network import Network

__all__ = [
    "RUN_LABELS",
    "GraphView",
    "alternatives_table",
    "band",
    "combo_label",
    "covering_edges",
    "curves_figure",
    "edge_table",
    "effect_sizes",
    "effect_sizes_figure",
    "ema",
    "external_resources",
    "graph_height",
    "graph_html",
    "graph_nodes",
    "grid_curves_figure",
    "marginal_means_figure",
    "marginal_means_table",
    "mean_ordering",
    "ordering_disagreements",
    "parameter_names",
    "path_counts",
    "phase_boundaries",
    "phases_table",
    "report_html",
    "report_tables",
    "results_table",
    "reward_grid",
    "reward_heatmap",
    "seed_entry",
    "seed_paths",
    "seeds",
    "transfer_matrix",
    "transfer_matrix_figure",
    "value_text",
]

Combo = tuple[float, ...]

RUN_LABELS = {
    "curriculum": "curriculum run",
    "vanilla": "vanilla run (same t)",
    "vanilla_full_cost": "vanilla run (t + design cost)",
}
"""The three training runs of the comparison, by their key in a seed's report entry."""

RUN_COLORS = {"curriculum": "#d62728", "vanilla": "#1f77b4", "vanilla_full_cost": "#7f7f7f"}
PATH_COLOR = "#d62728"
ALTERNATIVE_COLOR = "#ff7f0e"
EDGE_COLOR = "rgba(110, 110, 110, 0.45)"
COLORSCALE = "Viridis"

_EXTERNAL = re.compile(r"<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)\s*=\s*[\"']?\s*(?:https?:)?//", re.IGNORECASE)


# --- the report's vocabulary -----------------------------------------------------------


def parameter_names(report: Mapping) -> list[str]:
    """The parameter names, in the order the spec declares them."""
    return list(report["spec"]["parameters"])


def seeds(report: Mapping) -> list[int]:
    """The experiment's seeds, in spec order."""
    return [entry["seed"] for entry in report["seeds"]]


def seed_entry(report: Mapping, seed: int) -> dict:
    """One seed's entry of the report.

    Raises
    ------
    ValueError
        If the experiment has no such seed.
    """
    for entry in report["seeds"]:
        if entry["seed"] == seed:
            return entry
    raise ValueError(f"seed {seed!r} is not one of the experiment's seeds {seeds(report)}")


def value_text(value: float) -> str:
    """A value as people write it: ``10`` rather than ``10.0``, all digits when they matter."""
    short = f"{value:g}"
    return short if float(short) == float(value) else repr(float(value))


def combo_label(names: Sequence[str], combination: Mapping | Sequence[float], sep: str = ", ") -> str:
    """``g=10, m=1.4``: a combination (mapping or tuple in parameter order), escaped for HTML."""
    values = [combination[n] for n in names] if isinstance(combination, Mapping) else list(combination)
    return sep.join(f"{html.escape(str(n))}={html.escape(value_text(v))}" for n, v in zip(names, values, strict=True))


def _combo(names: Sequence[str], combination: Mapping) -> Combo:
    return _combo_reader(names)(combination)


def _combo_reader(names: Sequence[str]) -> Callable[[Mapping], Combo]:
    """``_combo`` for many combinations of one report: a 256-node report holds 131 072 evaluations."""
    if len(names) == 1:
        name = names[0]
        return lambda combination: (float(combination[name]),)
    values = itemgetter(*names)
    return lambda combination: tuple(map(float, values(combination)))


def _is_pooled(report: Mapping) -> bool:
    return report["spec"].get("mode") == "pooled"


def _train_rewards(entry: Mapping, names: Sequence[str]) -> dict[Combo, float]:
    combo = _combo_reader(names)
    return {combo(r["combination"]): r["reward"] for r in entry["train_rewards"]}


def _all_combos(report: Mapping) -> list[Combo]:
    return [tuple(float(v) for v in c) for c in itertools.product(*report["spec"]["parameters"].values())]


# --- ordering -------------------------------------------------------------------------


def _seed_marginal_means(report: Mapping, entry: Mapping) -> dict[str, dict[float, float]] | None:
    """The stored marginal means of a seed; computed from its rewards before its plan is stored."""
    if entry.get("marginal_means"):
        return {n: {float(v): m for v, m in vm.items()} for n, vm in entry["marginal_means"].items()}
    names = parameter_names(report)
    rewards = _train_rewards(entry, names)
    combos = _all_combos(report)
    if not combos or any(c not in rewards for c in combos):
        return None
    out: dict[str, dict[float, float]] = {}
    for i, (name, values) in enumerate(report["spec"]["parameters"].items()):
        out[name] = {}
        for v in map(float, values):
            chosen = [r for c, r in rewards.items() if c[i] == v]
            out[name][v] = math.fsum(chosen) / len(chosen)
    return out


def marginal_means_table(report: Mapping) -> pd.DataFrame:
    """Each parameter value's marginal mean training reward: mean and std over seeds, and per seed.

    Columns: ``parameter``, ``value``, ``rank`` (0 = easiest, by the mean over seeds; ties
    keep the spec's order), ``mean``, ``std`` (population std over seeds, as the summary's),
    ``seeds`` (how many seeds have it) and one ``seed <s>`` column per seed. Rows go
    parameter by parameter in spec order, each easy to hard. Empty before any seed's
    grid is complete.
    """
    per_seed = {e["seed"]: _seed_marginal_means(report, e) for e in report["seeds"]}
    per_seed = {s: m for s, m in per_seed.items() if m is not None}
    rows = []
    for name, values in report["spec"]["parameters"].items():
        block = []
        for order, v in enumerate(map(float, values)):
            got = [per_seed[s][name][v] for s in per_seed]
            if not got:
                continue
            row = {"parameter": name, "value": v, "mean": float(np.mean(got)), "std": float(np.std(got))}
            row["seeds"] = len(got)
            row.update({f"seed {s}": per_seed[s][name][v] for s in per_seed})
            block.append((order, row))
        block.sort(key=lambda item: (-item[1]["mean"], item[0]))
        for rank, (_, row) in enumerate(block):
            rows.append({**row, "rank": rank})
    columns = ["parameter", "value", "rank", "mean", "std", "seeds", *[f"seed {s}" for s in per_seed]]
    return pd.DataFrame(rows, columns=columns)


def ordering_disagreements(report: Mapping) -> dict[str, dict[int, list[float]]]:
    """The parameters whose stored ordering differs between seeds, with each seed's ordering of them."""
    orderings = {e["seed"]: e["ordering"] for e in report["seeds"] if e.get("ordering")}
    out = {}
    for name in parameter_names(report):
        by_seed = {s: [float(v) for v in o[name]] for s, o in orderings.items()}
        if len({tuple(v) for v in by_seed.values()}) > 1:
            out[name] = by_seed
    return out


def mean_ordering(report: Mapping) -> dict[str, list[float]]:
    """Each parameter's values easy to hard by their mean marginal mean (the spec's order before the grid ends)."""
    table = marginal_means_table(report)
    if table.empty:
        return {n: [float(v) for v in vs] for n, vs in report["spec"]["parameters"].items()}
    return {n: list(table[table.parameter == n].sort_values("rank").value) for n in parameter_names(report)}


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
        labels = [html.escape(value_text(v)) for v in block.value]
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
    grid.index = [value_text(v) for v in grid.index]
    grid.columns = [value_text(v) for v in grid.columns]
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


# --- the curriculum graph -------------------------------------------------------------


@dataclass(frozen=True)
class GraphView:
    """The Graph page's switches."""

    show_alternatives: bool = False
    """Also draw the next-best paths (dashed)."""
    covering_only: bool = False
    """Draw only the covering edges (the transitive reduction) plus the paths shown: for big grids."""
    max_weight: float | None = None
    """Hide edges heavier than this; the paths shown are always drawn."""


def _ordering(report: Mapping, entry: Mapping) -> dict[str, list[float]]:
    if entry.get("ordering"):
        return {n: [float(v) for v in vs] for n, vs in entry["ordering"].items()}
    return mean_ordering(report)


def _index_vector(combo: Combo, ordering: Mapping[str, Sequence[float]]) -> tuple[int, ...]:
    return tuple(list(vs).index(v) for v, vs in zip(combo, ordering.values(), strict=True))


def _index_vectors(combos: Iterable[Combo], ordering: Mapping[str, Sequence[float]]) -> dict[Combo, tuple[int, ...]]:
    """``_index_vector`` of many combinations at once."""
    positions = []
    for values in ordering.values():
        position: dict[float, int] = {}
        for i, v in enumerate(values):
            position.setdefault(v, i)
        positions.append(position)
    out = {}
    for c in combos:
        if c not in out:
            try:
                out[c] = tuple(p[v] for v, p in zip(c, positions, strict=True))
            except KeyError:
                out[c] = _index_vector(c, ordering)  # raises the ValueError that names the value
    return out


def _evaluations(report: Mapping, seed: int | None, own_only: bool = False) -> dict[tuple[Combo, Combo], float]:
    """Eval(M_a, b) of one seed, or the mean over seeds (None): what a pooled plan's weights come from.

    ``own_only`` keeps only Eval(M_a, a), the diagonal, for a fraction of the work.
    """
    names = parameter_names(report)
    combo = _combo_reader(names)
    entries = report["seeds"] if seed is None else [seed_entry(report, seed)]
    if len(entries) == 1:  # each pair once
        return {
            (combo(ev["trained_on"]), combo(ev["evaluated_on"])): float(ev["reward"])
            for ev in entries[0]["evaluations"]
            if not own_only or ev["trained_on"] == ev["evaluated_on"]
        }
    sums: dict[tuple[Combo, Combo], list[float]] = {}
    for e in entries:
        for ev in e["evaluations"]:
            a, b = ev["trained_on"], ev["evaluated_on"]
            if own_only and a != b:
                continue
            sums.setdefault((combo(a), combo(b)), []).append(ev["reward"])
    return {p: math.fsum(v) / len(v) for p, v in sums.items() if len(v) == len(entries)}


def _path(entry: Mapping, names: Sequence[str]) -> list[Combo]:
    combo = _combo_reader(names)
    return [combo(c) for c in entry.get("path") or []]


def _alternatives(entry: Mapping, names: Sequence[str]) -> list[tuple[list[Combo], float]]:
    combo = _combo_reader(names)
    return [([combo(c) for c in a["path"]], a["cost"]) for a in entry.get("alternatives") or []]


def _edges(entry: Mapping, names: Sequence[str]) -> dict[tuple[Combo, Combo], float]:
    combo = _combo_reader(names)
    return {(combo(e["source"]), combo(e["target"])): e["weight"] for e in entry.get("edges") or []}


def covering_edges(pairs: Sequence[tuple[Any, Any]]) -> set[tuple[Any, Any]]:
    """The covering edges of a DAG (its transitive reduction): the Hasse diagram of the easy→hard order.

    >>> sorted(covering_edges([("a", "b"), ("b", "c"), ("a", "c")]))
    [('a', 'b'), ('b', 'c')]
    """
    graph = nx.DiGraph(list(pairs))
    return set(nx.transitive_reduction(graph).edges)


def graph_nodes(report: Mapping, seed: int) -> pd.DataFrame:
    """Every combination as a node: label, index vector, level, own evaluation, training reward, phase.

    ``level`` is the sum of the index vector (0 = easiest); ``own evaluation`` is
    Eval(M_a, a) (the mean over seeds in pooled mode, like the weights); ``phase`` is the
    node's position on the chosen path (1 = first), empty off the path. Sorted easy → hard.
    """
    names = parameter_names(report)
    entry = seed_entry(report, seed)
    ordering = _ordering(report, entry)
    evals = _evaluations(report, None if _is_pooled(report) else seed, own_only=True)
    rewards = _train_rewards(entry, names)
    phase = {c: i for i, c in enumerate(_path(entry, names), start=1)}
    combos = _all_combos(report)
    indices = _index_vectors(combos, ordering)
    rows = []
    for c in combos:
        index = indices[c]
        rows.append(
            {
                "combination": combo_label(names, c),
                "index vector": str(index),
                "level": sum(index),
                "own evaluation": evals.get((c, c), math.nan),
                "training reward": rewards.get(c, math.nan),
                "phase": phase.get(c),
                "_combo": c,
                "_index": index,
            }
        )
    rows.sort(key=lambda r: (r["level"], r["_index"]))
    out = pd.DataFrame(rows)
    out["phase"] = out["phase"].astype("Int64")
    return out


def edge_table(report: Mapping, seed: int) -> pd.DataFrame:
    """The curriculum graph's edges with W(a→b) = Eval(M_a, a) − Eval(M_a, b), easy → hard.

    Columns: ``source``, ``target``, ``weight``, ``normalised`` (0 = lightest edge, 1 =
    heaviest), ``on path``, ``alternative`` (the best alternative path it lies on, 1 =
    next best; empty if none) and ``covering`` (whether it is a covering edge).
    """
    names = parameter_names(report)
    entry = seed_entry(report, seed)
    weights = _edges(entry, names)
    columns = ["source", "target", "weight", "normalised", "on path", "alternative", "covering"]
    if not weights:
        return pd.DataFrame(columns=columns)
    path = _path(entry, names)
    on_path = set(itertools.pairwise(path))
    alternative: dict[tuple[Combo, Combo], int] = {}
    for rank, (alt, _) in enumerate(_alternatives(entry, names), start=1):
        for pair in itertools.pairwise(alt):
            alternative.setdefault(pair, rank)
    cover = covering_edges(list(weights))
    low, high = min(weights.values()), max(weights.values())
    ordering = _ordering(report, entry)
    ends = [c for pair in weights for c in pair]
    index = _index_vectors(ends, ordering)
    label = {c: combo_label(names, c) for c in index}
    rows = [
        {
            "source": label[a],
            "target": label[b],
            "weight": w,
            "normalised": (w - low) / (high - low) if high > low else 0.5,
            "on path": (a, b) in on_path,
            "alternative": alternative.get((a, b)),
            "covering": (a, b) in cover,
            "_key": (index[a], index[b]),
        }
        for (a, b), w in weights.items()
    ]
    rows.sort(key=lambda r: r["_key"])
    out = pd.DataFrame(rows).drop(columns="_key")
    out["alternative"] = out["alternative"].astype("Int64")
    return out[columns]


def _colors(values: Sequence[float]) -> tuple[list[str], float, float]:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    low, high = (min(finite), max(finite)) if finite else (0.0, 1.0)
    span = high - low
    scaled = [0.5 if not (v is not None and math.isfinite(v)) or span == 0 else (v - low) / span for v in values]
    return sample_colorscale(COLORSCALE, scaled), low, high


def _spacing(n_names: int, nodes: pd.DataFrame) -> tuple[float, float, int]:
    """Column and row spacing, and the canvas height, so the drawing roughly fills a wide canvas."""
    dy = 34 + 16 * n_names  # room for one label line per parameter
    tallest = int(nodes.groupby("level").size().max())
    columns = max(1, int(nodes.level.max()))
    dx = max(120 + 45 * n_names, 1.6 * tallest * dy / columns)
    return dx, dy, min(max(160 + tallest * dy, 320), 680)


def graph_height(report: Mapping, seed: int) -> int:
    """The canvas height (px) ``graph_html`` picks for this seed's graph when not told one."""
    return _spacing(len(parameter_names(report)), graph_nodes(report, seed))[2]


def graph_html(report: Mapping, seed: int, view: GraphView | None = None, height: int | None = None) -> str:
    """The curriculum graph as a standalone pyvis (vis-network) HTML document that works offline.

    Positions are computed here, easy → hard from left to right (x from the level, the
    sum of the index vector; nodes of one level spread along y), and physics is off, so
    256 nodes draw at once. Nodes are coloured by their own evaluation reward; edge width
    grows with the normalised weight and the hover shows the weight; the chosen path is
    drawn red and thick, alternatives (on request) orange and dashed.
    """
    view = view or GraphView()
    names = parameter_names(report)
    entry = seed_entry(report, seed)
    nodes = graph_nodes(report, seed)
    edges = edge_table(report, seed)
    path = _path(entry, names)
    path_pairs = set(itertools.pairwise(path))
    alternatives = _alternatives(entry, names) if view.show_alternatives else []
    alt_pairs: dict[tuple[Combo, Combo], int] = {}
    for rank, (alt, _) in enumerate(alternatives, start=1):
        for pair in itertools.pairwise(alt):
            alt_pairs.setdefault(pair, rank)

    dx, dy, auto_height = _spacing(len(names), nodes)
    height = height or auto_height
    net = Network(height=f"{height}px", width="100%", directed=True, cdn_resources="in_line", bgcolor="#ffffff")
    colors, low, high = _colors(list(nodes["own evaluation"]))
    ids = {}
    for level, group in nodes.groupby("level", sort=True):
        for j, (i, node) in enumerate(group.iterrows()):
            ids[node["_combo"]] = i
            on_path = not pd.isna(node["phase"])
            own, reward = node["own evaluation"], node["training reward"]
            title = "\n".join(
                [
                    combo_label(names, node["_combo"]),
                    f"index vector {node['index vector']}, level {level}",
                    f"own evaluation Eval(M_a, a) = {own:.4g}",
                    f"training reward = {reward:.4g}",
                    *([f"phase {node['phase']} of the path"] if on_path else []),
                ]
            )
            net.add_node(
                i,
                label=combo_label(names, node["_combo"], sep="\n"),
                title=title,
                x=float(level * dx),
                y=float((j - (len(group) - 1) / 2) * dy),
                shape="dot",
                size=16 if on_path else 11,
                borderWidth=4 if on_path else 1,
                color={
                    "background": colors[i],
                    "border": PATH_COLOR if on_path else "#444444",
                    "highlight": {"background": colors[i], "border": "#000000"},
                },
                font={"size": 13, "face": "sans-serif"},
            )
    names_of = dict(zip(nodes["combination"], nodes["_combo"], strict=True))
    columns = ["source", "target", "weight", "normalised", "covering"]
    for source, target, weight, norm, covering in zip(*(edges[c] for c in columns), strict=True):
        pair = (names_of[source], names_of[target])
        on_path, alt = pair in path_pairs, alt_pairs.get(pair)
        if not (on_path or alt):
            if view.covering_only and not covering:
                continue
            if view.max_weight is not None and weight > view.max_weight:
                continue
        # ordinary 1-5 px, alternatives a little wider, the path always wider than any other edge (6-9 px)
        where = "on the path" if on_path else f"on alternative {alt}" if alt else ""
        net.add_edge(
            ids[pair[0]],
            ids[pair[1]],
            title=f"{source} → {target}\nW = {weight:.4g}" + (f"\n{where}" if where else ""),
            width=6.0 + 3.0 * norm if on_path else 1.5 + 4.0 * norm if alt else 1.0 + 4.0 * norm,
            color=PATH_COLOR if on_path else ALTERNATIVE_COLOR if alt else EDGE_COLOR,
            dashes=bool(alt) and not on_path,
        )
    net.set_options(
        json.dumps(
            {
                "physics": {"enabled": False},
                "layout": {"improvedLayout": False},
                "edges": {"smooth": False, "arrows": {"to": {"enabled": True, "scaleFactor": 0.6}}},
                "interaction": {"hover": True, "tooltipDelay": 120, "hideEdgesOnDrag": len(edges) > 2000},
            }
        )
    )
    doc = _strip_external(net.generate_html())
    return doc.replace("<body>", "<body>" + _graph_legend(low, high), 1)


def _graph_legend(low: float, high: float) -> str:
    stops = ", ".join(sample_colorscale(COLORSCALE, [i / 8 for i in range(9)]))
    return (
        '<div style="font: 12px sans-serif; margin: 0 0 4px 2px; color: #333;">'
        f"own evaluation {html.escape(f'{low:.4g}')} "
        f'<span style="display:inline-block; width:120px; height:10px; vertical-align:middle; '
        f'background: linear-gradient(to right, {stops});"></span> {html.escape(f"{high:.4g}")}'
        f' &nbsp; <span style="color:{PATH_COLOR}; font-weight:bold;">━ path</span>'
        f' &nbsp; <span style="color:{ALTERNATIVE_COLOR};">┅ alternative</span>'
        " &nbsp; edge width: normalised weight · hover for W</div>"
    )


def _strip_external(doc: str) -> str:
    """Drop what pyvis's template loads from the network even with inlined resources.

    Bootstrap (CDN) styles menus the graph does not use; a commented-out script tag and the
    source-map hint would only confuse a check for external resources; empty headings take space.
    """
    doc = re.sub(r"<link\b[^>]*bootstrap[^>]*>", "", doc, flags=re.IGNORECASE | re.DOTALL)
    doc = re.sub(r"<script\b[^>]*bootstrap[^>]*>\s*</script>", "", doc, flags=re.IGNORECASE | re.DOTALL)
    doc = re.sub(r"<!-- <link rel=\"stylesheet\" href=\"\.\./node_modules.*?-->", "", doc, flags=re.DOTALL)
    doc = re.sub(r"<center>\s*<h1></h1>\s*</center>", "", doc)
    doc = doc.replace("//# sourceMappingURL=vis-network.min.js.map", "")
    found = external_resources(doc)
    if found:
        raise RuntimeError(f"the graph HTML still loads {found[0]!r}; it must work offline")
    return doc


def external_resources(doc: str) -> list[str]:
    """The tags of an HTML document that load something over the network (script/link/img/iframe URLs)."""
    return [m.group(0) for m in _EXTERNAL.finditer(doc)]


def transfer_matrix(report: Mapping, seed: int | None) -> pd.DataFrame:
    """Eval(M_a, b): rows the combination trained on, columns the one evaluated on, both easy → hard.

    ``seed`` None averages over seeds. Pairs that were not evaluated are NaN.
    """
    names = parameter_names(report)
    entry = seed_entry(report, seed if seed is not None else seeds(report)[0])
    ordering = _ordering(report, entry)
    index = _index_vectors(_all_combos(report), ordering)
    combos = sorted(index, key=lambda c: (sum(index[c]), index[c]))
    evals = _evaluations(report, seed)
    labels = [combo_label(names, c) for c in combos]
    position = {c: i for i, c in enumerate(combos)}
    values = np.full((len(combos), len(combos)), math.nan)
    for (a, b), reward in evals.items():
        if a in position and b in position:
            values[position[a], position[b]] = reward
    out = pd.DataFrame(values, index=labels, columns=labels)
    out.index.name, out.columns.name = "trained on", "evaluated on"
    return out


def transfer_matrix_figure(matrix: pd.DataFrame) -> go.Figure:
    """The transfer matrix as a heatmap; the diagonal is each model's own evaluation."""
    n = len(matrix)
    fig = go.Figure(
        go.Heatmap(
            z=matrix.to_numpy(dtype=float),
            x=list(matrix.columns),
            y=list(matrix.index),
            colorscale=COLORSCALE,
            colorbar={"title": {"text": "Eval(M_a, b)"}},
            hovertemplate="trained on %{y}<br>evaluated on %{x}<br>Eval = %{z:.4g}<extra></extra>",
            texttemplate="%{z:.4g}" if n <= 12 else None,
        )
    )
    size = min(900, 260 + 22 * n)
    fig.update_layout(
        xaxis={"title": "evaluated on b (easy → hard)", "type": "category", "showticklabels": n <= 40},
        yaxis={
            "title": "trained on a (easy → hard)",
            "type": "category",
            "autorange": "reversed",
            "showticklabels": n <= 40,
        },
        height=size,
        margin={"t": 30},
    )
    return fig


def phases_table(report: Mapping, seed: int) -> pd.DataFrame:
    """The chosen path as phases: combination, index vector, weight of the edge into it, and the run's steps.

    ``starts at`` and ``steps`` come from the seed's curriculum run, empty before it ran.
    """
    names = parameter_names(report)
    entry = seed_entry(report, seed)
    path = _path(entry, names)
    weights = _edges(entry, names)
    ordering = _ordering(report, entry)
    run = entry.get("curriculum") or {}
    starts = run.get("phase_starts") or []
    total = run.get("timesteps")
    rows = []
    for i, c in enumerate(path):
        start = starts[i] if i < len(starts) else None
        end = starts[i + 1] if i + 1 < len(starts) else total
        rows.append(
            {
                "phase": i + 1,
                "combination": combo_label(names, c),
                "index vector": str(_index_vector(c, ordering)),
                "weight in": weights.get((path[i - 1], c)) if i else None,
                "starts at": start,
                "steps": end - start if start is not None and end is not None else None,
            }
        )
    out = pd.DataFrame(rows, columns=["phase", "combination", "index vector", "weight in", "starts at", "steps"])
    for col in ("starts at", "steps"):
        out[col] = out[col].astype("Int64")
    out["weight in"] = out["weight in"].astype(float)
    return out


def _path_text(names: Sequence[str], path: Sequence[Mapping]) -> str:
    return " → ".join(f"({combo_label(names, c)})" for c in path)


def planned_seeds(report: Mapping) -> list[int]:
    """The seeds whose path is planned already."""
    return [s for s in seeds(report) if seed_entry(report, s).get("path")]


def seed_paths(report: Mapping) -> pd.DataFrame:
    """Each seed's chosen path: ``seed``, ``path`` (as text), ``phases`` and ``cost``."""
    names = parameter_names(report)
    rows = [
        {"seed": e["seed"], "path": _path_text(names, e["path"]), "phases": len(e["path"]), "cost": e["path_cost"]}
        for e in report["seeds"]
        if e.get("path")
    ]
    return pd.DataFrame(rows, columns=["seed", "path", "phases", "cost"])


def alternatives_table(report: Mapping, seed: int) -> pd.DataFrame:
    """The seed's chosen path and the next-best ones: ``rank`` (0 = chosen), ``path``, ``phases``, ``cost``."""
    names = parameter_names(report)
    entry = seed_entry(report, seed)
    paths = [{"path": entry.get("path") or [], "cost": entry.get("path_cost")}, *(entry.get("alternatives") or [])]
    rows = [
        {"rank": i, "path": _path_text(names, p["path"]), "phases": len(p["path"]), "cost": p["cost"]}
        for i, p in enumerate(paths)
        if p["path"]
    ]
    return pd.DataFrame(rows, columns=["rank", "path", "phases", "cost"])


def path_counts(report: Mapping) -> pd.DataFrame:
    """How often each path was chosen over the seeds.

    Columns: ``path``, ``seeds`` (how many chose it), ``share``, ``which`` (those seeds) and ``mean cost``.
    """
    per_seed = seed_paths(report)
    columns = ["path", "seeds", "share", "which", "mean cost"]
    if per_seed.empty:
        return pd.DataFrame(columns=columns)
    grouped = per_seed.groupby("path", sort=False).agg(
        seeds=("seed", "size"), which=("seed", lambda s: ", ".join(map(str, s))), cost=("cost", "mean")
    )
    grouped = grouped.reset_index().rename(columns={"cost": "mean cost"})
    grouped["share"] = grouped["seeds"] / len(per_seed)
    return grouped.sort_values("seeds", ascending=False, kind="stable").reset_index(drop=True)[columns]


# --- curves ---------------------------------------------------------------------------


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


def _rgba(color: str, alpha: float) -> str:
    color = color.lstrip("#")
    r, g, b = (int(color[i : i + 2], 16) for i in (0, 2, 4))
    return f"rgba({r}, {g}, {b}, {alpha})"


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
            at.setdefault(float(start), {}).setdefault(combo_label(names, phase), []).append(e["seed"])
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
                fillcolor=_rgba(color, 0.18),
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
    ordering = _ordering(report, entry)
    curves: dict[Combo, list] = {}
    for e in report["seeds"] if seed is None else [entry]:
        for g in e["grid_curves"]:
            curves.setdefault(_combo(names, g["combination"]), []).append(g["curve"])
    levels = {c: sum(_index_vector(c, ordering)) for c in curves}
    top = max(levels.values(), default=0) or 1
    fig = go.Figure()
    for c in sorted(curves, key=lambda c: (levels[c], _index_vector(c, ordering))):
        b = band(curves[c], smoothing, points)
        if b.empty:
            continue
        fig.add_trace(
            go.Scatter(
                x=b.step,
                y=b["mean"],
                mode="lines",
                line={"color": sample_colorscale("Plasma", [0.85 * levels[c] / top])[0], "width": 1.5},
                name=combo_label(names, c),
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


def results_table(report: Mapping) -> pd.DataFrame:
    """The final evaluation on the target per seed, then its mean and std over seeds.

    Index: ``seed <s>``, ``mean``, ``std`` (population std, as the summary's). Columns:
    ``t`` (steps the curriculum used), the evaluation rewards of the three runs and of the
    grid model trained on the target, and the improvement I (a fraction) against vanilla
    with the same t and against vanilla charged with the design cost.
    """
    columns = {
        "timesteps": "t",
        "curriculum": "curriculum",
        "vanilla": "vanilla (t)",
        "vanilla_full_cost": "vanilla (t + design)",
        "grid_target": "grid on target",
        "improvement": "improvement I",
        "improvement_full_cost": "I vs t + design",
    }
    summary = report.get("summary") or {}
    per_seed = summary.get("per_seed") or []
    if not per_seed:
        return pd.DataFrame(columns=list(columns.values()))
    rows = {f"seed {r['seed']}": {label: r.get(key) for key, label in columns.items()} for r in per_seed}
    for stat in ("mean", "std"):
        rows[stat] = {label: (summary.get(key) or {}).get(stat, math.nan) for key, label in columns.items()}
    out = pd.DataFrame.from_dict(rows, orient="index").astype(float)
    out.index.name = "seed"
    return out


# --- the report -----------------------------------------------------------------------


def report_tables(report: Mapping) -> dict[str, pd.DataFrame]:
    """Every table of the report by file stem: what the CSV and JSON downloads hold."""
    names = parameter_names(report)
    rewards = [
        {"seed": e["seed"], **r["combination"], "training reward": r["reward"]}
        for e in report["seeds"]
        for r in e["train_rewards"]
    ]
    evaluations = [
        {
            "seed": e["seed"],
            **{f"trained_on.{n}": ev["trained_on"][n] for n in names},
            **{f"evaluated_on.{n}": ev["evaluated_on"][n] for n in names},
            "reward": ev["reward"],
        }
        for e in report["seeds"]
        for ev in e["evaluations"]
    ]
    edges = [edge_table(report, s).assign(seed=s) for s in seeds(report)]
    phases = [phases_table(report, s).assign(seed=s) for s in seeds(report)]
    return {
        "results": results_table(report).reset_index(),
        "marginal_means": marginal_means_table(report),
        "effect_sizes": effect_sizes(report),
        "training_rewards": pd.DataFrame(rewards, columns=["seed", *names, "training reward"]),
        "evaluations": pd.DataFrame(evaluations),
        "edges": pd.concat(edges, ignore_index=True) if edges else pd.DataFrame(),
        "phases": pd.concat(phases, ignore_index=True) if phases else pd.DataFrame(),
        "paths": path_counts(report),
    }


def _as_percent(frame: pd.DataFrame, columns: Sequence[str]) -> pd.DataFrame:
    out = frame.copy()
    for col in columns:
        out[col] = [f"{v:+.1%}" if isinstance(v, float) and math.isfinite(v) else "" for v in frame[col]]
    return out


def _table_html(frame: pd.DataFrame, index: bool = False) -> str:
    return frame.to_html(index=index, escape=True, na_rep="", float_format=lambda v: f"{v:.6g}", border=0)


_REPORT_CSS = """
body { font-family: system-ui, sans-serif; margin: 24px auto; max-width: 1200px; color: #222; padding: 0 16px; }
h1 { margin-bottom: 4px; } h2 { margin-top: 32px; border-bottom: 1px solid #ddd; padding-bottom: 4px; }
table { border-collapse: collapse; font-size: 13px; margin: 8px 0; }
th, td { padding: 3px 8px; border-bottom: 1px solid #eee; text-align: right; }
th { background: #f6f6f6; } pre { background: #f6f6f6; padding: 12px; overflow-x: auto; font-size: 12px; }
.muted { color: #666; } iframe { border: 1px solid #ddd; width: 100%; }
"""


def report_html(report: Mapping, seed: int | None = None) -> str:
    """The whole experiment as one standalone HTML file that works offline.

    Spec, ordering (marginal means, effect sizes), the curriculum graph of ``seed`` (default
    the first) with its path and phases, the path counts over seeds, the curves and the
    results table. plotly.js is inlined once; the pyvis graph, with vis-network inlined,
    sits in an ``iframe srcdoc``; no tag loads anything from the network.
    """
    seed = seeds(report)[0] if seed is None else seed
    figures = [marginal_means_figure(report), effect_sizes_figure(report), curves_figure(report, 0.6, False, seed)]
    plots = [
        fig.to_html(full_html=False, include_plotlyjs=(i == 0), config={"displaylogo": False})
        for i, fig in enumerate(figures)
    ]
    name = html.escape(str(report["name"]))
    results = results_table(report)
    improvement = (report.get("summary") or {}).get("improvement") or {}
    headline = ""
    if improvement and not math.isnan(improvement.get("mean", math.nan)):
        headline = (
            f"<p><b>Improvement I = {100 * improvement['mean']:+.1f} % ± {100 * improvement['std']:.1f} %</b>"
            " (mean ± std over seeds, against vanilla with the same steps).</p>"
        )
    graph = graph_html(report, seed, GraphView(covering_only=len(_all_combos(report)) > 25))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>Currigraph report: {name}</title><style>{_REPORT_CSS}</style></head><body>",
        f"<h1>{name}</h1>",
        f'<p class="muted">Experiment #{html.escape(str(report["id"]))} · status {html.escape(str(report["status"]))}'
        f" · environment {html.escape(str(report['spec'].get('environment')))}"
        f" · {len(_all_combos(report))} combinations · seeds {html.escape(', '.join(map(str, seeds(report))))}</p>",
        headline,
        "<h2>Results</h2>",
        _table_html(_as_percent(results, ["improvement I", "I vs t + design"]), index=True),
        "<h2>Ordering</h2>",
        plots[0],
        _table_html(effect_sizes(report)),
        plots[1],
        f"<h2>Curriculum graph (seed {html.escape(str(seed))})</h2>",
        f'<iframe srcdoc="{html.escape(graph, quote=True)}" height="{graph_height(report, seed) + 40}"></iframe>',
        "<h3>Path as phases</h3>",
        _table_html(phases_table(report, seed)),
        "<h3>Paths over seeds</h3>",
        _table_html(path_counts(report)),
        f"<h2>Curves (phases of seed {html.escape(str(seed))}, smoothing 0.6)</h2>",
        plots[2],
        "<h2>Spec</h2>",
        f"<pre>{html.escape(yaml.safe_dump(report['spec'], sort_keys=False))}</pre>",
        "</body></html>",
    ]
    doc = "\n".join(parts)
    found = external_resources(doc)
    if found:
        raise RuntimeError(f"the report HTML loads {found[0]!r}; it must work offline")
    return doc
