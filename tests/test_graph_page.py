"""The Graph page: its transfer matrix (one plotly heatmap), the drawn graph's labels, the edge
table under the weight slider, and a click on a node picking it in the node picker.

AppTest runs the real router (app.py) on synthetic finished experiments written through the
Store API (tests/fixtures/synthetic.py); the click is checked in Debian's chromium against
``streamlit run app.py``. Expected values come from the stored report (``experiment_report``),
never from the Graph page's own builders.
"""

from __future__ import annotations

import itertools
import math
import re
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

import pytest
from playwright.sync_api import expect
from streamlit.testing.v1 import AppTest

from dashboard import graph_view
from engine.reports.experiment import experiment_report
from engine.store import Store
from tests.fixtures.browser import SHOTS, wait_until_idle
from tests.fixtures.server import streamlit_server
from tests.fixtures.synthetic import add_synthetic_experiment
from tests.test_dashboard_views import figure, graph_data, label, open_page, table

# Its synthetic stores are built once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("test_graph_page")

ROOT = Path(__file__).resolve().parent.parent


# --- helpers --------------------------------------------------------------------------


def drawn_pairs(at: AppTest) -> set[tuple[str, str]]:
    """The (source, target) labels of every edge the page's graph draws."""
    nodes, edges = graph_data(at.get("iframe")[0].proto.srcdoc)
    name = {n["id"]: n["label"].replace("\n", ", ") for n in nodes}
    return {(name[e["from"]], name[e["to"]]) for e in edges}


def stored_matrix(rep: dict, seed: int) -> dict[tuple[str, str], float]:
    """Eval(M_a, b) of one seed as the store holds it, by (trained on, evaluated on) labels."""
    names = list(rep["spec"]["parameters"])
    entry = next(e for e in rep["seeds"] if e["seed"] == seed)
    return {(label(e["trained_on"], names), label(e["evaluated_on"], names)): e["reward"] for e in entry["evaluations"]}


def cells(trace: dict) -> dict[tuple[str, str], float]:
    """A heatmap trace's cells by (row, column) label."""
    return {(a, b): trace["z"][i][j] for i, a in enumerate(trace["y"]) for j, b in enumerate(trace["x"])}


# --- fixtures -------------------------------------------------------------------------


def synthetic_store(tmp_path_factory, name: str, values: int, parameters: int) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp(name)
    with Store(root) as store:
        exp = add_synthetic_experiment(store, values, parameters, seeds=(0, 1))
        return root, experiment_report(store, exp)


@pytest.fixture(scope="module")
def grid9(tmp_path_factory) -> tuple[Path, dict]:
    """A finished synthetic 3 × 3 grid (2 parameters, 9 combinations, seeds 0 and 1): its store and report."""
    return synthetic_store(tmp_path_factory, "grid9", 3, 2)


@pytest.fixture(scope="module")
def grid6(tmp_path_factory) -> tuple[Path, dict]:
    """One parameter of 6 values: the grid whose transfer matrix a user saw with 3 of its 6 columns labelled."""
    return synthetic_store(tmp_path_factory, "grid6", 6, 1)


# --- the transfer matrix --------------------------------------------------------------


def test_transfer_matrix_is_one_heatmap_of_the_seeds_stored_evaluations(monkeypatch, grid9):
    store, rep = grid9
    at = open_page(monkeypatch, store, "pages/graph.py", seed=1, graph_section="Transfer matrix")
    fig = figure(at, "transfer_matrix")
    (trace,) = fig["data"]
    assert trace["type"] == "heatmap"
    assert cells(trace) == pytest.approx(stored_matrix(rep, 1)), "each cell is seed 1's stored Eval(M_a, b)"
    assert cells(trace) != pytest.approx(stored_matrix(rep, 0)), "and not seed 0's"
    names = list(rep["spec"]["parameters"])
    path = [label(c, names) for c in rep["seeds"][1]["path"]]
    assert trace["y"][0] == trace["x"][0] == path[0], "easy → hard: the path's start comes first"
    assert trace["y"][-1] == trace["x"][-1] == path[-1], "and its target last"
    layout = fig["layout"]
    assert layout["xaxis"]["tickvals"] == trace["x"] and layout["yaxis"]["tickvals"] == trace["y"], "every one labelled"
    # the first row (easy) is drawn at the top: the y axis is reversed, and its title says so in words, where
    # "(easy → hard)" on a title that reads upwards pointed the other way
    assert layout["yaxis"]["autorange"] == "reversed"
    assert layout["yaxis"]["title"]["text"] == "model trained on a (easy at the top)"
    assert layout["xaxis"]["title"]["text"] == "evaluated on b (easy → hard)"
    assert "images" not in layout, "drawn as a heatmap trace, never an image"
    assert not any("one image" in c.value for c in at.caption), "no caption about a matrix drawn as an image"


def test_every_column_of_a_six_combination_matrix_is_labelled_with_its_whole_combination(monkeypatch, grid6):
    store, rep = grid6
    at = open_page(monkeypatch, store, "pages/graph.py", graph_section="Transfer matrix")
    fig = figure(at, "transfer_matrix")
    (trace,) = fig["data"]
    names = list(rep["spec"]["parameters"])
    every = [label(c["combination"], names) for c in rep["seeds"][0]["train_rewards"]]
    assert len(every) == 6
    assert sorted(fig["layout"]["xaxis"]["tickvals"]) == sorted(every), "all 6 columns, each named in full"
    assert sorted(fig["layout"]["yaxis"]["tickvals"]) == sorted(every)
    assert fig["layout"]["xaxis"]["tickvals"] == trace["x"]
    assert fig["layout"]["height"] >= 6 * 22 + 100, "a readable row per combination, and room for the column labels"


def test_a_256_combination_transfer_matrix_is_one_trace(tmp_path):
    with Store(tmp_path) as store:
        rep = experiment_report(store, add_synthetic_experiment(store, 4, 4, seeds=(0,)))
    fig = graph_view.transfer_matrix_chart(rep, 0)
    (trace,) = fig["data"]
    assert trace["type"] == "heatmap" and len(trace["y"]) == len(trace["x"]) == 256
    assert all(len(row) == 256 for row in trace["z"])
    stored = stored_matrix(rep, 0)
    assert len(stored) == 256 * 256
    assert cells(trace) == pytest.approx(stored)
    assert "images" not in fig["layout"]
    assert fig["layout"]["height"] <= 1500, "it stays one screenful or so"


# --- the drawn graph ------------------------------------------------------------------


def test_node_labels_sit_on_a_white_box_that_edges_pass_under(grid9):
    _, rep = grid9
    nodes, _ = graph_data(graph_view.graph_html(rep, 0))
    for node in nodes:
        red, green, blue, alpha = map(
            float, re.fullmatch(r"rgba\((.*)\)", node["font"]["background"]).group(1).split(",")
        )
        assert (red, green, blue) == (255, 255, 255) and alpha >= 0.85, node["font"]


def test_the_negative_weight_is_explained_next_to_the_graph(monkeypatch, grid9):
    store, _ = grid9
    at = open_page(monkeypatch, store, "pages/graph.py")
    elements = list(at.main)
    graph = next(i for i, e in enumerate(elements) if e.type == "iframe")
    following = []
    for element in elements[graph + 1 :]:
        if element.type == "subheader":
            break
        following.append(element)
    sentences = [e.value for e in following if e.type == "caption"]
    assert any("negative weight" in s.lower() and "scores higher on b than on a itself" in s for s in sentences), (
        sentences
    )


# --- the edge table under the slider --------------------------------------------------


def test_the_edge_table_lists_exactly_the_edges_the_graph_draws_under_the_slider(monkeypatch, grid9):
    store, rep = grid9
    names = list(rep["spec"]["parameters"])
    entry = rep["seeds"][0]
    weights = {(label(e["source"], names), label(e["target"], names)): e["weight"] for e in entry["edges"]}
    path = set(itertools.pairwise(label(c, names) for c in entry["path"]))
    at = open_page(monkeypatch, store, "pages/graph.py", graph_section="Edges")
    assert not at.toggle(key="graph_covering").value, "a 9-node graph starts with every edge"

    def listed() -> set[tuple[str, str]]:
        edges = table(at, "source", "target", "weight", "on path")
        return set(zip(edges.source, edges.target, strict=True))

    assert listed() == drawn_pairs(at) == set(weights), "at the slider's right end every edge is drawn and listed"
    assert "max_weight" not in at.query_params

    cut = sorted(weights.values())[len(weights) // 3]
    at.slider(key="graph_max_weight").set_value(cut).run()
    assert not at.exception
    kept = {pair for pair, w in weights.items() if w <= cut} | path
    assert path and kept != set(weights), "the cut hides some edges off the path"
    assert listed() == kept, "the table follows the slider"
    assert drawn_pairs(at) == kept, "and lists exactly what the graph draws"
    hidden = len(weights) - len(kept)
    assert any(c.value.startswith(f"{len(kept)} edges drawn ({hidden} more hidden") for c in at.caption)
    assert float(at.query_params["max_weight"]) == pytest.approx(cut)

    at.toggle(key="graph_covering").set_value(True).run()
    assert not at.exception
    assert listed() == drawn_pairs(at) and listed() < kept, "covering edges only: the table still lists the drawn ones"

    at.slider(key="graph_max_weight").set_value(at.slider(key="graph_max_weight").max).run()
    at.toggle(key="graph_covering").set_value(False).run()
    assert listed() == drawn_pairs(at) == set(weights), "back at the right end, the heaviest edge is kept too"
    assert "max_weight" not in at.query_params


# --- a click on a node, in a real browser ---------------------------------------------


def test_a_click_on_a_node_picks_it_in_the_node_picker_without_a_reload(page, grid9):
    store, rep = grid9
    names = list(rep["spec"]["parameters"])
    target = label(rep["seeds"][0]["path"][-1], names)  # the hardest node: not the picker's first choice
    with streamlit_server(ROOT / "app.py", store, env={"CURRIGRAPH_NO_WORKER": "1"}) as url:
        errors: list[str] = []
        page.on("pageerror", lambda e: errors.append(str(e)))
        page.goto(f"{url}/graph?experiment=1&seed=0&graph_section=Transfer+matrix")  # its heatmap drawn too
        wait_until_idle(page)
        canvas = page.frame_locator("iframe").first.locator("canvas")
        expect(canvas).to_have_count(1, timeout=30_000)
        expect(page.locator(".js-plotly-plot").first).to_be_visible(timeout=30_000)
        picker = page.get_by_test_id("stSelectbox").filter(has_text="Node").locator("input")
        expect(picker).to_have_value(label(rep["seeds"][0]["path"][0], names), timeout=30_000)
        graph = next(f for f in page.frames if f != page.main_frame and "vis-network" in f.content())
        spot = graph.evaluate(
            """(wanted) => {
                const id = nodes.getIds().find((i) => nodes.get(i).label.replaceAll("\\n", ", ") === wanted);
                return network.canvasToDOM(network.getPositions([id])[id]);
            }""",
            target,
        )
        box = canvas.bounding_box()
        assert box is not None
        page.evaluate("() => { window.sameDocument = true; }")  # a reload would lose it
        page.mouse.click(box["x"] + spot["x"], box["y"] + spot["y"])
        expect(picker).to_have_value(target, timeout=30_000)
        wait_until_idle(page)
        assert parse_qs(urlsplit(page.url).query)["node"] == [target]
        assert page.evaluate("() => window.sameDocument === true"), "picked in the same session, no reload"
        main = page.get_by_test_id("stMain")
        width = main.evaluate("(m) => [m.scrollWidth, m.clientWidth]")
        assert width[0] <= width[1], f"nothing on the page is wider than a 1400-px window: {width}"
        assert errors == []
        height = main.evaluate("(m) => m.scrollHeight")
        page.mouse.move(box["x"] + 5, box["y"] + 5)  # off the node: no tooltip in the picture
        page.set_viewport_size({"width": 1400, "height": math.ceil(height) + 60})  # the page scrolls inside stMain
        page.wait_for_timeout(1000)
        page.screenshot(path=str(SHOTS / "graph_page.png"), full_page=True)
        page.set_viewport_size({"width": 1400, "height": 1000})
