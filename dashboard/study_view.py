"""Behind the Study page: the study reports the server holds, and a forest plot of every policy.

A report is the JSON that ``python -m engine study`` writes (``docs/study.json`` ships with
the product). The page shows it as the engine writes it (``engine.study.to_markdown``), so
the page and ``docs/study.md`` never disagree. Pure builders, no ``st.*`` calls.
"""

from __future__ import annotations

import html
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dashboard.curves_view import RUN_COLORS
from engine.stats import format_estimate
from engine.study import read_report

__all__ = ["REPORT_FOLDERS", "STUDY_AGAINST", "compare_links", "find_reports", "policy_forest"]

ROOT = Path(__file__).resolve().parent.parent
REPORT_FOLDERS = (ROOT / "docs", ROOT / "studies")
"""Where the page looks for study reports by default: the product's own folders.

``CURRIGRAPH_STUDY_REPORTS`` (folders joined by ``os.pathsep``) replaces them: the server's
setting, never a path from a browser."""

STUDY_AGAINST = {"vs_vanilla": "vanilla at the same t", "vs_vanilla_design_cost": "vanilla at t + design cost"}


def find_reports(folders: Sequence[Path] | None = None) -> dict[str, dict]:
    """Every study report JSON in ``folders``, by its path relative to the product; other files are skipped."""
    if folders is None:
        configured = os.environ.get("CURRIGRAPH_STUDY_REPORTS")
        folders = [Path(f) for f in configured.split(os.pathsep) if f] if configured else list(REPORT_FOLDERS)
    out = {}
    for folder in folders:
        for path in sorted(folder.glob("*.json")):
            rep = read_report(path)
            if rep is not None:
                out[str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)] = rep
    return out


def policy_forest(rep: Mapping, against: str = "vs_vanilla") -> go.Figure:
    """I (%) and P(C > V), each with its 95 % CI, one row per environment and policy that finished.

    Rewards differ in scale between environments, so the plot shows the two scale-free
    figures; the report's tables give the reward gains. A missing dot is an undefined I
    (vanilla reached the target).
    """
    rows = [(env, p) for env in rep["environments"] for p in env["policies"] if p["status"] == "done"]
    labels = [html.escape(f"{env['name']} · {p['policy']}") for env, p in rows]
    fig = make_subplots(rows=1, cols=2, shared_yaxes=True, subplot_titles=("improvement I (%)", "P(C > V)"))
    for col, (key, scale, zero) in enumerate(
        (("improvement", 100.0, 0.0), ("probability_of_improvement", 1.0, 0.5)), 1
    ):
        xs, lows, highs, hover = [], [], [], []
        for _, p in rows:
            comparison = p[against]
            est = comparison[key]
            value = None if key == "improvement" and comparison["vanilla_reached_target"] else est["value"]
            xs.append(math.nan if value is None else scale * value)
            lows.append(0.0 if value is None or est["low"] is None else scale * (value - est["low"]))
            highs.append(0.0 if value is None or est["high"] is None else scale * (est["high"] - value))
            text = format_estimate(est, comparison["seeds"], percent=key == "improvement", signed=key == "improvement")
            hover.append(html.escape(text if value is not None else "undefined: vanilla reached the target"))
        fig.add_trace(
            go.Scatter(
                x=xs,
                y=labels,
                mode="markers",
                marker={"size": 9, "color": RUN_COLORS["curriculum"]},
                error_x={"type": "data", "symmetric": False, "array": highs, "arrayminus": lows, "thickness": 2},
                customdata=hover,
                hovertemplate="%{y}: %{customdata}<extra></extra>",
                showlegend=False,
            ),
            row=1,
            col=col,
        )
        fig.add_vline(x=zero, line={"dash": "dot", "color": "#666"}, row=1, col=col)
    fig.update_yaxes(autorange="reversed", type="category")
    fig.update_layout(height=140 + 30 * max(1, len(rows)), margin={"t": 40, "l": 10})
    return fig


def compare_links(rep: Mapping, names: Mapping[int, str]) -> dict[str, str]:
    """Each environment's Compare link (``compare?experiments=…``), where this store holds its finished experiments.

    ``names`` maps the store's finished experiment ids to their names; an id counts only if
    its name is the study's for that environment, so a report from another store links nothing.
    """
    out = {}
    for env in rep["environments"]:
        ids = [
            p["experiment_id"]
            for p in env["policies"]
            if p["status"] == "done" and names.get(p["experiment_id"], "").endswith(f" · {env['name']} · {p['policy']}")
        ]
        if ids:
            out[env["name"]] = "compare?experiments=" + ",".join(map(str, ids))
    return out
