"""Vega-Lite charts: the pieces every chart builder shares, and the chart as HTML for the offline report.

Every chart of the dashboard is a plain Vega-Lite spec (a dict), drawn by
``st.vega_lite_chart`` on the pages and by vega-embed in the exported report. Streamlit
bundles Vega-Lite, so a chart page loads no other library: side by side in the render
benchmark, a page with one plotly chart took 2.5× the empty page and one with a Vega-Lite
chart 1.4× (``docs/benchmarks.md``). Data rides in the spec (``values``, or named
``datasets`` that layers share), so the spec alone is the whole chart: Streamlit sends top-level
data and datasets as Arrow tables. Undefined numbers become ``null``, which JSON allows and NaN is not.
"""

from __future__ import annotations

import base64
import functools
import io
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

from dashboard.formatting import sample_colors

__all__ = [
    "MAX_CELLS",
    "SCHEMA",
    "ZOOM",
    "chart_html",
    "embed_script",
    "heatmap",
    "heatmap_image",
    "layer",
    "records",
    "zero_rule",
]

SCHEMA = "https://vega.github.io/schema/vega-lite/v6.json"
"""The Vega-Lite version Streamlit 1.68 draws with (a name only: nothing fetches it)."""
MAX_CELLS = 1_600
"""The most cells a heatmap draws as marks (a 40 × 40 grid); a larger one is one image."""
ZOOM = {"name": "zoom", "select": "interval", "bind": "scales"}
"""Drag to pan, scroll to zoom, double-click to reset: a unit view's ``params`` entry."""


def _plain(value: Any) -> Any:
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if value is pd.NA or value is pd.NaT:
        return None
    return value


def records(rows: pd.DataFrame | Iterable[Mapping]) -> list[dict]:
    """Rows as JSON-ready dicts: numpy numbers made plain, NaN and infinities made ``None``.

    >>> records(pd.DataFrame({"x": [1, 2], "y": [0.5, float("nan")]}))
    [{'x': 1, 'y': 0.5}, {'x': 2, 'y': None}]
    """
    if isinstance(rows, pd.DataFrame):
        rows = rows.to_dict("records")
    return [{str(k): _plain(v) for k, v in row.items()} for row in rows]


def layer(*layers: Mapping, height: int, **props: Any) -> dict:
    """A layered chart whose plot is ``height`` pixels tall and fills its container's width; ``props`` go on top.

    Only the width fits the container (``fit-x``): fitting the height too would shrink the plot
    by its legend and axes.
    """
    return {
        "$schema": SCHEMA,
        "width": "container",
        "height": height,
        "autosize": {"type": "fit-x", "contains": "padding"},
        "layer": list(layers),
        **props,
    }


def zero_rule(x: float = 0.0, axis: str = "x") -> dict:
    """A dotted grey line at ``x`` across the view: "no difference" in a forest plot, or the target reward."""
    return {
        "data": {"values": [{"at": x}]},
        "mark": {"type": "rule", "strokeDash": [2, 3], "color": "#666"},
        "encoding": {axis: {"field": "at", "type": "quantitative"}},
    }


def embed_script(spec: Mapping, element_id: str) -> str:
    """A ``<script>`` that draws ``spec`` into the element ``element_id`` with vega-embed (loaded by ``chart_html``).

    The spec is JSON with every ``<`` written ``\\u003c``, so no label can close the script.
    """
    text = json.dumps(spec, allow_nan=False).replace("<", "\\u003c")
    return f'<script>vegaEmbed("#{element_id}", {text}, {{"actions": false}});</script>'


@functools.cache
def _bundle() -> str:
    import vl_convert  # only the offline report needs it: 1.4 s to bundle, once per process

    return vl_convert.javascript_bundle().replace("</script", "<\\/script")


def chart_html(specs: Sequence[Mapping], prefix: str = "chart") -> list[str]:
    """Each spec as an HTML fragment that draws it offline; the first carries Vega, Vega-Lite and vega-embed inline."""
    out = []
    for i, spec in enumerate(specs):
        sized = {**spec, "width": 860} if spec.get("width") == "container" else spec
        lead = f"<script>{_bundle()}</script>" if i == 0 else ""
        out.append(f'{lead}<div id="{prefix}-{i}"></div>{embed_script(sized, f"{prefix}-{i}")}')
    return out


def heatmap(
    grid: pd.DataFrame,
    *,
    value: str,
    x_title: str,
    y_title: str,
    numbers: bool = True,
    tick_labels: bool = True,
    height: int = 420,
    scale: Sequence[str] = (),
) -> dict:
    """``grid`` (rows down, columns across, both in their order) as coloured cells, each hovered for its value.

    ``value`` names the colour legend and the hover; ``numbers`` writes each cell's value
    in it (to 4 significant digits), white on dark cells. Empty cells (NaN) stay blank.
    ``scale`` is the colour scale's stops, low to high. A grid of more than ``MAX_CELLS``
    cells is drawn as one image instead (``heatmap_image``): Streamlit's Vega evaluates every
    cell's encoding in an interpreter, 2.5 s for the 65,536 cells of a 256-combination
    transfer matrix here.
    """
    if grid.size > MAX_CELLS:
        return heatmap_image(grid, value=value, x_title=x_title, y_title=y_title, height=height, scale=scale)
    x_name, y_name = str(grid.columns.name or "x"), str(grid.index.name or "y")
    rows = [
        {"x": str(col), "y": str(row), "value": grid.iat[i, j]}
        for i, row in enumerate(grid.index)
        for j, col in enumerate(grid.columns)
    ]
    rows = [r for r in records(rows) if r["value"] is not None]
    finite = [r["value"] for r in rows]
    middle = (min(finite) + max(finite)) / 2 if finite else 0.0
    axis = {"labelLimit": 220} if tick_labels else {"labels": False, "ticks": False}
    columns, index = [str(c) for c in grid.columns], [str(i) for i in grid.index]
    # the domain keeps a row or column without any value, blank, where a sort alone would drop it
    x = {
        "field": "x",
        "type": "nominal",
        "sort": columns,
        "scale": {"domain": columns},
        "title": x_title,
        "axis": {**axis, "labelAngle": -40},
    }
    y = {"field": "y", "type": "nominal", "sort": index, "scale": {"domain": index}, "title": y_title, "axis": axis}
    tooltip = [
        {"field": "y", "type": "nominal", "title": y_name},
        {"field": "x", "type": "nominal", "title": x_name},
        {"field": "value", "type": "quantitative", "title": value, "format": ".4g"},
    ]
    color = {"field": "value", "type": "quantitative", "title": value, "scale": {"range": list(scale)} if scale else {}}
    layers = [
        {
            "mark": {"type": "rect"},
            "encoding": {"x": x, "y": y, "color": color, "tooltip": tooltip},
        }
    ]
    if numbers:
        layers.append(
            {
                "mark": {"type": "text", "fontSize": 11},
                "encoding": {
                    "x": x,
                    "y": y,
                    "text": {"field": "value", "type": "quantitative", "format": ".4g"},
                    "color": {"condition": {"test": f"datum.value < {middle!r}", "value": "white"}, "value": "black"},
                    "tooltip": tooltip,
                },
            }
        )
    return layer(*layers, height=height, data={"values": rows})


def heatmap_image(
    grid: pd.DataFrame, *, value: str, x_title: str, y_title: str, height: int, scale: Sequence[str]
) -> dict:
    """``grid`` as one square PNG, a pixel per cell scaled up unsmoothed, with its colour legend: no labels, no hover.

    NaN cells are transparent. The legend comes from two invisible points at the grid's
    least and greatest values, so it reads as ``heatmap``'s does.
    """
    from PIL import Image

    values = grid.to_numpy(dtype=float)
    finite = values[np.isfinite(values)]
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    span = (high - low) or 1.0
    stops = np.array([[int(c[i : i + 2], 16) for i in (1, 3, 5)] for c in sample_colors(scale, np.linspace(0, 1, 256))])
    shade = np.clip(np.nan_to_num((values - low) / span * 255, nan=0), 0, 255).astype(int)
    pixels = np.dstack([stops[shade], np.where(np.isfinite(values), 255, 0)]).astype(np.uint8)
    buffer = io.BytesIO()
    Image.fromarray(pixels, "RGBA").save(buffer, format="PNG")
    url = "data:image/png;base64," + base64.b64encode(buffer.getvalue()).decode()
    side = min(height, 560)  # room for the legend beside it in a page's width
    hidden = {"labels": False, "ticks": False, "grid": False, "domain": False}
    return {
        "$schema": SCHEMA,
        "width": side,
        "height": side,
        "autosize": {"type": "pad"},  # the image keeps its side; axes and legend go around it
        "layer": [
            {
                "data": {"values": [{"x": 0, "y": 0, "url": url}]},
                "mark": {
                    "type": "image",
                    "width": {"expr": "width"},  # the view's, whatever width the page gives it
                    "height": {"expr": "height"},
                    "align": "left",
                    "baseline": "top",
                    "aspect": False,
                    "smooth": False,
                },
                "encoding": {
                    "x": {
                        "field": "x",
                        "type": "quantitative",
                        "scale": {"domain": [0, 1]},
                        "title": x_title,
                        "axis": hidden,
                    },
                    "y": {
                        "field": "y",
                        "type": "quantitative",
                        "scale": {"domain": [0, 1], "reverse": True},
                        "title": y_title,
                        "axis": hidden,
                    },
                    "url": {"field": "url", "type": "nominal"},
                },
            },
            {
                "data": {"values": [{"value": low}, {"value": high}]},
                "mark": {"type": "point", "opacity": 0},
                "encoding": {
                    "color": {
                        "field": "value",
                        "type": "quantitative",
                        "title": value,
                        "scale": {"range": list(scale)},
                    },
                },
            },
        ],
        "description": f"{value}: {len(grid.index)} × {len(grid.columns)} cells, drawn as one image",
    }
