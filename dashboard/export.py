"""Behind the Report page: the standalone offline HTML report and the tables of the CSV and JSON downloads."""

from __future__ import annotations

import html
from collections.abc import Mapping
from typing import Any

import pandas as pd
import yaml

from dashboard.curves_view import curves_figure, eval_spread_figure
from dashboard.formatting import combination_label, format_columns
from dashboard.graph_view import (
    GraphView,
    edge_table,
    external_resources,
    graph_height,
    graph_html,
    path_counts,
    phases_table,
    transfer_matrix,
    transfer_matrix_figure,
)
from dashboard.ordering_view import (
    effect_sizes,
    effect_sizes_figure,
    marginal_means_figure,
    marginal_means_table,
    reward_grid,
    reward_heatmap,
)
from dashboard.plots import figures_html
from dashboard.report_data import (
    all_combinations,
    parameter_names,
    seeds,
)
from dashboard.results_view import (
    PER_SEED_FORMATS,
    comparison_table,
    design_cost_text,
    has_comparison,
    headline,
    how_to_read,
    per_seed_table,
    plan_text,
)
from engine.store import Store

__all__ = [
    "CLIP_BUDGET",
    "load_snippet",
    "model_choices",
    "model_file",
    "report_html",
    "report_tables",
    "table_csv",
    "table_json",
    "tables_zip",
    "tensorboard_zip",
]


def report_tables(report: Mapping) -> dict[str, pd.DataFrame]:
    """Every table of the report by file stem: what the CSV and JSON downloads hold."""
    names = parameter_names(report)
    rewards = [
        {"seed": e["seed"], **r["combination"], "training reward": r["reward"]}
        for e in report["seeds"]
        for r in e["train_rewards"]
    ]
    evaluations = [
        {
            "seed": e["seed"],
            **{f"trained_on.{n}": ev["trained_on"][n] for n in names},
            **{f"evaluated_on.{n}": ev["evaluated_on"][n] for n in names},
            "reward": ev["reward"],
        }
        for e in report["seeds"]
        for ev in e["evaluations"]
    ]
    edges = [edge_table(report, s).assign(seed=s) for s in seeds(report)]
    phases = [phases_table(report, s).assign(seed=s) for s in seeds(report)]
    return {
        "results": per_seed_table(report).reset_index(),
        **({"comparison": comparison_table(report).reset_index()} if has_comparison(report) else {}),
        "marginal_means": marginal_means_table(report),
        "effect_sizes": effect_sizes(report),
        "training_rewards": pd.DataFrame(rewards, columns=["seed", *names, "training reward"]),
        "evaluations": pd.DataFrame(evaluations),
        "edges": pd.concat(edges, ignore_index=True) if edges else pd.DataFrame(),
        "phases": pd.concat(phases, ignore_index=True) if phases else pd.DataFrame(),
        "paths": path_counts(report),
    }


def table_csv(table: pd.DataFrame) -> str:
    """A report table as the CSV download holds it: raw numbers, no index; a count as an integer."""
    return _counts_as_integers(table).to_csv(index=False)


def table_json(table: pd.DataFrame) -> str:
    """A report table as the JSON download holds it: a list of records; a count as an integer."""
    return _counts_as_integers(table).to_json(orient="records", indent=1)


def _counts_as_integers(table: pd.DataFrame) -> pd.DataFrame:
    """Float columns that hold only whole numbers (steps, t, counts: floats where a row lacks one) as integers,
    so that a t of 12,288 is written ``12288``, not ``12288.0``; a missing value stays empty."""
    out = table.copy()
    for column in out.columns:
        values = out[column]
        if pd.api.types.is_float_dtype(values) and values.notna().any():
            present = values.dropna()
            if ((present % 1) == 0).all() and (present.abs() < 2**53).all():
                out[column] = values.astype("Int64")
    return out


def tables_zip(tables: Mapping[str, pd.DataFrame], stem: str) -> bytes:
    """Every table of ``report_tables`` in one zip: each as ``<stem>-<name>.csv`` and ``.json``, as downloaded alone."""
    import io
    import zipfile

    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, table in tables.items():
            archive.writestr(f"{stem}-{name}.csv", table_csv(table))
            archive.writestr(f"{stem}-{name}.json", table_json(table))
    return buffer.getvalue()


def _table_html(frame: pd.DataFrame, index: bool = False) -> str:
    """A table as HTML in the report's style: one header row (the index's name, if any, heads its column)."""
    frame = frame.copy()
    if index:
        name = frame.index.name or ""
        frame = frame.reset_index().rename(columns={"index": name} if name == "" else {})
    frame.columns.name = None
    for column in frame.columns:  # pandas writes a missing value of a text or nullable column as <NA>: blank
        if not pd.api.types.is_float_dtype(frame[column]):
            frame[column] = frame[column].astype(object).where(frame[column].notna(), "")
    return frame.to_html(index=False, escape=True, na_rep="", float_format=lambda v: f"{v:.6g}", border=0)


_REPORT_CSS = """
body { font-family: system-ui, sans-serif; margin: 24px auto; max-width: 1200px; color: #222; padding: 0 16px; }
h1 { margin-bottom: 4px; } h2 { margin-top: 32px; border-bottom: 1px solid #ddd; padding-bottom: 4px; }
table.dataframe { border-collapse: collapse; font-size: 13px; margin: 8px 0 16px; font-variant-numeric: tabular-nums; }
.dataframe th, .dataframe td { padding: 4px 10px; border-bottom: 1px solid #eee; text-align: right; }
.dataframe th { background: #f4f5f7; border-bottom: 2px solid #ccc; font-weight: 600; }
.dataframe tbody tr:nth-child(even) { background: #fafafa; } .dataframe td:first-child { text-align: left; }
.table { overflow-x: auto; max-height: 520px; overflow-y: auto; }
pre { background: #f6f6f6; padding: 12px; overflow-x: auto; font-size: 12px; }
.muted { color: #666; } iframe { border: 1px solid #ddd; width: 100%; } .chart { width: 100%; }
"""


CLIP_BUDGET = 5_000_000
"""The most bytes of rollout clips the offline report embeds."""


def report_html(report: Mapping, seed: int | None = None, clips: Mapping[str, bytes] | None = None) -> str:
    """The whole experiment as one standalone HTML file that works offline.

    Spec, ordering (marginal means, effect sizes), the curriculum graph of ``seed`` (default
    the first) with its path and phases, the path counts over seeds, the curves and the
    results table, the edge table, the transfer matrix, the per-episode evaluation spread and the
    training-reward heatmap. The charts are plotly figures, plotly.js inlined once
    (``dashboard.plots.figures_html``); the pyvis graph, with vis-network inlined,
    sits in an ``iframe srcdoc``; no tag loads anything from the network. ``clips`` (label ->
    GIF bytes, the seed's rollout clips) are embedded as data URIs while they fit
    ``CLIP_BUDGET``; the report says which were left out.
    """
    seed = seeds(report)[0] if seed is None else seed
    names = parameter_names(report)
    pooled = report["spec"].get("mode") == "pooled"
    figures = [
        (marginal_means_figure(report), "marginal-means"),
        (effect_sizes_figure(report), "effect-sizes"),
        (curves_figure(report, 0.6, False, seed), f"curves-seed-{seed}"),
        (eval_spread_figure(report), "evaluation-spread"),
        (transfer_matrix_figure(transfer_matrix(report, None if pooled else seed)), f"transfer-matrix-seed-{seed}"),
    ]
    if len(names) >= 2:
        grid = reward_grid(report, names[0], names[1])
        figures.append((reward_heatmap(grid, "mean over seeds; other parameters averaged"), "training-rewards"))
    plots = figures_html(figures)
    name = html.escape(str(report["name"]))
    results = per_seed_table(report)
    comparison = ""
    if has_comparison(report):
        comparison = (
            "".join(f"<p><b>{html.escape(line)}</b></p>" for line in headline(report))
            + f"<p>{html.escape(design_cost_text(report))}</p><p>"
            f"{html.escape(plan_text(report))}.</p>"
            + _table_html(comparison_table(report), index=True)
            + f'<p class="muted">{html.escape(how_to_read(report))}</p>'
        )
    graph = graph_html(report, seed, GraphView(covering_only=len(all_combinations(report)) > 25))
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>Currigraph report: {name}</title><style>{_REPORT_CSS}</style></head><body>",
        f"<h1>{name}</h1>",
        f'<p class="muted">Experiment #{html.escape(str(report["id"]))} · status {html.escape(str(report["status"]))}'
        f" · environment {html.escape(str(report['spec'].get('environment')))}"
        f" · {len(all_combinations(report))} combinations"
        f" · seeds {html.escape(', '.join(map(str, seeds(report))))}</p>",
        "<h2>Results</h2>",
        comparison,
        "<h3>Every seed</h3>",
        _table_html(format_columns(results, PER_SEED_FORMATS), index=True),
        "<h2>Ordering</h2>",
        plots[0],
        _table_html(effect_sizes(report)),
        plots[1],
        *(
            [f"<h3>Training rewards over {html.escape(names[0])} and {html.escape(names[1])}</h3>", plots[5]]
            if len(plots) > 5
            else []
        ),
        f"<h2>Curriculum graph (seed {html.escape(str(seed))})</h2>",
        f'<iframe srcdoc="{html.escape(graph, quote=True)}" height="{graph_height(report, seed) + 40}"></iframe>',
        "<h3>Path as phases</h3>",
        _table_html(phases_table(report, seed)),
        "<h3>Edges</h3>",
        f'<div class="table">{_table_html(edge_table(report, seed))}</div>',
        "<h3>Transfer matrix Eval(M_a, b)</h3>",
        '<p class="muted">Rows: the model trained on a; columns: the combination b it is evaluated on; '
        "both easy → hard.</p>",
        plots[4],
        "<h3>Paths over seeds</h3>",
        _table_html(format_columns(path_counts(report), {"share": "share"})),
        f"<h2>Curves (phases of seed {html.escape(str(seed))}, smoothing 0.6)</h2>",
        plots[2],
        "<h3>Every evaluation episode on the target</h3>",
        plots[3],
        _clips_html(clips or {}, seed),
        "<h2>Spec</h2>",
        f"<pre>{html.escape(yaml.safe_dump(report['spec'], sort_keys=False))}</pre>",
        "</body></html>",
    ]
    doc = "\n".join(parts)
    found = external_resources(doc)
    if found:
        raise RuntimeError(f"the report HTML loads {found[0]!r}; it must work offline")
    return doc


def _clips_html(clips: Mapping[str, bytes], seed: int) -> str:
    if not clips:
        return ""
    import base64

    shown, left, used = [], [], 0
    for label, data in clips.items():
        if used + len(data) > CLIP_BUDGET:
            left.append(label)
            continue
        used += len(data)
        uri = "data:image/gif;base64," + base64.b64encode(data).decode()
        name = html.escape(label)
        shown.append(f'<figure><img src="{uri}" alt="{name}"><figcaption>{name}</figcaption></figure>')
    note = ""
    if left:
        note = '<p class="muted">Left out to keep the file small: ' + html.escape(", ".join(left)) + ".</p>"
    return f"<h2>What the agents do (seed {html.escape(str(seed))}, on the target)</h2>" + "".join(shown) + note


def model_choices(report: Mapping, store: Store) -> dict[str, tuple[str, Any]]:
    """Every stored model of the experiment, by label: ("run", its run) or ("grid", its training key).

    Runs made before runs kept their models have none, and are left out.
    """
    from dashboard.curves_view import RUN_LABELS
    from engine.spec import ExperimentSpec
    from engine.spec.keys import grid_keys

    spec = ExperimentSpec.parse(report["spec"])
    keys = grid_keys(spec, held=store.training_keys)
    stored = store.training_keys(keys.values())
    out: dict[str, tuple[str, Any]] = {}
    for entry in report["seeds"]:
        seed = entry["seed"]
        for kind, label in RUN_LABELS.items():
            run = entry.get(kind)
            if run and run.get("model"):
                out[f"seed {seed} · {label}"] = ("run", run)
        for (s, combo), key in keys.items():
            if s == seed and key in stored:
                out[f"seed {seed} · grid model of ({combination_label(spec.names, combo)})"] = ("grid", key)
    return out


def model_file(store: Store, choice: tuple[str, Any]) -> bytes:
    """The SB3 zip of a ``model_choices`` entry, checked against the SHA-256 the store keeps."""
    kind, what = choice
    return store.read_run_model(what) if kind == "run" else store.read_model(what)


def load_snippet(algorithm: str, file_name: str) -> str:
    """The two lines that load a downloaded model."""
    return f'from stable_baselines3 import {algorithm}\nmodel = {algorithm}.load("{file_name}", device="cpu")'


def tensorboard_zip(store: Store, experiment_id: int) -> bytes:
    """``engine export --tensorboard``'s event files of the experiment, zipped: unzip, then ``tensorboard --logdir``."""
    import io
    import tempfile
    import zipfile
    from pathlib import Path

    from engine.reports.event_files import write_event_files

    buffer = io.BytesIO()
    with tempfile.TemporaryDirectory() as folder, zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        root = Path(folder) / f"currigraph-{experiment_id}"
        write_event_files(store, experiment_id, root)
        for path in sorted(root.rglob("*")):
            if path.is_file():
                archive.write(path, path.relative_to(folder).as_posix())
    return buffer.getvalue()
