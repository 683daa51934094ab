"""Behind the Study page: the study reports the server holds, and a forest plot of every policy.

A report is the JSON that ``python -m engine study`` writes (``docs/study.json`` ships with
the product). The page shows it as the engine writes it (``engine.reports.study.to_markdown``), so
the page and ``docs/study.md`` never disagree. Pure builders, no ``st.*`` calls; the forest is a plotly figure.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from dashboard.compare_view import forest, forest_panel
from dashboard.plots import text as shown_text
from engine.method.comparison import AGAINST
from engine.method.stats import format_estimate, improvement_unstable
from engine.reports.study import policy_figures, read_report

__all__ = [
    "REPORT_CSS",
    "REPORT_FOLDERS",
    "ROOT",
    "compare_links",
    "find_reports",
    "policy_forest",
    "report_comparisons",
    "report_html",
    "report_sections",
]

ROOT = Path(__file__).resolve().parent.parent
REPORT_FOLDERS = (ROOT / "docs", ROOT / "studies")
"""Where the page looks for study reports by default: the product's own folders.

``CURRIGRAPH_STUDY_REPORTS`` (folders joined by ``os.pathsep``) replaces them: the server's
setting, never a path from a browser."""


def find_reports(
    folders: Sequence[Path] | None = None, read: Callable[[Path], dict | None] = read_report
) -> dict[str, dict]:
    """Every study report JSON in ``folders``, by its path relative to the product; other files are skipped.

    A folder's ``study.json`` (the thesis rerun: ``docs/study.json`` here) comes first, so the
    page opens on it; the rest follow by name. ``read`` reads one (the page passes one that
    keeps each file's report until the file changes).
    """
    if folders is None:
        configured = os.environ.get("CURRIGRAPH_STUDY_REPORTS")
        folders = [Path(f) for f in configured.split(os.pathsep) if f] if configured else list(REPORT_FOLDERS)
    out = {}
    for folder in folders:
        for path in sorted(folder.glob("*.json"), key=lambda p: (p.name != "study.json", p.name)):
            rep = read(path)
            if rep is not None:
                out[str(path.relative_to(ROOT) if path.is_relative_to(ROOT) else path)] = rep
    return out


def policy_forest(rep: Mapping, against: str = "vs_vanilla") -> dict:
    """I (%) and P(C > V), each with its 95 % CI, one row per environment and policy that finished.

    Rewards differ in scale between environments, so the plot shows the two scale-free
    figures; the report's tables give the reward gains. A missing dot is an undefined I
    (vanilla reached the target); a dot without whiskers has no interval (too few seeds).
    """
    # each policy's figures as the report computes them from its seeds (engine.reports.study.policy_figures)
    # (a policy whose runs are another's, seed for seed, is left out, as in the report's tables)
    # (and one without runs of that baseline, such as a study before domain randomization, has no row)
    rows = [
        (env, p) for env in rep["environments"] for p in policy_figures(env) if not p["duplicate_of"] and against in p
    ]
    labels = [shown_text(f"{env['name']} · {p['policy']}") for env, p in rows]
    panels = []
    for key, scale, zero, title in (
        ("improvement", 100.0, 0.0, "improvement I (%)"),
        ("probability_of_improvement", 1.0, 0.5, "P(C > V)"),
    ):
        estimates, hover, unstable = [], [], []
        for env, p in rows:
            comparison = p[against]
            undefined = key == "improvement" and comparison["vanilla_reached_target"]
            unstable.append(key == "improvement" and improvement_unstable(comparison, env["target_reward"]))
            estimates.append(None if undefined else comparison[key])
            text = format_estimate(
                comparison[key], comparison["seeds"], percent=key == "improvement", signed=key == "improvement"
            )
            hover.append("undefined: vanilla reached the target" if undefined else text)
        panels.append(forest_panel(labels, estimates, hover, title=title, scale=scale, zero=zero, unstable=unstable))
    return forest(panels, len(rows))


def report_comparisons(rep: Mapping) -> list[str]:
    """The comparisons (``comparison.AGAINST`` keys) that some finished policy of the report has, in order.

    Both vanilla runs always; domain randomization only in a study that trained it.
    """
    held = {a for env in rep["environments"] for p in policy_figures(env) for a in AGAINST if a in p}
    return [a for a in AGAINST if a in held] or ["vs_vanilla"]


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


REPORT_CSS = """
.st-key-study_text table { display: block; overflow-x: auto; max-width: 100%; border-collapse: collapse;
  font-size: 0.875rem; margin: 0 0 1rem; font-variant-numeric: tabular-nums; }
.st-key-study_text th, .st-key-study_text td { border: 1px solid rgba(49, 51, 63, 0.12);
  padding: 0.25rem 0.5rem; text-align: left; white-space: nowrap; }
.st-key-study_text th { background: rgba(49, 51, 63, 0.04); font-weight: 600; }
.st-key-study_text h2 { font-size: 1.5rem; padding: 1rem 0 0.5rem; }
.st-key-study_text h3 { font-size: 1.25rem; padding: 0.75rem 0 0.25rem; }
.st-key-study_text code { font-size: 0.85em; background: rgba(49, 51, 63, 0.05); padding: 0.1em 0.25em;
  border-radius: 0.25rem; }
"""
"""The study text's look: Streamlit's own markdown, near enough, and wide tables that scroll sideways."""


def report_html(markdown: str) -> str:
    """A study report's Markdown (``to_markdown``) as HTML, for ``st.html``.

    The browser parses it natively: drawn as ``st.markdown``, the 180 table rows of
    ``docs/study.md`` became some thousand React elements, 0.5 s of the page's main thread on
    every visit. Raw HTML in the text is escaped, not passed on (``html: False``), and
    ``st.html`` sanitises what it draws.
    """
    from markdown_it import MarkdownIt

    return MarkdownIt("commonmark", {"html": False}).enable("table").render(markdown)


def report_sections(markdown: str) -> tuple[str, dict[str, str]]:
    r"""A study report's Markdown as HTML in parts: the text before its first ``## `` heading, and each ``## ``
    section by its heading, without the heading (the page's tab names it).

    >>> intro, parts = report_sections("Written then.\n\n## The bar\n\n- 0 of 1\n\n## What it says\n\nLittle.\n")
    >>> intro, list(parts), parts["The bar"]
    ('<p>Written then.</p>\n', ['The bar', 'What it says'], '<ul>\n<li>0 of 1</li>\n</ul>\n')
    """
    head, *parts = re.split(r"^## ", markdown, flags=re.MULTILINE)
    sections = {}
    for part in parts:
        title, _, text = part.partition("\n")
        sections[title.strip()] = report_html(text)
    return report_html(head), sections
