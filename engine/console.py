"""What the command line prints: progress bars, an experiment's summary, orderings, and strict JSON.

``engine.cli`` parses the commands and runs them; this module only writes to the terminal, with rich.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = [
    "ProgressBars",
    "dry_run",
    "iso",
    "json_default",
    "ordering_text",
    "pipe_console",
    "print_summary",
    "strict_json",
]


def pipe_console(**options: Any):
    """A rich console whose closed pipe ends the command as ``print``'s does (exit 141), not with rich's exit 1."""
    from rich.console import Console

    class _PipeConsole(Console):
        def on_broken_pipe(self) -> None:
            raise BrokenPipeError("the reader of this output went away")

    return _PipeConsole(**options)


class ProgressBars:
    """One rich progress bar per stage: jobs done, env steps and time left."""

    def __enter__(self) -> ProgressBars:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._progress = Progress(
            TextColumn("{task.description:<10}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[steps]}"),
            TextColumn("left"),
            TimeRemainingColumn(),
            console=pipe_console(stderr=True),  # progress is not output: ``engine run > out.txt`` keeps only results
            transient=False,
        )
        self._tasks: dict[str, Any] = {}
        self._progress.start()
        return self

    def update(self, p) -> None:
        steps = f"{p.steps_done:,}/{p.steps_total:,} steps" if p.steps_total else ""
        if p.stage not in self._tasks:
            self._tasks[p.stage] = self._progress.add_task(p.stage, total=p.total, completed=p.done, steps=steps)
        self._progress.update(self._tasks[p.stage], total=p.total, completed=p.done, steps=steps)

    def __exit__(self, *exc: object) -> None:
        self._progress.stop()


def print_summary(experiment_id: int, spec, summary: dict) -> None:
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    from engine.method.comparison import (
        AGAINST,
        FIGURES,
        comparisons,
        design_cost_line,
        figure_cell,
        headlines,
        ordering_label,
        split_text,
    )
    from engine.method.stats import HOW_TO_READ, format_figure, format_p

    names = list(spec.names)
    label = lambda c: ", ".join(f"{n}={c[n]:g}" for n in names) if c else "each seed's own easiest"  # noqa: E731
    ordering = "; ".join(f"{n} " + " → ".join(f"{v:g}" for v in summary["ordering"][n]) for n in names)
    title = (
        f"experiment {experiment_id}: {escape(spec.name)}\n"
        f"target reward T = {summary['target_reward']:g} · start ({label(summary['start'])}) · "
        f"target ({label(summary['target'])}) · ordering ({ordering_label(summary)}): {ordering}"
    )
    table = Table(title=title)
    randomized = "vs_domain_randomization" in summary
    columns = ("seed", "t", "design cost", "of it", "curriculum C", "vanilla V (t)", "vanilla (t + design cost)")
    columns += ("domain randomization (t)",) * randomized
    for col in (*columns, "grid on target", "C − V", "I (t)", "I (t + design cost)"):
        table.add_column(col, justify="right")
    for r in summary["per_seed"]:
        parts = r.get("design_cost_parts")
        split = split_text(parts) if parts else "not split"
        table.add_row(
            str(r["seed"]),
            f"{r['timesteps']:,}",
            f"{r['design_cost']:,}",
            split,
            format_figure(r["curriculum"]),
            format_figure(r["vanilla"]),
            format_figure(r["vanilla_design_cost"]),
            *([format_figure(r.get("domain_randomization"))] if randomized else []),
            format_figure(r["grid_target"]),
            format_figure(r["gain"], signed=True),
            format_figure(r["improvement"], percent=True, missing="undefined"),
            format_figure(r["improvement_design_cost"], percent=True, missing="undefined"),
        )
    n = summary["seeds"]
    figures = Table(
        title="curriculum against vanilla" + (" and domain randomization" * randomized) + ", paired over seeds"
    )
    figures.add_column("figure", justify="left")
    for against in comparisons(summary):
        figures.add_column(AGAINST[against], justify="right")
    both = [summary[a] for a in comparisons(summary)]
    for text, key, how in FIGURES:
        figures.add_row(text, *(figure_cell(c, key, how, summary["target_reward"]) for c in both))
    figures.add_row("seeds won (C_s > V_s)", *(f"{c['seeds_won']} of {n}" for c in both))
    figures.add_row("p (paired sign-flip test of the gain)", *(format_p(c["p_value"]) for c in both))
    if n >= 4:
        figures.add_row(
            "IQM of C / of V",
            *(f"{format_figure(c['iqm_curriculum'])} / {format_figure(c['iqm_vanilla'])}" for c in both),
        )
    console = pipe_console(width=max(Console().width, 120))  # a pipe's 80 columns would cut the headers
    console.print(table)
    console.print(figures)
    for line in headlines(summary):
        console.print(escape(line), highlight=False)
    console.print(escape(design_cost_line(summary)), highlight=False)
    console.print(escape(HOW_TO_READ.format(n=n)), highlight=False)


def ordering_text(ordering: Mapping[str, Sequence[float]]) -> str:
    """``g 10 → 14; m 1.4 → 1``: each parameter's values easy to hard."""
    return "; ".join(f"{n} " + " → ".join(f"{float(v):g}" for v in vs) for n, vs in ordering.items())


def strict_json(value: Any) -> Any:
    """The value with every NaN or infinity replaced by None, so that the output is JSON (``null``)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict_json(v) for v in value]
    return value


def iso(t: float) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t))


def json_default(o: object) -> object:
    if isinstance(o, float):
        return None
    raise TypeError(f"cannot encode {type(o).__name__}")


def dry_run(spec, store_dir, workers: int | None):
    """A spec's plan as ``engine run --dry-run`` prints it, and the error that refuses it where it is too big
    to start without ``--yes`` (``estimates.too_big``), or None.

    Priced at the pace of the store's trainings where the store exists; nothing is written.
    """
    from engine.errors import SpecError, StoreError
    from engine.inputs import printable
    from engine.method import planning
    from engine.running import estimates
    from engine.store.database import Store

    workers = workers or os.cpu_count() or 1
    try:
        with Store(store_dir, create=False) as store:
            planned, rate, runs = estimates.machine_estimate(
                store, spec, reused=estimates.stored_work(store, spec), workers=workers
            )
        pace = f"the grid at {rate.described()}"
        if runs is not None:
            pace += f"; the runs at {runs.described()}"
    except StoreError:  # no store yet, or a damaged row (the run drops and recomputes it): the rough pace
        planned = estimates.estimate(spec, estimates.ROUGH_STEPS_PER_SECOND, workers)
        pace = f"{estimates.ROUGH_STEPS_PER_SECOND:,.0f} env steps/s per process (rough: no store to measure from)"
    obs, action = spec.family.space_sizes(planning.as_dict(spec.names, planning.combinations(spec.parameters)[0]))
    memory = estimates.memory_bytes(spec, obs, action, workers)
    machine = estimates.machine_memory()
    over = estimates.too_big(planned, memory, machine)
    lines = [
        f"plan for {printable(spec.name)!r} (nothing is stored or trained by --dry-run)",
        f"  {planned.combinations:,} combinations x {len(spec.seeds)} seeds: {planned.trainings:,} grid trainings "
        f"({planned.reused_trainings:,} stored), {planned.evaluations:,} evaluations ({planned.reused_evaluations:,} "
        "stored)",
        f"  {'stage':<32}{'env steps':>14}{'time':>12}",
    ]
    for label, steps, seconds in estimates.stage_parts(planned):  # the vanilla stage's runs under it
        lines.append(f"  {label:<32}{steps:>14,}{estimates.duration_text(seconds):>12}")
    lines.append(f"  {'total':<32}{planned.total_steps:>14,}{estimates.duration_text(planned.total_seconds):>12}")
    lines.append(f"  at {pace}; {workers} worker processes side by side; curriculum runs at their most phases")
    if planned.rough or "rough" in pace:
        lines.append(
            f"  the time is rough: `python -m engine probe SPEC` times a few seconds of {spec.environment} training "
            "here, and the estimate then goes at that pace"
        )
    if (rounding := estimates.rounded_budgets(spec)) is not None:
        lines.append(f"  {rounding}")
    gb = 2**30
    lines.append(
        f"  memory: about {memory / gb:.1f} GB for the worker processes (this machine has {machine / gb:.1f} GB)"
    )
    lines.append(f"  too big to start without --yes: {over}" if over else "  within the bounds: engine run starts it")
    refusal = None
    if over is not None:
        reason = f"this run was not started: {over}; see its plan with --dry-run, or start it anyway with --yes"
        refusal = SpecError([("--yes", reason)], subject="the command line")
    return "\n".join(lines), refusal
