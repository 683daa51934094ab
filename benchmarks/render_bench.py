"""How long the Graph and Curves pages take to render in a real browser: ``python -m benchmarks.render_bench``.

A benchmark (a script, not a timed test). It fills a temporary store with three
synthetic finished experiments (``tests.fixtures.synthetic``, 2 seeds, every evaluation stored)
of 4, 81 and 256 combinations, starts ``streamlit run app.py`` on it, and a second
Streamlit server on an empty page (a script of just ``st.write("")``) as the baseline.
Python playwright drives Debian's chromium. Every load opens a fresh page in one browser
context (static files come from the browser cache, as for someone who has used the
dashboard before), and a probe installed in every frame before the page's own scripts
(``PROBE``) records, in the page's own clock (zero = the navigation's start), the moment
each condition becomes true:

- *ready*: Streamlit has finished the script run (``stApp``'s ``data-test-script-state``
  is ``notRunning`` and ``stStatusWidget`` shows no running icon), and the page's main
  content is drawn. Graph: vis-network in the graph iframe fires ``afterDrawing`` holding
  every node on a canvas of non-zero size (physics is off, so it draws once; after the
  load the canvas is checked for drawn pixels). Curves: the Vega-Lite chart has drawn its
  marks (an SVG or a canvas). Baseline: its ``stMarkdown`` is there.
- *complete*: ready, and everything below the fold is drawn too: every chart
  (Graph: the transfer matrix) has drawn its Vega marks, every dataframe its grid canvas,
  and the last element (the "Copy link" control) is there.

Before any measurement, unmeasured loads warm up the servers and the browser: the empty
page, and the Graph and Curves pages of a fifth, small experiment. Then each page is
loaded once as *first* (the first load of that URL since the server started: the page's
own Streamlit caches are cold, though an earlier page may have cached the experiment's
report) and ``--repeat`` more times, of which the median and max are reported, with the
ratio of the median to the baseline's. The table and the command go
into ``docs/benchmarks.md`` under "## Dashboard render times".

Targets: the 81-node Graph page ready in under 1.5 s, the 256-node one under 3 s.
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
from dataclasses import asdict, dataclass, field
from pathlib import Path

from engine.store import Store
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS
from tests.fixtures.server import streamlit_server
from tests.fixtures.synthetic import add_synthetic_experiment

__all__ = [
    "SIZES",
    "Measurement",
    "command_line",
    "main",
    "probe_script",
    "replace_section",
    "run_benchmark",
    "write_docs",
]

ROOT = Path(__file__).resolve().parent.parent
SIZES = {4: (2, 2), 81: (3, 4), 256: (4, 4)}
"""Combinations → (values per parameter, parameters) of the synthetic grid."""
TARGETS = {("graph", 81): 1.5, ("graph", 256): 3.0}
"""Page-ready targets in seconds, by (page, combinations)."""
SECTION = "## Dashboard render times"
EMPTY_PAGE = 'import streamlit as st\n\nst.write("")\n'
PLOT_PAGE = (
    "import plotly.graph_objects as go\nimport streamlit as st\n\nst.write('')\n"
    "st.plotly_chart(go.Figure(go.Scatter(x=[0, 1, 2], y=[0, 1, 0])), key='p')\n"
)
"""The floor of any page with a chart: the empty page plus one three-point plotly chart."""
PAGE_FLOOR = (
    "import pandas as pd\nimport streamlit as st\n\n"
    "pages = [st.Page(lambda: None, title=f'page {i}', url_path=f'p{i}') for i in range(8)]\n"
    "st.navigation([st.Page(lambda: None, title='here', default=True), *pages])\n"
    "st.title('A page')\n"
    "left, right = st.columns(2)\n"
    "left.slider('smoothing', 0.0, 1.0, 0.5)\nleft.toggle('seeds')\nright.selectbox('seed', [0, 1])\n"
    "right.radio('band', ['a', 'b'], horizontal=True)\n"
    "st.line_chart(pd.DataFrame({'y': [0, 1, 0]}))\n"
    "st.caption('a caption')\nst.dataframe(pd.DataFrame({'y': [0, 1, 0]}))\n"
)
"""The least a page of ours can cost: the sidebar of pages, a title, four controls, one Vega-Lite chart and one
dataframe, each three points or rows; every chart page draws at least these kinds of element."""
FLOOR_PAGES = {
    "plotly floor": PLOT_PAGE,
    "vega-lite floor": (
        "import pandas as pd\nimport streamlit as st\n\nst.write('')\nst.line_chart(pd.DataFrame({'y': [0, 1, 0]}))\n"
    ),
    "dataframe floor": (
        "import pandas as pd\nimport streamlit as st\n\nst.write('')\nst.dataframe(pd.DataFrame({'y': [0, 1, 0]}))\n"
    ),
    "page floor": PAGE_FLOOR,
}
"""Floors: the empty page plus one three-point element of a kind (plotly, Streamlit's own Vega-Lite chart, a
dataframe), each the least a page that draws one costs; Vega-Lite is the lighter chart Streamlit bundles."""

PROBE = r"""(() => {
    // Installed in every frame before its own scripts run; records milliseconds since the navigation began.
    const want = WANT;
    if (window !== window.top) {
        // The graph iframe: vis-network's own "afterDrawing" event, once it holds every node on a sized canvas.
        if (want.kind !== 'graph') return;
        let net;
        Object.defineProperty(window, 'network', {
            configurable: true,
            get: () => net,
            set: (value) => {
                net = value;
                if (!value || !value.on) return;
                value.on('afterDrawing', () => {
                    const bench = window.top.__bench, canvas = document.querySelector('#mynetwork canvas');
                    if (bench && bench.graph === undefined && value.body.nodeIndices.length === want.nodes
                        && canvas && canvas.width && canvas.height) {
                        bench.graph = window.top.performance.now();
                        bench.check();
                    }
                });
            },
        });
        return;
    }
    const bench = window.__bench = {};
    const scriptDone = () => {
        const app = document.querySelector('[data-testid="stApp"]');
        return !!app && app.getAttribute('data-test-script-state') === 'notRunning'
            && !document.querySelector('[data-testid="stStatusWidgetRunningIcon"]');
    };
    const drawn = (outer, inner) => [...document.querySelectorAll(outer)].filter((e) => e.querySelector(inner)).length;
    const complete = () => drawn('[data-testid="stVegaLiteChart"]', VEGA_DRAWN) >= want.plots
        && drawn('[data-testid="stDataFrame"]', '[data-testid="data-grid-canvas"]') >= want.tables
        && !!document.querySelector(want.last);
    bench.check = () => {
        const now = performance.now();
        if (bench.script === undefined && scriptDone()) bench.script = now;
        if (bench.content === undefined && want.kind !== 'graph' && document.querySelector(want.content)) {
            bench.content = now;
        }
        if (want.kind === 'graph' && bench.graph !== undefined) bench.content = bench.graph;
        if (bench.script === undefined || bench.content === undefined) return;
        bench.ready ??= Math.max(bench.script, bench.content);
        if (bench.complete === undefined && complete()) bench.complete = now;
    };
    const observer = new MutationObserver(bench.check);
    observer.observe(document, {
        subtree: true, childList: true, attributes: true, attributeFilter: ['data-test-script-state'],
    });
})();"""
GRAPH_PIXELS = """() => {
    const canvas = document.querySelector('#mynetwork canvas');
    const pixels = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
    for (let i = 3; i < pixels.length; i += 4) if (pixels[i]) return true;
    return false;
}"""
MARKDOWN = '[data-testid="stMarkdown"]'
COPY_LINK = '[data-testid="stCode"], [data-testid="stPopover"]'
"""What ``dashboard.common.copy_link`` draws, the last element of both pages."""
PLOT = ".js-plotly-plot .main-svg .scatterlayer .trace, .js-plotly-plot .main-svg .heatmaplayer .hm"
"""A plotly chart with drawn traces: the plotly floor's content."""
TABLE = '[data-testid="stDataFrame"] [data-testid="data-grid-canvas"]'
VEGA_DRAWN = "canvas, svg .role-mark"
VEGA = f'[data-testid="stVegaLiteChart"] :is({VEGA_DRAWN})'
"""A Vega-Lite chart with drawn marks (SVG under 2,000 marks, canvas above: Streamlit's choice)."""
PAGES = {
    "graph": {"plots": 1, "tables": 4, "last": COPY_LINK},
    "curves": {"content": VEGA, "plots": 1, "tables": 1, "last": COPY_LINK},
    "baseline": {"content": MARKDOWN, "plots": 0, "tables": 0, "last": MARKDOWN},
    "plotly floor": {"content": PLOT, "plots": 0, "tables": 0, "last": PLOT},
    "vega-lite floor": {"content": VEGA, "plots": 0, "tables": 0, "last": VEGA},
    "dataframe floor": {"content": TABLE, "plots": 0, "tables": 1, "last": TABLE},
    "page floor": {"content": TABLE, "plots": 1, "tables": 1, "last": TABLE},
    "experiments": {"content": TABLE, "plots": 0, "tables": 1, "last": TABLE},
    "setup": {"content": '[data-testid="stMetricValue"]', "plots": 0, "tables": 1, "last": TABLE},
    "runs": {"content": TABLE, "plots": 0, "tables": 2, "last": COPY_LINK},
    "ordering": {"content": VEGA, "plots": 2, "tables": 1, "last": COPY_LINK},
    "report": {"content": VEGA, "plots": 2, "tables": 3, "last": COPY_LINK},
    "compare": {"content": VEGA, "plots": 2, "tables": 1, "last": COPY_LINK},
}
EVERY_PAGE = ("experiments", "setup", "runs", "ordering", "report", "compare")
"""The pages measured at the largest size only, beside Graph and Curves at every size."""
"""Each page's content that makes it ready, and what it shows when complete: charts, dataframes, last element."""


@dataclass
class Measurement:
    """One page's timings, in seconds from the navigation's start."""

    page: str
    """``graph``, ``curves`` or ``baseline``."""
    combinations: int | None
    """The experiment's size (None for the baseline)."""
    first: float
    """Ready: the first load of that URL since the server started."""
    first_complete: float
    """Complete: the same load."""
    repeats: list[float] = field(default_factory=list)
    """Ready: the later loads."""
    repeats_complete: list[float] = field(default_factory=list)
    """Complete: the later loads."""

    def summary(self) -> dict:
        """The measurement with the medians and maxima of the later loads."""
        return {
            **asdict(self),
            "median": statistics.median(self.repeats),
            "max": max(self.repeats),
            "median_complete": statistics.median(self.repeats_complete),
            "max_complete": max(self.repeats_complete),
        }


def build_store(root: Path) -> tuple[dict[int, int], int]:
    """Fill ``root`` with one synthetic finished experiment per size and a small one to warm up on.

    Returns {combinations: experiment id} and the warm-up experiment's id.
    """
    with Store(root) as store:
        warm = add_synthetic_experiment(store, 2, 2, name="warm-up, not measured")
        return {size: add_synthetic_experiment(store, v, n) for size, (v, n) in SIZES.items()}, warm


def probe_script(want: dict) -> str:
    """``PROBE`` for one page: ``want`` names its kind, node count, content, charts, tables and last element."""
    return PROBE.replace("WANT", json.dumps(want)).replace("VEGA_DRAWN", json.dumps(VEGA_DRAWN))


def load(
    context, url: str, page_kind: str, nodes: int = 0, timeout: float = 60.0, screenshot: Path | None = None
) -> tuple[float, float]:
    """Open ``url`` in a fresh page; seconds from the navigation until it is ready and until it is complete.

    The times are taken inside the browser (``performance.now()`` of the page, whose zero
    is the navigation's start) by ``PROBE``, the moment each condition becomes true, so a
    busy main thread cannot delay the reading, only the page.
    """
    page = context.new_page()
    ms = timeout * 1000
    try:
        page.add_init_script(probe_script({"kind": page_kind, "nodes": nodes, **PAGES[page_kind]}))
        page.goto(url, wait_until="commit", timeout=ms)
        page.wait_for_function("() => window.__bench && window.__bench.complete !== undefined", timeout=ms, polling=50)
        bench = page.evaluate("({ready: window.__bench.ready, complete: window.__bench.complete})")
        if page_kind == "graph":
            frame = page.wait_for_selector('iframe[data-testid="stIFrame"]', timeout=ms).content_frame()
            if not frame.evaluate(GRAPH_PIXELS):
                raise RuntimeError(f"{url}: vis-network reported drawing, but its canvas is blank")
        if screenshot is not None:
            page.set_viewport_size({"width": 1400, "height": 3200})  # Streamlit scrolls inside, not the page
            page.wait_for_timeout(1000)
            page.screenshot(path=str(screenshot), full_page=True)
        return bench["ready"] / 1000, bench["complete"] / 1000
    finally:
        page.close()


def warm_up(context, url: str, timeout: float = 90.0) -> None:
    """Load ``url`` once, unmeasured, so the server has imported and routed before the first measurement."""
    page = context.new_page()
    try:
        page.goto(url, timeout=timeout * 1000)
        page.wait_for_function(
            """() => document.querySelector('[data-testid="stApp"]')
                ?.getAttribute('data-test-script-state') === 'notRunning'""",
            timeout=timeout * 1000,
        )
    finally:
        page.close()


def run_benchmark(repeat: int = 5, screenshots: Path | None = None, log=print) -> dict:
    """Build the store, start both servers, time every page; the results as a JSON-ready dict.

    ``screenshots``, when given, is a folder for full-page screenshots of the 256-node Graph
    and the 81-node Curves page, taken after the measurements.
    """
    from playwright.sync_api import sync_playwright

    if repeat < 1:
        raise ValueError(f"repeat: {repeat} is not allowed; it must be at least 1")
    results: list[Measurement] = []
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="render_bench_") as tmp:
        tmp_path = Path(tmp)
        started = time.perf_counter()
        ids, warm = build_store(tmp_path / "store")
        log(f"store with {sorted(ids)} combinations built in {time.perf_counter() - started:.1f} s")
        empty = tmp_path / "empty_page.py"
        empty.write_text(EMPTY_PAGE)
        floor_scripts = {}
        for i, (kind, text) in enumerate(FLOOR_PAGES.items()):
            floor_scripts[kind] = tmp_path / f"floor_{i}.py"
            floor_scripts[kind].write_text(text)
        with contextlib.ExitStack() as servers, sync_playwright() as p:
            app = servers.enter_context(streamlit_server(ROOT / "app.py", tmp_path / "store", tmp_path / "app.log"))
            baseline = servers.enter_context(streamlit_server(empty, tmp_path / "empty_store", tmp_path / "empty.log"))
            floors = {
                kind: servers.enter_context(
                    streamlit_server(script, tmp_path / "empty_store", tmp_path / f"{script.stem}.log")
                )
                for kind, script in floor_scripts.items()
            }
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            context = browser.new_context(viewport={"width": 1400, "height": 900})

            def measure(page_kind: str, url: str, size: int | None) -> None:
                m = Measurement(page_kind, size, *load(context, url, page_kind, size or 0))
                for _ in range(repeat):
                    ready, complete = load(context, url, page_kind, size or 0)
                    m.repeats.append(ready)
                    m.repeats_complete.append(complete)
                results.append(m)
                s = m.summary()
                log(
                    f"{page_kind:>8} {size or '':>4}: ready first {s['first']:.3f} s, median {s['median']:.3f} s, "
                    f"max {s['max']:.3f} s; complete first {s['first_complete']:.3f} s, "
                    f"median {s['median_complete']:.3f} s"
                )

            warm_up(context, f"{baseline}/")
            for url in floors.values():
                warm_up(context, f"{url}/")
            for page_kind in ("graph", "curves", *EVERY_PAGE):
                warm_up(context, f"{app}/{page_kind}?experiment={warm}&experiments={warm}")
            measure("baseline", f"{baseline}/", None)
            for kind, url in floors.items():
                measure(kind, f"{url}/", None)
            for size, exp in ids.items():
                measure("graph", f"{app}/graph?experiment={exp}", size)
                measure("curves", f"{app}/curves?experiment={exp}", size)
            largest = max(ids)
            for page_kind in EVERY_PAGE:
                path = "" if page_kind == "experiments" else page_kind
                query = f"experiments={ids[largest]},{ids[min(ids)]}" if page_kind == "compare" else ""
                query = query or f"experiment={ids[largest]}"
                measure(page_kind, f"{app}/{path}?{query}", largest)
            measure("baseline", f"{baseline}/", None)  # again at the end: a shared machine drifts
            if screenshots is not None:
                screenshots.mkdir(parents=True, exist_ok=True)
                for page_kind, size in (("graph", 256), ("curves", 81)):
                    path = screenshots / f"{page_kind}_{size}.png"
                    load(context, f"{app}/{page_kind}?experiment={ids[size]}", page_kind, size, screenshot=path)
                    log(f"screenshot {path}")
            browser.close()
    return {
        "machine": f"{platform.node()}: {os.cpu_count()} CPUs, {platform.platform()}",
        "load_average": {"before": list(load_before), "after": list(os.getloadavg())},
        "repeat": repeat,
        "baseline": 'the empty page, a script of just `st.write("")` served by a second `streamlit run`',
        "measurements": [m.summary() for m in results],
    }


def table(result: dict) -> str:
    """The results as a Markdown table, with the ratio to the baseline and the targets."""
    rows = result["measurements"]
    base = statistics.median(r["median"] for r in rows if r["page"] == "baseline")
    lines = [
        "| page | combinations | ready: first | median | max | median / baseline | median / page floor "
        "| complete: first | median | max | target (ready) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    floor = next((r["median"] for r in rows if r["page"] == "page floor"), math.nan)
    for r in rows:
        target = TARGETS.get((r["page"], r["combinations"]))
        verdict = ""
        if target is not None:
            worst = max(r["first"], r["max"])
            verdict = f"< {target} s: {'met' if worst < target else '**missed**'}"
        lines.append(
            f"| {r['page']} | {r['combinations'] or ''} | {r['first']:.2f} s | {r['median']:.2f} s | {r['max']:.2f} s "
            f"| {r['median'] / base:.1f}× | {r['median'] / floor:.1f}× "
            f"| {r['first_complete']:.2f} s | {r['median_complete']:.2f} s "
            f"| {r['max_complete']:.2f} s | {verdict} |"
        )
    return "\n".join(lines)


def write_docs(result: dict, command: str, path: Path) -> None:
    """Put the figures under "## Dashboard render times" in ``path``, leaving its other sections as they are."""
    before, after = (" / ".join(f"{v:.2f}" for v in result["load_average"][k]) for k in ("before", "after"))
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
            "  machine is shared: compare rows of one run, and each row with that run's baseline.",
            "- Seconds from the navigation's start, in Debian's chromium driven by playwright: a fresh page per",
            "  load in one browser context (static files from the browser cache), timed inside the page by a",
            "  probe that records the moment each condition becomes true.",
            "- *Ready*: Streamlit has finished the script run (`stApp`'s `data-test-script-state` is `notRunning`,",
            "  no running icon in `stStatusWidget`) and the main content is drawn. Graph: vis-network fires",
            "  `afterDrawing` in the graph iframe with every node on a sized canvas (physics is off, so it draws",
            "  once; the canvas is then checked for drawn pixels). Curves: the Vega-Lite chart has drawn its marks.",
            "- *Complete*: ready, and every chart (Graph: the transfer matrix) and every dataframe drawn,",
            "  and the page's last element (the Copy link control) there.",
            "- *first*: the first load of that URL since the server started (the page's own caches cold; the",
            "  servers and the browser were warmed up on other pages). Median and max: over the",
            f"  {result['repeat']} loads after it.",
            f"- Baseline: {result['baseline']}. Floors: the same page with one three-point",
            "  `st.plotly_chart`, `st.line_chart` (Streamlit's own Vega-Lite) or `st.dataframe`, served the",
            "  same way: the least a page that draws one of them can cost. The *page floor* is the least a",
            "  page of ours can cost: a sidebar of nine pages, a title, four controls (slider, toggle, select,",
            "  radio), one Vega-Lite chart, a caption and one dataframe, each of three points or rows.",
            "- Experiments: synthetic and finished (`tests.fixtures.synthetic`: CartPole grids, 2 seeds, every",
            "  evaluation stored), in a temporary store.",
            "- Targets: Graph ready at 81 nodes in under 1.5 s, at 256 in under 3 s, judged on the",
            "  worse of first and max.",
            "",
            table(result),
            "",
        ]
    )
    replace_section(path, SECTION, section)


def replace_section(path: Path, heading: str, section: str) -> None:
    """Put ``section`` (starting with its ``heading`` line) in ``path`` in place of the old one, or at the end."""
    text = path.read_text() if path.exists() else "# Benchmarks\n\n"
    pattern = re.compile(rf"^{re.escape(heading)}\n.*?(?=^## |\Z)", re.MULTILINE | re.DOTALL)
    if pattern.search(text):
        text = pattern.sub(lambda _: section + "\n", text, count=1)
    else:
        text = text.rstrip("\n") + "\n\n" + section
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text.rstrip("\n") + "\n")


def command_line(module: str, argv: list[str] | None) -> str:
    """The command that ran ``module`` with ``argv`` (default: this process's), as the docs record it."""
    python = Path(sys.executable)
    with contextlib.suppress(ValueError):
        python = python.relative_to(ROOT)
    return shlex.join([str(python), "-m", module, *(argv if argv is not None else sys.argv[1:])])


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print its table and record it in docs/benchmarks.md (see ``--help``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.render_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=5, help="loads per page after the first (default 5)")
    parser.add_argument("--json", type=Path, help="also write the results as JSON here")
    parser.add_argument("--screenshots", type=Path, help="save the 256-node Graph and 81-node Curves pages here")
    parser.add_argument(
        "--docs", type=Path, default=ROOT / "docs" / "benchmarks.md", help="where to record the figures"
    )
    parser.add_argument("--no-docs", action="store_true", help="do not touch docs/benchmarks.md")
    args = parser.parse_args(argv)
    result = run_benchmark(args.repeat, args.screenshots)
    print()
    print(table(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    if not args.no_docs:
        write_docs(result, command_line("benchmarks.render_bench", argv), args.docs)
        print(f"\nrecorded in {args.docs}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
