"""Behind the Study page: the study reports the server holds, and a forest plot of every policy.

A report is the JSON that ``python -m engine study`` writes (``docs/study.json`` ships with
the product). The page shows it as the engine writes it (``engine.study_report.to_markdown``), so
the page and ``docs/study.md`` never disagree. Pure builders, no ``st.*`` calls.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import plotly.graph_objects as go
from plotly.subplots import make_subplots

from dashboard.compare_view import add_forest_panel
from engine.stats import format_estimate
from engine.study_report import read_report

__all__ = ["REPORT_FOLDERS", "compare_links", "find_reports", "policy_forest"]

ROOT = Path(__file__).resolve().parent.parent
REPORT_FOLDERS = (ROOT / "docs", ROOT / "studies")
"""Where the page looks for study reports by default: the product's own folders.

``CURRIGRAPH_STUDY_REPORTS`` (folders joined by ``os.pathsep``) replaces them: the server's
setting, never a path from a browser."""


def find_reports(folders: Sequence[Path] | None = None) -> dict[str, dict]:
    """Every study report JSON in ``folders``, by its path relative to the product; other files are skipped.

    A folder's ``study.json`` (the thesis rerun: ``docs/study.json`` here) comes first, so the
    page opens on it; the rest follow by name.
    """
    if folders is None:
        configured = os.environ.get("CURRIGRAPH_STUDY_REPORTS")
        folders = [Path(f) for f in configured.split(os.pathsep) if f] if configured else list(REPORT_FOLDERS)
    out = {}
    for folder in folders:
        for path in sorted(folder.glob("*.json"), key=lambda p: (p.name != "study.json", p.name)):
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
    labels = [f"{env['name']} · {p['policy']}" for env, p in rows]
    fig = make_subplots(rows=1, cols=2, shared_yaxes=True, subplot_titles=("improvement I (%)", "P(C > V)"))
    for col, (key, scale, zero) in enumerate(
        (("improvement", 100.0, 0.0), ("probability_of_improvement", 1.0, 0.5)), 1
    ):
        estimates, hover = [], []
        for _, p in rows:
            comparison = p[against]
            undefined = key == "improvement" and comparison["vanilla_reached_target"]
            estimates.append(None if undefined else comparison[key])
            text = format_estimate(
                comparison[key], comparison["seeds"], percent=key == "improvement", signed=key == "improvement"
            )
            hover.append("undefined: vanilla reached the target" if undefined else text)
        add_forest_panel(fig, col, labels, estimates, hover, scale=scale, zero=zero, size=9)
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
