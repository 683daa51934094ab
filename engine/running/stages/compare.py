"""The compare stage: each seed's curriculum run against its baselines, on the experiment's one target.

``compare`` scores again any run stored with other episodes (``vanilla.rescore``), compares
each seed's runs, summarizes the seeds, stores the summary and, with ``videos``, records
each run's agent.
"""

from __future__ import annotations

from engine.errors import CurrigraphError
from engine.method import planning
from engine.method.comparison import BASELINES, RUN_KINDS, compare_seed, summarize
from engine.running.stages import evaluate, vanilla
from engine.running.stages.state import StageRun

__all__ = ["compare"]


def compare(st: StageRun, plans: dict[int, planning.Plan], design_cost: dict[int, dict[str, int]]) -> dict:
    """The comparison on the experiment's one target, stored as the experiment's summary."""
    vanilla.rescore(st, plans)
    runs = st.store.runs(st.id)
    target_reward = st.spec.resolved_target_reward()
    targets = {plans[s].target for s in st.seeds}
    if len(targets) != 1:  # every mode and ordering gives one target; a change that breaks that must not pass
        raise CurrigraphError(f"the seeds' paths end at different targets {sorted(targets)}")
    per_seed = [
        compare_seed(
            s,
            {kind: runs[(s, kind)] for kind in (*RUN_KINDS, *BASELINES) if (s, kind) in runs},
            evaluate.evaluations(st, s)[(plans[s].target, plans[s].target)],
            target_reward,
            design_cost[s],
        )
        for s in st.seeds
    ]
    first = plans[st.seeds[0]]
    summary = summarize(
        per_seed,
        target_reward,
        seed=st.spec.evaluation.seed,
        floor=st.spec.resolved_reward_floor(),
        plan={
            # per-seed orderings with no start named: each seed starts at its own easiest
            "start": st.combination(first.start) if len({plans[s].start for s in st.seeds}) == 1 else None,
            "target": st.combination(first.target),
            "ordering": first.ordering,
            "ordering_rule": "pooled" if st.spec.mode == "pooled" else st.spec.ordering,
        },
    )
    st.store.set_summary(st.id, summary)
    if st.spec.videos:  # a few seconds of each run's agent on the target; failures become notes
        from engine.training.videos import record_grid_models, record_runs

        summary["video_notes"] = record_runs(st.store, st.id) + record_grid_models(st.store, st.id)
        st.store.set_summary(st.id, summary)
    st.progress("compare", 1, 1)
    return summary
