"""The comparison of an experiment, as the Curves, Report and Compare pages and the export show it.

Every figure comes from the stored summary (``engine.running.pipeline.summarize``, the statistics of
``engine.method.stats``); nothing here recomputes them. Pure builders, no ``st.*`` calls.
"""

from __future__ import annotations

from collections.abc import Mapping

import pandas as pd

from dashboard.formatting import combination_label, format_number
from engine.method.comparison import (
    AGAINST,
    DESIGN_COST_PARTS,
    FIGURES,
    SUMMARY_FORMAT,
    comparisons,
    design_cost_line,
    figure_cell,
    headlines,
    ordering_label,
)
from engine.method.stats import HOW_TO_READ, MIN_SEEDS_FOR_IQM, format_p

__all__ = [
    "AGAINST",
    "FIGURES",
    "PER_SEED_FORMATS",
    "comparison_table",
    "design_cost_table",
    "design_cost_text",
    "has_comparison",
    "headline",
    "how_to_read",
    "per_seed_table",
    "plan_text",
]

PER_SEED_FORMATS = {
    "t": "count",
    "design cost": "count",
    "curriculum": "reward",
    "vanilla (t)": "reward",
    "vanilla (t + design cost)": "reward",
    "domain randomization (t)": "reward",
    "grid on target": "reward",
    "C − V": "signed",
    "C − V (t + design cost)": "signed",
    "I": "percent",
    "I (t + design cost)": "percent",
    "I (domain randomization)": "percent",
}
"""How each column of ``per_seed_table`` is shown (``formatting.FORMATS``): rewards to 0.1, steps whole, I in %."""


def has_comparison(report: Mapping) -> bool:
    """Whether the experiment's summary holds the paired comparison (a finished compare stage of this version)."""
    return (report.get("summary") or {}).get("format") == SUMMARY_FORMAT


def headline(report: Mapping) -> list[str]:
    """Both comparisons with equal weight, one line each: same t, then t + design cost."""
    return headlines(report["summary"])


def comparison_table(report: Mapping) -> pd.DataFrame:
    """Every figure of the paired comparison, one row each, against both vanilla runs and each baseline the
    experiment has (domain randomization), as text with its CI."""
    summary = report["summary"]
    held = comparisons(summary)
    t = summary["target_reward"]
    rows = {label: {AGAINST[a]: figure_cell(summary[a], key, how, t) for a in held} for label, key, how in FIGURES}
    rows["seeds won (C_s > V_s)"] = {AGAINST[a]: f"{summary[a]['seeds_won']} of {summary[a]['seeds']}" for a in held}
    rows["p (paired sign-flip test of the gain)"] = {AGAINST[a]: format_p(summary[a]["p_value"]) for a in held}
    if summary["seeds"] >= MIN_SEEDS_FOR_IQM:
        rows["IQM of C / of V"] = {
            AGAINST[a]: f"{summary[a]['iqm_curriculum']:.1f} / {summary[a]['iqm_vanilla']:.1f}" for a in held
        }
    out = pd.DataFrame.from_dict(rows, orient="index")
    out.index.name = "figure"
    return out


def per_seed_table(report: Mapping) -> pd.DataFrame:
    """Every seed's figures on the target, none left out: rewards, gains and I (None where undefined).

    Index: ``seed <s>``. Columns: ``t``, ``design cost``, the evaluation rewards of the three
    runs and of the grid model trained on the target, the gains C − V and the improvements
    (fractions) against vanilla with the same t and with t + the design cost.
    """
    columns = {
        "timesteps": "t",
        "design_cost": "design cost",
        "curriculum": "curriculum",
        "vanilla": "vanilla (t)",
        "vanilla_design_cost": "vanilla (t + design cost)",
        "domain_randomization": "domain randomization (t)",
        "grid_target": "grid on target",
        "gain": "C − V",
        "gain_design_cost": "C − V (t + design cost)",
        "improvement": "I",
        "improvement_design_cost": "I (t + design cost)",
        "improvement_domain_randomization": "I (domain randomization)",
    }
    per_seed = (report.get("summary") or {}).get("per_seed") or []
    if not any("domain_randomization" in r for r in per_seed):  # an experiment without the baseline
        columns = {k: v for k, v in columns.items() if "domain_randomization" not in k}
    rows = {f"seed {r['seed']}": {label: r.get(key) for key, label in columns.items()} for r in per_seed}
    out = pd.DataFrame.from_dict(rows, orient="index", columns=list(columns.values())).astype(float)
    out.index.name = "seed"
    return out


def design_cost_table(report: Mapping) -> pd.DataFrame:
    """Each seed's design cost in its parts, in env steps; empty for summaries stored before the split."""
    rows = {
        f"seed {r['seed']}": {label: r["design_cost_parts"].get(k) for k, label in DESIGN_COST_PARTS.items()}
        for r in (report.get("summary") or {}).get("per_seed") or []
        if r.get("design_cost_parts")
    }
    out = pd.DataFrame.from_dict(rows, orient="index", columns=list(DESIGN_COST_PARTS.values()))
    out.index.name = "seed"
    return out


def design_cost_text(report: Mapping) -> str:
    """What each seed was charged, and why (``comparison.design_cost_line``)."""
    return design_cost_line(report.get("summary") or {})


def plan_text(report: Mapping) -> str:
    """``start (g=10, m=1) → target (g=16, m=1.3); ordering (experiment): g 10 → 13 → 16; m 1 → 1.3``."""
    summary = report["summary"]
    names = list(report["spec"]["parameters"])
    ordering = "; ".join(f"{n} " + " → ".join(format_number(v) for v in summary["ordering"][n]) for n in names)
    start = combination_label(names, summary["start"]) if summary.get("start") else "each seed's own easiest"
    target = combination_label(names, summary["target"])
    held = (
        ""
        if summary.get("held_out", True)
        else "; scored on the design's own episodes (stored before held-out scoring)"
    )
    return f"start ({start}) → target ({target}); ordering ({ordering_label(summary)}): {ordering}{held}"


def how_to_read(report: Mapping) -> str:
    """The note under every comparison: which interval, how many seeds, what an interval across 0 means."""
    return HOW_TO_READ.format(n=report["summary"]["seeds"])
