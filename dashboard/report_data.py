"""Reading an experiment report: its parameters, seeds, and each seed's rewards, evaluations and plan.

The report is the dict of ``engine.reports.experiment.experiment_report`` (the shape of ``python -m
engine show --json``, described by ``engine.reports.experiment.ExperimentReport``). Every page's
module reads it through these accessors, which turn its JSON combinations back into the
engine's tuples. The method's maths (marginal means, orderings, index vectors, the mean
over seeds) comes from ``engine.method.planning``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from operator import itemgetter

from engine.method import planning

__all__ = [
    "Combo",
    "all_combinations",
    "alternatives_of",
    "combo_reader",
    "edge_weights_of",
    "evaluations",
    "is_pooled",
    "marginal_means_by_seed",
    "mean_ordering",
    "parameter_names",
    "parameters",
    "path_of",
    "planned_seeds",
    "seed_entry",
    "seed_ordering",
    "seeds",
    "train_rewards",
]

Combo = tuple[float, ...]


def parameter_names(report: Mapping) -> list[str]:
    """The parameter names, in the order the spec declares them."""
    return list(report["spec"]["parameters"])


def parameters(report: Mapping) -> dict[str, list[float]]:
    """Each parameter's values, in the order the spec gives them, as floats."""
    return {n: [float(v) for v in vs] for n, vs in report["spec"]["parameters"].items()}


def seeds(report: Mapping) -> list[int]:
    """The experiment's seeds, in spec order."""
    return [entry["seed"] for entry in report["seeds"]]


def seed_entry(report: Mapping, seed: int) -> dict:
    """One seed's entry of the report.

    Raises
    ------
    ValueError
        If the experiment has no such seed.
    """
    for entry in report["seeds"]:
        if entry["seed"] == seed:
            return entry
    raise ValueError(f"seed {seed!r} is not one of the experiment's seeds {seeds(report)}")


def planned_seeds(report: Mapping) -> list[int]:
    """The seeds whose path is planned already."""
    return [s for s in seeds(report) if seed_entry(report, s).get("path")]


def is_pooled(report: Mapping) -> bool:
    """Whether one plan, from seed-averaged rewards and evaluations, serves every seed."""
    return report["spec"].get("mode") == "pooled"


def combo_reader(names: Sequence[str]) -> Callable[[Mapping], Combo]:
    """A function from a JSON combination to the engine's tuple, fast: a 256-node report holds 131,072 evaluations.

    >>> combo_reader(["g", "m"])({"m": 1, "g": 10})
    (10.0, 1.0)
    """
    if len(names) == 1:
        name = names[0]
        return lambda combination: (float(combination[name]),)
    values = itemgetter(*names)
    return lambda combination: tuple(map(float, values(combination)))


def all_combinations(report: Mapping) -> list[Combo]:
    """Every combination of the grid, in the spec's order."""
    return planning.combinations(parameters(report))


def train_rewards(entry: Mapping, names: Sequence[str]) -> dict[Combo, float]:
    """One seed's training rewards by combination; combinations not trained yet are missing."""
    combo = combo_reader(names)
    return {combo(r["combination"]): r["reward"] for r in entry["train_rewards"]}


def marginal_means_by_seed(report: Mapping) -> dict[str, dict[float, dict[int, float]]]:
    """Each parameter value's marginal mean for every seed that has one: parameter -> value -> seed -> mean.

    A planned seed's are the ones its plan stored; a seed whose grid is complete but not
    yet planned gets them from ``planning.marginal_means``; a seed with missing training
    rewards has none yet.
    """
    params, names = parameters(report), parameter_names(report)
    combos = planning.combinations(params)
    per_seed: dict[int, dict[str, dict[float, float]]] = {}
    for entry in report["seeds"]:
        if entry.get("marginal_means"):
            stored = entry["marginal_means"]
            per_seed[entry["seed"]] = {n: {float(v): m for v, m in stored[n].items()} for n in names}
            continue
        rewards = train_rewards(entry, names)
        if combos and all(c in rewards for c in combos):
            per_seed[entry["seed"]] = planning.marginal_means(params, rewards)
    return {n: {v: {s: m[n][v] for s, m in per_seed.items()} for v in vs} for n, vs in params.items()}


def mean_ordering(report: Mapping) -> dict[str, list[float]]:
    """Each parameter's values easy to hard by their marginal mean averaged over seeds.

    The spec's order for a parameter whose values have no marginal mean yet (before any
    seed's grid is complete).
    """
    params = parameters(report)
    by_seed = marginal_means_by_seed(report)
    if any(not seeds_ for by_value in by_seed.values() for seeds_ in by_value.values()):
        return params
    means = {n: {v: math.fsum(s.values()) / len(s) for v, s in by_value.items()} for n, by_value in by_seed.items()}
    return planning.order_by_means(params, means)


def seed_ordering(report: Mapping, entry: Mapping) -> dict[str, list[float]]:
    """The ordering a seed's plan used; the mean ordering before it is planned."""
    if entry.get("ordering"):
        return {n: [float(v) for v in vs] for n, vs in entry["ordering"].items()}
    return mean_ordering(report)


def evaluations(report: Mapping, seed: int | None, own_only: bool = False) -> dict[tuple[Combo, Combo], float]:
    """Eval(M_a, b) of one seed, or with ``seed`` None the mean over seeds, as a pooled plan's weights use it.

    ``own_only`` keeps only Eval(M_a, a), the diagonal, for a fraction of the work. The
    mean over seeds keeps only the pairs every seed has (``planning.mean_over_seeds``).
    """
    combo = combo_reader(parameter_names(report))
    entries = report["seeds"] if seed is None else [seed_entry(report, seed)]
    per_seed = [
        {
            (combo(ev["trained_on"]), combo(ev["evaluated_on"])): float(ev["reward"])
            for ev in e["evaluations"]
            if not own_only or ev["trained_on"] == ev["evaluated_on"]
        }
        for e in entries
    ]
    return per_seed[0] if len(per_seed) == 1 else planning.mean_over_seeds(per_seed)


def path_of(entry: Mapping, names: Sequence[str]) -> list[Combo]:
    """A seed's chosen path, easy to hard; empty before it is planned."""
    combo = combo_reader(names)
    return [combo(c) for c in entry.get("path") or []]


def alternatives_of(entry: Mapping, names: Sequence[str]) -> list[tuple[list[Combo], float]]:
    """A seed's next-best paths with their costs, best first."""
    combo = combo_reader(names)
    return [([combo(c) for c in a["path"]], a["cost"]) for a in entry.get("alternatives") or []]


def edge_weights_of(entry: Mapping, names: Sequence[str]) -> dict[tuple[Combo, Combo], float]:
    """A seed's edge weights W(a→b) as its plan stored them; empty before it is planned."""
    combo = combo_reader(names)
    return {(combo(e["source"]), combo(e["target"])): e["weight"] for e in entry.get("edges") or []}
