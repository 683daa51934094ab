"""The plan stage: each seed's ordering, graph and path, and, before any evaluation, the pairs it will read.

``plan_inputs`` gives each seed's rewards and settings as the mode and ordering ask;
``needed_evaluations`` turns them into the evaluation pairs each seed's plan reads (run
by the evaluate stage, before the plans), refusing seeds with no path before any
evaluation is spent; ``plan`` makes and stores each seed's plan from the stored
evaluations.
"""

from __future__ import annotations

from typing import Any

from engine.errors import NoPath
from engine.method import planning
from engine.running.stages import evaluate
from engine.running.stages.state import StageRun
from engine.store.rows import POOLED_SEED

__all__ = ["make_plan", "needed_evaluations", "plan", "plan_inputs"]


def plan_inputs(st: StageRun, rewards: dict[int, dict[tuple, float]]) -> dict[int, dict[str, Any]]:
    """Each seed's rewards and keyword arguments for ``planning.make_plan``.

    Pooled: the seed-averaged rewards for every seed. Independent, with the experiment's
    ordering: each seed's own rewards, ordered by the seed-averaged ones, so every seed
    shares one graph shape, start and target. Per-seed ordering: each seed on its own.
    """
    spec = st.spec
    kwargs: dict[str, Any] = {
        "edges": spec.edges,
        "start": spec.combination_tuple("start"),
        "target": spec.combination_tuple("target"),
    }
    mean = planning.mean_over_seeds([rewards[s] for s in st.seeds])
    if spec.mode == "pooled":
        return {s: {"train_rewards": mean, **kwargs} for s in st.seeds}
    by = mean if spec.ordering == "experiment" else None
    return {s: {"train_rewards": rewards[s], "ordering_rewards": by, **kwargs} for s in st.seeds}


def needed_evaluations(st: StageRun, rewards: dict[int, dict[tuple, float]]) -> dict[int, list[tuple[tuple, tuple]]]:
    """The evaluation pairs each seed needs; refuses, before any evaluation, seeds with no path.

    Raises
    ------
    NoPath
        Naming every seed whose graph has no path from the start to the target.
    """
    spec = st.spec
    needed, stuck = {}, []
    for s, inputs in plan_inputs(st, rewards).items():
        try:
            needed[s] = planning.needed_evaluations(spec.parameters, scope=spec.evaluation.scope, **inputs)
        except NoPath as err:
            stuck.append(f"seed {s}: {err}")
    if stuck:
        raise NoPath("; ".join(stuck))
    return needed


def plan(st: StageRun, rewards: dict[int, dict[tuple, float]]) -> dict[int, planning.Plan]:
    """Each seed's plan (pooled: one plan shared by every seed)."""
    st.progress("plan", 0, 1)
    inputs = plan_inputs(st, rewards)
    if st.spec.mode == "pooled":
        evaluations = planning.mean_over_seeds([evaluate.evaluations(st, s) for s in st.seeds])
        plan = make_plan(st, inputs[st.seeds[0]], evaluations)
        st.store.put_plan(st.id, POOLED_SEED, plan.to_json())
        plans = dict.fromkeys(st.seeds, plan)
    else:
        plans = {s: make_plan(st, inputs[s], evaluate.evaluations(st, s)) for s in st.seeds}
        for s, plan in plans.items():
            st.store.put_plan(st.id, s, plan.to_json())
    st.progress("plan", 1, 1)
    return plans


def make_plan(st: StageRun, inputs: dict[str, Any], evaluations) -> planning.Plan:
    kwargs = {k: v for k, v in inputs.items() if k != "train_rewards"}
    return planning.make_plan(
        st.spec.parameters, inputs["train_rewards"], evaluations, max_phases=st.spec.max_phases, **kwargs
    )
