"""Behind the Graph page: the curriculum graph drawn with pyvis, its edges, paths, phases and transfer matrix.

Pure builders, no ``st.*`` calls. The drawing is a standalone HTML document that works
offline (vis-network inlined); every label drawn into HTML goes through ``html.escape``.

A click on a node posts ``{"type": NODE_MESSAGE, "node": <its label>}`` to the page that
embeds the drawing; on the Graph page, ``NODE_CLICKS_JS`` (a custom component's script)
hands it to the Python side, which selects the node in the page's node picker.
"""

from __future__ import annotations

import html
import itertools
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import networkx as nx
import numpy as np
import pandas as pd
from pyvis.network import Network

from dashboard.formatting import COLORSCALE, combination_label, format_figure, sample_colors
from dashboard.plots import heatmap
from dashboard.report_data import (
    Combo,
    all_combinations,
    alternatives_of,
    edge_weights_of,
    evaluations,
    is_pooled,
    parameter_names,
    path_of,
    seed_entry,
    seed_ordering,
    seeds,
    train_rewards,
)
from engine.method import planning

__all__ = [
    "ALTERNATIVE_COLOR",
    "EDGE_COLOR",
    "LABEL_BACKGROUND",
    "NODE_CLICKS_JS",
    "NODE_MESSAGE",
    "PATH_COLOR",
    "PHASE_FORMATS",
    "GraphView",
    "alternatives_table",
    "covering_edges",
    "edge_table",
    "external_resources",
    "graph_height",
    "graph_html",
    "graph_nodes",
    "path_counts",
    "phases_table",
    "seed_paths",
    "shown_edges",
    "transfer_matrix",
    "transfer_matrix_chart",
    "transfer_matrix_figure",
]

PATH_COLOR = "#d62728"


ALTERNATIVE_COLOR = "#ff7f0e"


EDGE_COLOR = "rgba(110, 110, 110, 0.45)"


LABEL_BACKGROUND = "rgba(255, 255, 255, 0.9)"
"""Behind every node label: vis-network draws edges first, so an edge passing under a label stays out of its way."""

NODE_MESSAGE = "currigraph.graph-node"
"""The ``type`` of the message a click on a node posts to the embedding page."""

NODE_CLICKS_JS = f"""
// Runs in the app page (a custom component without HTML): the graph's iframe posts a message
// when a node is clicked, and this sends the node's label to Python as a one-run trigger.
let active = null;
export default function ({{ setTriggerValue }}) {{
  const fromAFrame = (source) =>
    Array.from(document.querySelectorAll("iframe")).some((frame) => frame.contentWindow === source);
  const listener = (event) => {{
    const message = event.data;
    if (!message || message.type !== {json.dumps(NODE_MESSAGE)} || typeof message.node !== "string") return;
    if (!fromAFrame(event.source)) return;
    setTriggerValue("node", message.node);
  }};
  if (active) window.removeEventListener("message", active);
  active = listener;
  window.addEventListener("message", listener);
  return () => {{
    window.removeEventListener("message", listener);
    if (active === listener) active = null;
  }};
}}
"""
"""The script of the Graph page's node-click component: a node clicked in the graph's iframe, as ``node``."""

_CLICKS = f"""<script type="text/javascript">
network.on("click", function (params) {{
  if (!params.nodes.length || window.parent === window) return;
  var node = nodes.get(params.nodes[0]);
  window.parent.postMessage({{type: {json.dumps(NODE_MESSAGE)}, node: node.combination}}, "*");
}});
</script>
"""


_EXTERNAL = re.compile(r"<(?:script|link|img|iframe)\b[^>]*\b(?:src|href)\s*=\s*[\"']?\s*(?:https?:)?//", re.IGNORECASE)


@dataclass(frozen=True)
class GraphView:
    """The Graph page's switches."""

    show_alternatives: bool = False
    """Also draw the next-best paths (dashed)."""
    covering_only: bool = False
    """Draw only the covering edges (the transitive reduction) plus the paths shown: for big grids."""
    max_weight: float | None = None
    """Hide edges heavier than this; the paths shown are always drawn."""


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
    ordering = seed_ordering(report, entry)
    evals = evaluations(report, None if is_pooled(report) else seed, own_only=True)
    rewards = train_rewards(entry, names)
    phase = {c: i for i, c in enumerate(path_of(entry, names), start=1)}
    combos = all_combinations(report)
    indices = planning.index_vectors(combos, ordering)
    rows = []
    for c in combos:
        index = indices[c]
        rows.append(
            {
                "combination": combination_label(names, c),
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
    weights = edge_weights_of(entry, names)
    columns = ["source", "target", "weight", "normalised", "on path", "alternative", "covering"]
    if not weights:
        return pd.DataFrame(columns=columns)
    path = path_of(entry, names)
    on_path = set(itertools.pairwise(path))
    alternative: dict[tuple[Combo, Combo], int] = {}
    for rank, (alt, _) in enumerate(alternatives_of(entry, names), start=1):
        for pair in itertools.pairwise(alt):
            alternative.setdefault(pair, rank)
    cover = covering_edges(list(weights))
    low, high = min(weights.values()), max(weights.values())
    ordering = seed_ordering(report, entry)
    ends = [c for pair in weights for c in pair]
    index = planning.index_vectors(ends, ordering)
    label = {c: combination_label(names, c) for c in index}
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
    return sample_colors(COLORSCALE, scaled), low, high


def _spacing(n_names: int, nodes: pd.DataFrame) -> tuple[float, float, int]:
    """Column and row spacing, and the canvas height, so the drawing roughly fills a wide canvas."""
    dy = 48 + 16 * n_names  # the node, then one label line per parameter, then a gap
    tallest = int(nodes.groupby("level").size().max())
    columns = max(1, int(nodes.level.max()))
    dx = max(120 + 45 * n_names, 1.6 * tallest * dy / columns)
    return dx, dy, min(max(160 + tallest * dy, 320), 680)


def graph_height(report: Mapping, seed: int) -> int:
    """The canvas height (px) ``graph_html`` picks for this seed's graph when not told one."""
    return _spacing(len(parameter_names(report)), graph_nodes(report, seed))[2]


def shown_edges(edges: pd.DataFrame, view: GraphView) -> pd.DataFrame:
    """The rows of ``edge_table`` that the graph draws under ``view``: what the page's edge table lists.

    An edge on the path, or on an alternative when alternatives are shown, is always drawn;
    any other is drawn unless it is not covering under ``covering_only``, or heavier than
    ``max_weight``.
    """
    kept = edges["on path"].astype(bool)
    if view.show_alternatives:
        kept |= edges["alternative"].notna()
    other = pd.Series(True, index=edges.index)
    if view.covering_only:
        other &= edges["covering"].astype(bool)
    if view.max_weight is not None:
        other &= edges["weight"] <= view.max_weight
    return edges[kept | other]


def graph_html(report: Mapping, seed: int, view: GraphView | None = None, height: int | None = None) -> str:
    """The curriculum graph as a standalone pyvis (vis-network) HTML document that works offline.

    Positions are computed here, easy → hard from left to right (x from the level, the
    sum of the index vector; nodes of one level spread along y), and physics is off, so
    256 nodes draw at once. Nodes are coloured by their own evaluation reward; edge width
    grows with the normalised weight and the hover shows the weight; the chosen path is
    drawn red and thick, alternatives (on request) orange and dashed. Labels sit on a white
    box that edges pass under. Each node carries its ``combination`` label (as the page's node
    picker writes it), which a click posts to the embedding page (``NODE_MESSAGE``).
    """
    view = view or GraphView()
    names = parameter_names(report)
    entry = seed_entry(report, seed)
    nodes = graph_nodes(report, seed)
    edges = edge_table(report, seed)
    path = path_of(entry, names)
    path_pairs = set(itertools.pairwise(path))
    alternatives = alternatives_of(entry, names) if view.show_alternatives else []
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
                    combination_label(names, node["_combo"]),
                    f"index vector {node['index vector']}, level {level}",
                    f"own evaluation Eval(M_a, a) = {format_figure(own)}",
                    f"training reward = {format_figure(reward)}",
                    *([f"phase {node['phase']} of the path"] if on_path else []),
                ]
            )
            net.add_node(
                i,
                label=combination_label(names, node["_combo"], sep="\n"),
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
                font={"size": 13, "face": "sans-serif", "background": LABEL_BACKGROUND},
                combination=combination_label(names, node["_combo"]),
            )
    names_of = dict(zip(nodes["combination"], nodes["_combo"], strict=True))
    columns = ["source", "target", "weight", "normalised"]
    shown = shown_edges(edges, view)  # the page's edge table lists the same rows
    for source, target, weight, norm in zip(*(shown[c] for c in columns), strict=True):
        pair = (names_of[source], names_of[target])
        on_path, alt = pair in path_pairs, alt_pairs.get(pair)
        # ordinary 1-5 px, alternatives a little wider, the path always wider than any other edge (6-9 px)
        where = "on the path" if on_path else f"on alternative {alt}" if alt else ""
        net.add_edge(
            ids[pair[0]],
            ids[pair[1]],
            title=f"{source} → {target}\nW = {format_figure(weight)}" + (f"\n{where}" if where else ""),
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
    doc = doc.replace("<body>", "<body>" + _graph_legend(low, high), 1)
    head, tail = doc.rsplit("</body>", 1)
    return head + _CLICKS + "</body>" + tail


def _graph_legend(low: float, high: float) -> str:
    stops = ", ".join(COLORSCALE)
    return (
        '<div style="font: 12px sans-serif; margin: 0 0 4px 2px; color: #333;">'
        f"own evaluation {html.escape(format_figure(low))} "
        f'<span style="display:inline-block; width:120px; height:10px; vertical-align:middle; '
        f'background: linear-gradient(to right, {stops});"></span> {html.escape(format_figure(high))}'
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
    ordering = seed_ordering(report, entry)
    index = planning.index_vectors(all_combinations(report), ordering)
    combos = sorted(index, key=lambda c: (sum(index[c]), index[c]))
    evals = evaluations(report, seed)
    labels = [combination_label(names, c) for c in combos]
    position = {c: i for i, c in enumerate(combos)}
    values = np.full((len(combos), len(combos)), math.nan)
    for (a, b), reward in evals.items():
        if a in position and b in position:
            values[position[a], position[b]] = reward
    out = pd.DataFrame(values, index=labels, columns=labels)
    out.index.name, out.columns.name = "trained on", "evaluated on"
    return out


def transfer_matrix_chart(report: Mapping, seed: int | None) -> dict:
    """``transfer_matrix_figure`` of the seed's matrix (None: the mean over seeds)."""
    return transfer_matrix_figure(transfer_matrix(report, seed))


def transfer_matrix_figure(matrix: pd.DataFrame) -> dict:
    """The transfer matrix as one plotly heatmap trace; the diagonal is each model's own evaluation.

    Every row and column is labelled with its whole combination up to ``plots.LABELLED`` of them
    (past that plotly labels some, and hover names every cell). The labels stay HTML-escaped:
    plotly reads entities back as text, and would draw a raw ``<b>`` as markup. The figure is
    tall enough for a readable row per combination plus the column labels under it.
    """
    n = len(matrix)
    size = 12 if n <= 30 else 10
    angle = -40 if n <= 16 else -90
    longest = max((len(html.unescape(str(c))) for c in matrix.columns), default=0)
    label_room = longest * 0.6 * size * (0.65 if angle == -40 else 1.0)  # a character is about 0.6 em wide
    rows = min(max(n * (size + 12), 240), 900)
    fig = heatmap(
        matrix,
        value="Eval(M_a, b)",
        x_title="evaluated on b (easy → hard)",
        y_title="model trained on a (easy at the top)",
        numbers=n <= 12,
        height=int(rows + min(label_room, 420) + 90),
        scale=COLORSCALE,
    )
    layout = fig["layout"]
    layout["xaxis"] = {**layout["xaxis"], "tickangle": angle, "tickfont": {"size": size}}
    layout["yaxis"] = {**layout["yaxis"], "tickfont": {"size": size}}
    return fig


PHASE_FORMATS = {"weight in": "weight", "starts at": "count", "steps": "count"}
"""How ``phases_table``'s numbers are written (``formatting.format_columns``): a blank where a phase has none."""


def phases_table(report: Mapping, seed: int) -> pd.DataFrame:
    """The chosen path as phases: combination, index vector, weight of the edge into it, and the run's steps.

    ``starts at`` and ``steps`` come from the seed's curriculum run, empty before it ran.
    """
    names = parameter_names(report)
    entry = seed_entry(report, seed)
    path = path_of(entry, names)
    weights = edge_weights_of(entry, names)
    ordering = seed_ordering(report, entry)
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
                "combination": combination_label(names, c),
                "index vector": str(planning.index_vector(c, ordering)),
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
    return " → ".join(f"({combination_label(names, c)})" for c in path)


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
