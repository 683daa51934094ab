"""Two revisions of the dashboard side by side in one browser: ``python -m benchmarks.render_ab REV``.

A benchmark (a script, not a timed test) for a change that should make pages faster. It
checks ``REV`` (any git revision: a commit, ``main~3``) out into a temporary worktree, and
serves its ``app.py`` and this checkout's ``app.py`` on one synthetic store (the render
benchmark's: ``render_bench.build_store``), beside the empty page. Each page is timed to
*ready* both ways the render benchmark times it, with its helpers (``render_bench.load``,
``render_bench.Session``): a *first load* in a fresh browser page, and a *page change*, a
click on the sidebar's link in a session kept open (one per revision and experiment, each
taken round its lap once, unmeasured, before the measurements). A chart counts as drawn
whether plotly or Vega-Lite drew it, and a sidebar of ``st.navigation``'s own links serves
as well as ``app.py``'s, so an older revision can be timed too.

Rounds alternate the two revisions, first one then the other, so that a shared machine's
drift falls on both alike. Both servers run on this checkout's virtual environment, which
must hold what the older revision imports.

Prints, for each page and each way, the median ready time of each revision and their ratio,
with the empty page's median for scale, and records the table under "## Two revisions side
by side" in ``docs/benchmarks.md`` (unless ``--no-docs``).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import statistics
import subprocess
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

from benchmarks import render_bench as rb
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS
from tests.fixtures.server import streamlit_server

__all__ = ["PAGES", "compare", "main", "run", "table"]

ROOT = rb.ROOT
SECTION = "## Two revisions side by side"
PAGES = [("graph", 81), ("graph", 256), ("curves", 256), ("ordering", 256), ("report", 256), ("compare", 256)]
"""The pages compared, by (page, combinations)."""
WAYS = {"first": "first load", "change": "page change"}


@contextlib.contextmanager
def _worktree(rev: str) -> Iterator[Path]:
    with tempfile.TemporaryDirectory(prefix="render_ab_") as tmp:
        path = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(path), rev], check=True)
        try:
            yield path
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(path)], check=False)


def _median(times: Sequence[float | None]) -> float:
    came = [t for t in times if t is not None]
    return statistics.median(came) if came else math.nan


def compare(
    apps: dict[str, Path],
    repeat: int = 4,
    pages: Sequence[tuple[str, int]] = PAGES,
    timeout: float = 60.0,
    log: Callable[[str], None] = print,
) -> dict:
    """Time ``pages`` on each of two ``app.py`` scripts (``{"before": path, "after": path}``), interleaved.

    Returns ``repeat``, the empty page's first loads (``baseline``) and, for each page, each
    way's readings by revision (None where a load failed).
    """
    from playwright.sync_api import sync_playwright

    if repeat < 2:
        raise ValueError(f"repeat: {repeat} is not allowed; it must be at least 2 (each revision goes first in turn)")
    if sorted(apps) != ["after", "before"]:
        raise ValueError(f"apps: {sorted(apps)} is not allowed; it must name 'before' and 'after'")
    sizes = sorted({size for _, size in pages})
    laps = {size: rb.dashboard_lap([page for page, s in pages if s == size], size) for size in sizes}
    times = {row: {way: {"before": [], "after": []} for way in WAYS} for row in pages}
    with tempfile.TemporaryDirectory(prefix="render_ab_store_") as tmp:
        tmp_path = Path(tmp)
        stores = {which: tmp_path / f"store-{which}" for which in apps}
        ids = {which: _build_store(script.parent, stores[which]) for which, script in apps.items()}
        (tmp_path / "empty.py").write_text(rb.EMPTY_PAGE)
        no_worker = {"CURRIGRAPH_NO_WORKER": "1"}
        with sync_playwright() as p, contextlib.ExitStack() as stack:
            served = {
                which: stack.enter_context(
                    streamlit_server(script, stores[which], tmp_path / f"{which}.log", env=no_worker)
                )
                for which, script in apps.items()
            }
            empty = stack.enter_context(streamlit_server(tmp_path / "empty.py", tmp_path / "e", tmp_path / "e.log"))
            browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            stack.callback(browser.close)
            context = browser.new_context(viewport={"width": 1400, "height": 900})

            def url(which: str, page: str, size: int) -> str:
                own = ids[which]
                query = f"experiments={own[size]},{own[min(own)]}" if page == "compare" else f"experiment={own[size]}"
                return f"{served[which]}/{page}?{query}"

            rb.warm_up(context, f"{empty}/")
            for page, size in pages:
                for which in served:
                    rb.warm_up(context, url(which, page, size))
            sessions = {which: [] for which in served}
            for which, app in served.items():
                for size, lap in laps.items():
                    start = f"{app}/ordering?experiment={ids[which][size]}"
                    session, _ = rb.start_session(context, start, lap, timeout, f"{which} at {size}", log)
                    stack.callback(session.close)
                    sessions[which].append((session, lap))

            def first_load(address: str, page: str, nodes: int = 0) -> float | None:
                return rb.attempt(log, address, lambda: rb.load(context, address, page, nodes, timeout))

            baseline = []
            for i in range(repeat):
                order = ("before", "after") if i % 2 == 0 else ("after", "before")
                baseline.append(first_load(f"{empty}/", "empty page"))
                for page, size in pages:
                    for which in order:
                        ready = first_load(url(which, page, size), page, rb.nodes_of(page, size))
                        times[(page, size)]["first"][which].append(ready)
                for which in order:
                    for session, lap in sessions[which]:
                        for row, ready in session.round(lap, log).items():
                            times[row]["change"][which].append(ready)
                log(
                    f"round {i + 1} of {repeat}: "
                    + ", ".join(
                        f"{page} {size} {WAYS[way]} {_median(t['before']):.2f}/{_median(t['after']):.2f} s"
                        for (page, size), ways in times.items()
                        for way, t in ways.items()
                    )
                )
            baseline.append(first_load(f"{empty}/", "empty page"))
    return {
        "repeat": repeat,
        "baseline": baseline,
        "pages": [{"page": page, "combinations": size, **ways} for (page, size), ways in times.items()],
    }


def _build_store(tree: Path, root: Path) -> dict[int, int]:
    """The render benchmark's synthetic store at ``root``, written by ``tree``'s own code; {combinations: id}.

    Each revision gets its own, in the schema it reads: an older one refuses a store of a newer schema."""
    if tree.resolve() == ROOT.resolve():
        return rb.build_store(root)[0]
    code = (
        "import json, sys; from pathlib import Path; from benchmarks.render_bench import build_store; "
        "print(json.dumps(build_store(Path(sys.argv[1]))[0]))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(root)],
        cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, check=True, capture_output=True, text=True,
    )  # fmt: skip
    return {int(k): v for k, v in json.loads(proc.stdout.strip().splitlines()[-1]).items()}


def run(rev: str, repeat: int = 4, log: Callable[[str], None] = print) -> dict:
    """Time every page of ``PAGES`` on ``rev`` and on this checkout, interleaved; the results as a dict."""

    def short(name: str) -> str:
        command = ["git", "-C", str(ROOT), "rev-parse", "--short", name]
        return subprocess.run(command, check=True, capture_output=True, text=True).stdout.strip()

    commit, head = short(rev), short("HEAD")
    with _worktree(rev) as tree:
        result = compare({"before": tree / "app.py", "after": ROOT / "app.py"}, repeat, log=log)
    return {"before": commit, "after": head, **result}


def table(result: dict) -> str:
    """The results as Markdown: each revision's median ready time by way to the page, and after / before."""
    before, after = result.get("before", "before"), result.get("after", "after")
    lines = [
        f"| page | combinations | first load: before ({before}) | after ({after}) | after / before "
        "| page change: before | after | after / before |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for row in result["pages"]:
        cells = [row["page"], str(row["combinations"])]
        for way in WAYS:
            b, a = _median(row[way]["before"]), _median(row[way]["after"])
            failed = sum(t is None for which in ("before", "after") for t in row[way][which])
            ratio = "—" if math.isnan(a / b) else f"{a / b:.2f}"
            cells += [f"{b:.2f} s", f"{a:.2f} s", ratio + (f" ({failed} failed)" if failed else "")]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append(f"| empty page | | {_median(result['baseline']):.2f} s | | | | | |")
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
            "  on the same synthetic store, written by its own code (an older revision reads an older schema),",
            "  with the empty page beside them; one chromium.",
            "- Each page timed to *ready* as the render benchmark times it, both ways: a first load in a fresh",
            "  browser page, and a page change (a click on the sidebar's link) in a session kept open, one",
            "  session per revision and experiment, taken round its lap once unmeasured before the rounds.",
            f"- {result['repeat']} rounds, the two revisions alternating (each first in turn); the medians.",
            f"  Empty page: the median of its {len(result['baseline'])} first loads, one per round and one after.",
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
    parser.add_argument("--repeat", type=int, default=4, help="rounds: loads per page, way and revision (default 4)")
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
