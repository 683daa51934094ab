"""Two revisions of the dashboard side by side in one browser: ``python -m benchmarks.render_ab REV``.

A benchmark (a script, not a timed test) for a change that should make pages faster. It
checks ``REV`` (any git revision: a commit, ``main~3``) out into a temporary worktree, and
serves its ``app.py`` and this checkout's ``app.py`` on one synthetic store (the render
benchmark's: ``render_bench.build_store``), beside the empty page. Loads of the two
alternate page by page, first one then the other, so that a shared machine's drift falls on
both alike; each is timed to *ready* as the render benchmark times it (``render_bench.PROBE``),
a chart counting as drawn whether plotly or Vega-Lite drew it. Both servers run on this
checkout's virtual environment, which must hold what the older revision imports.

Prints, for each page, the median ready time of each revision and their ratio, with the
empty page's median as the baseline, and records the table under "## Two revisions side by
side" in ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import subprocess
import tempfile
from pathlib import Path

from benchmarks import render_bench as rb
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS
from tests.fixtures.server import streamlit_server

__all__ = ["PAGES", "main", "run"]

ROOT = rb.ROOT
SECTION = "## Two revisions side by side"
PAGES = [("graph", 81), ("graph", 256), ("curves", 256), ("ordering", 256), ("report", 256), ("compare", 256)]
"""The pages compared, by (page, combinations)."""
CHART = f"{rb.PLOT}, {rb.VEGA}"
"""A drawn chart of either library."""


def _probe(kind: str, nodes: int) -> str:
    want = {**rb.PAGES[kind], "plots": 0, "tables": 0}
    if "content" in want and want["content"] in (rb.PLOT, rb.VEGA):
        want["content"] = CHART
    return rb.probe_script({"kind": kind, "nodes": nodes, **want})


def _ready(context, url: str, kind: str, nodes: int, timeout: float = 60.0) -> float:
    page = context.new_page()
    try:
        page.add_init_script(_probe(kind, nodes))
        page.goto(url, wait_until="commit", timeout=timeout * 1000)
        page.wait_for_function(
            "() => window.__bench && window.__bench.ready !== undefined", timeout=timeout * 1000, polling=50
        )
        return page.evaluate("window.__bench.ready") / 1000
    finally:
        page.close()


@contextlib.contextmanager
def _worktree(rev: str):
    with tempfile.TemporaryDirectory(prefix="render_ab_") as tmp:
        path = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(path), rev], check=True)
        try:
            yield path
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(path)], check=False)


def run(rev: str, repeat: int = 4, log=print) -> dict:
    """Time every page of ``PAGES`` on ``rev`` and on this checkout, interleaved; the results as a dict."""
    from playwright.sync_api import sync_playwright

    if repeat < 2:
        raise ValueError(f"repeat: {repeat} is not allowed; it must be at least 2 (each revision goes first in turn)")
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", rev], check=True, capture_output=True, text=True
    ).stdout.strip()
    head = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], check=True, capture_output=True, text=True
    ).stdout.strip()
    rows = []
    with _worktree(rev) as tree, tempfile.TemporaryDirectory(prefix="render_ab_store_") as tmp:
        tmp_path = Path(tmp)
        ids, _ = rb.build_store(tmp_path / "store")
        (tmp_path / "empty.py").write_text(rb.EMPTY_PAGE)
        with contextlib.ExitStack() as servers, sync_playwright() as p:
            apps = {
                "before": servers.enter_context(
                    streamlit_server(tree / "app.py", tmp_path / "store", tmp_path / "a.log")
                ),
                "after": servers.enter_context(
                    streamlit_server(ROOT / "app.py", tmp_path / "store", tmp_path / "b.log")
                ),
            }
            empty = servers.enter_context(streamlit_server(tmp_path / "empty.py", tmp_path / "e", tmp_path / "e.log"))
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            context = browser.new_context(viewport={"width": 1400, "height": 900})

            def url(app: str, kind: str, size: int) -> str:
                query = f"experiments={ids[size]},{ids[min(ids)]}" if kind == "compare" else f"experiment={ids[size]}"
                return f"{app}/{kind}?{query}"

            rb.warm_up(context, f"{empty}/")
            for kind, size in PAGES:
                for app in apps.values():
                    rb.warm_up(context, url(app, kind, size))
            baseline = [_ready(context, f"{empty}/", "baseline", 0) for _ in range(repeat)]
            for kind, size in PAGES:
                times: dict[str, list[float]] = {"before": [], "after": []}
                for i in range(repeat):
                    for which in ("before", "after") if i % 2 == 0 else ("after", "before"):
                        times[which].append(_ready(context, url(apps[which], kind, size), kind, size))
                row = {"page": kind, "combinations": size, **times}
                rows.append(row)
                log(
                    f"{kind:>8} {size:>4}: before {statistics.median(times['before']):.2f} s, "
                    f"after {statistics.median(times['after']):.2f} s"
                )
            baseline += [_ready(context, f"{empty}/", "baseline", 0) for _ in range(repeat)]
            browser.close()
    return {"before": commit, "after": head, "repeat": repeat, "baseline": baseline, "pages": rows}


def table(result: dict) -> str:
    """The results as Markdown: each revision's median ready time, its ratio to the empty page, after / before."""
    base = statistics.median(result["baseline"])
    lines = [
        f"| page | combinations | before ({result['before']}) | × empty page | after ({result['after']}) "
        "| × empty page | after / before |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for row in result["pages"]:
        before, after = statistics.median(row["before"]), statistics.median(row["after"])
        lines.append(
            f"| {row['page']} | {row['combinations']} | {before:.2f} s | {before / base:.1f}× "
            f"| {after:.2f} s | {after / base:.1f}× | {after / before:.2f} |"
        )
    lines.append(f"| empty page | | {base:.2f} s | 1.0× | | | |")
    return "\n".join(lines)


def write_docs(result: dict, command: str, path: Path) -> None:
    """Put the table under "## Two revisions side by side" in ``path``, leaving its other sections as they are."""
    section = "\n".join(
        [
            SECTION,
            "",
            "Written by `python -m benchmarks.render_ab`; measured with this command from the repository root:",
            "",
            "```",
            command,
            "```",
            "",
            f"- *Before* is {result['before']}, *after* {result['after']}, each served by its own `streamlit run`",
            "  on one synthetic store, with the empty page beside them; one chromium, a fresh page per load.",
            f"- Each page loaded {result['repeat']} times per revision, the two alternating (each first in turn),",
            "  timed to *ready* as the render benchmark times it; the medians. Empty page: the median of its",
            f"  {len(result['baseline'])} loads, half before the pages and half after.",
            "",
            table(result),
            "",
        ]
    )
    rb.replace_section(path, SECTION, section)


def main(argv: list[str] | None = None) -> int:
    """Run the comparison, print its table and record it in docs/benchmarks.md (see ``--help``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.render_ab", description=__doc__.split("\n")[0])
    parser.add_argument("rev", help="the revision to compare this checkout with (a commit, a tag, main~3)")
    parser.add_argument("--repeat", type=int, default=4, help="loads per page and revision (default 4)")
    parser.add_argument("--no-docs", action="store_true", help="do not touch docs/benchmarks.md")
    args = parser.parse_args(argv)
    result = run(args.rev, args.repeat)
    print()
    print(table(result))
    if not args.no_docs:
        write_docs(result, rb.command_line("benchmarks.render_ab", argv), ROOT / "docs" / "benchmarks.md")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
