"""Plotly figures: the theme, the run kinds' colours, the pieces every chart builder shares, and HTML offline.

Every chart of the dashboard and of the offline report is a plotly figure, kept as a plain
dict (``{"data": [...], "layout": {...}}``) so that a builder costs no validation of its own,
a figure can be cached and shared, and tests read it back as JSON. Pages draw them with
``dashboard.common.chart`` (``st.plotly_chart``); the exported report with ``figures_html``,
which inlines plotly.js once.

One template (``TEMPLATE``) and one colour per run kind (``RUN_STYLE``) on every page: the
curriculum is red wherever it is drawn, vanilla at the same t blue, vanilla charged the design
cost grey, domain randomization green.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "LABELLED",
    "RUN_STYLE",
    "TEMPLATE",
    "config",
    "fade",
    "figure",
    "figures_html",
    "fitted",
    "heatmap",
    "plain",
    "plain_list",
    "shade",
    "text",
]

RUN_STYLE = {
    "curriculum": {"label": "curriculum run", "color": "#d62728", "dash": "solid"},
    "vanilla": {"label": "vanilla run (same t)", "color": "#1f77b4", "dash": "dash"},
    "vanilla_design_cost": {"label": "vanilla run (t + design cost)", "color": "#7f7f7f", "dash": "dashdot"},
    "domain_randomization": {"label": "domain randomization", "color": "#2ca02c", "dash": "dot"},
}
"""Each kind of run, by its key in a seed's report entry: its name, colour and line style on every chart."""

_AXIS = {
    "gridcolor": "#ececec",
    "linecolor": "#bbb",
    "zerolinecolor": "#d0d0d0",
    "automargin": True,
    "ticks": "outside",
    "tickcolor": "#bbb",
}
"""Every axis of every chart: light grid, outside ticks, room made for its labels."""

TEMPLATE = {
    "layout": {
        "font": {"family": "system-ui, -apple-system, 'Segoe UI', sans-serif", "size": 13, "color": "#262730"},
        "paper_bgcolor": "white",
        "plot_bgcolor": "white",
        "colorway": ["#d62728", "#1f77b4", "#7f7f7f", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#17becf"],
        "hoverlabel": {"font": {"size": 12}, "namelength": -1},
        "hovermode": "closest",
        "legend": {"font": {"size": 12}},
        "margin": {"l": 10, "r": 10, "t": 40, "b": 10},
        "xaxis": _AXIS,
        "yaxis": _AXIS,
    }
}
"""The one template of every chart (Streamlit's own chart theme is off, so the page and the report look alike)."""

LABELLED = 60
"""A heatmap labels every row and column up to this many; past it plotly picks which ticks to label."""


def text(value: object) -> str:
    """User text (a name, a combination) made safe for plotly, which draws a subset of HTML in every label.

    ``<``, ``>`` and ``&`` become entities, and ``%`` one too, so that no name can read as a
    ``%{...}`` of a hover template.

    >>> text("<b>50%</b> & more")
    '&lt;b&gt;50&#37;&lt;/b&gt; &amp; more'
    """
    return html.escape(str(value), quote=False).replace("%", "&#37;")


def plain(value: Any) -> Any:
    """A number as JSON holds it: numpy numbers made Python ones, NaN and infinities ``None`` (a gap)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        value = float(value)
        return value if math.isfinite(value) else None
    if value is pd.NA or value is pd.NaT:
        return None
    return value


def plain_list(values: Iterable[Any]) -> list:
    """``plain`` of each value: a column of a trace."""
    return [plain(v) for v in values]


def fade(color: str, opacity: float) -> str:
    """``#rrggbb`` as ``rgba(r,g,b,opacity)``: a band's fill in its line's colour.

    >>> fade("#d62728", 0.2)
    'rgba(214,39,40,0.2)'
    """
    r, g, b = (int(color[i : i + 2], 16) for i in (1, 3, 5))
    return f"rgba({r},{g},{b},{opacity:g})"


def shade(x: Sequence[float], upper: Sequence[float], lower: Sequence[float], color: str, **common: Any) -> list[dict]:
    """A shaded band between ``upper`` and ``lower`` in ``color`` (faded): two edge-less line traces, the second
    filled to the first, out of the legend and the hover. ``common`` goes on both (a legend group, the axes)."""
    edge = {"type": "scatter", "mode": "lines", "x": plain_list(x), "line": {"width": 0}, "hoverinfo": "skip"}
    edge |= {"showlegend": False, **common}
    return [
        {**edge, "y": plain_list(upper)},
        {**edge, "y": plain_list(lower), "fill": "tonexty", "fillcolor": fade(color, 0.18)},
    ]


def figure(data: Sequence[Mapping], height: int, **layout: Any) -> dict:
    """A figure of ``data`` traces in the house template, ``height`` pixels tall, filling its container's width."""
    return {"data": list(data), "layout": {"template": TEMPLATE, "height": height, **layout}}


EM = 0.62
"""A character's width in em, a little over system-ui's average for digits and lower case, so a margin rather
fits than falls short."""
LEGEND_WIDTH = 760
"""The width, in pixels, that a horizontal legend is reckoned to wrap at: a plot on a laptop beside the sidebar."""
SIDE_GAP = 30
"""Pixels between the plot and a colour bar or legend right of it: plotly puts them 2 % of the plot's width
away, reckoned here for a plot 1,500 pixels wide."""


def _font_size(layout: Mapping) -> float:
    """The figure's font size: its own, else the template's."""
    return (layout.get("font") or {}).get("size", TEMPLATE["layout"]["font"]["size"])


def _lines(value: Any) -> list[str]:
    return html.unescape(str(value)).split("<br>")


def _text_width(values: Iterable[Any], size: float) -> float:
    """The widest of ``values`` written in a ``size``-pixel font (a label's ``<br>`` starts a new line)."""
    return max((len(line) * size * EM for v in values for line in _lines(v)), default=0.0)


def _tick_chars(low: float, high: float) -> int:
    """How many characters plotly's tick labels of a numeric axis spanning [low, high] take at most.

    Plotly writes up to 4 digits in full and shortens past them (12k, 1.5M); a span under 10
    takes decimals.

    >>> _tick_chars(-1300.0, -200.0), _tick_chars(0.0, 250_000.0), _tick_chars(0.0, 1.0)
    (5, 4, 3)
    """
    widest = max(abs(low), abs(high))
    digits = 1 if widest < 1 else min(int(math.log10(widest)) + 1, 4)
    decimals = 2 if high - low < 10 else 0
    return digits + decimals + (1 if low < 0 else 0)


def _axis_values(fig: Mapping, name: str) -> list:
    """Every value the traces put on axis ``name`` (``xaxis``, ``yaxis2``…)."""
    letter, suffix = name[0], name[5:]
    values: list = []
    for trace in fig.get("data", []):
        if trace.get(f"{letter}axis", letter) == letter + suffix and trace.get(letter) is not None:
            values.extend(list(trace[letter]))
    return values


def _tick_room(fig: Mapping, name: str, axis: Mapping, font: float) -> tuple[float, bool]:
    """(the widest tick label of axis ``name`` in pixels, whether it is categorical)."""
    size = (axis.get("tickfont") or {}).get("size", font)
    labels = axis.get("ticktext") or axis.get("tickvals") or axis.get("categoryarray")
    values = _axis_values(fig, name)
    categorical = axis.get("type") == "category" or any(isinstance(v, str) for v in values)
    if categorical:
        return _text_width(labels if labels is not None else {str(v) for v in values}, size) + 6, True
    numbers = [float(v) for v in values if isinstance(v, (int, float, np.number)) and math.isfinite(v)]
    span = axis.get("range") or ([min(numbers), max(numbers)] if numbers else [0.0, 1.0])
    chars = _tick_chars(float(min(span)), float(max(span))) + (1 if "%" in str(axis.get("tickformat", "")) else 0)
    return chars * size * EM + 4, False


def _legend_room(fig: Mapping, font: float) -> tuple[float, float]:
    """(the legend's height, if it lies below the plot; its width, if it lies right of it), in pixels."""
    layout = fig.get("layout", {})
    legend = layout.get("legend") or {}
    names = [t.get("name", "") for t in fig.get("data", []) if t.get("showlegend", True) and t.get("name")]
    if layout.get("showlegend") is False or len(names) < (1 if any("showlegend" in t for t in fig["data"]) else 2):
        return 0.0, 0.0
    size = (legend.get("font") or {}).get("size", 12)
    title = (legend.get("title") or {}).get("text")
    if legend.get("orientation") == "h":
        rows, used = 1, 0.0
        for width in (40 + _text_width([n], size) for n in names):
            if used and used + width > LEGEND_WIDTH:
                rows, used = rows + 1, 0.0
            used += width
        tall = rows * (size + 11) + 24 + (size + 12 if title else 0)
        return (tall if legend.get("y", 1) < 0 else 0.0), 0.0
    return 0.0, SIDE_GAP + 50 + max(_text_width(names, size), _text_width([title or ""], size))


def _anchored_at(layout: Mapping, name: str, other: str) -> bool:
    """Whether axis ``name`` sits at the plot's outer edge: its partner axis (``other`` kind) starts at 0."""
    partner = layout.get(name, {}).get("anchor", other[0])
    partner_axis = layout.get(f"{other}axis{partner[1:]}", {}) if partner != "free" else {}
    return (partner_axis.get("domain") or [0, 1])[0] == 0


def room(fig: Mapping) -> dict[str, int]:
    """The margins, in pixels, that ``fig``'s tick labels, axis titles, legend and colour bar need.

    Every axis has ``automargin`` (the template's): plotly measures its labels and, when a
    margin is short, grows it and draws the whole chart a second time, which doubles a chart's
    cost to mount. A figure given margins of this size is drawn once. The estimate is a little
    generous; where it falls short, automargin still makes the room.
    """
    layout = fig.get("layout", {})
    font = _font_size(layout)
    left = bottom = right = 0.0
    for name, axis in layout.items():
        if not name.startswith(("xaxis", "yaxis")) or not isinstance(axis, Mapping) or axis.get("visible") is False:
            continue
        width, categorical = _tick_room(fig, name, axis, font)
        size = (axis.get("tickfont") or {}).get("size", font)
        titled = bool((axis.get("title") or {}).get("text"))
        title = (axis.get("title", {}).get("font") or {}).get("size", font) * 1.3 + 12 if titled else 0.0
        if name.startswith("y") and axis.get("side") != "right" and _anchored_at(layout, name, "x"):
            left = max(left, width + 10 + title)
        elif name.startswith("x") and axis.get("side") != "top" and _anchored_at(layout, name, "y"):
            if not categorical and (axis.get("domain") or [0, 1])[1] > 0.99:  # the last tick label's right half
                right = max(right, width / 2 + 4)
            angle = math.radians(abs(axis.get("tickangle", 0) or 0))
            tall = width * math.sin(angle) + size * 1.3 * math.cos(angle) if categorical else size * 1.3
            bottom = max(bottom, tall + 10 + title)
    for trace in fig.get("data", []):
        if trace.get("type") == "heatmap" and trace.get("showscale", True):
            z = np.asarray(trace.get("z", []), dtype=float)
            finite = z[np.isfinite(z)] if z.size else z
            span = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
            bar = trace.get("colorbar") or {}
            ticks = _tick_chars(*span) * font * EM
            right = max(right, SIDE_GAP + bar.get("thickness", 30) + 25 + ticks + font * 1.5 + 10)
    # a legend below the plot hangs from the plot's bottom edge, ``legend.y`` plot heights under it
    below, beside = _legend_room(fig, font)
    drop = abs(min((layout.get("legend") or {}).get("y", 0), 0))
    top = (layout.get("margin") or {}).get("t", TEMPLATE["layout"]["margin"]["t"])
    plot = (layout.get("height", 450) - top - below) / (1 + drop)  # 450: plotly's height when none is given
    return {
        "l": math.ceil(left),
        "r": math.ceil(max(right, beside)),
        "b": math.ceil(max(bottom, drop * plot + below + 4) if below else bottom),
    }


def fitted(fig: Mapping) -> dict:
    """``fig`` with each margin at least what ``room`` says its labels need: plotly draws it once, not twice.

    A legend below the plot gets its own room: the figure grows by the legend's height, so the
    plot keeps the height its builder gave it however many rows the legend wraps to.
    """
    layout = dict(fig.get("layout", {}))
    font = _font_size(layout)
    below, _ = _legend_room(fig, font)
    if below and isinstance(layout.get("height"), (int, float)):
        layout["height"] = int(layout["height"] + below)
    sized = {**fig, "layout": layout}
    given = {**TEMPLATE["layout"]["margin"], **(layout.get("margin") or {})}
    need = room(sized)
    margin = {side: max(given.get(side, 0), need.get(side, 0)) for side in ("l", "r", "t", "b")}
    return {**sized, "layout": {**layout, "margin": margin}}


def config(name: str) -> dict:
    """The plotly config of a chart: no plotly logo, no "Share chart..." (plotly.js offers to upload the chart to
    a cloud by default), and the camera saves a PNG named ``name``.png at twice the size."""
    return {
        "displaylogo": False,
        "showSendToCloud": False,
        "toImageButtonOptions": {"format": "png", "filename": name, "scale": 2},
        "modeBarButtonsToRemove": ["lasso2d", "select2d"],
    }


WRITTEN_CELLS = 400
"""The most cells a heatmap writes its numbers in; a larger one is read by hovering."""


def heatmap(
    grid: pd.DataFrame,
    *,
    value: str,
    x_title: str,
    y_title: str,
    numbers: bool = True,
    height: int = 420,
    scale: Sequence[str] = (),
) -> dict:
    """``grid`` (rows down, columns across, both in their order) as one ``go.Heatmap`` trace; hover reads a cell.

    The first row is at the top. ``value`` names the colour bar and the hover; ``numbers`` writes
    each cell's value in it (4 significant digits) while the grid has at most ``LABELLED`` columns
    and rows. Every row and column is labelled up to ``LABELLED`` of them. Empty cells (NaN) stay blank.
    ``scale`` is the colour scale's stops, low to high. ``z`` is a numpy array (NaN a gap): plotly
    validates and sends it as one typed array, where a 256 × 256 list of lists cost 0.4 s a page run.
    A grid too large for its numbers to be written (over ``WRITTEN_CELLS`` cells) travels as float32:
    its hover reads 4 significant digits, float32 holds 7, and a 256 × 256 matrix weighs half as much.
    """
    x_name, y_name = str(grid.columns.name or "x"), str(grid.index.name or "y")
    columns, index = [str(c) for c in grid.columns], [str(i) for i in grid.index]
    # numpy: plotly sends it as one typed array (a list of 65,536 took 0.4 s); float32 once no number is written
    z = grid.to_numpy(dtype=np.float32 if grid.size > WRITTEN_CELLS else float)
    trace: dict[str, Any] = {
        "type": "heatmap",
        "x": columns,
        "y": index,
        "z": z,
        "hoverongaps": False,
        "colorbar": {"title": {"text": value, "side": "right"}, "thickness": 14},
        "hovertemplate": f"{y_name}: %{{y}}<br>{x_name}: %{{x}}<br>{value}: %{{z:.4g}}<extra></extra>",
    }
    if scale:
        trace["colorscale"] = [[i / (len(scale) - 1), c] for i, c in enumerate(scale)]
    small = len(columns) <= LABELLED and len(index) <= LABELLED
    if numbers and small and grid.size <= WRITTEN_CELLS:
        trace["texttemplate"] = "%{z:.4g}"
        trace["textfont"] = {"size": 11}
    x_axis = {"title": {"text": x_title}, "type": "category", "tickangle": -40, "showgrid": False}
    y_axis = {"title": {"text": y_title}, "type": "category", "autorange": "reversed", "showgrid": False}
    if small:  # every label, not plotly's pick
        x_axis |= {"tickmode": "array", "tickvals": columns}
        y_axis |= {"tickmode": "array", "tickvals": index}
    return figure([trace], height, xaxis=x_axis, yaxis=y_axis)


def figures_html(figures: Sequence[tuple[Mapping, str]], prefix: str = "chart") -> list[str]:
    """Each (figure, file name) as an HTML fragment that draws it offline; the first carries plotly.js inline.

    The figure is JSON with every ``<`` written ``\\u003c``, so no label can close the script.
    """
    from plotly.offline import get_plotlyjs  # plotly's own bundle: 4.8 MB, read once per report
    from plotly.utils import PlotlyJSONEncoder  # numpy arrays as lists, NaN as null

    out = []
    for i, (fig, name) in enumerate(figures):
        lead = "<script>" + get_plotlyjs().replace("</script", "<\\/script") + "</script>" if i == 0 else ""
        data = json.dumps(fig.get("data", []), cls=PlotlyJSONEncoder).replace("<", "\\u003c")
        layout = {k: v for k, v in fitted(fig).get("layout", {}).items() if k != "width"}  # the page's width
        layout = json.dumps(layout, allow_nan=False).replace("<", "\\u003c")
        settings = json.dumps({**config(name), "responsive": True})
        element = f"{prefix}-{i}"
        out.append(
            f'{lead}<div id="{element}" class="chart"></div>'
            f'<script>Plotly.newPlot("{element}", {data}, {layout}, {settings});</script>'
        )
    return out
