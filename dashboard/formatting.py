"""Shared formatting: numbers, combinations, durations and counts as people read them.

One formatter per kind of value, used by every page, the tables and the exported report.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Mapping, Sequence

import pandas as pd

from engine.method.stats import format_figure

__all__ = [
    "COLORSCALE",
    "FORMATS",
    "MISSING",
    "PLASMA",
    "combination_label",
    "format_columns",
    "format_compact",
    "format_duration",
    "format_figure",
    "format_number",
    "plain",
    "sample_colors",
]

MISSING = "—"
"""What every table shows in a cell with no value yet (Streamlit's own default is "None")."""

COLORSCALE = (
    "#440154",
    "#482878",
    "#3e4989",
    "#31688e",
    "#26828e",
    "#1f9e89",
    "#35b779",
    "#6ece58",
    "#b5de2b",
    "#fde725",
)
"""The colour scale of every reward heatmap and of the graph's nodes: viridis, in ten even stops."""
PLASMA = ("#0d0887", "#46039f", "#7201a8", "#9c179e", "#bd3786", "#d8576b", "#ed7953", "#fb9f3a", "#fdca26", "#f0f921")
"""The grid curves' colour scale, by a combination's level: plasma, in ten even stops."""


def sample_colors(scale: Sequence[str], values: Sequence[float]) -> list[str]:
    """The colours at ``values`` (each in [0, 1], clipped) along ``scale``'s evenly spaced stops, as ``#rrggbb``.

    >>> sample_colors(("#000000", "#ff8000"), [0.0, 0.5, 1.0, 2.0])
    ['#000000', '#804000', '#ff8000', '#ff8000']
    """
    stops = [tuple(int(c.lstrip("#")[i : i + 2], 16) for i in (0, 2, 4)) for c in scale]
    out = []
    for value in values:
        x = min(max(float(value), 0.0), 1.0) * (len(stops) - 1)
        i = min(int(x), len(stops) - 2)
        a, b = stops[i], stops[i + 1]
        out.append("#" + "".join(f"{round(u + (x - i) * (v - u)):02x}" for u, v in zip(a, b, strict=True)))
    return out


def format_number(value: float) -> str:
    """A number as a person writes it: ``10`` for 10.0, ``1.3`` for 1.3, every digit that matters otherwise.

    >>> format_number(10.0), format_number(1.3), format_number(1234567.0), format_number(2.5e-7), format_number(3)
    ('10', '1.3', '1234567', '2.5e-07', '3')
    """
    if isinstance(value, int) and not isinstance(value, bool):
        return str(value)
    value = float(value)
    if value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value)


def combination_label(
    names: Sequence[str], combination: Mapping | Sequence[float], sep: str = ", ", escape: bool = True
) -> str:
    """``g=10, m=1.4``: a combination (mapping or tuple in parameter order), escaped for HTML unless ``escape`` is off.

    Charts take it escaped too: plotly draws a subset of HTML in its labels (``dashboard.plots.text``).

    >>> combination_label(["g", "m"], {"m": 1.4, "g": 10.0}), combination_label(["g"], (9.81,), sep="; ")
    ('g=10, m=1.4', 'g=9.81')
    >>> combination_label(["<b>"], (1,)), combination_label(["<b>"], (1,), escape=False)
    ('&lt;b&gt;=1', '<b>=1')
    """
    values = [combination[n] for n in names] if isinstance(combination, Mapping) else list(combination)
    quote = html.escape if escape else str
    return sep.join(f"{quote(str(n))}={quote(format_number(v))}" for n, v in zip(names, values, strict=True))


FORMATS = {
    "count": lambda v: f"{int(v):,}",
    "reward": lambda v: format_figure(v),
    "signed": lambda v: format_figure(v, signed=True),
    "percent": lambda v: format_figure(v, percent=True),
    "share": lambda v: format_figure(v, percent=True, signed=False),
    "weight": lambda v: format_figure(v),  # a difference of rewards, written as rewards are
}
"""How a column of numbers is written, by kind: every table of the dashboard and of the report uses these."""


def format_columns(frame: pd.DataFrame, kinds: Mapping[str, str]) -> pd.DataFrame:
    """A copy with each column of ``kinds`` written as text of its kind (``FORMATS``): ``−16.9 %``, ``+3.4``, ``2,048``.

    One format for every number a person reads (``engine.method.stats.format_figure``): a Unicode minus,
    a space before ``%``, and a blank where a number is undefined. Columns the frame lacks are skipped.
    """
    out = frame.copy()
    for column, kind in kinds.items():
        if column in out.columns:
            write = FORMATS[kind]
            out[column] = [write(v) if _defined(v) else "" for v in frame[column]]
    return out


def _defined(value: object) -> bool:
    try:
        return value is not None and math.isfinite(float(value))  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return False


def format_duration(seconds: float | None) -> str:
    """``45 s``, ``12 min``, ``3.5 h``, ``148 days``, ``9 years`` (as the engine's estimates write them); an em
    dash when unknown."""
    if seconds is None or not math.isfinite(seconds):
        return MISSING
    from engine.running.estimates import duration_text

    return duration_text(seconds)


def format_compact(n: int) -> str:
    """``950``, ``4.1k``, ``1.2M``: a count short enough for a metric."""
    for size, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(n) >= size:
            return f"{n / size:.1f}{suffix}"
    return str(n)


_MARKDOWN_SPECIAL = re.compile(r"([\\`*_{}\[\]()#+\-.!|<>~$:])")


def plain(text: object) -> str:
    """Text from a user (an experiment name, a value) made inert for Streamlit markdown: no links, no LaTeX."""
    return _MARKDOWN_SPECIAL.sub(r"\\\1", str(text))
