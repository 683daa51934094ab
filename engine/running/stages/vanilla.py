"""The vanilla stage: the baselines each curriculum run is compared with, and each seed's design cost.

``design_cost`` counts what each seed's plan read (its grid trainings and evaluations);
``vanilla`` trains agents on the target for the curriculum run's steps t, for t plus that
design cost, and (with ``domain_randomization``) on the whole grid, copying a run another
experiment already made; ``rescore`` scores again, on the held-out episodes, a run stored
before held-out scoring.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from engine.errors import CurrigraphError, StoreError
from engine.method import planning
from engine.method.comparison import design_cost_parts
from engine.running.launcher import process_alive
from engine.running.live import LiveSteps
from engine.running.stages import curriculum
from engine.running.stages.state import StageRun, run_json
from engine.spec.keys import randomized_key, vanilla_key
from engine.store.rows import combo_key

__all__ = ["design_cost", "rescore", "vanilla"]

_KIND_LABELS = {"vanilla": "t", "vanilla_design_cost": "t + design cost", "domain_randomization": "randomized"}


def vanilla(st: StageRun, plans: dict[int, planning.Plan], design_cost: dict[int, dict[str, int]]) -> None:
    """Train vanilla agents on the target for t, and for t plus the seed's design cost; and, with
    ``domain_randomization``, an agent for t on combinations drawn uniformly from the grid's.

    A run another experiment already made (same target, seed, settings and steps, as a
    study's policies at one budget ask for) is copied, not trained again.
    """
    runs = st.store.runs(st.id)
    wanted = []
    for s in st.seeds:
        t = runs[(s, "curriculum")]["timesteps"]
        # the curriculum's whole cost: the design, and its own steps past the grid model it may start from
        whole = t + design_cost[s]["total"] - design_cost[s]["warm_start"]
        wanted += [(s, "vanilla", t), (s, "vanilla_design_cost", whole)]
        if st.spec.domain_randomization:
            wanted.append((s, "domain_randomization", t))
    # a stored run short of its budget was trained for a smaller design cost (before every step the plan
    # read was charged): it is trained again, as is one that lacks its run
    todo = [w for w in wanted if (w[0], w[1]) not in runs or runs[(w[0], w[1])]["timesteps"] < w[2]]
    keyed = {"domain_randomization": randomized_key}
    keys = {w: keyed.get(w[1], vanilla_key)(st.spec, st.combination(plans[w[0]].target), w[0], w[2]) for w in todo}
    every = tuple(st.combination(c) for c in st.combos)  # what a domain-randomized episode draws from
    steps_done = sum(runs[(s, kind)]["timesteps"] for s, kind, _ in wanted if (s, kind, _) not in todo)
    steps_total = steps_done + sum(steps for _, _, steps in todo)  # runs end at whole rollouts: a little more
    done = len(wanted) - len(todo)
    pid = os.getpid()
    while todo:
        # a run stored by another experiment (or another head, meanwhile) is copied, not trained again
        stored = st.store.vanilla_runs(keys[w] for w in todo)  # a key names its budget: stored runs have it
        for w in [w for w in todo if keys[w] in stored]:
            st.store.put_run(st.id, w[0], w[1], stored[keys[w]])
            done += 1
            steps_done += stored[keys[w]]["timesteps"]
            steps_total += stored[keys[w]]["timesteps"] - w[2]
        todo = [w for w in todo if keys[w] not in stored]
        st.progress("vanilla", done, len(wanted), steps_done, steps_total)
        if not todo:
            return
        # train what no other live process trains now (the same key in another experiment): leased by key
        lease = {w: f"vanilla:{keys[w]}" for w in todo}
        mine = st.store.claim(lease.values(), pid, process_alive)
        # a run another head stored (and released) since ``stored`` was read is copied next time round
        meanwhile = {f"vanilla:{k}" for k in st.store.vanilla_runs(keys[w] for w in todo if lease[w] in mine)}
        st.store.release(meanwhile, pid)
        mine -= meanwhile
        claimed = [w for w in todo if lease[w] in mine]
        jobs = [
            (curriculum.curriculum_job(st, s, plans[s]), steps, every if kind == "domain_randomization" else None)
            for s, kind, steps in claimed
        ]

        def publish(extra: int, critical: int) -> None:  # the counters as they are when a report comes
            st.progress("vanilla", done, len(wanted), steps_done + extra, steps_total, critical=critical)  # noqa: B023

        live = LiveSteps(publish, {}, store=st.store, experiment_id=st.id, stage="vanilla")
        labels = [f"seed {s} · {_KIND_LABELS[kind]}" for s, kind, _ in claimed]
        dropped = []
        try:
            for i, result in st.run_jobs(jobs, live, labels, [steps for _, _, steps in claimed]):
                s, kind, steps = claimed[i]
                run = {**run_json(result, st.scored, st.spec.resolved_run_trainer()), "key": keys[claimed[i]]}
                # named by its key: the experiments that share the run share the file
                model = (f"vanilla-{keys[claimed[i]]}", result.model) if result.model else None
                if not st.store.put_leased_run(st.id, s, kind, run, lease[claimed[i]], pid, model):
                    print(  # paused past its lease: the head that took it over stores it, and it is copied
                        f"seed {s} · {_KIND_LABELS[kind]}: another process took its lease over while this one was "
                        "paused; this result is dropped",
                        file=sys.stderr,
                        flush=True,
                    )
                    dropped.append(claimed[i])
                    continue
                done += 1
                steps_done += result.timesteps
                steps_total += result.timesteps - steps
                live.flush()
        finally:
            st.store.release([lease[w] for w in claimed], pid)
        todo = [w for w in todo if w not in claimed or w in dropped]
        if todo:
            st.wait_for_others()


def design_cost(
    st: StageRun, needed: dict[int, list[tuple[tuple, tuple]]], plans: dict[int, planning.Plan]
) -> dict[int, dict[str, int]]:
    """Each seed's design cost in parts (``comparison.design_cost_parts``): what its plan read."""
    stored = st.store.trainings(st.keys.values())
    ev = st.spec.evaluation
    steps = st.store.evaluation_steps(st.keys.values(), ev.episodes, ev.seed)
    grid = {s: sum(stored[st.keys[(s, c)]]["timesteps"] for c in st.combos) for s in st.seeds}
    evaluations = {
        s: sum(steps[(st.keys[(s, a)], combo_key(st.combination(b)))] for a, b in needed[s]) for s in st.seeds
    }
    warm = dict.fromkeys(st.seeds, 0)
    if st.spec.curriculum.warm_start == "grid":  # the grid model the run starts from: in t as well
        warm = {s: stored[st.keys[(s, plans[s].path[0])]]["timesteps"] for s in st.seeds}
    rule = "pooled" if st.spec.mode == "pooled" else st.spec.ordering
    return design_cost_parts(rule, grid, evaluations, warm)


def rescore(st: StageRun, plans: dict[int, planning.Plan]) -> None:
    """Score again, on the held-out episodes, every run stored with other episodes (or none recorded).

    Runs made before held-out scoring were scored on the design's own episodes; a resumed
    experiment could pair such a run with one scored on the held-out ones. Only evaluation
    episodes are spent: each run's stored model is evaluated, not trained again.

    Raises
    ------
    CurrigraphError
        If such a run has no stored model to score.
    """
    from engine.training.jobs import EvalJob, Task

    evaluate_job = Task("engine.training.evaluation", "evaluate_job")

    runs = st.store.runs(st.id)
    stale = [k for k, r in runs.items() if (r.get("eval_episodes"), r.get("eval_seed")) != st.scored]
    if not stale:
        return
    jobs = []
    for s, kind in stale:
        try:
            model = st.store.read_run_model(runs[(s, kind)])
        except StoreError as err:
            raise CurrigraphError(
                f"the {kind} run of seed {s} was scored on other episodes than evaluation.final_episodes and "
                f"final_seed, and cannot be scored again: {err}"
            ) from err
        target = st.combination(plans[s].target)
        settings = st.job_settings()
        jobs.append(EvalJob(kind, model, settings["environment"], settings["algorithm"], [target], *st.scored))
    for i, ((returns, _),) in st.executor.run(evaluate_job, jobs, should_stop=st.should_stop):
        s, kind = stale[i]
        run = {**runs[(s, kind)], "eval_returns": returns, "eval_reward": float(np.mean(returns))}
        st.store.put_run(st.id, s, kind, {**run, "eval_episodes": st.scored[0], "eval_seed": st.scored[1]})
