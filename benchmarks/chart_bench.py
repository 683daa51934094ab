"""What each chart of the pages costs plotly.js to draw: ``python -m benchmarks.chart_bench``.

A benchmark (a script, not a timed test). It fills the render benchmark's synthetic store
(``render_bench.build_store``), runs each page that draws charts headless (Streamlit's
``AppTest``) at 81 and 256 combinations, and takes every plotly figure as the page sends it
to the browser. In one chromium page, with the plotly.js that the ``plotly`` package ships,
it draws each figure ``--repeat`` times, median of the times from ``Plotly.newPlot`` until
the next frame, in two ways side by side:

- *as sent*: the figure as the page sends it, its margins sized by ``dashboard.plots.fitted``;
- *margins 10 px*: the same figure with the template's 10-pixel margins (the top one kept),
  as every chart was sent before ``fitted``: plotly's ``automargin`` then grows the margins
  to fit the labels, legend and colour bar, and draws the chart a second time.

Prints a table, and records it under "## Charts: what each costs plotly to draw" with
``--write docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import statistics
import tempfile
from pathlib import Path

from benchmarks.render_bench import build_store, load_text, write_section
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS
from tests.fixtures.figures import page_figures

__all__ = ["main", "pages_figures", "time_figures"]

SECTION = "## Charts: what each costs plotly to draw"
PAGES = ("ordering", "graph", "curves", "report", "compare", "study")
DRAW = """async ([fig, repeat]) => {
    const times = [];
    for (let i = 0; i < repeat; i++) {
        const div = document.createElement('div');
        div.style.width = '1100px';
        document.body.appendChild(div);
        const start = performance.now();
        await Plotly.newPlot(div, fig.data, fig.layout);
        await new Promise((done) => requestAnimationFrame(() => setTimeout(done, 0)));
        times.push(performance.now() - start);
        Plotly.purge(div);
        div.remove();
    }
    return times;
}"""


def pages_figures(store: Path, experiments: dict[int, int]) -> dict[str, dict]:
    """Every plotly figure of ``PAGES`` for each experiment ({combinations: id}), by "page at N: key"."""
    os.environ["CURRIGRAPH_STORE"] = str(store)
    os.environ["CURRIGRAPH_NO_WORKER"] = "1"
    size = {experiment: n for n, experiment in experiments.items()}
    views = [(page, {"experiment": e}) for _, e in sorted(experiments.items()) for page in PAGES]
    views += [("report", {"experiment": e, "section": "Curves"}) for e in experiments.values()]  # drawn when open
    views += [("graph", {"experiment": e, "graph_section": "Transfer matrix"}) for e in experiments.values()]
    views += [("compare", {"experiment": e, "compare_section": "Mean curves"}) for e in experiments.values()]
    views += [
        ("ordering", {"experiment": e, "ordering_section": s})
        for e in experiments.values()
        for s in ("Effect sizes", "Over two parameters")
    ]
    return page_figures(views, name=lambda page, query, key: f"{page} at {size[query['experiment']]}: {key}")


def _margins_10(fig: dict) -> dict:
    out = copy.deepcopy(fig)
    out["layout"]["margin"] = {"l": 10, "r": 10, "b": 10, "t": fig["layout"].get("margin", {}).get("t", 40)}
    return out


def time_figures(figures: dict[str, dict], repeat: int = 7) -> list[dict]:
    """Each figure's median draw time in ms, as sent and with 10-pixel margins."""
    import plotly
    from playwright.sync_api import sync_playwright

    bundle = Path(plotly.__file__).parent / "package_data" / "plotly.min.js"
    rows = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1400, "height": 900})
        page.set_content("<html><body></body></html>")
        page.add_script_tag(path=str(bundle))
        for fig in figures.values():  # every kind of trace drawn once, unmeasured: plotly compiles its code
            page.evaluate(DRAW, [fig, 1])
        for name, fig in figures.items():
            ways = {"as sent": fig, "margins 10 px": _margins_10(fig)}
            times: dict[str, list[float]] = {way: [] for way in ways}
            for i in range(repeat):  # side by side, one draw of each way in turn, the first way alternating
                for way in list(ways)[:: 1 if i % 2 == 0 else -1]:
                    times[way] += page.evaluate(DRAW, [ways[way], 1])
            rows.append({"chart": name, **{way: statistics.median(t) for way, t in times.items()}})
        browser.close()
    return rows


def table(rows: list[dict]) -> str:
    """The rows as a Markdown table, with the ratio of the 10-pixel margins' time to the time as sent.

    >>> print(table([{"chart": "graph at 81: transfer_matrix", "as sent": 50.0, "margins 10 px": 100.0}]))
    | chart | as sent | margins 10 px | ÷ as sent |
    |---|---:|---:|---:|
    | graph at 81: transfer_matrix | 50 ms | 100 ms | 2.00× |
    | every chart, summed | 50 ms | 100 ms | 2.00× |
    """
    lines = ["| chart | as sent | margins 10 px | ÷ as sent |", "|---|---:|---:|---:|"]
    summed = {"chart": "every chart, summed", **{w: sum(r[w] for r in rows) for w in ("as sent", "margins 10 px")}}
    for r in [*rows, summed]:
        sent, bare = r["as sent"], r["margins 10 px"]
        lines.append(f"| {r['chart']} | {sent:.0f} ms | {bare:.0f} ms | {bare / sent:.2f}× |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Build the store, take the pages' figures, time them both ways; print, and record with ``--write``."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.chart_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--repeat", type=int, default=7, help="draws of each figure each way (default 7)")
    parser.add_argument("--write", type=Path, help=f"record the table under {SECTION[3:]!r} in this file")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error(f"--repeat: {args.repeat} is not allowed; it must be at least 1")
    load_before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="chart_bench_") as tmp:
        ids, _ = build_store(Path(tmp) / "store")
        figures = pages_figures(Path(tmp) / "store", ids)
    rows = time_figures(figures, args.repeat)
    print(table(rows))
    if args.write:
        before, after = load_text(load_before), load_text(os.getloadavg())
        protocol = (
            f"Machine: {platform.node()}: {os.cpu_count()} CPUs, {platform.platform()}; load average {before} "
            f"before the run, {after} after. Medians of {args.repeat} draws of each figure each way in one "
            "chromium page (plotly.js of the pinned `plotly` package), 1,100 px wide; see "
            "`benchmarks/chart_bench.py` for the ways."
        )
        write_section(args.write, SECTION, "benchmarks.chart_bench", argv, protocol, table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
