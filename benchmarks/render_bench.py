"""How soon each dashboard page is ready in a real browser, opened and reached: ``python -m benchmarks.render_bench``.

A benchmark (a script, not a timed test). A user opens the dashboard once and then moves
between pages by the sidebar's links. Streamlit's frontend loads the code of each kind of
element once per browser page, so what a user feels is the *first load* of a page and, after
it, each *page change* within that session. Both are measured, side by side in one run.

What is served: a temporary store of two synthetic finished experiments
(``tests.fixtures.synthetic``, 2 seeds, every evaluation stored) of 81 and 256 combinations,
and a small one to warm up on, behind ``streamlit run app.py``; beside it two more servers
(``tests.fixtures.server.streamlit_server``), for the floors:

- the *empty page*: a script of just ``st.write("")``;
- the *floor app* (``FLOOR_APP``): routed and linked as ``app.py`` routes its pages
  (``st.navigation`` hidden, a sidebar of nine ``st.page_link`` links drawn after the page),
  whose pages are each the *page floor*, the least a page of ours can cost: a title, a
  select box, a caption, a three-point plotly chart, a three-row dataframe and a popover,
  the kinds of element every page draws; and one *graph floor* page: the page floor with an
  empty pyvis network (no nodes, vis-network inlined) in an ``st.iframe``, as Graph draws its
  graph.

Python playwright drives Debian's chromium in one browser context (static files come from
the browser cache, as for someone who has used the dashboard before). A probe installed in
every frame before the page's own scripts (``PROBE``) records, in the page's own clock, the
moment the page is *ready*: Streamlit has finished the script run (``stApp``'s
``data-test-script-state`` is ``notRunning`` and ``stStatusWidget`` shows no running icon)
and the page's main content (``PAGES``) is drawn, new since the clock started:

- a chart (Ordering, Curves, Report, Compare, Study, the page floor): plotly has drawn its
  traces in a ``.js-plotly-plot`` (a Vega-Lite chart with drawn marks counts too, while pages
  move from Vega-Lite to plotly);
- a dataframe's grid canvas (Experiments, Runs), Setup's metrics, the empty page's markdown;
- a graph (Graph, the graph floor): vis-network in the iframe fires ``afterDrawing`` holding
  every node on a canvas of non-zero size (physics is off, so it draws once); afterwards the
  canvas is checked for drawn pixels.

The two ways to a page:

- *first load*: a fresh browser page opens the page's URL; timed from the navigation's start.
- *page change*: a browser page kept open (a *session*) clicks the sidebar's link to the page
  (a real mouse click); timed from the click. A session goes round a lap: the dashboard at
  256 combinations through its pages in the sidebar's order, each reached from the one above
  it (Experiments from Study); the dashboard at 81 combinations from Ordering to Graph and
  back; the floor app from page A to page B (the page floor), to the graph floor, and back
  to A (unmeasured).

Before any measurement, unmeasured loads warm up the servers and the browser: every server
once, every page on the small experiment, and one lap of every session (so each session has
loaded every element kind's code, as a user's has after a few pages). A first load opens the
URL that its page change landed on in that lap, so both show the same view. Then ``--repeat``
rounds, each with one first load of every page and one lap of every session, in the reverse
order every other round, so that a shared machine's drift falls on every page alike; the
table gives each page's median and max over the rounds, and its ratio to its floor's median.

A page that shows an exception, or is not ready within ``--timeout``, counts as failed in its
row (and misses its goal), and the run goes on. ``--pages`` picks the dashboard pages (the
floors are always measured, and Graph at 81 nodes with Graph).

Goals (``GOALS``), each judged on the medians: at 256 combinations every page's page change
is ready in at most 1.5× the page floor's page change, and its first load in at most 1.3×
the page floor's first load; Graph at 81 nodes is ready in at most 1.3× the graph floor,
both ways. ``--write docs/benchmarks.md`` records the table and the command under
"## Dashboard render times".
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import platform
import re
import shlex
import statistics
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from engine.store import Store
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS
from tests.fixtures.server import streamlit_server
from tests.fixtures.synthetic import add_synthetic_experiment

__all__ = [
    "DASHBOARD",
    "FLOOR_LAP",
    "GOALS",
    "GRAPH_GOAL",
    "PAGES",
    "SIZES",
    "PageNotReady",
    "Session",
    "Stop",
    "attempt",
    "command_line",
    "dashboard_lap",
    "load",
    "load_text",
    "main",
    "nodes_of",
    "probe_script",
    "replace_section",
    "run_benchmark",
    "start_session",
    "summary",
    "table",
    "verdicts",
    "want",
    "write_docs",
    "write_section",
]

ROOT = Path(__file__).resolve().parent.parent
SIZES = {81: (3, 4), 256: (4, 4)}
"""Combinations → (values per parameter, parameters) of the synthetic grid."""
LARGEST = max(SIZES)
"""Every dashboard page is measured at this size; Graph at every size."""
SECTION = "## Dashboard render times"
EMPTY_PAGE = 'import streamlit as st\n\nst.write("")\n'
FLOOR_APP = '''"""The floor app: pages of the least a page of ours can cost, routed and linked as app.py does it."""

from pathlib import Path

import pandas as pd
import streamlit as st

GRAPH = Path(GRAPH_FILE).read_text()

st.set_page_config(page_title="floor", layout="wide")


def page(title: str, graph: bool = False) -> None:
    st.title(title)
    st.selectbox("Seed", [0, 1], key="seed")
    st.caption("A caption.")
    if graph:
        st.iframe(GRAPH, height=440)
    chart = {"data": [{"type": "scatter", "x": [0, 1, 2], "y": [0, 1, 0]}], "layout": {}}
    st.plotly_chart(chart, key="chart", theme=None, width="stretch")
    st.dataframe(pd.DataFrame({"y": [0, 1, 0]}), key="table")
    with st.popover("Copy link", icon=":material/link:"):
        st.code("http://localhost/", language=None)


PAGES = [
    st.Page(lambda: page("Page A"), title="Page A", url_path="a", default=True),
    st.Page(lambda: page("Page B"), title="Page B", url_path="b"),
    st.Page(lambda: page("Graph floor", graph=True), title="Graph floor", url_path="graph"),
    *[st.Page(lambda: page("Other"), title=f"Other {i}", url_path=f"other{i}") for i in range(6)],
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
"""The floor app's script (``GRAPH_FILE`` becomes the path of the empty graph's HTML)."""

MARKDOWN = '[data-testid="stMarkdown"]'
TABLE = '[data-testid="stDataFrame"] [data-testid="data-grid-canvas"]'
PLOT = ".js-plotly-plot .main-svg :is(g.trace, g.hm, g.im)"
"""A plotly chart with drawn traces (scatter, bar and box traces; heatmaps; images)."""
VEGA = '[data-testid="stVegaLiteChart"] :is(canvas, svg .role-mark)'
"""A Vega-Lite chart with drawn marks (an SVG under 2,000 marks, a canvas above: Streamlit's choice)."""
CHART = f"{PLOT}, {VEGA}"
"""A drawn chart of either library: the pages are moving from Vega-Lite to plotly."""
PAGES: dict[str, dict] = {
    "empty page": {"content": MARKDOWN},
    "page floor": {"content": CHART},
    "graph floor": {"graph": True},
    "experiments": {"content": TABLE},
    "setup": {"content": '[data-testid="stMetricValue"]'},
    "runs": {"content": TABLE},
    "ordering": {"content": CHART},
    "graph": {"graph": True},
    "curves": {"content": CHART},
    "report": {"content": CHART},
    "compare": {"content": CHART},
    "study": {"content": CHART},
}
"""What makes each page ready beside the finished script run: its main content drawn (``content``, a CSS
selector), or its graph drawn by vis-network (``graph``)."""
DASHBOARD = ("experiments", "setup", "runs", "ordering", "graph", "curves", "report", "compare", "study")
"""The dashboard's pages in the sidebar's order (``app.py``'s ``PAGES``); each one's URL path is its name, but the
first's, the default page, which is ''."""
GOALS = {"first": 1.3, "change": 1.5}
"""At most this many times the page floor's median, by way to the page (first load, page change)."""
GRAPH_GOAL = 1.3
"""Graph at 81 nodes: at most this many times the graph floor's median, both ways."""

PROBE = r"""(() => {
    // Installed in every frame before its own scripts run. Times are milliseconds in the top page's clock, from
    // the navigation's start (a first load) or from the click on the sidebar's link (a page change: arm()).
    if (window !== window.top) {
        // The graph iframe: vis-network's own "afterDrawing" event, once it holds every node on a sized canvas.
        let net;
        Object.defineProperty(window, 'network', {
            configurable: true,
            get: () => net,
            set: (value) => {
                net = value;
                if (!value || !value.on) return;
                value.on('afterDrawing', () => {
                    const bench = window.top.__bench, canvas = document.querySelector('#mynetwork canvas');
                    const stale = window.frameElement?.closest('[data-testid="stElementContainer"]')
                        ?.getAttribute('data-stale') === 'true';  // an earlier run's graph, kept meanwhile
                    if (bench && bench.want.graph && bench.start !== undefined && bench.graph === undefined && !stale
                        && value.body.nodeIndices.length === bench.want.nodes
                        && canvas && canvas.width && canvas.height) {
                        bench.graph = window.top.performance.now();
                        bench.check();
                    }
                });
            },
        });
        return;
    }
    const ERROR = '[data-testid="stException"]';  // an exception the script raised: the page is broken, not slow
    // the sidebar's links: app.py's st.page_link ones, or st.navigation's own (an older revision's)
    const LINKS = '[data-testid="stSidebar"] a:is([data-testid="stPageLink-NavLink"], '
        + '[data-testid="stSidebarNavLink"])';
    const bench = window.__bench = {want: WANT, start: 0, old: new Set()};
    const scriptDone = () => {
        const app = document.querySelector('[data-testid="stApp"]');
        return !!app && app.getAttribute('data-test-script-state') === 'notRunning'
            && !document.querySelector('[data-testid="stStatusWidgetRunningIcon"]');
    };
    // a link's page: Streamlit's hrefs are relative to the app's root ('' is the default page, 'b?x=1' page b)
    const pathOf = (a) => new URL(a.getAttribute('href') ?? '', location.origin + '/').pathname.split('/').pop();
    // drawn by the run the clock waits for: not there when the clock started (a page change leaves the last
    // page's elements in bench.old), nor an element of an earlier run that Streamlit keeps, marked stale, meanwhile
    const current = (e) => !bench.old.has(e)
        && e.closest('[data-testid="stElementContainer"]')?.getAttribute('data-stale') !== 'true';
    const fresh = (selector) => [...document.querySelectorAll(selector)].find(current);
    bench.arm = (want) => {
        // The next page change goes to want.path ('' is the default page): mark its sidebar link, forget the
        // last page's times; the clock starts when that link is clicked.
        const link = [...document.querySelectorAll(LINKS)].find((a) => pathOf(a) === want.path);
        if (!link) return false;
        for (const a of document.querySelectorAll('[data-bench-next]')) a.removeAttribute('data-bench-next');
        link.setAttribute('data-bench-next', '');
        for (const name of ['start', 'ran', 'script', 'content', 'graph', 'error', 'ready']) delete bench[name];
        bench.want = want;
        bench.old = new Set(document.querySelectorAll([ERROR, want.content].filter(Boolean).join(', ')));
        return true;
    };
    window.addEventListener('click', (event) => {
        if (bench.start === undefined && event.target.closest && event.target.closest('[data-bench-next]')) {
            bench.start = performance.now();
        }
    }, true);
    bench.check = () => {
        if (bench.start === undefined || bench.ready !== undefined || bench.error !== undefined) return;
        const now = performance.now(), want = bench.want, done = scriptDone();
        if (!done) bench.ran = true;  // the run this clock waits for has started
        if (bench.content === undefined) {
            if (want.graph) bench.content = bench.graph;
            else if (want.content && fresh(want.content)) bench.content = now;
        }
        // the script state of the last page reads notRunning until the new run starts: wait for that run
        if (bench.script === undefined && done && (bench.ran || bench.content !== undefined)) bench.script = now;
        if (bench.script === undefined) return;
        // judged once the run is over: while it runs, Streamlit may draw elements of the last run afresh for a moment
        const error = fresh(ERROR);
        if (error) bench.error = error.innerText.slice(0, 400) || 'an exception';
        if (error || bench.content === undefined) return;
        if (!want.graph && !fresh(want.content)) {
            delete bench.content;  // it was one of those: wait for the page's own
            return;
        }
        bench.ready = Math.max(bench.script, bench.content) - bench.start;
    };
    const observer = new MutationObserver(bench.check);
    observer.observe(document, {
        subtree: true, childList: true, attributes: true, attributeFilter: ['data-test-script-state', 'data-stale'],
    });
})();"""
GRAPH_PIXELS = """() => {
    const canvas = document.querySelector('#mynetwork canvas');
    if (!canvas) return null;  // not the graph's frame
    const pixels = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
    for (let i = 3; i < pixels.length; i += 4) if (pixels[i]) return true;
    return false;
}"""
WAIT_READY = "() => window.__bench && (window.__bench.ready !== undefined || window.__bench.error !== undefined)"
SCRIPT_DONE = """() => document.querySelector('[data-testid="stApp"]')
    ?.getAttribute('data-test-script-state') === 'notRunning'"""


class PageNotReady(RuntimeError):
    """A page did not get ready: it showed an exception, its content never came, or its link is missing."""


def want(page: str, nodes: int = 0, path: str = "") -> dict:
    """What ``PROBE`` waits for on ``page`` (a ``PAGES`` key): its content, or a graph of ``nodes`` nodes.

    ``path`` is the page's URL path, for the sidebar link that a page change clicks.
    """
    if page not in PAGES:
        raise ValueError(f"page: {page!r} is not one of {sorted(PAGES)}")
    return {"kind": page, "nodes": nodes, "path": path, **PAGES[page]}


def probe_script(wanted: dict) -> str:
    """``PROBE`` for a first load of one page: ``wanted`` as ``want`` makes it."""
    return PROBE.replace("WANT", json.dumps(wanted))


def _wait_ready(tab, what: str, timeout: float) -> float:
    """Seconds until the probe in ``tab`` saw the page ready; PageNotReady if it broke or ``timeout`` passed."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    try:
        tab.wait_for_function(WAIT_READY, timeout=timeout * 1000, polling=50)
    except PlaywrightTimeout as err:
        raise PageNotReady(f"{what}: not ready within {timeout:.0f} s") from err
    bench = tab.evaluate("({ready: window.__bench.ready, error: window.__bench.error})")
    if bench["error"] is not None:
        raise PageNotReady(f"{what}: the page shows an exception: {bench['error'].splitlines()[0]}")
    return bench["ready"] / 1000


def _check_graph(tab, what: str, nodes: int) -> None:
    """Raise PageNotReady unless the page's graph iframe has drawn pixels (a graph of no nodes draws none)."""
    if nodes == 0:
        return
    from playwright.sync_api import Error as PlaywrightError

    drawn = []
    for frame in tab.frames:  # the graph's iframe among any other (a component's)
        with contextlib.suppress(PlaywrightError):  # a frame that went away meanwhile
            drawn.append(frame.evaluate(GRAPH_PIXELS))
    if True not in drawn:
        raise PageNotReady(f"{what}: vis-network reported drawing, but its canvas is blank")


def load(context, url: str, page: str, nodes: int = 0, timeout: float = 60.0, screenshot: Path | None = None) -> float:
    """Open ``url`` in a fresh browser page; seconds from the navigation's start until ``page`` is ready.

    The time is taken inside the browser (``performance.now()`` of the page, whose zero is
    the navigation's start) by ``PROBE``, the moment the condition becomes true, so a busy
    main thread cannot delay the reading, only the page. ``screenshot``, when given, is
    where a full-page screenshot goes once it is ready.
    """
    tab = context.new_page()
    try:
        tab.add_init_script(probe_script(want(page, nodes)))
        tab.goto(url, wait_until="commit", timeout=timeout * 1000)
        ready = _wait_ready(tab, url, timeout)
        if PAGES[page].get("graph"):
            _check_graph(tab, url, nodes)
        if screenshot is not None:
            tab.set_viewport_size({"width": 1400, "height": 3200})  # Streamlit scrolls inside, not the page
            tab.wait_for_timeout(1000)
            tab.screenshot(path=str(screenshot), full_page=True)
        return ready
    finally:
        tab.close()


@dataclass(frozen=True)
class Stop:
    """A page that a session's lap goes to by its sidebar link."""

    page: str
    """What makes it ready: a ``PAGES`` key."""
    path: str
    """Its URL path on its server ('' for the default page)."""
    nodes: int = 0
    """How many nodes its graph draws (a graph page)."""
    row: tuple[str, int | None] | None = None
    """The table row that its page change counts in, (page, combinations); None: not measured."""


class Session:
    """One browser page kept open that moves between pages by the sidebar's links, as a user does.

    It opens ``url`` and waits for its script run to finish (not for its content: a broken
    opening page still draws the sidebar). ``timeout`` bounds every wait, in seconds; ``name``
    goes in front of what it logs; ``init_scripts`` run in every frame before its own, after the probe.
    """

    def __init__(
        self, context, url: str, timeout: float = 60.0, name: str = "session", init_scripts: Sequence[str] = ()
    ) -> None:
        self.timeout = timeout
        self.name = name
        self.tab = context.new_page()
        try:
            self.tab.add_init_script(probe_script(want("empty page")))
            for script in init_scripts:
                self.tab.add_init_script(script)
            self.tab.goto(url, timeout=timeout * 1000)
            self.tab.wait_for_function(SCRIPT_DONE, timeout=timeout * 1000)
            self.tab.wait_for_load_state("networkidle", timeout=timeout * 1000)  # every element's code fetched
        except BaseException:
            self.tab.close()
            raise

    @property
    def url(self) -> str:
        """Where the session is now."""
        return self.tab.url

    def go(self, page: str, path: str, nodes: int = 0) -> float:
        """Click the sidebar's link to ``path``; seconds from the click until ``page`` is ready there.

        Raises PageNotReady when there is no such link, the page shows an exception, it is not
        ready within the timeout, or the click landed elsewhere.
        """
        from playwright.sync_api import TimeoutError as PlaywrightTimeout

        what = f"page change to /{path}"
        self.tab.bring_to_front()  # a page in the background may not be drawn
        try:  # the links are drawn after the page: wait for the one to click
            self.tab.wait_for_function(
                "(wanted) => window.__bench.arm(wanted)", arg=want(page, nodes, path), timeout=self.timeout * 1000
            )
            self.tab.click("[data-bench-next]", timeout=self.timeout * 1000)
        except PlaywrightTimeout as err:
            raise PageNotReady(f"{what}: {self.url} has no sidebar link to /{path} to click") from err
        ready = _wait_ready(self.tab, what, self.timeout)
        landed = urlsplit(self.url).path.strip("/").split("/")[-1]
        if landed != path:
            raise PageNotReady(f"{what}: landed on {self.url}")
        if PAGES[page].get("graph"):
            _check_graph(self.tab, what, nodes)
        return ready

    def round(self, stops: Sequence[Stop], log: Callable[[str], None] = print) -> dict[tuple, float | None]:
        """Go to each of ``stops`` in turn; each measured stop's reading by its row (None where it failed, logged)."""
        readings = {}
        for stop in stops:
            ready = attempt(log, self.name, lambda stop=stop: self.go(stop.page, stop.path, stop.nodes))
            if stop.row is not None:
                readings[stop.row] = ready
        return readings

    def close(self) -> None:
        """Close its browser page (its Streamlit session ends with it)."""
        self.tab.close()


def start_session(
    context,
    url: str,
    lap: Sequence[Stop],
    timeout: float = 60.0,
    name: str = "session",
    log: Callable[[str], None] = print,
    init_scripts: Sequence[str] = (),
) -> tuple[Session, dict[tuple, str]]:
    """A session opened at ``url`` and taken round ``lap`` once, unmeasured: every element kind's code loaded.

    It first goes to the lap's last stop unless it opened there: a lap ends where it began.
    Returns the session and, by row, the URL where each measured stop's page change landed
    (a first load of that URL shows the same view). ``init_scripts`` as for ``Session``.
    """
    session = Session(context, url, timeout, name, init_scripts)
    try:
        if urlsplit(session.url).path.strip("/") != lap[-1].path:
            session.round(lap[-1:], log)
        landed = {}
        for stop in lap:
            session.round([stop], log)
            if stop.row is not None:
                landed[stop.row] = session.url
        return session, landed
    except BaseException:
        session.close()
        raise


def attempt(log: Callable[[str], None], what: str, measure: Callable[[], float]) -> float | None:
    """``measure()``, or None (logged after ``what``) when the page did not get ready."""
    try:
        return measure()
    except PageNotReady as err:
        log(f"  failed: {what}: {err}")
        return None


def nodes_of(page: str, combinations: int | None) -> int:
    """How many nodes ``page`` draws in its graph at that size (0: no graph, or the graph floor's empty one)."""
    return (combinations or 0) if PAGES[page].get("graph") else 0


def dashboard_lap(pages: Sequence[str], combinations: int = LARGEST) -> list[Stop]:
    """A lap through ``pages`` of the dashboard in the sidebar's order, each one measured.

    A session ends each lap where it began it, so the first page is reached from the last. A
    single page is reached from the one above it in the sidebar (that stop unmeasured).

    >>> [(s.path, s.row) for s in dashboard_lap(["graph"], 81)]
    [('ordering', None), ('graph', ('graph', 81))]
    >>> [s.path for s in dashboard_lap(["study", "experiments", "curves"])]
    ['', 'curves', 'study']
    """
    unknown = [p for p in pages if p not in DASHBOARD]
    if unknown or not pages:
        raise ValueError(f"pages: {list(pages)!r} is not allowed; name one or more of {', '.join(DASHBOARD)}")
    ordered = [p for p in DASHBOARD if p in pages]

    def stop(page: str, measured: bool) -> Stop:
        path = "" if page == DASHBOARD[0] else page
        return Stop(page, path, nodes_of(page, combinations), (page, combinations) if measured else None)

    if len(ordered) == 1:
        above = DASHBOARD[DASHBOARD.index(ordered[0]) - 1]
        return [stop(above, False), stop(ordered[0], True)]
    return [stop(p, True) for p in ordered]


FLOOR_LAP = [
    Stop("page floor", "b", row=("page floor", None)),
    Stop("graph floor", "graph", row=("graph floor", None)),
    Stop("page floor", ""),
]
"""The floor app's lap: A to B (the page floor), B to the graph floor, back to A (unmeasured)."""


def empty_graph_html() -> str:
    """An empty pyvis network as the Graph page embeds one: vis-network inlined, nothing loaded over the network."""
    from pyvis.network import Network

    from dashboard.graph_view import external_resources

    net = Network(height="400px", width="100%", directed=True, cdn_resources="in_line", bgcolor="#ffffff")
    net.set_options(json.dumps({"physics": {"enabled": False}, "layout": {"improvedLayout": False}}))
    # pyvis's template links Bootstrap from a CDN whatever cdn_resources says; the Graph page drops it too
    doc = re.sub(r"<(link|script)\b[^>]*bootstrap[^>]*>(\s*</script>)?", "", net.generate_html(), flags=re.I)
    if found := external_resources(doc):
        raise RuntimeError(f"the empty graph still loads {found[0]!r}; it must work offline")
    return doc


def build_store(root: Path) -> tuple[dict[int, int], int]:
    """Fill ``root`` with one synthetic finished experiment per size and a small one to warm up on.

    Returns {combinations: experiment id} and the warm-up experiment's id.
    """
    with Store(root) as store:
        warm = add_synthetic_experiment(store, 2, 2, name="warm-up, not measured")
        return {size: add_synthetic_experiment(store, v, n) for size, (v, n) in SIZES.items()}, warm


def warm_up(context, url: str, timeout: float = 90.0) -> None:
    """Load ``url`` once, unmeasured, so the server has imported and routed before the first measurement."""
    tab = context.new_page()
    try:
        tab.goto(url, timeout=timeout * 1000)
        tab.wait_for_function(SCRIPT_DONE, timeout=timeout * 1000)
        tab.wait_for_load_state("networkidle", timeout=timeout * 1000)  # every element's code in the browser cache
    finally:
        tab.close()


def run_benchmark(
    repeat: int = 5,
    pages: Sequence[str] = DASHBOARD,
    screenshots: Path | None = None,
    timeout: float = 60.0,
    log: Callable[[str], None] = print,
) -> dict:
    """Build the store, start the servers, time every page both ways; the results as a JSON-ready dict.

    ``pages`` are the dashboard pages measured (``DASHBOARD`` names; the floors always are, and
    Graph at 81 nodes when Graph is among them). ``screenshots``, when given, is a folder for
    full-page screenshots of the 256-combination Graph and Curves pages, taken at the end.
    ``timeout`` bounds each page's wait, in seconds. A page that does not get ready is logged
    and counted as failed in its row; the run goes on.
    """
    from playwright.sync_api import sync_playwright

    if repeat < 1:
        raise ValueError(f"repeat: {repeat} is not allowed; it must be at least 1")
    big_lap = dashboard_lap(pages, LARGEST)
    small_lap = dashboard_lap(["graph"], min(SIZES)) if "graph" in pages else []
    rows: dict[tuple[str, int | None], dict[str, list[float | None]]] = {("empty page", None): {"first": []}}
    for stop in FLOOR_LAP + big_lap + small_lap:
        if stop.row is not None:
            rows[stop.row] = {"first": [], "change": []}
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="render_bench_") as tmp:
        tmp_path = Path(tmp)
        started = time.perf_counter()
        ids, warm = build_store(tmp_path / "store")
        log(f"store with {sorted(ids)} combinations built in {time.perf_counter() - started:.1f} s")
        (tmp_path / "empty_page.py").write_text(EMPTY_PAGE)
        (tmp_path / "empty_graph.html").write_text(empty_graph_html())
        (tmp_path / "floor_app.py").write_text(
            FLOOR_APP.replace("GRAPH_FILE", repr(str(tmp_path / "empty_graph.html")))
        )
        no_worker = {"CURRIGRAPH_NO_WORKER": "1"}  # nothing here launches; no worker to compete for the CPUs
        with sync_playwright() as p, contextlib.ExitStack() as stack:
            app = stack.enter_context(
                streamlit_server(ROOT / "app.py", tmp_path / "store", tmp_path / "app.log", env=no_worker)
            )
            empty = stack.enter_context(
                streamlit_server(tmp_path / "empty_page.py", tmp_path / "none", tmp_path / "empty.log")
            )
            floor = stack.enter_context(
                streamlit_server(tmp_path / "floor_app.py", tmp_path / "none", tmp_path / "floor.log")
            )
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            stack.callback(browser.close)
            context = browser.new_context(viewport={"width": 1400, "height": 900})

            warm_up(context, f"{empty}/")
            warm_up(context, f"{floor}/")
            for page in dict.fromkeys(s.page for s in big_lap + small_lap):
                warm_up(context, f"{app}/{'' if page == DASHBOARD[0] else page}?experiment={warm}")
            laps = [("floor app", f"{floor}/", FLOOR_LAP)]
            for size, lap in ((LARGEST, big_lap), (min(SIZES), small_lap)):
                if lap:
                    laps.append((f"dashboard at {size}", f"{app}/ordering?experiment={ids[size]}", lap))
            sessions, first_urls = [], {("empty page", None): f"{empty}/"}
            for name, url, lap in laps:
                session, landed = start_session(context, url, lap, timeout, name, log)
                stack.callback(session.close)
                sessions.append((session, lap))
                first_urls.update(landed)
            log(f"warmed up; {repeat} round(s) of {len(first_urls)} first loads and {len(sessions)} laps")

            for round_ in range(repeat):
                step = 1 if round_ % 2 == 0 else -1  # every other round in the reverse order
                for row, url in list(first_urls.items())[::step]:
                    ready = attempt(
                        log, "first load", lambda u=url, r=row: load(context, u, r[0], nodes_of(*r), timeout)
                    )
                    rows[row]["first"].append(ready)
                for session, lap in sessions[::step]:
                    for row, ready in session.round(lap, log).items():
                        rows[row]["change"].append(ready)
                log(f"round {round_ + 1} of {repeat}: " + ", ".join(_brief(row, rows[row]) for row in rows))

            if screenshots is not None:
                screenshots.mkdir(parents=True, exist_ok=True)
                for row in (("graph", LARGEST), ("curves", LARGEST)):
                    if row in first_urls:
                        path = screenshots / f"{row[0]}_{row[1]}.png"
                        shot = attempt(
                            log,
                            "screenshot",
                            lambda u=first_urls[row], r=row, f=path: load(context, u, r[0], nodes_of(*r), timeout, f),
                        )
                        if shot is not None:
                            log(f"screenshot {path}")
    return {
        "machine": f"{platform.node()}: {os.cpu_count()} CPUs, {platform.platform()}",
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
        "repeat": repeat,
        "pages": list(pages),
        "measurements": [{"page": page, "combinations": size, **times} for (page, size), times in rows.items()],
    }


def _brief(row: tuple[str, int | None], times: dict[str, list[float | None]]) -> str:
    """One row's last readings, for the log: ``graph 81 1.93/1.21 s``."""
    last = "/".join("—" if t[-1] is None else f"{t[-1]:.2f}" for t in times.values())
    return f"{row[0]}{f' {row[1]}' if row[1] else ''} {last} s"


def _median(times: Sequence[float | None]) -> float:
    """The median of the readings that came (NaN when none did)."""
    came = [t for t in times if t is not None]
    return statistics.median(came) if came else math.nan


def floor_of(page: str, combinations: int | None) -> str | None:
    """The floor a page's goals compare it with: the graph floor for Graph at 81 nodes, else the page floor.

    >>> floor_of("graph", 81), floor_of("graph", 256), floor_of("page floor", None)
    ('graph floor', 'page floor', None)
    """
    if combinations is None:
        return None
    return "graph floor" if page == "graph" and combinations < LARGEST else "page floor"


def goal_of(page: str, combinations: int | None, way: str) -> float | None:
    """The most times its floor's median a page may take, by ``way`` (``first`` or ``change``); None: no goal."""
    floor = floor_of(page, combinations)
    if floor is None:
        return None
    return GRAPH_GOAL if floor == "graph floor" else GOALS[way]


def verdicts(result: dict) -> list[dict]:
    """Every goal of ``result``: page, combinations, way, floor, ratio, goal, failed loads and whether it is met."""
    rows = result["measurements"]
    floors = {
        (r["page"], way): _median(r[way])
        for r in rows
        if r["combinations"] is None
        for way in ("first", "change")
        if way in r
    }
    out = []
    for r in rows:
        for way in ("first", "change"):
            goal = goal_of(r["page"], r["combinations"], way)
            if goal is None or way not in r:
                continue
            floor = floor_of(r["page"], r["combinations"])
            ratio = _median(r[way]) / floors.get((floor, way), math.nan)
            failed = sum(t is None for t in r[way])
            out.append(
                {
                    "page": r["page"],
                    "combinations": r["combinations"],
                    "way": way,
                    "floor": floor,
                    "ratio": ratio,
                    "goal": goal,
                    "failed": failed,
                    "met": failed == 0 and ratio <= goal,
                }
            )
    return out


def table(result: dict) -> str:
    """The results as a Markdown table: both ways to each page, their ratio to its floor and its goals."""
    judged = {(v["page"], v["combinations"], v["way"]): v for v in verdicts(result)}
    lines = [
        "| page | combinations | floor | first load: median | max | × floor | goal "
        "| page change: median | max | × floor | goal |",
        "|---|---:|---|---:|---:|---:|---|---:|---:|---:|---|",
    ]
    for r in result["measurements"]:
        cells = [r["page"], str(r["combinations"] or ""), floor_of(r["page"], r["combinations"]) or ""]
        for way in ("first", "change"):
            times = r.get(way)
            if times is None:
                cells += ["", "", "", ""]
                continue
            came = [t for t in times if t is not None]
            failed = len(times) - len(came)
            note = f" ({failed} failed)" if failed else ""
            cells += [f"{statistics.median(came):.2f} s{note}", f"{max(came):.2f} s"] if came else [f"—{note}", "—"]
            v = judged.get((r["page"], r["combinations"], way))
            if v is None:
                cells += ["", ""]
            else:
                ratio = "—" if math.isnan(v["ratio"]) else f"{v['ratio']:.2f}×"
                cells += [ratio, f"≤ {v['goal']}×: {'met' if v['met'] else '**missed**'}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary(result: dict) -> str:
    """One line: how many goals are met, and which are missed."""
    judged = verdicts(result)
    missed = [v for v in judged if not v["met"]]
    line = f"Goals met: {len(judged) - len(missed)} of {len(judged)}."
    if missed:
        ways = {"first": "first load", "change": "page change"}
        line += (
            " Missed: "
            + ", ".join(
                f"{v['page']} {v['combinations']} {ways[v['way']]} ({v['ratio']:.2f}× > {v['goal']}×)"
                if not v["failed"]
                else f"{v['page']} {v['combinations']} {ways[v['way']]} ({v['failed']} failed)"
                for v in missed
            )
            + "."
        )
    return line


def write_docs(result: dict, command: str, path: Path) -> None:
    """Put the figures under "## Dashboard render times" in ``path``, leaving its other sections as they are."""
    before, after = (load_text(result["load_average"][k]) for k in ("before", "after"))
    section = "\n".join(
        [
            SECTION,
            "",
            "Written by `python -m benchmarks.render_bench`; measured with this command from the repository root:",
            "",
            "```",
            command,
            "```",
            "",
            f"- Machine: {result['machine']}; load average {before} before the run, {after} after. The",
            "  machine is shared: compare rows of one run, and each row with that run's floors.",
            "- Seconds until the page is *ready*, in Debian's chromium driven by playwright, timed inside the",
            "  page by a probe that records the moment it becomes true: Streamlit has finished the script run",
            "  (`stApp`'s `data-test-script-state` is `notRunning`, no running icon in `stStatusWidget`) and the",
            "  page's main content is drawn, new since the clock started. A chart: plotly's traces drawn (or",
            "  Vega-Lite's marks, on a page not yet moved to plotly); Experiments and Runs: a dataframe's grid;",
            "  Setup: its metrics. Graph: vis-network fires `afterDrawing` in the graph iframe with every node on",
            "  a sized canvas (physics is off, so it draws once; the canvas is then checked for drawn pixels).",
            "- *First load*: a fresh browser page opens the page's URL (static files from the browser cache of",
            "  one browser context); from the navigation's start. *Page change*: a browser page kept open",
            "  clicks the sidebar's link to the page; from the click. Its laps: the dashboard at 256",
            "  combinations through its pages in the sidebar's order (Experiments from Study), at 81 from",
            "  Ordering to Graph and back; the floor app from page A to B (page floor) to the graph floor",
            "  and back to A (unmeasured). A first load opens the URL its page change landed on.",
            "- Before any measurement the servers, the browser and every session were warmed up (one",
            "  unmeasured lap each), so a session has loaded each element kind's code once, as a user's",
            f"  has after a few pages. Then {result['repeat']} round(s), each with one first load of every",
            "  page and one lap of every session, the order reversed every other round; median and max over",
            "  the rounds, the ratio of the medians to the floor's.",
            '- Floors: the *empty page* is a script of just `st.write("")`. The *page floor* is the least',
            "  a page of ours can cost, served by a multipage app routed and linked as `app.py` does",
            "  (`st.navigation` hidden, a sidebar of nine `st.page_link` links drawn after the page): a",
            "  title, a select box, a caption, a three-point plotly chart, a three-row dataframe and a",
            "  popover. The *graph floor* is the page floor with an empty pyvis network (vis-network",
            "  inlined, no nodes) in an `st.iframe`.",
            "- Experiments: synthetic and finished (`tests.fixtures.synthetic`: CartPole grids, 2 seeds, every",
            "  evaluation stored), in a temporary store.",
            "- Goals, on the medians: at 256 combinations every page's page change at most 1.5× the page",
            "  floor's, its first load at most 1.3× the page floor's; Graph at 81 nodes at most 1.3× the",
            "  graph floor, both ways. A page with a failed load misses its goal.",
            "",
            table(result),
            "",
            summary(result),
            "",
        ]
    )
    replace_section(path, SECTION, section)


def replace_section(path: Path, heading: str, section: str) -> None:
    """Put ``section`` (starting with its ``heading`` line) in ``path`` in place of the old one, or at the end."""
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    pattern = re.compile(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", re.MULTILINE | re.DOTALL)
    if pattern.search(text):
        text = pattern.sub(lambda _: section.rstrip("\n") + "\n\n", text, count=1)
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.rstrip("\n") + "\n")


def load_text(load: Sequence[float]) -> str:
    """A load average (1, 5 and 15 minutes) as the docs write it.

    >>> load_text((1.0, 2.5, 0.125))
    '1.00 / 2.50 / 0.12'
    """
    return " / ".join(f"{v:.2f}" for v in load)


def write_section(path: Path, heading: str, module: str, argv: list[str] | None, *parts: str) -> None:
    """Record a benchmark in ``path`` under ``heading``: the command that ran ``module``, then ``parts``
    (its protocol, tables, findings), each a paragraph; and say where it went."""
    section = "\n\n".join([heading, f"```\n{command_line(module, argv)}\n```", *parts])
    replace_section(path, heading, section)
    print(f"recorded in {path}")


def command_line(module: str, argv: list[str] | None) -> str:
    """The command that ran ``module`` with ``argv`` (default: this process's), as the docs record it."""
    python = Path(sys.executable)
    with contextlib.suppress(ValueError):
        python = python.relative_to(ROOT)
    return shlex.join([str(python), "-m", module, *(argv if argv is not None else sys.argv[1:])])


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print its table, and record it with ``--write`` (see ``--help``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.render_bench", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--repeat", type=int, default=5, help="rounds: first loads and page changes per page (default 5)"
    )
    parser.add_argument(
        "--pages",
        default=",".join(DASHBOARD),
        help=f"the dashboard pages to measure, comma-separated (default all: {','.join(DASHBOARD)}); the floors always",
    )
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds a page may take to be ready (default 60)")
    parser.add_argument("--json", type=Path, help="also write the results as JSON here")
    parser.add_argument("--screenshots", type=Path, help="save the 256-combination Graph and Curves pages here")
    parser.add_argument("--write", type=Path, help=f"record the table under {SECTION[3:]!r} in this file")
    args = parser.parse_args(argv)
    pages = [p.strip() for p in args.pages.split(",") if p.strip()]
    if not pages or any(p not in DASHBOARD for p in pages):
        parser.error(f"--pages: {args.pages!r} is not allowed; name one or more of {','.join(DASHBOARD)}")
    if args.repeat < 1:
        parser.error(f"--repeat: {args.repeat} is not allowed; it must be at least 1")
    result = run_benchmark(args.repeat, pages, args.screenshots, args.timeout)
    print()
    print(table(result))
    print()
    print(summary(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    if args.write:
        write_docs(result, command_line("benchmarks.render_bench", argv), args.write)
        print(f"\nrecorded in {args.write}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
