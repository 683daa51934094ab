"""What every page shares: the store handle, the experiment in view, and the view in the URL.

Every page keeps its view in the URL's query string (``?experiment=3&seed=1&smooth=0.6``)
so that a pasted link reopens exactly the same view in another browser. The experiment and
seed in view (``CARRIED``) also follow the user across pages: the sidebar's links carry no
query string, so a page whose URL lacks them takes the session's last ones, and writes them
back into its URL.
"""

from __future__ import annotations

import hashlib
import html
import math
import runpy
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import urlencode

import streamlit as st

from dashboard.formatting import MISSING, plain
from dashboard.plots import config, fitted
from dashboard.results_view import design_cost_table, design_cost_text
from engine.errors import CorruptRow, SpecError
from engine.method.comparison import DESIGN_COST_PARTS
from engine.reports.experiment import experiment_overview, experiment_report
from engine.running.lifecycle import shown_status
from engine.store import Store, default_store_dir

__all__ = [
    "CARRIED",
    "PICKER_KEY",
    "carried_query",
    "carry",
    "chart",
    "copy_link",
    "design_cost",
    "drawn",
    "escape",
    "get_store",
    "overview",
    "pick_experiment",
    "query_value",
    "report",
    "report_in_view",
    "require_router",
    "routed",
    "set_query",
    "spec_refused",
]

T = TypeVar("T")

APP = Path(__file__).resolve().parent.parent / "app.py"
_run = threading.local()  # each browser session's script runs in a thread of its own


@contextmanager
def routed() -> Iterator[None]:
    """Mark the page that ``app.py``'s router runs now (app.py wraps ``page.run()`` in this)."""
    _run.routed = True
    try:
        yield
    finally:
        _run.routed = False


def require_router() -> None:
    """Make sure this page runs inside the router; call it first thing in every page.

    Until ``st.navigation`` has run once in a server process, Streamlit treats a folder
    named ``pages/`` the legacy way and runs a deep link such as ``/graph?experiment=3``
    as that page file alone: no shared sidebar, no page config. Then this runs
    ``app.py`` instead, which routes to this very page, and stops the direct run.
    """
    if not getattr(_run, "routed", False):
        runpy.run_path(str(APP), run_name="__main__")
        st.stop()


@st.cache_resource
def _store(root: str) -> Store:
    return Store(root)


def get_store() -> Store:
    """The store named by ``CURRIGRAPH_STORE`` (default ``./runs``), one handle per process."""
    return _store(str(default_store_dir().resolve()))


# A report is shared, not copied: st.cache_data would unpickle a fresh copy on every call
# (a 256-combination report is 19 MB pickled, about 100 MB of objects, 0.3 s to unpickle).
# That is safe because nothing mutates a report: pages and dashboard.charts only read it.
@st.cache_resource(ttl=2, max_entries=4, show_spinner=False)
def _live_report(root: str, experiment_id: int, updated: float) -> dict:
    return experiment_report(_store(root), experiment_id)


@st.cache_resource(ttl=600, max_entries=4, show_spinner=False)
def _done_report(root: str, experiment_id: int, updated: float) -> dict:
    return experiment_report(_store(root), experiment_id)


def report(experiment_id: int) -> dict:
    """``engine.reports.experiment.experiment_report`` of an experiment, cached until it changes; never mutate it.

    While a worker writes, trainings and evaluations arrive without touching the
    experiment's ``updated`` time, so the report of an experiment that is not done is read
    again after 2 s (a failed or cancelled one too: its worker's last tasks may still land).
    A done one changes only through its status (which bumps ``updated``), or by evaluations
    another experiment adds to trainings they share, so it is kept 10 minutes.
    """
    store = get_store()
    exp = store.experiment(experiment_id)
    cached = _done_report if exp["status"] == "done" else _live_report
    return cached(str(store.root.resolve()), experiment_id, exp["updated"])


@st.cache_resource(ttl=600, max_entries=64, show_spinner=False)
def _drawn(
    root: str, experiment_id: int, updated: float, name: str, args: tuple, kwargs: tuple, _build: Callable[..., Any]
) -> Any:
    return _build(_done_report(root, experiment_id, updated), *args, **dict(kwargs))


def drawn(build: Callable[..., T], experiment_id: int, *args: Any, **kwargs: Any) -> T:
    """``build(report(experiment_id), *args, **kwargs)``: a figure, table or graph of the report; never mutate it.

    For a done experiment it is drawn once and shared until the experiment changes (the
    arguments must be hashable values), so a page load that asks again costs nothing: at 256
    combinations the Report page's graph took 0.2 s and its curves 0.1 s on every load. One
    that is still running is drawn afresh each time, as its report is.
    """
    store = get_store()
    exp = store.experiment(experiment_id)
    if exp["status"] != "done":
        return build(report(experiment_id), *args, **kwargs)
    name = f"{build.__module__}.{build.__qualname__}"
    key = tuple(sorted(kwargs.items()))
    return _drawn(str(store.root.resolve()), experiment_id, exp["updated"], name, args, key, build)


@st.cache_resource(ttl=600, max_entries=32, show_spinner=False)
def _overview(root: str, experiment_id: int, updated: float) -> dict:
    return experiment_overview(_store(root), experiment_id)


def overview(experiment_id: int) -> dict:
    """``experiment_overview`` (``engine.reports.experiment``) of an experiment, cached until it changes."""
    store = get_store()
    exp = store.experiment(experiment_id)
    return _overview(str(store.root.resolve()), experiment_id, exp["updated"])


PICKER_KEY = "experiment_pick"
"""The experiment picker's key prefix (its full key ends in a digest of its labels)."""
CARRIED = ("experiment", "seed")
"""The view settings that carry over every page change, the sidebar's included."""


def _carried(name: str) -> str | None:
    return st.session_state.get(f"view.{name}") if name in CARRIED else None


def carried_query() -> dict[str, str]:
    """The ``CARRIED`` settings of this session's view, for links to other pages."""
    return {name: value for name in CARRIED if (value := _carried(name)) is not None}


def query_value(name: str, default: T, cast: Callable[[str], T] | None = None) -> T:
    """A view setting from the URL (or, for ``CARRIED`` ones, the page before), or ``default``.

    A malformed one (not of its type, or a number that is not finite) is ignored with a note on
    the page, and taken out of the URL, so no URL can make a page raise.
    """
    raw = st.query_params.get(name)
    if raw is None:
        raw = _carried(name)
    if raw is None:
        return default
    try:
        value = (cast or type(default))(raw)  # type: ignore[call-arg]
    except (TypeError, ValueError, OverflowError):
        value = None
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        st.caption(f"Ignored ?{name}={plain(str(raw)[:40])}: not a value this page can show.")
        del st.query_params[name]
        return default
    return value


def carry(**values: Any) -> None:
    """Make ``values`` of ``CARRIED`` settings the view the next page opens with, leaving this page's URL alone
    (Setup, after Launch: the sidebar then opens the new experiment)."""
    for name, value in values.items():
        if name not in CARRIED:
            raise ValueError(f"{name!r} is not carried across pages; carried: {', '.join(CARRIED)}")
        st.session_state[f"view.{name}"] = None if value is None else str(value)


def set_query(**values: Any) -> None:
    """Write view settings into the URL (None removes a setting); unchanged ones are left alone."""
    for name, value in values.items():
        if name in CARRIED:
            st.session_state[f"view.{name}"] = None if value is None else str(value)
        if value is None:
            if name in st.query_params:
                del st.query_params[name]
        elif st.query_params.get(name) != str(value):
            st.query_params[name] = str(value)


def pick_experiment(label: str = "Experiment") -> int | None:
    """A select box of the store's experiments, kept in ``?experiment=<id>``; the chosen id."""
    experiments = get_store().experiments()
    if not experiments:
        st.info("No experiments yet: set one up on the Setup page, or run `python -m engine run SPEC.yaml`.")
        return None
    ids = [e["id"] for e in experiments]
    names = {e["id"]: f"#{e['id']} {e['name']} [{shown_status(e)}]" for e in experiments}
    raw = st.query_params.get("experiment")
    if raw is not None and not raw.strip().isdigit():
        st.warning(f"?experiment={plain(raw[:40])} is not an experiment id (a whole number); showing the newest.")
        del st.query_params["experiment"]
        wanted = ids[0]
    else:
        wanted = query_value("experiment", ids[0], int)
    if wanted not in ids:
        if raw is None:  # the page before showed one that is gone since
            wanted = ids[0]
        else:
            st.warning(f"Experiment {wanted} is not in this store; showing the newest.")
            wanted = ids[0]
    # the key carries a digest of the labels: a widget that keeps its key keeps showing its old label in the
    # browser, so "#3 … [running]" would stay after the run ends; a new key draws the new one
    digest = hashlib.sha1("\n".join(names[i] for i in ids).encode()).hexdigest()[:8]
    chosen = st.selectbox(
        label, ids, index=ids.index(wanted), format_func=names.__getitem__, key=f"{PICKER_KEY}.{digest}"
    )
    set_query(experiment=chosen)
    return chosen


def report_in_view() -> tuple[int, dict]:
    """The experiment picked in ``?experiment=`` and its report; stops the page when the store is empty."""
    experiment_id = pick_experiment()
    if experiment_id is None:
        st.stop()
    try:
        return experiment_id, report(experiment_id)
    except CorruptRow as err:  # one damaged experiment: a line for it, and the others keep being served
        st.error(f"Experiment {experiment_id} cannot be shown: {err}", icon=":material/error:")
        st.stop()
        raise  # st.stop raises; this keeps type checkers sure the function returns only a report
    except SpecError as err:  # e.g. a custom environment whose module this server cannot import
        spec_refused(err)
        st.stop()
        raise


def spec_refused(err: SpecError) -> None:
    """Say that an experiment's stored spec no longer parses here, and why, as its issues (no stack, no paths)."""
    st.error(f"This experiment's stored spec no longer parses ({len(err.issues)} problems):", icon=":material/error:")
    st.code(str(err), language=None, wrap_lines=True)


COPY_JS = """
// Runs in the app page: the button copies the page's own URL (the view lives in its query string)
// to the clipboard. Where the browser refuses (an http:// address other than localhost is not a
// secure context), it says so, and the "Show link" popover beside it has the link to select.
export default function ({ parentElement }) {
  const button = parentElement.querySelector("button");
  const note = parentElement.querySelector(".note");
  button.onclick = async () => {
    const url = window.location.href;
    try {
      await navigator.clipboard.writeText(url);
      note.textContent = "Copied";
    } catch (err) {
      note.textContent = "This browser did not allow copying: open Show link and copy it from there";
    }
    button.dataset.copied = url;
  };
}
"""
"""The Copy link button's script."""
COPY_HTML = '<button type="button" class="copy">Copy link</button><span class="note" role="status"></span>'
COPY_CSS = """
.copy { font: inherit; font-size: 14px; padding: 6px 14px; border: 1px solid rgba(49, 51, 63, 0.2);
  border-radius: 8px; background: white; color: rgb(49, 51, 63); cursor: pointer; }
.copy:hover { border-color: #d62728; color: #d62728; }
.note { margin-left: 10px; font-size: 13px; color: rgb(85, 88, 103); }
"""


@st.cache_resource
def _copy_button() -> Callable[..., Any]:
    return st.components.v2.component("currigraph_copy_link", html=COPY_HTML, css=COPY_CSS, js=COPY_JS)


def copy_link() -> None:
    """A "Copy link" button that copies this view's shareable link to the clipboard, and the link itself beside it.

    The link sits in a popover because the browser draws a popover's content only when it
    opens: ``st.code`` loads a 1.5 MB syntax highlighter, about 0.2 s of every page's load.
    """
    query = urlencode(st.query_params.to_dict())
    base = (st.context.url or "").split("?")[0]
    button, fallback = st.columns([1, 5], vertical_alignment="center")
    with button:
        _copy_button()(key="copy_link")
    with fallback.popover("Show link", icon=":material/link:", help="The link that reopens exactly this view"):
        st.code(f"{base}?{query}" if query else base, language=None)


def escape(text: object) -> str:
    """Text made safe to draw into HTML or an iframe."""
    return html.escape(str(text), quote=True)


def chart(figure: dict, key: str, where: Any = None, name: str | None = None) -> None:
    """Draw a plotly ``figure`` (the ``dashboard.*_view`` builders') in ``where`` (default: the page).

    ``key`` is the chart's element key, and goes in the figure's ``layout.meta`` too: the
    tests and benchmarks find a chart by it. The camera button saves a PNG named ``name``
    (default ``currigraph-<key>``). A figure of a fixed width keeps it; any other fills the page.
    Streamlit's chart theme is off: every chart wears the house template (``dashboard.plots``).
    """
    fixed = isinstance(figure.get("layout", {}).get("width"), int)
    sized = fitted(figure)  # margins that already fit its labels: plotly draws it once, not twice
    drawn_figure = {**sized, "layout": {**sized["layout"], "meta": {"key": key}}}
    (where or st).plotly_chart(
        drawn_figure,
        key=key,
        theme=None,
        width="content" if fixed else "stretch",
        config=config(name or f"currigraph-{key}"),
    )


def design_cost(report: Any, key: str) -> None:
    """The design cost under its heading: the sentence that sums it, and its parts by seed where there are some
    (Report's Results and Runs both draw it; ``key`` is the table's element key)."""
    st.markdown("#### Design cost")
    st.caption(design_cost_text(report))
    parts = design_cost_table(report)
    if not parts.empty:
        st.dataframe(
            parts,
            key=key,
            column_config={c: st.column_config.NumberColumn(format="localized") for c in DESIGN_COST_PARTS.values()},
            placeholder=MISSING,
        )
