"""Reading an experiment back from the store, in the shape of ``python -m engine show --json``.

No torch and no training here: the dashboard reads experiments through this module.
"""

from __future__ import annotations

from typing import Any

from engine import planning
from engine.keys import training_key
from engine.pipeline import training_reward
from engine.spec import ExperimentSpec
from engine.store import POOLED_SEED, Store, combo_key

__all__ = ["experiment_report", "seed_rewards"]

RUN_KINDS = ("curriculum", "vanilla", "vanilla_full_cost")


def seed_rewards(
    store: Store, spec: ExperimentSpec, seed: int
) -> tuple[dict[tuple, float], dict[tuple[tuple, tuple], float], dict[tuple, dict]]:
    """One seed's stored training rewards, evaluations and training rows, by combination tuple.

    Combinations whose training is not stored yet are left out.
    """
    combos = planning.combinations(spec.parameters)
    keys = {training_key(spec, planning.as_dict(spec.names, c), seed): c for c in combos}
    rows = store.trainings(keys)
    rewards = {}
    for k, row in rows.items():
        if row["curve"]:
            rewards[keys[k]] = training_reward(row["curve"], spec.grid.last_episodes)
    by_combo = {combo_key(planning.as_dict(spec.names, c)): c for c in combos}
    ev = spec.evaluation
    stored = store.evaluations(keys, ev.episodes, ev.seed)
    evaluations = {(keys[k], by_combo[on]): r for (k, on), r in stored.items() if on in by_combo}
    return rewards, evaluations, {keys[k]: row for k, row in rows.items()}


def experiment_report(store: Store, experiment_id: int) -> dict[str, Any]:
    """Everything about one experiment: spec, status, per-seed results and the summary."""
    exp = store.experiment(experiment_id)
    spec = ExperimentSpec.parse(exp["spec"])
    names = spec.names
    d = lambda c: planning.as_dict(names, c)  # noqa: E731
    plans = store.plans(experiment_id)
    runs = store.runs(experiment_id)
    summary = exp["summary"] or {}
    per_seed = {r["seed"]: r for r in summary.get("per_seed", [])}
    seeds = []
    for seed in spec.seeds:
        rewards, evaluations, rows = seed_rewards(store, spec, seed)
        plan = plans.get(POOLED_SEED if spec.mode == "pooled" else seed, {})
        entry: dict[str, Any] = {
            "seed": seed,
            "train_rewards": [{"combination": d(c), "reward": r} for c, r in rewards.items()],
            "evaluations": [
                {"trained_on": d(a), "evaluated_on": d(b), "reward": r} for (a, b), r in sorted(evaluations.items())
            ],
            "grid_curves": [{"combination": d(c), "curve": row["curve"]} for c, row in rows.items()],
            "ordering": plan.get("ordering"),
            "marginal_means": plan.get("marginal_means"),
            "edges": plan.get("edges"),
            "path": plan.get("path"),
            "path_cost": plan.get("path_cost"),
            "alternatives": plan.get("alternatives"),
        }
        for kind in RUN_KINDS:
            entry[kind] = runs.get((seed, kind))
        figures = per_seed.get(seed, {})
        entry["grid_target_reward"] = figures.get("grid_target")
        entry["improvement"] = figures.get("improvement")
        entry["improvement_full_cost"] = figures.get("improvement_full_cost")
        seeds.append(entry)
    out = {
        "id": exp["id"],
        "name": exp["name"],
        "spec": exp["spec"],
        "status": exp["status"],
        "error": exp["error"],
        "created": exp["created"],
        "progress": store.progress(experiment_id),
        "seeds": seeds,
        "summary": summary,
    }
    if spec.mode == "pooled":
        out["pooled"] = plans.get(POOLED_SEED)
    return out
