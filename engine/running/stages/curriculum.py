"""The curriculum stage: a fresh agent trained along each seed's path, for one experiment or several at once.

``curriculum_job`` builds a seed's run (its phases, thresholds, warm start and budget), as
the vanilla runs and ``pipeline.exported_curriculum`` build it too; ``curricula`` trains
the runs of several experiments together where they share batches (a study's policies),
each stored under its own experiment as it comes back.
"""

from __future__ import annotations

from typing import Any

from engine.method import planning
from engine.running.live import Fanout, LiveSteps
from engine.running.stages import evaluate
from engine.running.stages.state import StageRun, run_json

__all__ = ["curricula", "curriculum", "curriculum_job", "curriculum_state", "store_curriculum"]


def curriculum_job(st: StageRun, seed: int, plan: planning.Plan):
    from engine.training.jobs import CurriculumJob

    c, ev = st.spec.curriculum, st.spec.evaluation
    own = {a: r for (a, b), r in evaluate.evaluations(st, seed).items() if a == b} if c.policy == "grid-matched" else {}
    warm: dict[str, Any] = {}
    if c.warm_start == "grid":  # the grid model of the path's first node, with its steps and curve
        key = st.keys[(seed, plan.path[0])]
        stored = st.store.trainings([key])[key]
        warm = {
            "initial_model": st.store.read_model(key),
            "initial_timesteps": stored["timesteps"],
            "initial_curve": tuple(tuple(p) for p in stored["curve"]),
            "initial_metrics": tuple(stored["metrics"]),
        }
    return CurriculumJob(
        phases=[st.combination(p) for p in plan.path],
        seed=seed,
        phase_timesteps=c.phase_timesteps,
        reward_threshold=c.reward_threshold,
        window=c.window,
        min_episodes=c.min_episodes,
        total_timesteps=c.total_timesteps,
        eval_episodes=ev.final_episodes,  # the final comparison scores on held-out episodes
        eval_seed=ev.final_seed,
        phase_thresholds=tuple(planning.phase_thresholds(c.policy, plan.path, c.reward_threshold, own)),
        target_envs=st.spec.target_envs(),
        **warm,
        **st.job_settings(),
    )


def curriculum(st: StageRun, plans: dict[int, planning.Plan]) -> None:
    """Train a fresh agent along each seed's path."""
    curricula([st], [plans])


def curricula(stages: list[StageRun], plans: list[dict[int, planning.Plan]]) -> None:
    """Train a fresh agent along each seed's path, for every experiment in ``stages`` at once.

    Their runs go to the executor together (``stages[0].run_jobs``): with batched runs, one
    batch per worker for all of them. Each experiment reports its own progress and live
    curves, and each run is stored under its own experiment as it comes back. Each counts
    its share of the stage's working time, in proportion to the steps its runs have left,
    so that the experiments' times add up to the stage's and each one's pace is the batch's.
    """
    items, labels, budgets, owner = [], [], [], []
    states = [curriculum_state(st, pl) for st, pl in zip(stages, plans, strict=True)]
    left = [state["steps_total"] - state["steps_done"] for state in states]  # each one's steps to train
    everything = sum(left)
    for st, mine in zip(stages, left, strict=True):
        st._share["curriculum"] = mine / everything if everything else 1.0
    for k, state in enumerate(states):
        for i, s in enumerate(state["todo"]):
            items.append((state["jobs"][i], None, None))
            labels.append((k, f"seed {s}"))
            budgets.append(state["upper"][s])
            owner.append((k, i))
    fan = Fanout([state["live"] for state in states])
    for j, result in stages[0].run_jobs(items, fan, labels, budgets):  # its should_stop covers its group
        k, i = owner[j]
        store_curriculum(stages[k], states[k], i, result)


def curriculum_state(st: StageRun, plans: dict[int, planning.Plan]) -> dict[str, Any]:
    """This experiment's curriculum runs to train, their jobs and budgets, and its progress so far."""
    runs = st.store.runs(st.id)
    todo = [s for s in st.seeds if (s, "curriculum") not in runs]
    jobs = [curriculum_job(st, s, plans[s]) for s in todo]
    c = st.spec.curriculum  # the most a run can take: every phase to k, or B
    upper = {
        s: c.total_timesteps
        or len(plans[s].path) * st.spec.trained_steps(c.phase_timesteps) + jobs[i].initial_timesteps
        for i, s in enumerate(todo)
    }
    state: dict[str, Any] = {
        "todo": todo,
        "jobs": jobs,
        "upper": upper,
        "done": len(st.seeds) - len(todo),
        "steps_done": sum(runs[(s, "curriculum")]["timesteps"] for s in st.seeds if s not in todo),
    }
    state["steps_total"] = state["steps_done"] + sum(upper.values())
    st.progress("curriculum", state["done"], len(st.seeds), state["steps_done"], state["steps_total"])
    state["live"] = LiveSteps(
        lambda extra, critical: st.progress(
            "curriculum",
            state["done"],
            len(st.seeds),
            state["steps_done"] + extra,
            state["steps_total"],
            critical=critical,
        ),
        {},
        store=st.store,
        experiment_id=st.id,
        stage="curriculum",
    )
    return state


def store_curriculum(st: StageRun, state: dict[str, Any], i: int, result: Any) -> None:
    """Store the curriculum run of ``state``'s ``i``-th seed to train, and count it in the progress."""
    s = state["todo"][i]
    run = run_json(result, st.scored, st.spec.resolved_run_trainer(), phases=state["jobs"][i].phases)
    if result.model:
        run.update(st.store.put_run_model(f"curriculum-{st.id}-{s}", result.model))
    st.store.put_run(st.id, s, "curriculum", run)
    state["done"] += 1
    state["steps_done"] += result.timesteps
    state["steps_total"] += result.timesteps - state["upper"][s]
    state["live"].flush()
