"""Where a page change's time goes, page by page: ``python -m benchmarks.render_profile``.

A benchmark (a script, not a timed test), the render benchmark's (``benchmarks.render_bench``)
companion. That one says how soon each page is ready after a click on its sidebar link; this
one splits that time, for the same pages on the same synthetic store, into what the server
and what the browser spent:

- *to script*: from the click until the server started the page's script run, and *script*:
  the run itself, start to end, as a wrapper around the app's script logs them (``TIMED``,
  wall clock, beside the page's ``performance.timeOrigin``). While the script runs, its
  elements go to the browser as it makes them; the page cannot be ready before it ends.
- *handled*: from the click until the page's main thread handled the run's last websocket
  message (a probe wraps the page's ``WebSocket``).
- *after*: from the script's end until the page was ready (the last messages' transfer and the
  browser drawing what came).
- *busy*: the browser's main thread at work from the click until the page was read as ready
  (Chrome's ``Performance.getMetrics`` ``TaskDuration``, read before the click and right after
  ready, so up to one 50-ms poll late), and of it running JavaScript (*js*: ``ScriptDuration``),
  layout (``LayoutDuration``) and style (``RecalcStyleDuration``).
- what came (messages, kB) and what the page holds once ready: plotly charts, dataframes,
  iframes (the graph's, a component's) and element containers in all.

Beside the pages, the *parts app*: the render benchmark's page floor and that floor with one
kind of element added, each reached from the floor's page A, to price each kind alone: two
more three-point charts, one 256 × 256 heatmap as the chart (Graph's transfer matrix's size),
two more 256-row dataframes, the dashboard's own Copy link (``dashboard.common.copy_link``),
and the graph floor's empty pyvis iframe.

Rounds as in the render benchmark, after one unmeasured lap per session; medians over the
rounds. ``--write docs/benchmarks.md`` records the table under
"## Where a page change's time goes (render profile)".
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import statistics
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from benchmarks.render_bench import (
    DASHBOARD,
    LARGEST,
    ROOT,
    SIZES,
    Stop,
    attempt,
    build_store,
    dashboard_lap,
    empty_graph_html,
    load_text,
    start_session,
    warm_up,
    write_section,
)
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS
from tests.fixtures.server import streamlit_server

__all__ = ["PARTS", "PARTS_APP", "WS_PROBE", "main", "run_profile", "table"]

SECTION = "## Where a page change's time goes (render profile)"
WS_PROBE = r"""(() => {
    // Every websocket message's arrival, in the page's clock, and its size: the server's side of a page change.
    if (window !== window.top || window.__ws) return;
    window.__ws = [];
    const Native = window.WebSocket;
    window.WebSocket = class extends Native {
        constructor(...args) {
            super(...args);
            this.addEventListener('message', (event) => {
                const data = event.data, bytes = data.byteLength ?? data.size ?? data.length ?? 0;
                window.__ws.push([performance.now(), bytes]);
            });
        }
    };
})();"""
COUNTS = """() => {
    const main = document.querySelector('[data-testid="stMain"]') || document;
    const live = (e) => e.closest('[data-testid="stElementContainer"]')?.getAttribute('data-stale') !== 'true';
    const count = (selector) => [...main.querySelectorAll(selector)].filter(live).length;
    return {charts: count('.js-plotly-plot'), tables: count('[data-testid="stDataFrame"]'),
            iframes: count('iframe'), elements: count('[data-testid="stElementContainer"]')};
}"""
PARTS = {
    "b": ("page floor", {}),
    "charts": ("+ 2 charts", {"charts": 3}),
    "heatmap": ("+ 256 × 256 heatmap", {"heatmap": True}),
    "tables": ("+ 2 tables of 256 rows", {"tables": 3}),
    "copy": ("+ Copy link (ours)", {"copy": True}),
    "graph": ("+ empty pyvis iframe", {"graph": True}),
}
"""The parts app's measured pages: URL path → (row name, what the page floor gains)."""
PARTS_APP = '''"""The parts app: the page floor, and the floor with one more kind of element per page."""

from pathlib import Path

import numpy as np
import pandas as pd
import plotly.graph_objects as go
import streamlit as st

from dashboard.common import copy_link

GRAPH = Path(GRAPH_FILE).read_text()
PARTS = PARTS_SPEC

st.set_page_config(page_title="parts", layout="wide")


def page(title: str, charts: int = 1, heatmap: bool = False, tables: int = 1, copy: bool = False,
         graph: bool = False) -> None:
    st.title(title)
    st.selectbox("Seed", [0, 1], key="seed")
    st.caption("A caption.")
    if graph:
        st.iframe(GRAPH, height=440)
    if copy:
        copy_link()
    for i in range(charts):
        if heatmap and i == 0:
            z = (np.arange(256 * 256, dtype=float).reshape(256, 256) % 7) / 7
            figure = go.Figure(go.Heatmap(z=z))
        else:
            figure = go.Figure(go.Scatter(x=[0, 1, 2], y=[0, 1, 0]))
        st.plotly_chart(figure, key=f"chart{i}", theme=None, width="stretch")
    for i in range(tables):
        rows = 3 if i == 0 else 256
        st.dataframe(pd.DataFrame({f"c{j}": np.arange(rows) * j for j in range(8)}), key=f"table{i}")
    with st.popover("Copy link", icon=":material/link:"):
        st.code("http://localhost/", language=None)


PAGES = [
    st.Page(lambda: page("Page A"), title="Page A", url_path="a", default=True),
    *[st.Page(lambda kw=kw, name=name: page(name, **kw), title=name, url_path=path)
      for path, (name, kw) in PARTS.items()],
]
page_run = st.navigation(PAGES, position="hidden")
with st.sidebar:
    links = st.container()
    st.divider()
try:
    page_run.run()
finally:
    with links:
        for each in PAGES:
            st.page_link(each, width="stretch")
'''
"""The parts app's script (``GRAPH_FILE`` becomes the empty graph's HTML path, ``PARTS_SPEC`` the pages)."""
TIMED = '''"""The served app with its script runs timed: the app's code run as the main script, each run logged."""

import runpy
import time

_began = time.time()
try:
    runpy.run_path(__APP__, run_name="__main__")
finally:
    with open(__RUNS_LOG__, "a") as _log:
        _log.write(f"{_began!r} {time.time()!r}\\n")
'''
"""A wrapper that runs an app's script (``__APP__``) and logs each run's wall-clock start and end to ``__RUNS_LOG__``.

It sits beside a link to the app's ``pages`` folder, so ``st.Page("pages/...")`` finds the pages."""
METRICS = {"busy": "TaskDuration", "js": "ScriptDuration", "layout": "LayoutDuration", "style": "RecalcStyleDuration"}
"""Our names for Chrome's main-thread durations (``Performance.getMetrics``, cumulative seconds)."""


def parts_lap() -> list[Stop]:
    """Each of the parts app's pages, measured, reached from page A (unmeasured), back at A at the end."""
    lap = []
    for path, (name, kw) in PARTS.items():
        lap.append(Stop("graph floor" if kw.get("graph") else "page floor", path, row=(name, None)))
        lap.append(Stop("page floor", ""))
    return lap


def _metrics(cdp) -> dict[str, float]:
    return {m["name"]: m["value"] for m in cdp.send("Performance.getMetrics")["metrics"]}


def script_runs(log: Path) -> list[tuple[float, float]]:
    """The (start, end) wall-clock seconds of every script run ``TIMED`` logged."""
    if not log.exists():
        return []
    return [(float(a), float(b)) for a, b in (line.split() for line in log.read_text().splitlines() if line.strip())]


def _measure(session, cdp, stop: Stop, runs_log: Path) -> dict:
    """One page change to ``stop``, split: times in seconds from the click, main-thread work, what came."""
    session.tab.evaluate("window.__ws.length = 0")
    before = _metrics(cdp)
    ready = session.go(stop.page, stop.path, stop.nodes)
    after = _metrics(cdp)
    start, origin = session.tab.evaluate("[window.__bench.start, performance.timeOrigin]")
    messages = [m for m in session.tab.evaluate("window.__ws") if m[0] >= start and m[0] - start <= ready * 1000]
    handled = (messages[-1][0] - start) / 1000 if messages else float("nan")
    clicked = (origin + start) / 1000  # the click, in wall-clock seconds
    # the run the click started: the first to start after it (a run may start a hair before the
    # page's clock reads the click, the two clocks drifting by a millisecond or so)
    runs = [r for r in script_runs(runs_log) if r[0] >= clicked - 0.005]
    began, ended = runs[0] if runs else (float("nan"), float("nan"))
    return {
        "ready": ready,
        "to script": began - clicked,
        "script": ended - began,
        "handled": handled,
        "after": ready - (ended - clicked),
        **{ours: after.get(theirs, 0.0) - before.get(theirs, 0.0) for ours, theirs in METRICS.items()},
        "messages": len(messages),
        "kB": sum(m[1] for m in messages) / 1000,
        **session.tab.evaluate(COUNTS),
    }


def run_profile(repeat: int = 3, timeout: float = 60.0, log: Callable[[str], None] = print) -> dict:
    """Serve the store, the parts app; profile every page change ``repeat`` times; the results as a JSON-ready dict."""
    import json

    from playwright.sync_api import sync_playwright

    if repeat < 1:
        raise ValueError(f"repeat: {repeat} is not allowed; it must be at least 1")
    laps_wanted = [("dashboard at 256", dashboard_lap(DASHBOARD, LARGEST)), ("parts", parts_lap())]
    rows: dict[tuple, list[dict]] = {}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="render_profile_") as tmp:
        tmp_path = Path(tmp)
        ids, warm = build_store(tmp_path / "store")
        (tmp_path / "empty_graph.html").write_text(empty_graph_html())
        spec = {path: [name, kw] for path, (name, kw) in PARTS.items()}
        (tmp_path / "parts_app.py").write_text(
            PARTS_APP.replace("GRAPH_FILE", repr(str(tmp_path / "empty_graph.html"))).replace(
                "PARTS_SPEC", json.dumps(spec).replace("true", "True")
            )
        )
        runs_logs = {"dashboard": tmp_path / "app_runs.log", "parts": tmp_path / "parts_runs.log"}
        for folder, script in (("dashboard", ROOT / "app.py"), ("parts", tmp_path / "parts_app.py")):
            (tmp_path / folder).mkdir()
            (tmp_path / folder / "pages").symlink_to(ROOT / "pages")  # app.py's st.Page paths are relative
            (tmp_path / folder / "timed.py").write_text(
                TIMED.replace("__RUNS_LOG__", repr(str(runs_logs[folder]))).replace("__APP__", repr(str(script)))
            )
        with sync_playwright() as p, contextlib.ExitStack() as stack:
            no_worker = {"CURRIGRAPH_NO_WORKER": "1"}
            app = stack.enter_context(
                streamlit_server(
                    tmp_path / "dashboard" / "timed.py", tmp_path / "store", tmp_path / "app.log", env=no_worker
                )
            )
            parts = stack.enter_context(
                streamlit_server(tmp_path / "parts" / "timed.py", tmp_path / "none", tmp_path / "parts.log")
            )
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            stack.callback(browser.close)
            context = browser.new_context(viewport={"width": 1400, "height": 900})
            warm_up(context, f"{parts}/")
            warm_up(context, f"{app}/?experiment={warm}")
            sessions = []
            for name, lap in laps_wanted:
                url = f"{app}/ordering?experiment={ids[LARGEST]}" if name.startswith("dashboard") else f"{parts}/"
                session, _ = start_session(context, url, lap, timeout, name, log, init_scripts=[WS_PROBE])
                stack.callback(session.close)
                cdp = context.new_cdp_session(session.tab)
                cdp.send("Performance.enable")
                sessions.append((session, cdp, runs_logs[name.split()[0]], lap))
                for stop in lap:
                    if stop.row is not None:
                        rows.setdefault(stop.row, [])
            for round_ in range(repeat):
                for session, cdp, runs_log, lap in sessions[:: 1 if round_ % 2 == 0 else -1]:
                    for stop in lap:
                        reading = attempt(
                            log, session.name, lambda s=stop, t=session, c=cdp, r=runs_log: _measure(t, c, s, r)
                        )
                        if stop.row is not None and reading is not None:
                            rows[stop.row].append(reading)
                log(f"round {round_ + 1} of {repeat} done")
    return {
        "machine": f"{platform.node()}: {os.cpu_count()} CPUs, {platform.platform()}",
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
        "repeat": repeat,
        "sizes": sorted(SIZES),
        "rows": [{"page": page, "combinations": size, "readings": r} for (page, size), r in rows.items()],
    }


COLUMNS = ("ready", "to script", "script", "handled", "after", "busy", "js", "layout", "style")
COUNTED = ("messages", "kB", "charts", "tables", "iframes", "elements")


def _median(readings: Sequence[dict], key: str) -> float:
    values = [r[key] for r in readings if key in r and r[key] == r[key]]  # NaN is not equal to itself
    return statistics.median(values) if values else float("nan")


def table(result: dict) -> str:
    """The medians as a Markdown table: each page's times (s), main-thread work (s) and what it holds.

    >>> row = {"ready": 0.5, "to script": 0.25, "script": 0.3, "handled": 0.05, "after": 0.2, "busy": 0.4,
    ...        "js": 0.2, "layout": 0.05, "style": 0.02, "messages": 12, "kB": 40.0,
    ...        "charts": 1, "tables": 1, "iframes": 0, "elements": 9}
    >>> line = table({"rows": [{"page": "page floor", "combinations": None, "readings": [row]}]}).splitlines()[2]
    >>> print(line.replace(" s |", "|"))
    | page floor |  | 1 | 0.50| 0.25| 0.30| 0.05| 0.20| 0.40| 0.20| 0.05| 0.02| 12 | 40 | 1 | 1 | 0 | 9 |
    """
    lines = [
        "| page | combinations | rounds | ready | to script | script | handled | after | busy | js | layout "
        "| style | messages | kB | charts | tables | iframes | elements |",
        "|---|---:|---:|" + "---:|" * (len(COLUMNS) + len(COUNTED)),
    ]
    for r in result["rows"]:
        readings = r["readings"]
        cells = [r["page"], str(r["combinations"] or ""), str(len(readings))]
        cells += [f"{_median(readings, c):.2f} s" for c in COLUMNS]
        cells += [f"{_median(readings, c):,.0f}" for c in COUNTED]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the profile, print its table, and record it with ``--write``."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.render_profile", description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="rounds of every page change (default 3)")
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds a page may take to be ready (default 60)")
    parser.add_argument("--write", type=Path, help=f"record the table under {SECTION[3:]!r} in this file")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat: {args.repeat} is not allowed; it must be at least 1")
    result = run_profile(args.repeat, args.timeout)
    print()
    print(table(result))
    if args.write:
        before, after = (load_text(result["load_average"][k]) for k in ("before", "after"))
        protocol = (
            f"Machine: {result['machine']}; load average {before} before the run, {after} after. "
            f"Medians of {result['repeat']} round(s). Columns: see `benchmarks/render_profile.py`: times from the "
            "click on the sidebar link; *busy*, *js*, *layout* and *style* are the browser main thread's "
            "work in that time; the counts are what came over the websocket and what the page holds once ready."
        )
        write_section(args.write, SECTION, "benchmarks.render_profile", argv, protocol, table(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
