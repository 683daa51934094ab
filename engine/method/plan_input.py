"""``engine plan``'s input: rewards a user supplies, checked field by field, then planned without training.

Torch-free, like ``engine.method.planning``, which it calls once the input is valid.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from engine.errors import SpecError
from engine.inputs import is_finite_number, parameter_name_issue, shape_issues, short_repr
from engine.method import planning

__all__ = ["MAX_PLAN_COMBINATIONS", "MAX_REWARD", "plan_from_input"]

MAX_PLAN_COMBINATIONS = 4096
"""The largest grid ``engine plan`` plans: its edges grow with the square of the grid."""
PLAN_INPUT = "the plan input"
"""What its refusals say was read."""
MAX_REWARD = 1e12
"""The largest |reward| accepted: no environment pays more, and sums of rewards near 1e308 overflow."""
REWARD_RULE = f"must be a finite number with |reward| ≤ {MAX_REWARD:.0e}"


def plan_from_input(data: object) -> dict:
    """Ordering, curriculum graph, weights and path from user-supplied rewards; the JSON that ``plan`` prints.

    Raises
    ------
    SpecError
        Listing every structural problem of the input.
    PlanningError
        When a training reward is missing, or an edge's evaluation (named).
    """
    issues: list[tuple[str, str]] = []
    if not isinstance(data, Mapping):
        raise SpecError([("", "the input must be a JSON object")], PLAN_INPUT)
    if shape := shape_issues(data):
        raise SpecError(shape, PLAN_INPUT)
    allowed = {"parameters", "train_rewards", "evaluations", "edges", "start", "target", "max_phases"}
    issues += [(k, f"unknown field; allowed: {', '.join(sorted(allowed))}") for k in data if k not in allowed]
    params = data.get("parameters")
    if not isinstance(params, Mapping) or not params:
        raise SpecError(
            [*issues, ("parameters", "must map each parameter name to a non-empty list of numbers")], PLAN_INPUT
        )
    parameters: dict[str, list[float]] = {}
    sizes = [len(v) for v in params.values() if isinstance(v, list)]
    if math.prod(sizes) > MAX_PLAN_COMBINATIONS:
        raise SpecError(
            [*issues, ("parameters", f"the grid has {math.prod(sizes):,} combinations; the most is "
                                     f"{MAX_PLAN_COMBINATIONS:,}")],
            PLAN_INPUT,
        )  # fmt: skip
    for name, values in params.items():
        if (why := parameter_name_issue(name, dotted=True)) is not None:  # as a spec's: the same names, the same rule
            issues.append((f"parameters.{name}", why))
        elif not isinstance(values, list) or not values or not all(is_finite_number(v) for v in values):
            issues.append((f"parameters.{name}", f"{short_repr(values)} must be a non-empty list of finite numbers"))
        elif len(set(map(float, values))) != len(values):
            issues.append((f"parameters.{name}", f"duplicate values in {short_repr(values)}"))
        else:
            parameters[name] = [float(v) for v in values]
    names = list(params)

    def combo(value: object, path: str) -> tuple | None:
        if not isinstance(value, Mapping) or set(value) != set(names):
            issues.append(
                (path, f"{short_repr(value)} must give a value for exactly the parameters {short_repr(names)}")
            )
            return None
        for n, v in value.items():
            if n in parameters and (not is_finite_number(v) or float(v) not in parameters[n]):
                issues.append((f"{path}.{n}", f"{short_repr(v)} is not one of the values {short_repr(parameters[n])}"))
                return None
        if len(parameters) < len(names):
            return None  # a parameter's values are refused above: no combination of it can be read
        return tuple(float(value[n]) for n in names)

    train: dict[tuple, float] = {}
    for i, row in enumerate(_list(data.get("train_rewards"), "train_rewards", issues)):
        c = combo(row.get("combination") if isinstance(row, Mapping) else None, f"train_rewards.{i}.combination")
        if not (isinstance(row, Mapping) and _reward_ok(row.get("reward"))):
            issues.append((f"train_rewards.{i}.reward", REWARD_RULE))
        elif c is not None:
            if c in train:
                issues.append((f"train_rewards.{i}", f"a second reward for {short_repr(row['combination'])}; give one"))
            train[c] = float(row["reward"])
    evaluations: dict[tuple, float] | None = None
    if data.get("evaluations") is not None:
        evaluations = {}
        for i, row in enumerate(_list(data["evaluations"], "evaluations", issues)):
            ok = isinstance(row, Mapping)
            a = combo(row.get("trained_on") if ok else None, f"evaluations.{i}.trained_on")
            b = combo(row.get("evaluated_on") if ok else None, f"evaluations.{i}.evaluated_on")
            if not (ok and _reward_ok(row.get("reward"))):
                issues.append((f"evaluations.{i}.reward", REWARD_RULE))
            elif a is not None and b is not None:
                if (a, b) in evaluations:
                    issues.append((f"evaluations.{i}", "a second reward for this (trained_on, evaluated_on) pair"))
                evaluations[(a, b)] = float(row["reward"])
    edges = data.get("edges", "dominance")
    if edges not in planning.EDGE_RULES:
        issues.append(("edges", f"{short_repr(edges)} is not allowed; allowed: {', '.join(planning.EDGE_RULES)}"))
    start = combo(data["start"], "start") if data.get("start") is not None else None
    target = combo(data["target"], "target") if data.get("target") is not None else None
    max_phases = data.get("max_phases")
    if max_phases is not None and (not isinstance(max_phases, int) or isinstance(max_phases, bool) or max_phases < 1):
        issues.append(("max_phases", f"{short_repr(max_phases)} is not allowed; it must be an integer of at least 1"))
    if issues:
        raise SpecError(issues, PLAN_INPUT)
    plan = planning.make_plan(
        parameters, train, evaluations, edges=edges, start=start, target=target, max_phases=max_phases
    )
    out = plan.to_json()
    if evaluations is None:
        return {"ordering": out["ordering"], "marginal_means": out["marginal_means"]}
    return out


def _reward_ok(value: object) -> bool:
    return is_finite_number(value) and abs(value) <= MAX_REWARD  # type: ignore[arg-type]


def _list(value: object, path: str, issues: list) -> list:
    if not isinstance(value, list):
        issues.append((path, "must be a list"))
        return []
    return value
