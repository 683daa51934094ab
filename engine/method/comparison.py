"""The comparison on the target: each seed's row from its three runs, and the experiment's summary.

Pure functions of evaluation rewards (the statistics themselves are ``engine.method.stats``'s), so
the compare stage, the synthetic fixture and the tests compute one thing one way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from engine.method import planning

__all__ = [
    "AGAINST",
    "BASELINES",
    "BASELINE_LETTERS",
    "DESIGN_COST_PARTS",
    "DESIGN_COST_RULES",
    "FIGURES",
    "RUN_KINDS",
    "SUMMARY_FORMAT",
    "compare_seed",
    "comparisons",
    "current_summary",
    "design_cost_line",
    "design_cost_parts",
    "figure_cell",
    "headlines",
    "interval_reasons",
    "ordering_label",
    "split_text",
    "summarize",
]

RUN_KINDS = ("curriculum", "vanilla", "vanilla_design_cost")
"""The three training runs of the comparison: the curriculum run, vanilla for its t, vanilla for t + design cost."""


DESIGN_COST_RULES = {
    "experiment": "every seed's grid trainings (the experiment's ordering read them all) and this seed's evaluations",
    "per-seed": "this seed's own grid trainings and evaluations",
    "pooled": "every seed's grid trainings and evaluations (the one plan read them all)",
}
"""What each ordering rule charges a seed, in words."""


def design_cost_parts(
    rule: str, grid: Mapping[int, int], evaluations: Mapping[int, int], warm_start: Mapping[int, int]
) -> dict[int, dict[str, int]]:
    """Each seed's design cost in parts: every env step whose result its plan read.

    ``grid`` and ``evaluations`` are each seed's own grid-training and needed-evaluation
    steps; ``warm_start`` the grid steps of the model a warm-started curriculum begins from.
    Under ``experiment`` ordering a seed's ordering (and so its edges, start and target)
    was read from every seed's training rewards, so it is charged every seed's grid; under
    ``per-seed`` its own; ``pooled`` plans once from every seed's grid and evaluations.
    The warm start is part of the grid already and is counted in t as well, so it is shown,
    not added to the total.

    Parts: ``own_grid``, ``other_grids``, ``evaluations``, ``warm_start`` and their
    ``total`` (the first three).

    >>> parts = design_cost_parts("experiment", {0: 100, 1: 120}, {0: 10, 1: 30}, {0: 0, 1: 0})
    >>> parts[0]["total"], parts[1]["total"]  # 100 + 120 + 10, and 100 + 120 + 30
    (230, 250)
    >>> design_cost_parts("per-seed", {0: 100, 1: 120}, {0: 10, 1: 30}, {0: 50, 1: 60})[1]
    {'own_grid': 120, 'other_grids': 0, 'evaluations': 30, 'warm_start': 60, 'total': 150}
    """
    if rule not in DESIGN_COST_RULES:
        raise ValueError(f"rule: {rule!r} is not allowed; allowed: {', '.join(DESIGN_COST_RULES)}")
    all_grid, all_evaluations = sum(grid.values()), sum(evaluations.values())
    out = {}
    for s in grid:
        other = all_grid - grid[s] if rule in ("experiment", "pooled") else 0
        evals = all_evaluations if rule == "pooled" else evaluations[s]
        out[s] = {
            "own_grid": int(grid[s]),
            "other_grids": int(other),
            "evaluations": int(evals),
            "warm_start": int(warm_start.get(s, 0)),
            "total": int(grid[s] + other + evals),
        }
    return out


def compare_seed(
    seed: int,
    runs: Mapping[str, Mapping],
    grid_target: float,
    target_reward: float,
    design_cost: Mapping[str, int],
) -> dict:
    """One seed's row of the comparison: its three runs' rewards on the target, gains and improvements.

    ``runs`` maps ``RUN_KINDS`` to the stored runs; ``grid_target`` is the grid model's
    reward on the target; ``design_cost`` the seed's parts (``design_cost_parts``). An
    undefined improvement (vanilla reached T) is None.

    >>> runs = {"curriculum": {"eval_reward": -300.0, "timesteps": 1024},
    ...         "vanilla": {"eval_reward": -400.0}, "vanilla_design_cost": {"eval_reward": -150.0}}
    >>> row = compare_seed(0, runs, grid_target=-350.0, target_reward=-200.0, design_cost={"total": 8192})
    >>> row["improvement"], row["improvement_design_cost"], row["gain"], row["design_cost"]
    (0.5, None, 100.0, 8192)
    """
    cur, van, full = (runs[kind]["eval_reward"] for kind in RUN_KINDS)
    return {
        "seed": seed,
        "curriculum": cur,
        "vanilla": van,
        "vanilla_design_cost": full,
        "grid_target": grid_target,
        "timesteps": runs["curriculum"]["timesteps"],
        "design_cost": int(design_cost["total"]),
        **({"design_cost_parts": dict(design_cost)} if set(DESIGN_COST_PARTS) <= set(design_cost) else {}),
        "gain": cur - van,
        "gain_design_cost": cur - full,
        "improvement": _defined(planning.improvement(target_reward, van, cur)),
        "improvement_design_cost": _defined(planning.improvement(target_reward, full, cur)),
        **_baseline_fields(runs, cur, target_reward),
    }


BASELINES = ("domain_randomization",)
"""Runs beside vanilla that a curriculum is compared with at the same t, where the experiment has them."""


def _baseline_fields(runs: Mapping[str, Mapping], cur: float, target_reward: float) -> dict:
    """A seed's reward, gain and improvement against each baseline run it has (``BASELINES``)."""
    out: dict[str, Any] = {}
    for kind in BASELINES:
        if kind in runs:
            reward = runs[kind]["eval_reward"]
            out[kind] = reward
            out[f"gain_{kind}"] = cur - reward
            out[f"improvement_{kind}"] = _defined(planning.improvement(target_reward, reward, cur))
    return out


SUMMARY_FORMAT = 3
"""Format 3: Student-t, Fieller and logit-DeLong intervals, sign-flip p-values, the design cost's parts and
held-out scoring. Format 2 summaries (percentile bootstrap) are recomputed from their seeds on reading
(``current_summary``); older ones hold only means and stds of per-seed figures."""


def summarize(
    per_seed: list[dict],
    target_reward: float,
    *,
    seed: int,
    plan: Mapping[str, Any],
    held_out: bool = True,
    floor: float | None = None,
) -> dict:
    """The experiment's summary: every seed's row and, against each vanilla run, the paired comparison.

    ``seed`` seeds the sign-flip test's draws; ``plan`` holds the experiment's start, target,
    ordering and ordering rule; ``held_out`` says whether the runs were scored on held-out episodes;
    ``floor`` is the family's reward floor (``EnvFamily.reward_floor``), kept as ``reward_floor``: a
    comparison whose baseline seeds sit at it says so (``stats.compare``).
    """
    from engine.method.stats import compare

    cur = [r["curriculum"] for r in per_seed]
    parts = [r.get("design_cost_parts") for r in per_seed]
    return {
        "format": SUMMARY_FORMAT,
        "target_reward": target_reward,
        "reward_floor": floor,
        **plan,
        "seeds": len(per_seed),
        "per_seed": per_seed,
        "vs_vanilla": compare(target_reward, cur, [r["vanilla"] for r in per_seed], seed, floor),
        "vs_vanilla_design_cost": compare(
            target_reward, cur, [r["vanilla_design_cost"] for r in per_seed], seed, floor
        ),
        **{
            f"vs_{kind}": compare(target_reward, cur, [r[kind] for r in per_seed], seed, floor)
            for kind in BASELINES
            if per_seed and all(kind in r for r in per_seed)
        },
        "timesteps": {"mean": float(np.mean([r["timesteps"] for r in per_seed]))},
        "design_cost": {
            "mean": float(np.mean([r["design_cost"] for r in per_seed])),
            **({"parts": {k: float(np.mean([p[k] for p in parts])) for k in parts[0]}} if all(parts) else {}),
        },
        "held_out": held_out,
    }


def current_summary(summary: Mapping[str, Any] | None, spec: Mapping[str, Any]) -> dict:
    """A stored summary in ``SUMMARY_FORMAT``: a format-2 one recomputed from its seeds' rewards.

    ``spec`` is the experiment's stored spec; its ``evaluation.seed`` seeds the sign-flip draws, as
    the compare stage's do.

    Its runs were scored on the design's own episodes and its design cost has no parts; the
    result says so (``held_out`` False, no ``design_cost.parts``). Anything else is returned as stored.
    """
    summary = dict(summary or {})
    if summary.get("format") != 2 or not summary.get("per_seed"):
        return summary
    plan = {k: summary.get(k) for k in ("start", "target", "ordering", "ordering_rule")}
    seed = ((spec or {}).get("evaluation") or {}).get("seed", 10_000)
    out = summarize(
        summary["per_seed"],
        summary["target_reward"],
        seed=seed,
        plan=plan,
        held_out=False,
        floor=summary.get("reward_floor"),
    )
    return {**summary, **out}


FIGURES = (
    ("mean C (curriculum)", "curriculum", {}),
    ("mean V (vanilla or baseline)", "vanilla", {}),
    ("reward gain C − V", "gain", {"signed": True}),
    ("improvement I of the means", "improvement", {"percent": True}),
    (
        "P(C > V): a random curriculum run beats a random vanilla run",
        "probability_of_improvement",
        {"digits": 2},
    ),
)
"""The rows of a comparison: label, key in a ``stats.Comparison``, how ``stats.format_estimate`` writes it."""
BASELINE_LETTERS = {"vs_vanilla": "V", "vs_vanilla_design_cost": "V", "vs_domain_randomization": "DR"}
"""How a gain names the run it is compared with: C − V against vanilla, C − DR against domain randomization."""
AGAINST = {
    "vs_vanilla": "vs vanilla (same t)",
    "vs_vanilla_design_cost": "vs vanilla (t + design cost)",
    "vs_domain_randomization": "vs domain randomization (same t)",
}
"""The comparisons a summary may hold, by key, with their labels: both vanilla runs always, each baseline
(``BASELINES``) where the experiment trained it; ``comparisons`` gives a summary's own."""


def comparisons(summary: Mapping[str, Any]) -> list[str]:
    """The keys of ``AGAINST`` that ``summary`` holds, in ``AGAINST``'s order."""
    return [a for a in AGAINST if a in summary]


DESIGN_COST_PARTS = {
    "own_grid": "own grid trainings",
    "other_grids": "other seeds' grid trainings",
    "evaluations": "evaluations",
    "total": "design cost",
    "warm_start": "warm start (already in the grid, counted in t)",
}
"""The parts of a seed's design cost (``design_cost_parts``), as people read them."""


def ordering_label(summary: Mapping[str, Any]) -> str:
    """Whose ordering a summary shows: the experiment's, or under per-seed ordering the first seed's own."""
    rule = summary.get("ordering_rule", "experiment")
    first = (summary.get("per_seed") or [{}])[0].get("seed")
    return f"per-seed, seed {first}'s own" if rule == "per-seed" and first is not None else rule


def figure_cell(comparison: Mapping[str, Any], key: str, how: Mapping[str, Any], target: float | None = None) -> str:
    """One figure of a comparison (a ``FIGURES`` row) as a table cell: its interval, or the few-word reason for none.

    With ``target`` (T), an unstable I (``stats.improvement_unstable``) is marked ``‡``."""
    from engine.method.stats import UNSTABLE_MARK, format_estimate, improvement_unstable

    if key == "improvement" and comparison["vanilla_reached_target"]:
        return "undefined: vanilla reached the target"
    cell = format_estimate(comparison[key], comparison["seeds"], short=True, **how)
    if key == "improvement" and target is not None and improvement_unstable(comparison, target):
        cell += f" {UNSTABLE_MARK} unstable"
    return cell


def interval_reasons(summary: Mapping[str, Any]) -> list[str]:
    """Why a figure with a few-word "no finite CI" or "no CI" cell has no interval, in words; one line per reason.

    A table cell gives the few-word form; this gives the sentence behind it (``Estimate.note``),
    naming the figure and the comparisons it holds for. Cells that say why already are left out:
    too few seeds ("no CI below N seeds"), a mean reward (never one, as ``HOW_TO_READ`` says),
    and I where vanilla reached the target.

    >>> gap = {"value": 0.2, "low": None, "high": None, "note": "vanilla's shortfall is within noise of 0",
    ...        "short": "no finite CI"}
    >>> interval_reasons({"vs_vanilla": {"improvement": gap, "vanilla_reached_target": False}})
    ["improvement I of the means: vanilla's shortfall is within noise of 0 (same t)"]
    """
    short_names = {
        "vs_vanilla": "same t",
        "vs_vanilla_design_cost": "t + design cost",
        "vs_domain_randomization": "against domain randomization",
    }
    lines: dict[str, list[str]] = {}
    for label, key, _ in FIGURES:
        if key in ("curriculum", "vanilla"):
            continue
        for against in AGAINST:
            comparison = summary.get(against) or {}
            estimate = comparison.get(key) or {}
            if estimate.get("value") is None or estimate.get("low") is not None or not estimate.get("note"):
                continue
            if str(estimate.get("short", "")).startswith("no CI below"):
                continue
            if key == "improvement" and comparison.get("vanilla_reached_target"):
                continue
            lines.setdefault(f"{label}: {estimate['note']}", []).append(short_names[against])
    return [f"{text} ({' and '.join(which)})" for text, which in lines.items()]


def split_text(parts: Mapping[str, float]) -> str:
    """``grid + evaluations`` of a design cost's parts, with the warm start where there is one.

    >>> split_text({"own_grid": 100, "other_grids": 200, "evaluations": 30, "warm_start": 0, "total": 330})
    '300 grid + 30 evaluations'
    """
    text = f"{parts['own_grid'] + parts['other_grids']:,.0f} grid + {parts['evaluations']:,.0f} evaluations"
    return text + (f" (warm start {parts['warm_start']:,.0f}, in the grid)" if parts.get("warm_start") else "")


def headlines(summary: Mapping[str, Any]) -> list[str]:
    """Every comparison with equal weight, one line each (``stats.headline``): same t, then t + design cost,
    then each baseline the summary holds."""
    from engine.method.stats import headline

    return [
        f"{AGAINST[a]}: {headline(summary[a], summary['target_reward'], baseline=BASELINE_LETTERS[a])}"
        for a in comparisons(summary)
    ]


def design_cost_line(summary: Mapping[str, Any]) -> str:
    """What each seed was charged, and why: the mean of each part and the ordering rule's words."""
    parts = (summary.get("design_cost") or {}).get("parts")
    if not parts:
        charged = (
            "every seed's grid and evaluations"
            if summary.get("ordering_rule") == "pooled"
            else "each seed its own grid and evaluations only"
        )
        return (
            f"Design cost: {summary['design_cost']['mean']:,.0f} env steps per seed (mean), stored before the split"
            f" into parts; it charged {charged}."
        )
    rule = summary.get("ordering_rule", "experiment")
    shown = ", ".join(f"{DESIGN_COST_PARTS[k]} {parts[k]:,.0f}" for k in ("own_grid", "other_grids", "evaluations"))
    warm = (
        f"; warm start {parts['warm_start']:,.0f}, already in the grid and counted in t" if parts["warm_start"] else ""
    )
    return (
        f"Design cost {parts['total']:,.0f} env steps per seed (mean): {shown}{warm}. Under {rule} ordering a seed"
        f" is charged {DESIGN_COST_RULES.get(rule, rule)}."
    )


def _defined(x: float) -> float | None:
    return None if math.isnan(x) else x
