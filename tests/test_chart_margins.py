"""Every chart of the pages comes with margins that already fit it, so plotly draws it once.

Each axis keeps plotly's ``automargin``; when a margin falls short of its labels, plotly grows
it and draws the whole chart again, which doubles the chart's cost to mount on every page
change. ``dashboard.plots.fitted`` sizes the margins beforehand. The judge here is plotly's
own layout, in chromium: each figure the pages draw is drawn as they send it, and the margins
plotly ends with (``_fullLayout._size``) must be the ones the figure gave it, and not far over
what plotly needs when left to find them from 10 pixels.
"""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from engine.store import Store
from tests.fixtures.figures import page_figures
from tests.fixtures.synthetic import add_synthetic_experiment

pytestmark = pytest.mark.xdist_group("test_chart_margins")

SECTIONS = ("Effect sizes", "Over two parameters")
"""The Ordering page's sections after its first, each drawn only when open."""
SPARE = 80
"""The most pixels a margin may exceed what plotly needs: room for a longer label, not a blank band."""
DRAW = """async ([fig, width]) => {
    const div = document.createElement('div');
    div.style.width = width + 'px';
    document.body.appendChild(div);
    await Plotly.newPlot(div, fig.data, fig.layout);
    const s = div._fullLayout._size;
    Plotly.purge(div);
    div.remove();
    return {l: s.l, r: s.r, t: s.t, b: s.b};
}"""


def test_every_chart_is_drawn_with_the_margins_it_was_given(monkeypatch, tmp_path, page):
    store = tmp_path / "store"
    with Store(store) as s:
        small = add_synthetic_experiment(s, 2, 2, seeds=(0, 1, 2))
        large = add_synthetic_experiment(s, 3, 4)
    monkeypatch.setenv("CURRIGRAPH_STORE", str(store))
    monkeypatch.setenv("CURRIGRAPH_NO_WORKER", "1")
    views = [
        (p, {"experiment": e}) for e in (small, large) for p in ("ordering", "graph", "curves", "report", "compare")
    ]
    views += [
        ("curves", {"experiment": large, "seeds": 1, "grid": 1}),
        ("curves", {"experiment": small, "seed": 0, "grid": 1, "whole": 1}),
        ("compare", {"experiments": f"{small},{large}"}),
        ("compare", {"experiments": f"{small},{large}", "compare_section": "Mean curves"}),
        *(("report", {"experiment": e, "section": "Curves"}) for e in (small, large)),  # sections drawn when open
        *(("graph", {"experiment": e, "graph_section": "Transfer matrix"}) for e in (small, large)),
        *(("ordering", {"experiment": e, "ordering_section": s}) for e in (small, large) for s in SECTIONS),
    ]
    figures = page_figures(views)
    kinds = {name.rsplit(" ", 1)[1] for name in figures}
    assert {"curves_chart", "grid_curves_chart", "transfer_matrix", "reward_heatmap", "compare_forest"} <= kinds
    assert {"report_marginal_means", "report_curves", "compare_curves"} <= kinds, (
        "the report's two charts, each in its section"
    )

    plotly_js = Path(__import__("plotly").__file__).parent / "package_data" / "plotly.min.js"
    page.set_content("<html><body></body></html>")
    page.add_script_tag(path=str(plotly_js))
    short, wide = {}, {}
    for name, fig in figures.items():
        given = fig["layout"]["margin"]
        for width in (900, 1100, 1400):  # a chart fills the page: a laptop's and a wide screen's
            drawn = page.evaluate(DRAW, [fig, width])
            if any(drawn[side] > given[side] + 0.5 for side in "lrtb"):
                short[f"{name} at {width} px"] = (given, drawn)
        bare = copy.deepcopy(fig)
        bare["layout"]["margin"] = {"l": 10, "r": 10, "b": 10, "t": given["t"]}
        needed = page.evaluate(DRAW, [bare, 1100])
        if any(given[side] - needed[side] > SPARE for side in "lrb"):
            wide[name] = (given, needed)
    assert not short, f"plotly had to grow these margins and draw the chart twice: {short}"
    assert not wide, f"margins far wider than the labels need: {wide}"
