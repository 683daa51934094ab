"""The Study page: a study's report (``python -m engine study``), as ``docs/study.md`` shows it, with a forest plot.

View in the URL: ``?report=<path of a report the server holds>&against=<comparison>&study_section=<heading>``:
``against`` is one of ``vs_vanilla``, ``vs_vanilla_design_cost`` and ``vs_domain_randomization`` (where the study
trained it); ``study_section`` the report's section in view, one of its ``##`` headings (the first by default).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import streamlit as st

from dashboard.common import chart, copy_link, get_store, query_value, require_router, set_query
from dashboard.results_view import AGAINST
from dashboard.study_view import (
    REPORT_CSS,
    ROOT,
    compare_links,
    find_reports,
    policy_forest,
    report_comparisons,
    report_sections,
)
from engine.reports.study import read_report
from engine.reports.study_markdown import to_markdown

require_router()


@st.cache_resource(ttl=600, max_entries=32, show_spinner=False)
def _read(path: str, mtime: float, size: int) -> dict | None:
    return read_report(Path(path))


def read_kept(path: Path) -> dict | None:
    """A report file's report, read again only when the file changes (a 200 kB report took 0.3 s a page run)."""
    try:
        stat = path.stat()
    except OSError:
        return None
    return _read(str(path), stat.st_mtime, stat.st_size)


@st.cache_resource(ttl=600, max_entries=64, show_spinner=False)
def _kept(path: str, mtime: float, size: int, what: str, _make: Callable[[], Any]) -> Any:
    return _make()


def kept(path: Path, what: str, make: Callable[[], Any]) -> Any:
    """``make()``, made again only when the report file at ``path`` changes (afresh, if it is gone).

    ``what`` names what it makes, with every argument besides the report. The thesis study's
    text took 0.25 s to write as HTML, and its forest's intervals 0.2 s, on every page run.
    """
    try:
        stat = path.stat()
    except OSError:  # gone since it was read
        return make()
    return _kept(str(path), stat.st_mtime, stat.st_size, what, make)


def report_parts(rep: dict) -> tuple[str, dict[str, str]]:
    """The report as HTML, as ``docs/study.md`` writes it, less its title (the page's): its opening text, and
    each of its sections by heading."""
    return report_sections(to_markdown(rep).split("\n", 1)[1])


st.title("Study")
st.caption("A set of experiments, one per environment and curriculum policy, as one report.")
reports = find_reports(read=read_kept)
if not reports:
    st.info(
        "No study report yet. Run one with `python -m engine study studies/thesis.yaml --scale 0.05 "
        "--out docs/study.md`; the page shows every report JSON in docs/ and studies/."
    )
    st.stop()
wanted = query_value("report", "", str)
choice = st.selectbox(
    "Report", list(reports), index=list(reports).index(wanted) if wanted in reports else 0, key="study_report"
)
rep = reports[choice]
held = report_comparisons(rep)
wanted_against = query_value("against", "vs_vanilla", str)
if st.session_state.get("study_against", held[0]) not in held:  # a report without that baseline is chosen
    del st.session_state["study_against"]
against = st.radio(
    "Against",
    held,
    index=held.index(wanted_against) if wanted_against in held else 0,
    format_func=AGAINST.get,
    horizontal=True,
    key="study_against",
)
set_query(report=choice, against=against)
source = Path(choice) if Path(choice).is_absolute() else ROOT / choice
st.subheader("Every policy, scale-free")
chart(kept(source, f"forest {against}", lambda: policy_forest(rep, against)), "study_forest")
names = {e["id"]: e["name"] for e in get_store().experiments() if e["status"] == "done"}
links = compare_links(rep, names)
if links:
    st.caption("Open an environment's experiments side by side, with their curves:")
    st.markdown(" · ".join(f"[{name}]({url})" for name, url in links.items()))
# Table 6.7 side by side has 19 columns: each wide table scrolls sideways in the page's width, not off the page
st.html(f"<style>{REPORT_CSS}</style>")
intro, sections = kept(source, "text", lambda: report_parts(rep))
st.html(intro)
# One section of the text at a time, drawn only when open and named in the URL (?study_section=...): the thesis
# study's 180 table rows were the page's largest cost on every visit (docs/benchmarks.md).
tabs = st.tabs(list(sections), key="study_section", bind="query-params")
for tab, body in zip(tabs, sections.values(), strict=True):
    if tab.open:
        with tab, st.container(key="study_text"):
            st.html(body)
copy_link()
