"""The grid stage: every (combination, seed) trained once, and each seed's training rewards.

``grid`` trains what the store lacks and no other live process trains (leased per training
key), so a resumed or concurrent run trains each training once; ``train_rewards`` reads the
rewards the plans order the combinations by from the stored curves.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator

import numpy as np

from engine.errors import CurrigraphError
from engine.running.launcher import process_alive
from engine.running.live import LiveSteps
from engine.running.stages.state import StageRun
from engine.spec.keys import combination_label
from engine.store.rows import combo_key

__all__ = ["grid", "train", "train_job", "train_rewards", "training_reward"]


def training_reward(curve: list[list[float]], last_episodes: int, where: str = "") -> float:
    """The mean return of the last ``last_episodes`` episodes of a training curve.

    Raises
    ------
    CurrigraphError
        If the training finished no episode, so it has no training reward.
    """
    if not curve:
        raise CurrigraphError(
            f"the training of {where} finished no episode, so it has no training reward; raise grid.timesteps"
        )
    return float(np.mean([r for _, r in curve[-last_episodes:]]))


def grid(st: StageRun) -> None:
    """Train every (combination, seed) that the store does not hold yet, and no other live process trains."""
    stored = st.store.training_keys(st.keys.values())
    for (s, c), k in st.keys.items():
        if k in stored and not st.store.model_ok(k):  # truncated or replaced: retrain rather than wedge
            print(
                f"training of {st.combination(c)}, seed {s}: its model file is unreadable or not the one "
                "stored; training it again",
                file=sys.stderr,
            )
            st.store.forget_training(k)
            stored.discard(k)
    todo = [(s, c) for (s, c), k in st.keys.items() if k not in stored]
    per = st.spec.trained_steps(st.spec.grid.timesteps)  # a training stops at a whole rollout
    total, done = len(st.keys), len(st.keys) - len(todo)
    # a stored training this experiment did not train itself is reused (from another experiment)
    own = {(t["seed"], t["combination"]) for t in st.store.tasks(st.id, "grid") if t["state"] == "done"}
    held = [(s, combo_key(st.combination(c))) for (s, c) in st.keys if (s, c) not in todo]
    st.store.set_tasks(st.id, "grid", [t for t in held if t in own], "done")
    st.store.set_tasks(st.id, "grid", [t for t in held if t not in own], "reused")
    st.store.set_tasks(st.id, "grid", [(s, combo_key(st.combination(c))) for s, c in todo], "queued")
    st.progress("grid", done, total, done * per, total * per)
    pid = os.getpid()
    while todo:
        # train what no other live process is training; wait for the rest, or take it over if its owner dies
        mine = st.store.claim([st.keys[t] for t in todo], pid, process_alive)
        # a training another head stored (and released) after ``todo`` was read is not trained again
        meanwhile = st.store.training_keys(mine)
        st.store.release(meanwhile, pid)
        mine -= meanwhile
        claimed = [t for t in todo if st.keys[t] in mine]
        waiting = [(s, combo_key(st.combination(c))) for s, c in todo if st.keys[(s, c)] not in mine]
        st.store.set_tasks(st.id, "grid", waiting, "waiting")

        def publish(extra: int, critical: int) -> None:  # the counters as they are when a report comes
            st.progress("grid", done, total, done * per + extra, total * per, critical=critical)  # noqa: B023

        live = LiveSteps(publish, {}, store=st.store, experiment_id=st.id, stage="grid")  # train() fills it
        trained = set()
        for seed, combo in train(st, claimed, live):
            st.store.set_tasks(st.id, "grid", [(seed, combo_key(st.combination(combo)))], "done")
            trained.add((seed, combo))
            done += 1
            live.flush()
        if len(trained) < len(todo):
            st.wait_for_others()
        stored = st.store.training_keys(st.keys[t] for t in todo)
        # stored by another head: one this head waited for, or one it trained too but lost the lease of (paused)
        arrived = [t for t in todo if t not in trained and st.keys[t] in stored]
        st.store.set_tasks(st.id, "grid", [(s, combo_key(st.combination(c))) for s, c in arrived], "reused")
        done += len(arrived)
        st.progress("grid", done, total, done * per, total * per)
        todo = [t for t in todo if st.keys[t] not in stored]


def train(st: StageRun, todo: list[tuple[int, tuple]], live: LiveSteps | None = None) -> Iterator[tuple[int, tuple]]:
    """Train and store the grid trainings ``todo`` (leased to this process); each (seed, combination) as stored.

    The jobs' step reports go to ``live``.
    """
    from engine.training.jobs import Task

    jobs = [train_job(st, s, c) for s, c in todo]
    single = Task("engine.training.sb3", "train_grid")
    groups, fn, payloads = st.batches(jobs, st.spec.resolved_trainer() == "batched", "train_jobs", single)

    def started(i: int) -> None:
        tasks = [(todo[j][0], combo_key(st.combination(todo[j][1]))) for j in groups[i]]
        st.store.set_tasks(st.id, "grid", tasks, "running")

    try:
        reports = live.report if live is not None else None
        if live is not None:  # a job trains its group's trainings, each of the spec's grid steps
            per = st.spec.trained_steps(st.spec.grid.timesteps)
            live.budgets.update({i: len(g) * per for i, g in enumerate(groups)})
            live.labels.update(
                {
                    i: [f"seed {todo[j][0]} · {combination_label(st.combination(todo[j][1]))}" for j in g]
                    for i, g in enumerate(groups)
                }
            )
        for i, result in st.executor.run(fn, payloads, on_start=started, should_stop=st.should_stop, on_report=reports):
            if live is not None:
                live.end(i)
            for j, run in zip(groups[i], result if isinstance(result, list) else [result], strict=True):
                job = jobs[j]
                wrote = st.store.put_training(
                    job.key,
                    environment=job.environment,
                    combination=job.combination,
                    algorithm=job.algorithm,
                    seed=job.seed,
                    timesteps=run.timesteps,
                    curve=run.curve,
                    seconds=run.seconds,
                    model=run.model,
                    metrics=run.metrics,
                    owner=os.getpid(),
                )
                if not wrote:  # paused past its lease: the head that took the training over stores it
                    print(
                        f"grid training {job.key[:12]} (seed {job.seed}, {combination_label(job.combination)}): "
                        "another process took its lease over while this one was paused; this result is dropped",
                        file=sys.stderr,
                        flush=True,
                    )
                    continue
                st.store.release([job.key], os.getpid())
                yield todo[j]
    finally:
        st.store.release([j.key for j in jobs], os.getpid())


def train_job(st: StageRun, seed: int, combo: tuple):
    """The grid training of ``combo`` with ``seed``."""
    from engine.training.jobs import TrainJob

    return TrainJob(
        key=st.keys[(seed, combo)],
        combination=st.combination(combo),
        timesteps=st.spec.grid.timesteps,
        seed=seed,
        patience=st.spec.grid.patience,
        min_timesteps=st.spec.grid.min_timesteps,
        min_delta=st.spec.grid.min_delta,
        last_episodes=st.spec.grid.last_episodes,
        **st.job_settings(),
    )


def train_rewards(st: StageRun) -> dict[int, dict[tuple, float]]:
    """Each seed's training rewards, from the stored curves."""
    stored = st.store.trainings(st.keys.values())
    last = st.spec.grid.last_episodes
    return {
        s: {c: training_reward(stored[st.keys[(s, c)]]["curve"], last, str(st.combination(c))) for c in st.combos}
        for s in st.seeds
    }
