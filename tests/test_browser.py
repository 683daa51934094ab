"""End to end in a real browser: set an experiment up on Setup, launch it, watch it finish,
then find its path in the drawn graph and its curves on Curves.

Drives Debian's chromium (``apt-get install chromium``; ``.ci/run`` installs it) with
Python playwright against ``streamlit run app.py`` on a free port. Screenshots go to
``test-output/browser/``.
"""

from __future__ import annotations

import itertools
import json
import os
import signal
import subprocess
import sys
import time

import pytest
import yaml
from playwright.sync_api import expect

from dashboard.setup_form import default_spec
from engine.envs import get_family
from engine.running.launcher import worker_pid
from engine.store import Store
from tests.conftest import ONE_SEED_SPEC, ROOT, run_here
from tests.fixtures.browser import SHOTS, wait_until_idle
from tests.fixtures.server import streamlit_server
from tests.fixtures.synthetic import add_synthetic_experiment

# One dashboard and one chromium for the module, not one per xdist worker.
pytestmark = pytest.mark.xdist_group("test_browser")

RED, BLUE = "rgb(214, 39, 40)", "rgb(31, 119, 180)"
"""The curriculum's and vanilla's colours (``dashboard.plots.RUN_STYLE``) as the browser writes them."""


def line_colours(chart) -> set[str]:
    """The stroke colours of the lines a plotly chart drew."""
    styles = chart.locator(".scatterlayer .trace path.js-line").evaluate_all("ps => ps.map(p => p.style.stroke)")
    return set(styles)


@pytest.fixture(scope="module")
def dashboard(tmp_path_factory):
    """A real dashboard on a free port over an empty store; its URL and store folder."""
    store = tmp_path_factory.mktemp("browser") / "store"
    with streamlit_server(ROOT / "app.py", store) as url:
        yield url, store
    pid = worker_pid(store)
    if pid is not None:
        os.kill(pid, signal.SIGTERM)


def test_set_up_launch_watch_and_inspect_an_experiment(dashboard, page, tmp_path):
    url, store = dashboard
    spec_file = tmp_path / "tiny.yaml"
    spec_file.write_text(yaml.safe_dump({**ONE_SEED_SPEC, "name": "from a file"}))  # every page needs one seed
    # This machine's pace is in the store already, as after a first visit: the Setup page then starts no
    # probe of its own beside the run (test_dashboard_manage follows a probe started from the page).
    # The page opens on pendulum's defaults, which train their runs batched, before the file is loaded: those
    # are timed too.
    defaults_file = tmp_path / "defaults.yaml"
    defaults_file.write_text(yaml.safe_dump(default_spec(get_family("pendulum"))))
    for timed in (spec_file, defaults_file):
        run_here("probe", str(timed), "--store", str(store), "--seconds", "0.2", "--workers", "1")

    # Setup: load the tiny budgets from a file, rename it by typing, launch.
    page.goto(f"{url}/setup")
    expect(page.get_by_role("heading", name="Setup")).to_be_visible(timeout=30_000)
    page.locator("input[type=file]").set_input_files(str(spec_file))
    expect(page.get_by_text("Loaded tiny.yaml into the form.")).to_be_visible(timeout=30_000)
    # The note is drawn before the fields below it: typing while they are still arriving sends the
    # fields' old values back with the name (seen under load: the grid's 8,192 steps, not the file's 256).
    wait_until_idle(page)
    name = page.get_by_label("Name", exact=True)
    name.fill("browser e2e")
    name.press("Enter")
    wait_until_idle(page)
    expect(page.get_by_test_id("stMetricValue").first).to_have_text("4", timeout=10_000)  # 2 × 2 combinations
    launch = page.get_by_role("button", name="Launch")
    expect(launch).to_have_count(1, timeout=30_000)  # a busy machine may still show the last run's, stale, beside it
    launch.click()
    expect(page.get_by_text("Experiment #1 is queued")).to_be_visible(timeout=30_000)
    page.screenshot(path=str(SHOTS / "setup.png"), full_page=True)

    # The worker runs outside Streamlit; the Runs page follows it until it is done.
    with Store(store) as s:
        exp = s.experiment(1)
        assert exp["name"] == "browser e2e" and exp["spec"]["grid"]["timesteps"] == 256
    page.goto(f"{url}/runs?experiment=1")
    deadline = time.monotonic() + 300
    with Store(store) as s:
        while s.experiment(1)["status"] not in ("done", "failed") and time.monotonic() < deadline:
            time.sleep(1)
        finished = s.experiment(1)
    assert finished["status"] == "done", finished["error"]
    expect(page.get_by_text("done").first).to_be_visible(timeout=30_000)
    page.screenshot(path=str(SHOTS / "runs.png"), full_page=True)

    # Graph: the highlighted edges in the drawn network are exactly the stored path.
    report = json.loads(run_here("show", "1", "--store", str(store), "--json").stdout)
    stored_path = [f"g={c['g']:g}\nm={c['m']:g}" for c in report["seeds"][0]["path"]]
    page.goto(f"{url}/graph?experiment=1&seed=0")
    wait_until_idle(page)
    frame = page.frame_locator("iframe").first
    expect(frame.locator("canvas")).to_have_count(1, timeout=30_000)
    graph = next(f for f in page.frames if f != page.main_frame and "vis-network" in f.content())
    drawn = graph.evaluate(
        """() => edges.get().filter(e => e.color === '#d62728')
                 .map(e => [nodes.get(e.from).label, nodes.get(e.to).label])"""
    )
    assert drawn == [list(pair) for pair in itertools.pairwise(stored_path)]
    assert graph.evaluate("() => nodes.length") == 4
    box = graph.locator("canvas").bounding_box()
    assert box is not None and box["width"] > 300 and box["height"] > 200
    page.screenshot(path=str(SHOTS / "graph.png"), full_page=True)

    # Curves: the plot is drawn with the curriculum and both vanilla runs.
    page.goto(f"{url}/curves?experiment=1")
    wait_until_idle(page)
    curves = page.locator('[data-testid="stPlotlyChart"] .js-plotly-plot').first
    expect(curves).to_be_visible(timeout=30_000)
    expect(curves.locator(".legendtext").first).to_be_visible(timeout=30_000)
    legend = " ".join(curves.locator(".legendtext").all_text_contents()).lower()
    assert "curriculum" in legend and "vanilla" in legend
    expect(curves.locator(".scatterlayer .trace path.js-line").first).to_be_attached(timeout=30_000)  # drawn
    assert {RED, BLUE} <= line_colours(curves), "the curriculum and vanilla mean lines are drawn, each in its colour"
    page.screenshot(path=str(SHOTS / "curves.png"), full_page=True)

    # Compare: the real experiment beside a second (synthetic) one, a row and a forest-plot point each.
    with Store(store) as s:
        second = add_synthetic_experiment(s, 2, 2, seeds=(0, 1, 2), name="second")
    page.goto(f"{url}/compare?experiments=1,{second}")
    wait_until_idle(page)
    expect(page.get_by_role("heading", name="Forest plot")).to_be_visible(timeout=30_000)
    forest = page.locator('[data-testid="stPlotlyChart"] .js-plotly-plot').first
    expect(forest).to_be_visible(timeout=30_000)
    points = forest.locator(".scatterlayer .points path.point")
    expect(points).to_have_count(4, timeout=30_000)  # gain and I for each of the two experiments
    page.screenshot(path=str(SHOTS / "compare.png"), full_page=True)


def test_the_offline_report_draws_its_charts_with_the_network_off(page, tmp_path):
    """The exported report, opened from a file in a browser that cannot reach any network, draws every chart."""
    from dashboard import export
    from engine.reports.experiment import experiment_report

    with Store(tmp_path / "store") as store:
        report = experiment_report(store, add_synthetic_experiment(store, 3, 2, seeds=(0, 1, 2)))
    path = tmp_path / "report.html"
    path.write_text(export.report_html(report))
    context = page.context.browser.new_context(offline=True, viewport={"width": 1100, "height": 900})
    try:
        offline = context.new_page()
        errors: list[str] = []
        offline.on("pageerror", lambda e: errors.append(str(e)))
        offline.goto(path.as_uri())
        charts = offline.locator("div[id^='chart-'].js-plotly-plot")
        # marginal means, effect sizes, curves, evaluation spread, transfer matrix, training rewards
        expect(charts).to_have_count(6, timeout=30_000)
        curves = offline.locator("#chart-2")  # the report's figures by id: figures_html numbers them in order
        expect(curves.locator(".scatterlayer .trace").first).to_be_attached(timeout=30_000)
        assert {RED, BLUE} <= line_colours(curves), "the curves chart drew the curriculum and vanilla means"
        bars = offline.locator("#chart-1 .barlayer .point")
        assert bars.count() == len(report["spec"]["parameters"]), "one effect-size bar per parameter"
        assert offline.locator("#chart-4 .heatmaplayer image").count() == 1, "the transfer matrix is drawn"
        # the toolbar saves a picture, but offers no upload: plotly.js's "Share chart..." sends the chart to a cloud
        assert offline.locator('#chart-2 .modebar-btn[data-title^="Download plot"]').count() == 1
        assert offline.locator('.modebar-btn[data-title^="Share chart"]').count() == 0
        assert errors == []
        offline.screenshot(path=str(SHOTS / "offline_report.png"), full_page=True)
    finally:
        context.close()


def test_the_experiment_and_seed_in_view_follow_the_sidebar(page, tmp_path):
    """From /ordering?experiment=1&seed=1, the sidebar's Graph and Curves keep experiment 1 and seed 1, in the URL."""
    store = tmp_path / "store"
    with Store(store) as s:
        first = add_synthetic_experiment(s, 3, 2, seeds=(0, 1), name="the first")
        add_synthetic_experiment(s, 3, 2, seeds=(0, 1, 2), name="the newest")
    with streamlit_server(ROOT / "app.py", store, env={"CURRIGRAPH_NO_WORKER": "1"}) as url:
        page.goto(f"{url}/ordering?experiment={first}&seed=1")
        wait_until_idle(page)
        picker = page.get_by_test_id("stSelectbox").first.locator("input")  # the experiment picker comes first
        expect(picker).to_have_value(f"#{first} [synthetic] the first [done]", timeout=30_000)
        for title, path in (("Graph", "graph"), ("Curves", "curves"), ("Report", "report")):
            page.get_by_test_id("stSidebar").get_by_role("link", name=title).click()
            page.wait_for_url(f"**/{path}?*", timeout=30_000)
            wait_until_idle(page)
            query = page.url.split("?", 1)[1]
            assert f"experiment={first}" in query.split("&"), (title, page.url)
            expect(picker).to_have_value(f"#{first} [synthetic] the first [done]", timeout=30_000)
            if title in ("Graph", "Report"):  # pages that pick one seed show seed 1
                assert "seed=1" in query.split("&"), (title, page.url)
        page.screenshot(path=str(SHOTS / "carried_selection.png"), full_page=False)
        page.goto(f"{url}/graph?experiment=abc")
        wait_until_idle(page)
        expect(page.get_by_text("?experiment=abc is not an experiment id")).to_be_visible(timeout=30_000)


def test_copy_link_puts_the_views_link_on_the_clipboard(page, tmp_path):
    """Copy link copies the page's URL, its whole view included, and says so; Show link still shows it."""
    store = tmp_path / "store"
    with Store(store) as s:
        add_synthetic_experiment(s, 2, 2, seeds=(0, 1), name="copied")
    with streamlit_server(ROOT / "app.py", store, env={"CURRIGRAPH_NO_WORKER": "1"}) as url:
        context = page.context.browser.new_context(
            permissions=["clipboard-read", "clipboard-write"], viewport={"width": 1400, "height": 1100}
        )
        try:
            tab = context.new_page()
            tab.goto(f"{url}/curves?experiment=1&smooth=0.3&grid=1")
            wait_until_idle(tab)
            button = tab.locator("button.copy")
            expect(button).to_be_visible(timeout=30_000)
            button.click()
            expect(tab.locator(".note")).to_have_text("Copied", timeout=10_000)
            copied = tab.evaluate("navigator.clipboard.readText()")
            assert copied == tab.url and "smooth=0.3" in copied and "grid=1" in copied, copied
            tab.get_by_role("button", name="Show link").click()
            expect(tab.get_by_test_id("stCode").filter(has_text="smooth=0.3")).to_be_visible(timeout=10_000)
            tab.screenshot(path=str(SHOTS / "copy_link.png"))
        finally:
            context.close()


def test_the_runs_page_shows_a_live_curve_that_grows_while_a_run_trains(page, tmp_path):
    """An ``engine run`` trains; the Runs page, never reloaded, shows its jobs' episodes growing."""
    import re

    # sb3 runs of 8k-14k steps, several seconds each: a job must span two once-a-second reports while the page
    # polls it. Runs of 1k-phase curricula (3k-4k steps) ended between two polls on CI: the count seen once.
    spec = {**ONE_SEED_SPEC, "trainer": "sb3", "curriculum": {"phase_timesteps": 4096}}
    (tmp_path / "spec.yaml").write_text(yaml.safe_dump(spec))
    store = tmp_path / "store"
    with streamlit_server(ROOT / "app.py", store, env={"CURRIGRAPH_NO_WORKER": "1"}) as url:
        run = subprocess.Popen(
            [sys.executable, "-m", "engine", "run", str(tmp_path / "spec.yaml"), "--store", str(store)],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
        )
        try:
            from engine.errors import StoreError

            deadline = time.monotonic() + 120
            while True:  # until the run has stored its experiment (a store.db being made is empty at first)
                assert time.monotonic() < deadline and run.poll() is None, "the run did not start"
                try:
                    with Store(store, create=False) as s:
                        if s.experiments():
                            break
                except StoreError:
                    pass
                time.sleep(0.5)
            page.goto(f"{url}/runs?experiment=1")
            live = page.get_by_text(re.compile(r"Live: \d+ training\(s\) in flight have reported, [\d,]+ episodes"))
            expect(live.first).to_be_visible(timeout=120_000)
            counts = []
            chart = page.locator("[data-testid='stPlotlyChart'] .js-plotly-plot")
            charted = False  # the chart comes and goes between two stages (no job in flight): seen at some poll
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline and (len(set(counts)) < 2 or not charted) and run.poll() is None:
                if live.count():
                    text = live.first.inner_text()
                    counts.append(int(re.search(r"([\d,]+) episodes", text).group(1).replace(",", "")))
                charted = charted or chart.count() > 0
                time.sleep(0.5)
            page.screenshot(path=str(SHOTS / "runs_live.png"), full_page=True)
            assert len(set(counts)) >= 2, f"the live episode count never moved: {counts}"
            assert charted, "a live chart was drawn while the jobs trained"
            assert run.wait(timeout=300) == 0, run.stderr.read()
            # the page, still never reloaded, notices the end: its picker says done, and no job trains
            picker = page.get_by_test_id("stSelectbox").first.locator("input")
            expect(picker).to_have_value(f"#1 {spec['name']} [done]", timeout=30_000)
            expect(live).to_have_count(0, timeout=30_000)
        finally:
            if run.poll() is None:
                run.kill()


def test_a_page_asks_nothing_of_any_host_but_its_server(page, tmp_path):
    """Every request a page makes, its favicon's included, goes to the dashboard's own server, so nothing is missing
    offline (a named icon or an emoji as the favicon is fetched from an outside font or emoji host)."""
    from urllib.parse import urljoin, urlparse

    asked: list[str] = []
    context = page.context.browser.new_context(viewport={"width": 1400, "height": 1100})  # no earlier test's tabs
    try:
        fresh = context.new_page()
        fresh.on("request", lambda request: asked.append(request.url))
        with streamlit_server(ROOT / "app.py", tmp_path / "store", env={"CURRIGRAPH_NO_WORKER": "1"}) as url:
            fresh.goto(f"{url}/study")
            wait_until_idle(fresh)
            expect(fresh.locator("table", has_text="best policy").first).to_be_visible(timeout=30_000)
            icon = urljoin(fresh.url, fresh.locator("link[rel*='icon']").first.get_attribute("href") or "")
    finally:
        context.close()
    server = urlparse(url).netloc
    outside = sorted({u for u in asked if urlparse(u).scheme in ("http", "https", "ws", "wss")})
    outside = [u for u in outside if urlparse(u).netloc != server]
    assert len(asked) > 10 and not outside, f"requests to outside hosts: {outside}"
    assert urlparse(icon).netloc == server, f"the favicon is {icon}, not the server's"


def test_the_study_reports_wide_tables_scroll_within_the_page(page, tmp_path):
    """Table 6.7 side by side (19 columns, the committed docs/study-first-pass.json, five environments with results)
    is wider than the page's column at 1400 px: it scrolls sideways inside the column instead of running off the
    window, where no one can reach it."""
    page.set_viewport_size({"width": 1400, "height": 1200})
    with streamlit_server(ROOT / "app.py", tmp_path / "store", env={"CURRIGRAPH_NO_WORKER": "1"}) as url:
        page.goto(f"{url}/study?report=docs/study-first-pass.json")
        wait_until_idle(page)
        table = page.locator("table", has_text="best policy").first
        expect(table).to_contain_text("best policy", timeout=30_000)
        box = table.evaluate("t => [t.getBoundingClientRect().right, t.scrollWidth, t.clientWidth]")
        right, content, shown = box
        assert right <= 1400, f"the table's right edge is at {right} px, past the 1400 px window"
        assert content > shown, "the table is wider than the column: the test would pass for nothing otherwise"
        table.evaluate("t => { t.scrollLeft = t.scrollWidth; }")
        assert table.evaluate("t => t.scrollLeft") > 0, "its last columns are reached by scrolling it"
        page.screenshot(path=str(SHOTS / "study_wide_table.png"), full_page=False)
