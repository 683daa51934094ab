"""The Ordering, Graph, Curves and Report pages, and the modules behind them (ordering, graph, curves, export).

AppTest runs the real router (app.py) against a store that a real tiny experiment filled
(``finished_store``), or against synthetic experiments written through the Store API
(tests/fixtures/synthetic.py) for the 256-node and escaping checks.
"""

from __future__ import annotations

import base64
import html
import io
import itertools
import json
import math
import re
import zipfile
from pathlib import Path

import numpy as np
import pandas as pd
import plotly.graph_objects
import plotly.io
import pytest
from streamlit.testing.v1 import AppTest

from dashboard import curves_view, export, formatting, graph_view, ordering_view, plots, report_data, results_view
from engine.method import planning
from engine.reports.experiment import experiment_report
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import EPISODES
from tests.fixtures.figures import lists
from tests.fixtures.synthetic import EFFECTS, add_synthetic_experiment

ROOT = Path(__file__).resolve().parent.parent
EVIL = '<script>alert("x")</script>'


# --- helpers --------------------------------------------------------------------------


def open_page(monkeypatch, store, page: str, timeout: float = 120, **query) -> AppTest:
    """Run app.py on ``store``, switch to ``page`` with ``?query`` and return the finished run."""
    monkeypatch.setenv("CURRIGRAPH_STORE", str(store))
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=timeout)
    at.run()
    at.query_params = {k: str(v) for k, v in {"experiment": 1, **query}.items()}
    at.switch_page(page)
    at.run()
    assert not at.exception, [e.value for e in at.exception]
    return at


def table(at: AppTest, *columns: str):
    """The first dataframe on the page that has all of ``columns``."""
    for frame in at.dataframe:
        value = frame.value
        if all(c in value.columns for c in columns):
            return value
    raise AssertionError(f"no table with columns {columns}; tables: {[list(f.value.columns) for f in at.dataframe]}")


def figure(at: AppTest, key: str) -> dict:
    """The plotly figure of the chart with ``key`` (``dashboard.common.chart`` puts the key in ``layout.meta``)."""
    keys = []
    for chart in at.get("plotly_chart"):
        fig = lists(json.loads(chart.proto.spec))
        keys.append((fig.get("layout", {}).get("meta") or {}).get("key"))
        if keys[-1] == key:
            return fig
    raise AssertionError(f"no chart with key {key!r}; keys: {keys}")


def traces(fig: dict, kind: str | None = None, **where) -> list[dict]:
    """The traces of ``fig`` of type ``kind`` (``scatter``, ``box``, ``heatmap``…) whose fields equal ``where``'s."""
    return [
        t
        for t in fig["data"]
        if (kind is None or t.get("type", "scatter") == kind) and all(t.get(k) == v for k, v in where.items())
    ]


def graph_data(doc: str) -> tuple[list[dict], list[dict]]:
    """The nodes and edges that a pyvis document hands to vis-network."""
    nodes = re.search(r"nodes = new vis\.DataSet\((\[.*?\])\);", doc, re.DOTALL)
    edges = re.search(r"edges = new vis\.DataSet\((\[.*?\])\);", doc, re.DOTALL)
    assert nodes and edges, "the document holds no vis-network data"
    return json.loads(nodes.group(1)), json.loads(edges.group(1))


def label(combination: dict, names) -> str:
    """A node's label written independently of the dashboard's formatter: ``%g`` is exact for these grids' values."""
    return ", ".join(f"{n}={combination[n]:g}" for n in names)


@pytest.fixture(scope="module")
def real(finished_store) -> dict:
    with Store(finished_store) as store:
        return experiment_report(store, 1)


@pytest.fixture(scope="module")
def big_store(tmp_path_factory):
    """A synthetic finished experiment of 4^4 = 256 combinations (id 1)."""
    root = tmp_path_factory.mktemp("synthetic256")
    with Store(root) as store:
        add_synthetic_experiment(store, values_per_parameter=4, n_parameters=4, scope="edges")
    return root


@pytest.fixture(scope="module")
def evil_store(tmp_path_factory):
    """A synthetic 2×2 experiment (id 1) whose name carries a script tag."""
    root = tmp_path_factory.mktemp("evil")
    with Store(root) as store:
        add_synthetic_experiment(store, values_per_parameter=2, n_parameters=2, name=f"{EVIL} pendulum")
    return root


@pytest.fixture(scope="module")
def grid81() -> dict:
    """The report of a synthetic 3^4 = 81-combination experiment with 2 seeds."""
    import tempfile

    with tempfile.TemporaryDirectory() as root, Store(root) as store:
        exp = add_synthetic_experiment(store, values_per_parameter=3, n_parameters=4)
        return experiment_report(store, exp)


# --- the Ordering page ----------------------------------------------------------------


def test_ordering_page_shows_the_stored_marginal_means_and_effect_sizes(monkeypatch, finished_store, real):
    at = open_page(monkeypatch, finished_store, "pages/ordering.py")
    means = table(at, "parameter", "value", "rank", "mean", "std")
    for entry in real["seeds"]:
        for name, stored in entry["marginal_means"].items():
            for value, mean in stored.items():
                row = means[(means.parameter == name) & (means.value == float(value))]
                assert row[f"seed {entry['seed']}"].item() == pytest.approx(mean)
    for name in real["spec"]["parameters"]:
        block = means[means.parameter == name].sort_values("rank")
        per_seed = [[float(e["marginal_means"][name][str(v)]) for v in block.value] for e in real["seeds"]]
        assert list(block["mean"]) == pytest.approx(list(np.mean(per_seed, axis=0)))
        assert list(block["mean"]) == sorted(block["mean"], reverse=True), "easy → hard is highest mean first"
    assert [t.label for t in at.tabs] == ["Marginal means", "Effect sizes", "Over two parameters"]
    effects_at = open_page(monkeypatch, finished_store, "pages/ordering.py", ordering_section="Effect sizes")
    assert [figure(effects_at, "effect_sizes_chart")] and not [
        c for c in effects_at.get("plotly_chart") if "marginal_means_chart" in c.proto.spec
    ], "the effect sizes' section draws its own chart, not the marginal means'"
    effects = table(effects_at, "parameter", "effect size", "relative")
    for _, row in effects.iterrows():
        block = means[means.parameter == row.parameter]
        assert row["effect size"] == pytest.approx(block["mean"].max() - block["mean"].min())
    assert effects["relative"].max() == pytest.approx(1.0)
    assert any("done" in c.value for c in at.caption)
    chart = figure(at, "marginal_means_chart")
    panels = traces(chart, "scatter")
    assert [t["name"] for t in panels] == list(real["spec"]["parameters"]), "one panel per parameter"
    assert len({t["xaxis"] for t in panels}) == len(panels) and {t["yaxis"] for t in panels} == {"y"}, "y shared"
    for name, panel in zip(real["spec"]["parameters"], panels, strict=True):
        block = means[means.parameter == name].sort_values("rank")
        assert panel["y"] == pytest.approx(list(block["mean"])), "easy → hard, as the table"
        assert [float(v) for v in panel["x"]] == list(block.value)
        assert panel["error_y"]["array"] == pytest.approx(list(block["std"])), "± std whiskers"


def test_ordering_heatmap_view_comes_from_the_url(monkeypatch, finished_store, real):
    at = open_page(
        monkeypatch, finished_store, "pages/ordering.py", x="m", y="g", seed=1, ordering_section="Over two parameters"
    )
    assert at.selectbox(key="heat_x").value == "m"
    assert at.selectbox(key="heat_y").value == "g"
    assert at.selectbox(key="heat_seed").value == 1
    (heat,) = figure(at, "reward_heatmap")["data"]
    rewards = {(r["combination"]["g"], r["combination"]["m"]): r["reward"] for r in real["seeds"][1]["train_rewards"]}
    cells = {(float(y), float(x)): heat["z"][i][j] for i, y in enumerate(heat["y"]) for j, x in enumerate(heat["x"])}
    assert cells == pytest.approx(rewards), "rows g (y), columns m (x): every cell the stored training reward"
    assert at.query_params["x"] == "m" and at.query_params["seed"] == "1"


# --- the Graph page -------------------------------------------------------------------


def test_graph_page_lists_the_stored_path_as_phases(monkeypatch, finished_store, real):
    at = open_page(monkeypatch, finished_store, "pages/graph.py")
    names = list(real["spec"]["parameters"])
    entry = real["seeds"][0]
    phases = table(at, "phase", "combination", "weight in")
    assert list(phases.combination) == [label(c, names) for c in entry["path"]]
    assert list(phases["starts at"]) == [f"{s:,}" for s in entry["curriculum"]["phase_starts"]]
    weights = {(label(e["source"], names), label(e["target"], names)): e["weight"] for e in entry["edges"]}
    steps = [label(c, names) for c in entry["path"]]
    # one decimal, as every reward on every page (issue 34 #8: a weight was 16.4727, 16.47 or 16.5 by page)
    expected = ["", *(f"{weights[a, b]:.1f}".replace("-", "\u2212") for a, b in itertools.pairwise(steps))]
    assert list(phases["weight in"]) == expected, "the first phase has no edge in: a blank, not None"
    assert [t.label for t in at.tabs] == ["Path", "Edges", "Transfer matrix", "Paths over seeds"]
    assert not at.get("plotly_chart"), "a section's chart is drawn when its tab is open, not before"
    at = open_page(monkeypatch, finished_store, "pages/graph.py", graph_section="Edges")
    edges = table(at, "source", "target", "weight", "normalised")
    stored = {(label(e["source"], names), label(e["target"], names)): e["weight"] for e in entry["edges"]}
    assert dict(zip(zip(edges.source, edges.target, strict=True), edges.weight, strict=True)) == pytest.approx(stored)
    assert edges["on path"].sum() == len(entry["path"]) - 1
    nodes, drawn = graph_data(at.get("iframe")[0].proto.srcdoc)
    assert {n["label"].replace("\n", ", ") for n in nodes} == {
        label(c["combination"], names) for c in entry["train_rewards"]
    }
    assert len(drawn) == len(entry["edges"])
    at = open_page(monkeypatch, finished_store, "pages/graph.py", graph_section="Paths over seeds")
    counts = table(at, "path", "seeds", "share")
    assert counts.seeds.sum() == len(real["seeds"])
    at = open_page(monkeypatch, finished_store, "pages/graph.py", graph_section="Transfer matrix")
    (matrix,) = figure(at, "transfer_matrix")["data"]
    assert matrix["type"] == "heatmap" and len(matrix["z"]) == 4 and all(len(row) == 4 for row in matrix["z"])
    every = {label(c["combination"], names) for c in entry["train_rewards"]}
    assert set(matrix["y"]) == set(matrix["x"]) == every, "trained on × evaluated on, as plain text"
    stored = {
        (label(e["trained_on"], names), label(e["evaluated_on"], names)): e["reward"] for e in entry["evaluations"]
    }
    cells = {(a, b): matrix["z"][i][j] for i, a in enumerate(matrix["y"]) for j, b in enumerate(matrix["x"])}
    # scope "edges": the pairs the design evaluated are drawn, each the stored Eval(M_a, b); the rest are blank
    assert {k: v for k, v in cells.items() if v is not None} == pytest.approx(stored), "each cell the stored Eval"
    assert all(math.isfinite(v) for v in stored.values()) and len(stored) == 9 < len(cells) == 16


def test_graph_seed_and_switches_come_from_the_url(monkeypatch, finished_store, real):
    names = list(real["spec"]["parameters"])
    at = open_page(monkeypatch, finished_store, "pages/graph.py", seed=1, alternatives=1)
    assert at.selectbox(key="graph_seed").value == 1
    assert at.toggle(key="graph_alternatives").value is True
    phases = table(at, "phase", "combination")
    assert list(phases.combination) == [label(c, names) for c in real["seeds"][1]["path"]]
    alternatives = table(at, "rank", "path", "cost")
    assert list(alternatives.cost) == pytest.approx(
        [real["seeds"][1]["path_cost"], *[a["cost"] for a in real["seeds"][1]["alternatives"]]]
    )
    _, drawn = graph_data(at.get("iframe")[0].proto.srcdoc)
    assert any(e["dashes"] for e in drawn), "alternative paths are drawn dashed"
    assert at.query_params["seed"] == "1"


def test_graph_page_renders_256_nodes(monkeypatch, big_store):
    at = open_page(monkeypatch, big_store, "pages/graph.py")
    with Store(big_store) as store:
        rep = experiment_report(store, 1)
    names = list(rep["spec"]["parameters"])
    assert at.toggle(key="graph_covering").value is True, "big grids start with the covering edges only"
    nodes, edges = graph_data(at.get("iframe")[0].proto.srcdoc)
    assert len(nodes) == 256
    assert len({(n["x"], n["y"]) for n in nodes}) == 256, "positions are computed up front, none shared"
    covering = 4 * 3 * 4**3
    assert covering <= len(edges) < len(rep["seeds"][0]["edges"])
    phases = table(at, "phase", "combination")
    assert list(phases.combination) == [label(c, names) for c in rep["seeds"][0]["path"]]


# --- the Curves page ------------------------------------------------------------------


def test_curves_page_shows_every_seed_and_the_paired_comparison(monkeypatch, finished_store, real):
    at = open_page(monkeypatch, finished_store, "pages/curves.py")
    results = table(at, "I", "curriculum", "vanilla (t)")
    summary = real["summary"]
    for row in summary["per_seed"]:
        shown = results.loc[f"seed {row['seed']}"]
        # written by hand here: one decimal, a Unicode minus, a sign on differences, a space before %
        assert shown["I"] == f"{100 * row['improvement']:+.1f} %".replace("-", "\u2212")
        assert shown["curriculum"] == f"{row['curriculum']:.1f}".replace("-", "\u2212")
        assert shown["vanilla (t)"] == f"{row['vanilla']:.1f}".replace("-", "\u2212")
        assert shown["C − V"] == f"{row['curriculum'] - row['vanilla']:+.1f}".replace("-", "\u2212")
        assert shown["t"] == f"{row['timesteps']:,}"
    comparison = table(at, "vs vanilla (same t)")
    c = np.mean([r["curriculum"] for r in summary["per_seed"]])
    assert comparison.loc["mean C (curriculum)", "vs vanilla (same t)"] == f"{c:.1f} (no CI)".replace("-", "−")
    assert comparison.loc["reward gain C − V", "vs vanilla (same t)"].endswith("(no CI below 3 seeds)")
    assert comparison.loc["seeds won (C_s > V_s)", "vs vanilla (same t)"] == (
        f"{sum(r['curriculum'] > r['vanilla'] for r in summary['per_seed'])} of 2"
    )
    markdown = " ".join(m.value for m in at.markdown).replace("\\", "")
    assert "vs vanilla (same t): " in markdown and "vs vanilla (t + design cost): " in markdown, "both, equal weight"
    assert any("How to read this" in c.value for c in at.caption)
    # each seed was charged both seeds' 4 grid trainings of 256 steps (the experiment's ordering read them)
    cost = next(c.value for c in at.caption if c.value.startswith("Design cost"))
    # 9 evaluations a seed (scope "edges": each of the 4 combinations on itself, and on the 5 at least as hard in
    # both parameters and harder in one), of EPISODES Pendulum episodes of 200 steps
    assert f"own grid trainings 1,024, other seeds' grid trainings 1,024, evaluations {9 * EPISODES * 200:,}" in cost
    chart = figure(at, "curves_chart")
    means = [t for t in traces(chart, "scatter") if "(mean of" in t["name"]]
    order = ["domain_randomization", "vanilla_design_cost", "vanilla", "curriculum"]
    assert [t["legendgroup"] for t in means] == order, "curriculum on top"
    assert all(len(t["x"]) == len(t["y"]) > 1 for t in means), "each run's mean line has its points"
    assert all("mean of 2 seeds" in t["name"] for t in means), "curriculum, both vanilla runs, domain randomization"
    assert [t["line"]["color"] for t in means] == [plots.RUN_STYLE[t["legendgroup"]]["color"] for t in means]
    assert all("CI" not in t["hovertemplate"] for t in means), "no CI of a mean to hover"
    t = max(e["curriculum"]["timesteps"] for e in real["seeds"])
    assert chart["layout"]["xaxis"]["range"] == pytest.approx([0, 1.03 * t]), "the x axis starts on the curriculum's t"


def test_curves_page_shows_every_evaluation_episode_beside_the_means(monkeypatch, finished_store):
    at = open_page(monkeypatch, finished_store, "pages/curves.py")
    spread = figure(at, "eval_spread_chart")
    with Store(finished_store) as store:
        runs = store.runs(1)
    boxes = traces(spread, "box")
    assert all(b["boxpoints"] == "all" and b["boxmean"] is True for b in boxes), "every episode, and the mean"
    kinds = (("curriculum", "curriculum run"), ("vanilla", "vanilla run (same t)"))
    for kind, label in (*kinds, ("domain_randomization", "domain randomization")):
        (mine,) = traces(spread, "box", name=label)
        expected = [r for seed in (0, 1) for r in runs[(seed, kind)]["eval_returns"]]  # straight from the store
        assert mine["y"] == pytest.approx(expected)
        assert mine["x"] == [f"seed {seed}" for seed in (0, 1) for _ in runs[(seed, kind)]["eval_returns"]]
        assert mine["marker"]["color"] == plots.RUN_STYLE[kind]["color"]
    assert len(boxes) == 4, "curriculum, both vanilla runs, domain randomization"


def test_curves_settings_come_from_the_url(monkeypatch, finished_store, real):
    at = open_page(monkeypatch, finished_store, "pages/curves.py", smooth=0.3, seeds=1, seed=1, grid=1, whole=1)
    assert at.slider(key="curves_smooth").value == pytest.approx(0.3)
    assert at.toggle(key="curves_seeds").value is True
    assert at.selectbox(key="curves_seed").value == 1
    assert at.toggle(key="curves_whole").value is True
    chart = figure(at, "curves_chart")
    assert "range" not in chart["layout"]["xaxis"], "the whole design-cost run is in view"
    seed_lines = [t for t in chart["data"] if t["legendgroup"].endswith(" seeds")]
    assert len(seed_lines) == 4 * 2 and any(  # 4 run kinds × 2 seeds
        "curriculum run" in t["hovertemplate"] and "seed 1" in t["hovertemplate"] for t in seed_lines
    )
    curve = real["seeds"][1]["curriculum"]["curve"]
    (mine,) = [t for t in seed_lines if t["legendgroup"] == "curriculum seeds" and "seed 1<" in t["hovertemplate"]]
    assert mine["x"] == [p[0] for p in curve], "every episode of the seed's own curve"
    names = list(real["spec"]["parameters"])
    phases = real["seeds"][1]["curriculum"]["phases"]
    labels = chart["layout"]["annotations"]
    assert sorted(r["text"] for r in labels) == [f"P{i}" for i in range(1, len(phases) + 1)]
    assert [r["hovertext"].split(": ", 1)[1] for r in sorted(labels, key=lambda r: r["text"])] == [
        label(p, names) for p in phases
    ]
    assert len(chart["layout"]["shapes"]) == len(phases), "a dashed line where each phase begins"
    grid = figure(at, "grid_curves_chart")
    assert len(grid["data"]) == len(real["seeds"][1]["grid_curves"])
    assert len({t["line"]["color"] for t in grid["data"]}) == len(grid["data"]), "a colour per combination"
    assert "seed 1" in grid["layout"]["title"]["text"], "the chart says which seed it shows"
    assert at.query_params["smooth"] == "0.3"


# --- the Report page ------------------------------------------------------------------


def test_report_page_summarises_and_offers_every_table(monkeypatch, finished_store, real):
    at = open_page(monkeypatch, finished_store, "pages/report.py", seed=1, section="Graph and path")
    assert at.selectbox(key="report_seed").value == 1
    names = list(real["spec"]["parameters"])
    assert list(table(at, "phase", "combination").combination) == [label(c, names) for c in real["seeds"][1]["path"]]
    at.session_state["report_spec_yaml"] = True  # the whole spec's expander, opened
    at.run()
    assert any(real["spec"]["environment"] in c.value for c in at.code)
    at = open_page(monkeypatch, finished_store, "pages/report.py", seed=1, section="Export")
    keys = {b.key for b in at.get("download_button")}
    assert {"table_csv", "table_json", "tables_zip", "export_html"} <= keys
    tables = export.report_tables(real)
    picker = at.selectbox(key="report_table")
    assert picker.options == [f"{name} · {len(t):,} rows" for name, t in tables.items()], "every table is offered"
    # the zip holds every table twice, each file read back to the table itself
    with zipfile.ZipFile(io.BytesIO(export.tables_zip(tables, "currigraph-1"))) as archive:
        assert sorted(archive.namelist()) == sorted(f"currigraph-1-{n}.{x}" for n in tables for x in ("csv", "json"))
        for name, frame in tables.items():
            if frame.empty:
                continue
            from_csv = pd.read_csv(io.BytesIO(archive.read(f"currigraph-1-{name}.csv")))
            assert list(from_csv.columns) == [str(c) for c in frame.columns]
            assert len(from_csv) == len(frame)
            records = json.loads(archive.read(f"currigraph-1-{name}.json"))
            assert len(records) == len(frame) and set(records[0]) == {str(c) for c in frame.columns}
        rewards = pd.read_csv(io.BytesIO(archive.read("currigraph-1-training_rewards.csv")))["training reward"]
    stored = [r["reward"] for e in real["seeds"] for r in e["train_rewards"]]  # the store's own numbers
    assert np.allclose(rewards.to_numpy(), stored)


def test_pages_share_one_cached_report_and_leave_it_unchanged(monkeypatch, finished_store, real):
    from dashboard import common

    pages = {"ordering": {}, "graph": {"alternatives": 1}, "curves": {"seeds": 1, "grid": 1}, "report": {"seed": 1}}
    for page, query in pages.items():
        open_page(monkeypatch, finished_store, f"pages/{page}.py", **query)

    def not_again(*args):
        raise AssertionError("the report should come from the cache the pages filled")

    monkeypatch.setattr(common, "experiment_report", not_again)
    with Store(finished_store) as store:
        updated = store.experiment(1)["updated"]
    shared = common._done_report(str(Path(finished_store).resolve()), 1, updated)
    assert json.dumps(shared, sort_keys=True) == json.dumps(real, sort_keys=True), "no page changed the shared report"


def test_a_script_in_the_experiment_name_stays_text(monkeypatch, evil_store):
    at = open_page(monkeypatch, evil_store, "pages/report.py")
    assert next(b for b in at.selectbox if b.label == "Experiment").value == 1
    with Store(evil_store) as store:
        rep = experiment_report(store, 1)
    doc = export.report_html(rep)
    assert EVIL not in doc
    assert html.escape(EVIL) in doc


# --- the builders ---------------------------------------------------------------------


def test_graph_html_draws_every_node_and_highlights_the_path(real):
    names = list(real["spec"]["parameters"])
    entry = real["seeds"][0]
    doc = graph_view.graph_html(real, 0)
    assert graph_view.external_resources(doc) == []
    assert not re.search(r"<script[^>]*\bsrc=", doc), "every script is inlined"
    nodes, edges = graph_data(doc)
    by_id = {n["id"]: n["label"].replace("\n", ", ") for n in nodes}
    assert sorted(by_id.values()) == sorted(label(r["combination"], names) for r in entry["train_rewards"])
    path = [label(c, names) for c in entry["path"]]
    on_path = {(by_id[e["from"]], by_id[e["to"]]): e for e in edges if e["color"] == graph_view.PATH_COLOR}
    assert set(on_path) == set(itertools.pairwise(path))
    assert min(e["width"] for e in on_path.values()) > max(
        e["width"] for e in edges if e["color"] != graph_view.PATH_COLOR
    )
    for e in edges:
        assert "W = " in e["title"]
    path_nodes = [n for n in nodes if n["color"]["border"] == graph_view.PATH_COLOR]
    assert sorted(n["label"].replace("\n", ", ") for n in path_nodes) == sorted(path)


def test_graph_switches_filter_edges_but_keep_the_path(grid81):
    entry = grid81["seeds"][0]
    everything = graph_data(graph_view.graph_html(grid81, 0))[1]
    covering = graph_data(graph_view.graph_html(grid81, 0, graph_view.GraphView(covering_only=True)))[1]
    assert len(everything) == len(entry["edges"]) == 6**4 - 81
    edges = graph_view.edge_table(grid81, 0)
    assert edges.covering.sum() == 4 * 2 * 27, "covering edges join neighbouring difficulties"
    assert len(covering) == (edges.covering | edges["on path"]).sum()
    weights = sorted(e["weight"] for e in entry["edges"])
    cut = weights[len(weights) // 4]
    light = graph_data(graph_view.graph_html(grid81, 0, graph_view.GraphView(max_weight=cut)))[1]
    n_path = len(entry["path"]) - 1
    assert sum(e["color"] == graph_view.PATH_COLOR for e in light) == n_path
    assert len(light) <= sum(w <= cut for w in weights) + n_path


def own_evaluations(report: dict, seeds: list[int]) -> dict[str, float]:
    """Eval(M_a, a) by node label, read straight from the report's evaluation rows and averaged over ``seeds``."""
    names = list(report["spec"]["parameters"])
    got: dict[str, list[float]] = {}
    for entry in report["seeds"]:
        if entry["seed"] in seeds:
            for ev in entry["evaluations"]:
                if ev["trained_on"] == ev["evaluated_on"]:
                    got.setdefault(label(ev["trained_on"], names), []).append(ev["reward"])
    return {k: float(np.mean(v)) for k, v in got.items()}


def test_node_colours_are_each_models_own_evaluation(grid81, tmp_path):
    nodes = graph_view.graph_nodes(grid81, 1)
    matrix = graph_view.transfer_matrix(grid81, 1)
    expected = own_evaluations(grid81, [1])
    assert dict(zip(nodes.combination, nodes["own evaluation"], strict=True)) == expected
    assert [matrix.loc[c, c] for c in nodes.combination] == [expected[c] for c in nodes.combination]
    with Store(tmp_path) as store:
        pooled = experiment_report(store, add_synthetic_experiment(store, 3, 2, seeds=(0, 1, 2), mode="pooled"))
    nodes, matrix = graph_view.graph_nodes(pooled, 2), graph_view.transfer_matrix(pooled, None)
    expected = own_evaluations(pooled, [0, 1, 2])
    assert list(nodes["own evaluation"]) == pytest.approx([expected[c] for c in nodes.combination])
    assert [matrix.loc[c, c] for c in nodes.combination] == pytest.approx([expected[c] for c in nodes.combination])


def test_labels_drawn_into_html_are_escaped(real):
    evil = json.loads(json.dumps(real).replace('"m"', json.dumps("<img src=x onerror=alert(1)>")))
    doc = graph_view.graph_html(evil, 0)
    assert "<img src=x" not in doc
    nodes, edges = graph_data(doc)
    assert all("&lt;img src=x onerror=alert(1)&gt;=" in n["label"] for n in nodes)
    assert all("&lt;img" in e["title"] for e in edges)
    report = export.report_html(evil)
    assert "<img src=x" not in report
    graph = html.unescape(re.search(r'<iframe srcdoc="([^"]*)"', report).group(1))
    assert "<img src=x" not in graph, "the graph inside the report is escaped on its own too"


def test_report_html_is_standalone(real):
    doc = export.report_html(real)
    assert graph_view.external_resources(doc) == []
    assert not re.search(r"<script[^>]*\bsrc=", doc), "plotly.js is inlined, not loaded"
    assert not re.search(r"<link[^>]*\bhref=", doc)
    srcdoc = re.search(r'<iframe srcdoc="([^"]*)"', doc)
    assert srcdoc, "the graph is embedded"
    graph = html.unescape(srcdoc.group(1))
    assert graph_view.external_resources(graph) == [] and "new vis.Network" in graph
    assert doc.count('<script>Plotly.newPlot("chart-') == 6, "means, effects, curves, spread, matrix, rewards"
    assert doc.count("<script>/**") <= 2 and doc.count("plotly.js v") >= 1, "plotly.js inlined once"
    value = real["summary"]["vs_vanilla"]["improvement"]["value"]
    assert "tiny pendulum" in doc and f"I = {100 * value:+.1f} %".replace("-", "−") in doc
    assert "How to read this" in doc


def test_phase_labels_name_every_phase_once_above_the_data_without_overlap(grid81):
    names = list(grid81["spec"]["parameters"])
    spec = curves_view.curves_figure(grid81, 0.6)
    labels = spec["layout"]["annotations"]
    shown, by_row = [], {}
    for r in labels:
        assert r["yref"] == "paper" and r["y"] == 1 and r["yanchor"] == "bottom", "above the plot, never on the data"
        seed, phase, combination = re.fullmatch(
            r"seed (\d+), phase (\d+) from step [\d,]+: (.*)", r["hovertext"]
        ).groups()
        assert r["text"] == f"s{seed}·P{phase}"
        shown.append((combination, int(seed)))
        by_row.setdefault(r["yshift"], []).append(r["x"])
    phases = [(label(p, names), e["seed"]) for e in grid81["seeds"] for p in e["curriculum"]["phases"]]
    assert sorted(shown) == sorted(phases), "every seed's every phase is named once"
    assert len(by_row) > 1, "the seeds' labels need several rows"
    assert sorted(by_row) == [2 + 16 * i for i in range(len(by_row))], "rows 16 px apart"
    assert spec["layout"]["margin"]["t"] >= 16 * len(by_row), "the top margin holds every row"
    t = max(e["curriculum"]["timesteps"] for e in grid81["seeds"])
    for xs in by_row.values():
        xs.sort()
        assert all(b - a >= 0.07 * 1.03 * t for a, b in itertools.pairwise(xs)), "labels in one row stand apart"


def test_band_is_drawn_only_where_every_seed_has_data():
    out = curves_view.band([[[0, 0], [10, 10]], [[0, 2], [10, 4]]], points=3)
    assert list(out.step) == [0, 5, 10]
    assert list(out["mean"]) == pytest.approx([1, 4, 7])
    assert list(out["std"]) == pytest.approx([1, 1, 3])
    assert list(out.n) == [2, 2, 2]
    assert out["low"].isna().all(), "no CI from two seeds"
    partial = curves_view.band([[[0, 0], [10, 10]], [[5, 0], [8, 3], [12, 0]]], points=3)
    assert list(partial.step) == [5, 7.5, 10], "from the latest first step to the earliest last step"
    assert list(partial.n) == [3 - 1] * 3
    assert list(partial["mean"]) == pytest.approx([2.5, (7.5 + 2.5) / 2, (10 + 1.5) / 2])


def test_band_has_no_ci_of_the_mean_where_the_coverage_benchmark_gives_none():
    """No number of seeds up to 20 gave a mean's t-interval 93 % coverage on skewed seeds: no band claims 95 %."""
    curves = [[[0, 1], [10, 1]], [[0, 4], [10, 7]], [[0, 10], [10, 4]]] * 7  # 21 seeds
    out = curves_view.band(curves, points=2)
    assert out["low"].isna().all() and out["high"].isna().all()
    assert list(out["mean"]) == pytest.approx([5, 4]) and list(out["std"]) == pytest.approx(
        [np.std([1, 4, 10]), np.std([1, 7, 4])]
    )


def test_curves_legend_says_which_band_and_seed_lines_wear_their_runs_colour(grid81):
    spec = curves_view.curves_figure(grid81, 0.0, show_seeds=True, band_kind="std")
    assert spec["layout"]["legend"]["title"]["text"].endswith("band: ± std over seeds"), "the legend says which band"
    seed_lines = [t for t in spec["data"] if t["legendgroup"].endswith(" seeds")]
    assert len(seed_lines) == 3 * 2
    for t in seed_lines:
        kind = t["legendgroup"].removesuffix(" seeds")
        assert t["line"]["color"] == plots.RUN_STYLE[kind]["color"], "a seed's line is coloured by its run kind"
        assert t["line"]["dash"] == plots.RUN_STYLE[kind]["dash"]
    assert sum(t["showlegend"] for t in seed_lines) == 3, "one legend entry per run kind, not per seed"
    with pytest.raises(ValueError, match="band_kind"):
        curves_view.curves_figure(grid81, band_kind="iqr")


def test_the_target_phase_is_drawn_when_seeds_train_for_different_t(tmp_path):
    """Seed 0 trains 12,288 steps and seeds 1-2 16,384: the mean stops at 12,288, and the longer seeds' mean goes on,
    dotted, to 16,384, computed here by hand from their curves."""
    with Store(tmp_path) as store:
        rep = experiment_report(store, add_synthetic_experiment(store, 2, 2, seeds=(0, 1, 2)))
    ends = [12_288, 16_384, 16_384]
    for entry, end in zip(rep["seeds"], ends, strict=True):
        run = entry["curriculum"]
        run["curve"] = [[step, float(step) / 1000 + entry["seed"]] for step in range(256, end + 1, 256)]
        run["timesteps"] = end
    spec = curves_view.curves_figure(rep, 0.0)
    (mean,) = [t for t in spec["data"] if t["legendgroup"] == "curriculum" and "(mean of 3 seeds)" in t["name"]]
    assert max(mean["x"]) == pytest.approx(12_288), "the mean of all three stops where seed 0 stops"
    (tail,) = [t for t in spec["data"] if t["legendgroup"] == "curriculum" and "train on" in t["name"]]
    assert tail["line"]["dash"] == "dot" and max(tail["x"]) == pytest.approx(16_384)
    assert set(tail["customdata"]) == {2}, "two of three seeds go on"
    for step, value in zip(tail["x"], tail["y"], strict=True):
        assert value == pytest.approx(np.mean([step / 1000 + 1, step / 1000 + 2])), "the mean of seeds 1 and 2"
    assert spec["layout"]["xaxis"]["range"][1] >= 16_384, "the axis spans the longest t"


def test_grid_curves_give_every_combination_its_own_colour_easy_to_hard(grid81):
    spec = curves_view.grid_curves_figure(grid81, None)
    colours = [t["line"]["color"] for t in spec["data"]]
    assert len(colours) == 81 and len(set(colours)) == 81, "no two combinations share a colour"
    assert "mean over 2 seeds" in spec["layout"]["title"]["text"]


def test_effect_size_whiskers_never_go_below_zero(grid81):
    (bar,) = ordering_view.effect_sizes_figure(grid81)["data"]
    effects = ordering_view.effect_sizes(grid81)
    assert bar["x"] == pytest.approx(list(effects["effect size"]))
    lows = [x - m for x, m in zip(bar["x"], bar["error_x"]["arrayminus"], strict=True)]
    assert all(low >= 0 for low in lows), "a max − min quantity's whisker stops at 0"
    assert bar["error_x"]["array"] == pytest.approx(list(effects["std"].fillna(0)))


def test_every_chart_wears_the_house_template_and_saves_a_named_png(grid81):
    figures = [
        curves_view.curves_figure(grid81),
        curves_view.eval_spread_figure(grid81),
        curves_view.grid_curves_figure(grid81, 0),
        ordering_view.marginal_means_figure(grid81),
        ordering_view.effect_sizes_figure(grid81),
    ]
    for fig in figures:
        assert fig["layout"]["template"] is plots.TEMPLATE
        json.dumps(fig, allow_nan=False)  # plain JSON: no NaN, no numpy
    settings = plots.config("experiment-3-curves")
    assert settings["displaylogo"] is False and settings["toImageButtonOptions"]["filename"] == "experiment-3-curves"


def test_ema_smooths_like_tensorboard():
    assert list(curves_view.ema([3.0, 5.0, 7.0], 0.0)) == [3.0, 5.0, 7.0]
    smoothed = curves_view.ema([0.0, 10.0, 10.0], 0.5)
    assert smoothed[0] == 0.0
    assert smoothed[1] == pytest.approx(5 / 0.75)
    assert smoothed[2] == pytest.approx(7.5 / 0.875)
    with pytest.raises(ValueError, match="smoothing"):
        curves_view.ema([1.0], 1.0)


def test_per_seed_table_lists_every_seed(real):
    out = results_view.per_seed_table(real)
    assert list(out.index) == ["seed 0", "seed 1"]
    per_seed = real["summary"]["per_seed"]
    assert out.loc["seed 1", "I"] == pytest.approx(per_seed[1]["improvement"])
    assert out.loc["seed 0", "curriculum"] == per_seed[0]["curriculum"]
    # the experiment's ordering read both seeds' 4 grid trainings of 256 steps; its own 9 evaluations (scope "edges":
    # 4 on themselves, 5 on a harder combination) of EPISODES × 200
    assert out.loc["seed 0", "design cost"] == 2 * 4 * 256 + 9 * EPISODES * 200


def test_reward_grid_fixes_or_averages_the_other_parameters(grid81):
    names = list(grid81["spec"]["parameters"])
    rewards = {}
    for e in grid81["seeds"]:
        for r in e["train_rewards"]:
            rewards.setdefault(tuple(r["combination"][n] for n in names), []).append(r["reward"])
    x, y, a, b = names
    va, vb = grid81["spec"]["parameters"][a][1], grid81["spec"]["parameters"][b][2]
    fixed = ordering_view.reward_grid(grid81, x, y, {a: va, b: vb})
    vx, vy = grid81["spec"]["parameters"][x][0], grid81["spec"]["parameters"][y][1]
    cell = fixed.loc[formatting.format_number(vy), formatting.format_number(vx)]
    assert cell == pytest.approx(np.mean(rewards[(vx, vy, va, vb)]))
    averaged = ordering_view.reward_grid(grid81, x, y, {a: va})
    expected = np.mean([np.mean(rewards[(vx, vy, va, v)]) for v in grid81["spec"]["parameters"][b]])
    assert averaged.loc[formatting.format_number(vy), formatting.format_number(vx)] == pytest.approx(expected)
    assert list(fixed.columns) == [formatting.format_number(v) for v in report_data.mean_ordering(grid81)[x]]


def test_synthetic_experiment_reads_back_like_a_real_one(grid81):
    names = list(grid81["spec"]["parameters"])
    assert grid81["status"] == "done"
    for entry in grid81["seeds"]:
        assert len(entry["train_rewards"]) == 81 and len(entry["evaluations"]) == 81 * 81
        table = pd.DataFrame([{**r["combination"], "reward": r["reward"]} for r in entry["train_rewards"]])
        for name in names:
            means = table.groupby(name)["reward"].mean()  # a second method: pandas, not the engine's loop
            assert {float(v): m for v, m in entry["marginal_means"][name].items()} == pytest.approx(means.to_dict())
        ordering = entry["ordering"]
        assert entry["path"][0] == {n: ordering[n][0] for n in names}
        assert entry["path"][-1] == {n: ordering[n][-1] for n in names}
        assert entry["curriculum"]["phases"] == entry["path"]
        assert not math.isnan(entry["improvement"])
    effects = ordering_view.effect_sizes(grid81).set_index("parameter")
    assert effects.loc[names[0], "relative"] == 1.0
    assert effects.loc[names[-1], "relative"] < 2 * EFFECTS[-1] / EFFECTS[0] + 0.02, "the last parameter hardly matters"
    # within noise: the effect (max − min of the means) below the largest std over seeds of a value's mean
    table = ordering_view.marginal_means_table(grid81)
    for name in names:
        block = table[table.parameter == name]
        effect, noise = block["mean"].max() - block["mean"].min(), block["std"].max()
        assert effects.loc[name, "within noise"] == (effect < noise), name
    assert not effects.loc[names[0], "within noise"], "the parameter that matters most is ordered beyond noise"


def test_seeds_that_order_differently_still_share_one_start_and_one_target(grid81):
    disagreements = ordering_view.ordering_disagreements(grid81)
    assert disagreements, "the fixture's seeds order a parameter differently"
    ends = {
        (json.dumps(e["path"][0], sort_keys=True), json.dumps(e["path"][-1], sort_keys=True)) for e in grid81["seeds"]
    }
    assert len(ends) == 1, "every seed's curriculum starts and ends at the experiment's start and target"
    summary = grid81["summary"]
    assert [json.loads(x) for x in ends.pop()] == [summary["start"], summary["target"]]
    assert len({json.dumps(e["ordering"]) for e in grid81["seeds"]}) == 1, "one ordering for the edges"


def test_ordering_disagreements_name_only_parameters_the_seeds_order_differently(grid81, real):
    disagreements = ordering_view.ordering_disagreements(grid81)
    assert "force_mag" in disagreements, "the parameter that hardly matters is ordered by noise"
    assert "gravity" not in disagreements, "a parameter with a large effect is ordered alike by every seed"
    for name, by_seed in disagreements.items():
        for entry in grid81["seeds"]:
            table = pd.DataFrame([{**r["combination"], "reward": r["reward"]} for r in entry["train_rewards"]])
            means = table.groupby(name)["reward"].mean()
            assert by_seed[entry["seed"]] == sorted(means.index, key=lambda v, m=means: -m[v]), "easy (high) first"
        assert len({tuple(o) for o in by_seed.values()}) > 1
    # the real experiment: recompute each seed's ordering of each parameter from its training rewards
    differ = set()
    for name in real["spec"]["parameters"]:
        orders = set()
        for entry in real["seeds"]:
            table = pd.DataFrame([{**r["combination"], "reward": r["reward"]} for r in entry["train_rewards"]])
            means = table.groupby(name)["reward"].mean()
            orders.add(tuple(sorted(means.index, key=lambda v, m=means: -m[v])))
        if len(orders) > 1:
            differ.add(name)
    assert set(ordering_view.ordering_disagreements(real)) == differ


def test_path_counts_over_seeds_in_pooled_mode(tmp_path):
    with Store(tmp_path) as store:
        exp = add_synthetic_experiment(store, values_per_parameter=3, n_parameters=2, seeds=(0, 1, 2), mode="pooled")
        rep = experiment_report(store, exp)
    counts = graph_view.path_counts(rep)
    assert len(counts) == 1 and counts.seeds.item() == 3 and counts.share.item() == 1.0
    assert counts.which.item() == "0, 1, 2"
    assert graph_view.seed_paths(rep).path.nunique() == 1


def test_covering_edges_of_a_dominance_grid():
    ordering = {"a": [0.0, 1.0, 2.0], "b": [0.0, 1.0]}
    edges = planning.graph_edges(ordering)
    cover = graph_view.covering_edges(edges)
    idx = {c: planning.index_vector(c, ordering) for c in planning.combinations(ordering)}
    assert cover == {(s, t) for s, t in edges if sum(idx[t]) - sum(idx[s]) == 1}
    assert len(cover) == 2 * 2 + 3 * 1


# --- the Compare page -----------------------------------------------------------------


@pytest.fixture(scope="module")
def two_experiments(tmp_path_factory) -> Path:
    """A store with two synthetic finished experiments: one with a curriculum effect of +30, one without."""
    root = tmp_path_factory.mktemp("compare")
    with Store(root) as store:
        add_synthetic_experiment(store, 2, 2, seeds=(0, 1, 2, 3), name="helps", effect=30.0)
        add_synthetic_experiment(store, 2, 2, seeds=(0, 1, 2), name="does not")
    return root


def test_compare_page_shows_each_experiment_with_its_intervals(monkeypatch, two_experiments):
    at = open_page(monkeypatch, two_experiments, "pages/compare.py", experiments="1,2")
    assert at.multiselect(key="compare_pick").value == [1, 2]
    shown = table(at, "experiment", "reward gain C − V").set_index("experiment")
    gains = {}
    with Store(two_experiments) as store:
        for exp in (1, 2):
            summary = store.experiment(exp)["summary"]
            rows = summary["per_seed"]
            gain = sum(r["curriculum"] - r["vanilla"] for r in rows) / len(rows)  # by hand, from every seed's row
            gains[f"#{exp} {store.experiment(exp)['name']}"] = gain
            cell = shown.loc[f"#{exp} {store.experiment(exp)['name']}", "reward gain C − V"]
            assert cell.startswith(f"{gain:+.1f}".replace("-", "−") + " [")
            assert cell.endswith(f"(95 % CI, {len(rows)} seeds)")
    helps = shown.loc["#1 [synthetic] helps", "reward gain C − V"]
    low = float(helps.split("[")[1].split(",")[0].replace("−", "-"))
    assert low > 0, "an effect of +30 against a noise of about 7 is outside the interval of no difference"
    forest = figure(at, "compare_forest")
    dots = traces(forest, "scatter")
    assert [sum(v is not None for v in d["x"]) for d in dots] == [2, 2], "gain and I, one row per experiment"
    assert dict(zip(dots[0]["y"], dots[0]["x"], strict=True)) == pytest.approx(gains), "each dot at its gain"
    whiskers = dots[0]["error_x"]
    assert all(p > 0 and m > 0 for p, m in zip(whiskers["array"], whiskers["arrayminus"], strict=True)), (
        "whiskers on both sides (3 seeds each)"
    )
    assert forest["layout"]["yaxis"]["categoryarray"] == list(gains), "one row per experiment, in the order picked"
    assert not [c for c in at.get("plotly_chart") if "compare_curves" in c.proto.spec], "the curves' tab is closed"
    at.query_params["compare_section"] = "Mean curves"  # its tab, as a click sets it
    at.run()
    names = {t["name"].split(" (mean")[0] for t in figure(at, "compare_curves")["data"] if t.get("name")}
    assert names == {"curriculum run", "vanilla run (same t)"}, names
    at.radio(key="compare_against").set_value("vs_vanilla_design_cost").run()
    assert at.query_params["against"] == "vs_vanilla_design_cost"
    # the mean curves follow "Against": the baseline drawn is the one compared with, its curve the stored one
    curves = figure(at, "compare_curves")["data"]
    names = {t["name"].split(" (mean")[0] for t in curves if t.get("name")}
    assert names == {"curriculum run", "vanilla run (t + design cost)"}, names
    with Store(two_experiments) as store:
        rep = experiment_report(store, 1)
    longest = max(p[0] for e in rep["seeds"] for p in e["vanilla_design_cost"]["curve"])
    (line,) = [t for t in curves if t.get("name", "").startswith("vanilla run (t + design cost)") and t["xaxis"] == "x"]
    assert max(line["x"]) > max(e["curriculum"]["timesteps"] for e in rep["seeds"]) and max(line["x"]) <= longest


def test_compare_without_finished_experiments_says_so(monkeypatch, tmp_path):
    at = open_page(monkeypatch, tmp_path / "empty", "pages/compare.py")
    assert "No finished experiment yet" in at.info[0].value


def test_report_offers_every_stored_model_with_the_lines_that_load_it(monkeypatch, finished_store, tmp_path):
    from stable_baselines3 import PPO

    from dashboard.export import model_choices, model_file

    at = open_page(monkeypatch, finished_store, "pages/report.py", section="Models")
    box = at.selectbox(key="report_model")
    assert "seed 0 · curriculum run" in box.options and "seed 1 · vanilla run (t + design cost)" in box.options
    assert sum("grid model of" in o for o in box.options) == 8, "4 combinations × 2 seeds"
    assert any('PPO.load("currigraph-1-seed-0-curriculum-run.zip"' in c.value for c in at.code)
    with Store(finished_store) as store:
        rep = experiment_report(store, 1)
        choices = model_choices(rep, store)
        run = store.runs(1)[(0, "curriculum")]
        data = model_file(store, choices["seed 0 · curriculum run"])
    (tmp_path / "m.zip").write_bytes(data)
    model = PPO.load(tmp_path / "m.zip", device="cpu")
    from engine.training.evaluation import evaluate_policy_on

    # The downloaded model is the run's final agent: it scores what the run's held-out evaluation stored.
    final = ExperimentSpec.parse(rep["spec"]).evaluation
    assert (
        evaluate_policy_on(model, "pendulum", run["phases"][-1], final.final_episodes, final.final_seed)
        == (run["eval_returns"])
    )


def test_a_run_model_that_is_not_the_stored_one_is_never_offered(finished_store, tmp_path):
    import shutil

    from engine.errors import StoreError

    store_dir = tmp_path / "store"
    shutil.copytree(finished_store, store_dir)
    with Store(store_dir) as store:
        run = store.runs(1)[(0, "curriculum")]
        (store_dir / "models" / f"{run['model']}.zip").write_bytes(b"not the model")
        with pytest.raises(StoreError, match="is not the one this store wrote"):
            store.read_run_model(run)
        with pytest.raises(StoreError, match="kept no model"):
            store.read_run_model({"model": "../../etc/passwd"})


def test_the_report_says_why_a_tampered_model_is_not_downloadable(monkeypatch, finished_store, tmp_path):
    import shutil

    store_dir = tmp_path / "store"
    shutil.copytree(finished_store, store_dir)
    with Store(store_dir) as store:
        run = store.runs(1)[(0, "curriculum")]
    (store_dir / "models" / f"{run['model']}.zip").write_bytes(b"not the model")
    at = open_page(monkeypatch, store_dir, "pages/report.py", section="Models")
    at.selectbox(key="report_model").set_value("seed 0 · curriculum run").run()
    assert any(
        "seed 0 · curriculum run is not offered for download" in e.value
        and "is not the one this store wrote" in e.value
        for e in at.error
    ), [e.value for e in at.error]

    def model_button():
        return next(b for b in at.get("download_button") if b.proto.label == "Download its stable-baselines3 zip")

    assert model_button().proto.disabled
    at.selectbox(key="report_model").set_value("seed 1 · curriculum run").run()
    assert not [e for e in at.error if "not offered" in e.value], "an intact model is offered"
    assert not model_button().proto.disabled


def test_a_done_experiments_drawing_is_made_once_and_a_changed_one_again(monkeypatch, tmp_path):
    from dashboard import common

    monkeypatch.setenv("CURRIGRAPH_STORE", str(tmp_path / "store"))
    with Store(tmp_path / "store") as store:
        exp = add_synthetic_experiment(store, 2, 2)
    calls = []

    def build(report, seed, *, label=""):
        calls.append((report["id"], seed, label))
        return object()

    first = common.drawn(build, exp, 0, label="a")
    assert common.drawn(build, exp, 0, label="a") is first, "the same drawing, shared"
    common.drawn(build, exp, 1, label="a")
    common.drawn(build, exp, 0, label="b")
    assert calls == [(exp, 0, "a"), (exp, 1, "a"), (exp, 0, "b")]
    common.get_store().set_status(exp, "running")  # a running experiment is drawn afresh every time
    common.drawn(build, exp, 0, label="a")
    common.drawn(build, exp, 0, label="a")
    assert len(calls) == 5


def test_a_256_by_256_heatmap_is_one_trace_of_every_cell():
    """A 256-combination transfer matrix is one go.Heatmap trace holding all 65,536 values, NaN a gap; it travels
    as float32 (its hover reads 4 significant digits), a small one, whose numbers are written, as float64."""
    values = np.arange(256 * 256, dtype=float).reshape(256, 256)
    values[3, 5] = math.nan
    grid = pd.DataFrame(values, index=[f"r{i}" for i in range(256)], columns=[f"c{j}" for j in range(256)])
    big = plots.heatmap(grid, value="v", x_title="x", y_title="y", scale=formatting.COLORSCALE)
    sent = json.loads(plotly.io.to_json(plotly.graph_objects.Figure(big)))["data"][0]["z"]
    assert sent["dtype"] == "f4" and len(base64.b64decode(sent["bdata"])) == 4 * 256 * 256
    thirds = grid / 3  # 4 significant digits survive float32 (hover: %{z:.4g})
    z32 = lists(plots.heatmap(thirds, value="v", x_title="x", y_title="y")["data"][0]["z"])
    assert all(f"{z32[i][j]:.4g}" == f"{thirds.iat[i, j]:.4g}" for i in range(0, 256, 7) for j in range(0, 256, 5))
    assert plots.heatmap(grid.iloc[:20, :20], value="v", x_title="x", y_title="y")["data"][0]["z"].dtype == float
    (trace,) = lists(big["data"])
    assert trace["type"] == "heatmap" and len(trace["z"]) == 256 and all(len(row) == 256 for row in trace["z"])
    assert trace["z"][3][5] is None and trace["z"][255][255] == 256 * 256 - 1
    assert "texttemplate" not in trace, "no numbers written into 65,536 cells"
    assert trace["colorscale"][0] == [0.0, formatting.COLORSCALE[0]] and trace["colorscale"][-1][1] == "#fde725"
    small = plots.heatmap(grid.iloc[:6, :6], value="v", x_title="x", y_title="y")
    assert small["layout"]["xaxis"]["tickvals"] == [f"c{j}" for j in range(6)], "every column labelled"
    assert small["layout"]["yaxis"]["autorange"] == "reversed", "the first row on top"


def test_seeds_keep_their_order_and_empty_rows_their_place(tmp_path):
    """Seeds 2 and 10 are drawn in the report's order, not as text ("seed 10" < "seed 2"); a heatmap row without
    any value keeps its place, blank; the curves' hover gives no CI of a mean, which no seed count supports."""
    with Store(tmp_path) as store:
        rep = experiment_report(store, add_synthetic_experiment(store, 2, 2, seeds=(2, 10, 3)))
    order = [f"seed {s}" for s in report_data.seeds(rep)]
    assert sorted(order) != order, "the fixture's seeds would sort differently as text"
    spread = curves_view.eval_spread_figure(rep)
    assert spread["layout"]["xaxis"]["categoryarray"] == order
    grid = pd.DataFrame([[1.0, 2.0], [math.nan, math.nan]], index=["a", "b"], columns=["c", "d"])
    (cells,) = lists(plots.heatmap(grid, value="v", x_title="x", y_title="y")["data"])
    assert cells["y"] == ["a", "b"] and cells["z"] == [[1.0, 2.0], [None, None]], "row b kept, blank"
    means = [t for t in curves_view.curves_figure(rep)["data"] if "(mean of" in t.get("name", "")]
    assert means and all("CI" not in t["hovertemplate"] for t in means)


@pytest.mark.parametrize(
    ("page", "query"),
    [
        ("pages/curves.py", {"smooth": "nan", "seed": "x"}),
        ("pages/curves.py", {"smooth": "inf", "band": "ci"}),
        ("pages/graph.py", {"max_weight": "nan", "seed": "1e999"}),
        ("pages/ordering.py", {"seed": "nan", "ordering_section": "Over two parameters"}),
    ],
)
def test_a_bad_url_parameter_is_ignored_with_a_note_and_never_raises(monkeypatch, finished_store, page, query):
    at = open_page(monkeypatch, finished_store, page, **query)  # open_page asserts that nothing raised
    notes = [c.value for c in at.caption if c.value.startswith("Ignored ?")]
    bad = [k for k, v in query.items() if v in ("nan", "inf", "x", "1e999")]
    assert all(any(n.startswith(f"Ignored ?{k}=") for n in notes) for k in bad), notes


def test_a_name_with_markup_reaches_no_chart_as_markup(evil_store):
    """plotly draws a subset of HTML in labels: an experiment named with a script tag is drawn as text."""
    from dashboard import compare_view
    from engine.reports.experiment import experiment_overview

    with Store(evil_store) as store:
        overview = experiment_overview(store, 1)
        rep = experiment_report(store, 1)
    figures = [compare_view.mean_curves_figure([overview]), curves_view.grid_curves_figure(rep)]
    for fig in figures:
        drawn = json.dumps(fig)
        assert ("<script" not in drawn and "&lt;script&gt;" in drawn) or "pendulum" not in drawn
    assert "&lt;script&gt;" in json.dumps(figures[0]), "the panel's title names the experiment, escaped"


def test_curves_show_a_training_metric_picked_in_the_url(monkeypatch, finished_store):
    at = open_page(monkeypatch, finished_store, "pages/curves.py", metric="train/value_loss", smooth=0, seeds=1)
    picker = at.selectbox(key="curves_metric")
    assert picker.value == "train/value_loss"
    listed = " ".join(picker.options)  # AppTest gives the labels: name (SB3 tag)
    assert all(f"({tag})" in listed for tag in ("train/approx_kl", "train/clip_fraction", "train/explained_variance"))
    chart = figure(at, "curves_chart")
    assert chart["layout"]["yaxis"]["title"]["text"] == "value loss (train/value_loss)"
    with Store(finished_store) as store:
        runs = store.runs(1)
    for (seed, kind), run in runs.items():  # each seed's own line: its stored value loss at every update
        (line,) = [
            t for t in chart["data"] if t["legendgroup"] == f"{kind} seeds" and f"seed {seed}<" in t["hovertemplate"]
        ]
        assert line["x"] == [m["step"] for m in run["metrics"]]
        assert line["y"] == pytest.approx([m["train/value_loss"] for m in run["metrics"]])
    assert at.query_params["metric"] == "train/value_loss"


def test_the_report_page_offers_an_editor_the_runs_as_tensorboard_event_files(monkeypatch, finished_store, tmp_path):
    import io
    import zipfile

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    at = open_page(monkeypatch, finished_store, "pages/report.py", section="Export")
    assert any(b.proto.label == "TensorBoard event files (zip)" for b in at.get("download_button"))
    with Store(finished_store) as store:
        data = export.tensorboard_zip(store, 1)
        run = store.runs(1)[(0, "vanilla")]
    zipfile.ZipFile(io.BytesIO(data)).extractall(tmp_path)
    acc = EventAccumulator(str(tmp_path / "currigraph-1" / "seed0" / "vanilla"))
    acc.Reload()
    assert [e.value for e in acc.Scalars("train/value_loss")] == pytest.approx(
        [m["train/value_loss"] for m in run["metrics"]], rel=1e-6
    )


def test_curves_show_the_jobs_still_training_beside_the_stored_runs(monkeypatch, tmp_path):
    """An experiment with stored runs and a job in flight: Curves draws the job's live curve under Training now."""
    with Store(tmp_path) as store:
        exp = add_synthetic_experiment(store, 2, 2, seeds=(0, 1))
        store.put_live(exp, "vanilla", [("seed 1 · vanilla (t + design cost)", 300, [[100, -5.0], [250, -2.5]])])
    at = open_page(monkeypatch, tmp_path, "pages/curves.py", experiment=exp)
    assert any(e.label == "Training now" for e in at.expander)
    (line,) = figure(at, "curves_live_chart")["data"]
    assert line["x"] == [100, 250] and line["y"] == [-5.0, -2.5]
    assert "vanilla" in line["name"]
    figure(at, "curves_chart")  # the stored runs' chart is still there


@pytest.mark.parametrize("page", ["pages/report.py", "pages/curves.py", "pages/graph.py", "pages/ordering.py"])
def test_an_experiment_whose_spec_this_server_cannot_parse_is_a_message_not_a_stack(monkeypatch, tmp_path, page):
    """A custom environment's module that only the worker could import (here: no such module at all) makes the
    stored spec unparsable on the dashboard's server: each page says so with the spec's issues, as Runs does."""
    spec = {
        "name": "an environment this server cannot import",
        "environment": {
            "gym_id": "currigraph_no_such_pkg:Corridor-v0",
            "parameters": {"length": {"low": 1.0, "high": 10.0, "default": 5.0}},
        },
        "parameters": {"length": [2.0, 4.0]},
        "seeds": [0],
    }
    with Store(tmp_path / "store") as store:
        store.set_status(store.create_experiment(spec, "unparsable"), "failed", error="it could not be imported")
    at = open_page(monkeypatch, tmp_path / "store", page)
    assert [e.value for e in at.error] == ["This experiment's stored spec no longer parses (1 problems):"]
    (shown,) = [c.value for c in at.code]
    assert "environment.gym_id" in shown and "No module named 'currigraph_no_such_pkg'" in shown
    assert "Traceback" not in shown and 'File "' not in shown


def test_the_curves_y_axis_is_scaled_by_what_is_in_view_not_by_the_hidden_design_cost_run(grid81):
    """With the whole t + design cost run off, the x axis ends near t: a design-cost run that falls to
    −10,000 beyond it must not squash the curves in view. With it on, plotly scales to everything."""
    import copy

    rep = copy.deepcopy(grid81)
    t = max(e["curriculum"]["timesteps"] for e in rep["seeds"])
    for e in rep["seeds"]:
        run = e["vanilla_design_cost"]
        run["curve"] = [p for p in run["curve"] if p[0] <= t] + [[3 * t, -10_000.0], [4 * t, -10_000.0]]
    spec = curves_view.curves_figure(rep, 0.0)
    low, high = spec["layout"]["yaxis"]["range"]
    assert low > -10_000, "the hidden tail does not set the scale"
    in_view = [
        y
        for trace in spec["data"]
        for x, y in zip(trace.get("x") or [], trace.get("y") or [], strict=False)
        if y is not None and x <= spec["layout"]["xaxis"]["range"][1]
    ]
    assert in_view and low <= min(in_view) and max(in_view) <= high, "every point in view is on the plot"
    whole = curves_view.curves_figure(rep, 0.0, whole_design_cost=True)
    assert "range" not in whole["layout"]["yaxis"] and "range" not in whole["layout"]["xaxis"]


def test_the_curves_page_offers_no_band_choice_of_one(monkeypatch, finished_store):
    """Two seeds support no CI band: the page says which band it draws, where it offered a radio of one option."""
    at = open_page(monkeypatch, finished_store, "pages/curves.py")
    assert not [r for r in at.radio if r.label == "Band"]
    assert any(c.value.startswith("Band: ± std over seeds. No CI band:") for c in at.caption)


def test_the_downloads_write_steps_as_integers_and_a_missing_value_as_empty(real):
    """A t of 12,288 is written 12288 in the CSV and JSON, not 12288.0; a column of true fractions keeps them."""
    results = export.report_tables(real)["results"]
    numbers = results.select_dtypes("number")
    whole = [c for c in numbers.columns if numbers[c].dropna().map(float).map(float.is_integer).all()]
    assert whole, "the results table has step columns"
    written = pd.read_csv(io.StringIO(export.table_csv(results)), dtype=str, keep_default_na=False)
    for column in whole:
        assert not written[column].str.contains(r"\.", regex=True).any(), (column, list(written[column]))
    t = int(real["seeds"][0]["curriculum"]["timesteps"])  # the store's own number
    assert str(t) in written.to_numpy().ravel().tolist()
    records = json.loads(export.table_json(results))
    assert any(v == t and isinstance(v, int) for r in records for v in r.values())
    frame = pd.DataFrame({"t": [12288.0, None], "reward": [-1.5, -2.0]})
    assert export.table_csv(frame).splitlines() == ["t,reward", "12288,-1.5", ",-2.0"]


def test_an_unstable_i_is_flagged_in_every_cell_and_clipped_in_the_forest_plots():
    """The probe's case: Compare showed I = −11,021.2 % for an experiment whose vanilla (−207.6) was within 5 %
    of T (−200), with no flag, and the forest plot squashed every other row around it."""
    from dashboard.compare_view import comparison_rows, forest_figure
    from engine.method.comparison import SUMMARY_FORMAT
    from engine.method.stats import compare, improvement_unstable

    target = -200.0
    steady = compare(target, [-300.0, -250.0, -320.0, -280.0], [-400.0, -380.0, -390.0, -420.0], seed=0)
    near = compare(target, [-203.0, -300.0, -330.0, -310.0], [-207.0, -208.0, -207.5, -208.0], seed=0)
    # by hand: vanilla's mean −207.625 is 7.6 short of T, under 5 % of |T| = 10; I's value is far off any scale
    assert improvement_unstable(near, target) and not improvement_unstable(steady, target)
    assert near["improvement"]["value"] < -9.0, near["improvement"]
    overviews = [
        {"id": i, "name": name, "spec": {"environment": "pendulum"},
         "summary": {"vs_vanilla": c, "target_reward": target, "design_cost": {"mean": 1.0}, "format": SUMMARY_FORMAT}}
        for i, (name, c) in enumerate([("steady", steady), ("near T", near)], start=1)
    ]  # fmt: skip
    cells = comparison_rows(overviews).set_index("experiment")
    (column,) = [c for c in cells.columns if c.startswith("improvement I")]
    assert cells.loc["#2 near T", column].endswith("‡ unstable") and "‡" not in cells.loc["#1 steady", column]
    fig = forest_figure(overviews)
    axis = fig["layout"]["xaxis2"]
    i_trace = next(t for t in fig["data"] if t["name"] == "improvement I (%)")
    clipped = next(t for t in fig["data"] if t["name"] == "improvement I (%) (unstable)")
    assert i_trace["x"][1] is None and clipped["x"][1] == axis["range"][0], "clipped at the left edge"
    steady_i = 100 * steady["improvement"]["value"]
    assert axis["range"][0] < min(0.0, steady_i) and axis["range"][0] > 100 * near["improvement"]["value"] / 10
    assert clipped["text"][1] == "‡" and clipped["marker"]["symbol"][1] == "triangle-left"


def test_reports_model_picker_follows_the_seed_and_the_view_link_keeps_model_and_table(monkeypatch, finished_store):
    """The probe's case: the Model picker stayed on seed 0 when Seed was 2, and Model and Table were not in the link."""
    at = open_page(monkeypatch, finished_store, "pages/report.py", section="Models")
    assert at.selectbox(key="report_model").value.startswith("seed 0 · ")
    at.selectbox(key="report_seed").set_value(1).run()
    assert at.selectbox(key="report_model").value.startswith("seed 1 · "), "a new seed: that seed's first model"
    at.selectbox(key="report_model").set_value("seed 0 · vanilla run (same t)").run()
    at.query_params["section"] = "Export"  # the Export tab, as its click sets it
    at.run()
    at.selectbox(key="report_table").set_value("evaluations").run()
    link = {k: v if isinstance(v, str) else v[0] for k, v in dict(at.query_params).items()}
    assert link["model"] == "seed 0 · vanilla run (same t)" and link["section"] == "Export", link
    again = open_page(monkeypatch, finished_store, "pages/report.py", **link)
    assert again.selectbox(key="report_table").value == "evaluations", "the open section's table, from the link"
    assert again.selectbox(key="report_seed").value == 1
    models = open_page(monkeypatch, finished_store, "pages/report.py", **{**link, "section": "Models"})
    assert models.selectbox(key="report_model").value == "seed 0 · vanilla run (same t)", "restored from the link"


def test_the_report_draws_only_its_open_section_and_the_link_names_it(monkeypatch, finished_store):
    """Issue 34's page speed: a visit mounts the headline, the seed and the open section, not every section."""

    def drawn_on(at: AppTest) -> dict:
        return {
            "charts": sorted(json.loads(c.proto.spec)["layout"]["meta"]["key"] for c in at.get("plotly_chart")),
            "iframes": len(at.get("iframe")),
            "code": len([c for c in at.code if c.language in ("yaml", "python")]),  # not the link's, in its popover
            "pickers": sorted(b.key for b in at.selectbox if b.key and b.key.startswith("report_")),
        }

    first = open_page(monkeypatch, finished_store, "pages/report.py")
    assert [t.label for t in first.tabs] == ["Ordering", "Graph and path", "Curves", "Results", "Models", "Export"]
    assert drawn_on(first) == {"charts": ["report_marginal_means"], "iframes": 0, "code": 0, "pickers": ["report_seed"]}
    assert "section" not in first.query_params, "the first section is the default: the link stays short"
    wanted = {
        "Graph and path": {"charts": [], "iframes": 1, "code": 0, "pickers": ["report_seed"]},
        "Curves": {"charts": ["report_curves"], "iframes": 0, "code": 0, "pickers": ["report_seed"]},
        "Results": {"charts": [], "iframes": 0, "code": 0, "pickers": ["report_seed"]},
        "Models": {"charts": [], "iframes": 0, "code": 1, "pickers": ["report_model", "report_seed"]},
        "Export": {"charts": [], "iframes": 0, "code": 0, "pickers": ["report_seed", "report_table"]},
    }
    for section, shown in wanted.items():
        at = open_page(monkeypatch, finished_store, "pages/report.py", section=section)
        assert drawn_on(at) == shown, section
        assert at.query_params["section"] in (section, [section])
    results = open_page(monkeypatch, finished_store, "pages/report.py", section="Results")
    assert len(table(results, "curriculum", "C − V")) == 2, "the per-seed results table, a row a seed, in its section"


def test_the_target_phase_view_counts_each_curriculum_from_its_last_phase(monkeypatch, finished_store, real):
    """The view RL users ask for: the curriculum's steps on the target beside vanilla's, both from 0."""
    at = open_page(monkeypatch, finished_store, "pages/curves.py", smooth=0.0, seeds=1, target=1, log=1)
    assert at.toggle(key="curves_target").value is True and at.query_params["target"] == "1"
    chart = figure(at, "curves_chart")
    assert chart["layout"]["yaxis"]["type"] == "log" and at.toggle(key="curves_log").value is True
    assert not chart["layout"].get("shapes") and not chart["layout"].get("annotations"), "no phase lane"
    for entry in real["seeds"]:
        run = entry["curriculum"]
        start = run["phase_starts"][-1]
        expected = [s - start for s, _ in run["curve"] if s > start]  # by hand: the target phase's episodes
        (mine,) = [
            t
            for t in chart["data"]
            if t["legendgroup"] == "curriculum seeds" and f"seed {entry['seed']}<" in t["hovertemplate"]
        ]
        assert mine["x"] == expected and "from its last phase" in mine["name"]
        (vanilla,) = [
            t
            for t in chart["data"]
            if t["legendgroup"] == "vanilla seeds" and f"seed {entry['seed']}<" in t["hovertemplate"]
        ]
        assert vanilla["x"] == [s for s, _ in entry["vanilla"]["curve"]], "vanilla from its own start, unshifted"


def test_the_wall_clock_view_puts_each_point_at_the_second_of_training_it_was_reached(
    monkeypatch, finished_store, real
):
    """TensorBoard's relative axis: x is seconds of training, read from each update's time/time_elapsed."""
    at = open_page(monkeypatch, finished_store, "pages/curves.py", smooth=0.0, seeds=1, clock=1)
    assert at.toggle(key="curves_clock").value is True and at.query_params["clock"] == "1"
    chart = figure(at, "curves_chart")
    assert chart["layout"]["xaxis"]["title"]["text"] == "wall-clock seconds of training"
    assert not chart["layout"].get("shapes"), "no phase lane on a time axis"
    for entry in real["seeds"]:
        run = entry["vanilla"]
        rows = [(0.0, 0.0)] + [(m["step"], m["time/time_elapsed"]) for m in run["metrics"]]
        by_hand = [float(np.interp(s, *zip(*rows, strict=True))) for s, _ in run["curve"]]
        (mine,) = [
            t
            for t in chart["data"]
            if t["legendgroup"] == "vanilla seeds" and f"seed {entry['seed']}<" in t["hovertemplate"]
        ]
        assert mine["x"] == pytest.approx(by_hand)
        assert 0 < mine["x"][-1] <= run["seconds"], "within the run's own measured seconds"
        assert " s<br>" in mine["hovertemplate"]


def test_compare_overlays_the_experiments_curves_on_one_axis(monkeypatch, two_experiments):
    from dashboard.curves_view import band

    at = open_page(
        monkeypatch, two_experiments, "pages/compare.py", experiments="1,2", overlay=1, compare_section="Mean curves"
    )
    assert at.toggle(key="compare_overlay").value is True and at.query_params["overlay"] == "1"
    chart = figure(at, "compare_overlay_chart")
    assert all(t.get("xaxis", "x") == "x" for t in chart["data"]), "one axis"
    names = [t["name"] for t in chart["data"]]
    assert names == [
        "#1 [synthetic] helps · curriculum run",
        "#1 [synthetic] helps · vanilla run (same t)",
        "#2 [synthetic] does not · curriculum run",
        "#2 [synthetic] does not · vanilla run (same t)",
    ]
    colors = [t["line"]["color"] for t in chart["data"]]
    assert colors[0] == colors[1] != colors[2] == colors[3], "a colour per experiment"
    assert [t["line"]["dash"] for t in chart["data"]] == ["solid", "dash"] * 2
    with Store(two_experiments) as store:  # the mean, by the same band of every seed's stored curve
        runs = store.runs(1)
        curves = [runs[(s, "curriculum")]["curve"] for s in (0, 1, 2, 3)]
    expected = band(curves, 0.6, 120)["mean"].round(6).tolist()
    assert [round(y, 6) for y in chart["data"][0]["y"]] == expected
