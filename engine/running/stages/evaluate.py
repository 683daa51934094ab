"""The evaluate stage: every needed (trained on, evaluated on) pair scored once, and the stored scores read back.

``evaluate`` runs the evaluations the plans need (``plan.needed_evaluations``) that the
store lacks, one leased job per model, so two processes never both run one model's;
``evaluations`` reads one seed's back, for the plans, the curriculum thresholds and the
comparison.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterator

import numpy as np

from engine.running.launcher import process_alive
from engine.running.stages.state import StageRun
from engine.store.rows import combo_key

__all__ = ["evaluate", "evaluations", "run_evaluations"]


def evaluate(st: StageRun, needed: dict[int, list[tuple[tuple, tuple]]]) -> None:
    """Evaluate every needed (trained on, evaluated on) pair that the store does not hold yet.

    The evaluations of one model form one job, leased like a training, so two processes
    that need the same model's evaluations never both run them.
    """
    ev = st.spec.evaluation
    total = sum(len(pairs) for pairs in needed.values())
    upper = ev.episodes * st.spec.family.max_episode_steps  # an episode ends by its step limit at the latest
    pid = os.getpid()
    while True:
        stored = st.store.evaluation_steps(st.keys.values(), ev.episodes, ev.seed)
        missing: dict[tuple[int, tuple], list[tuple]] = {}
        steps_done = 0
        for s, pairs in needed.items():
            for a, b in pairs:
                pair = (st.keys[(s, a)], combo_key(st.combination(b)))
                if pair in stored:
                    steps_done += stored[pair]
                else:
                    missing.setdefault((s, a), []).append(b)
        done = total - sum(len(v) for v in missing.values())
        st.progress("evaluate", done, total, steps_done, steps_done + (total - done) * upper)
        if not missing:
            return
        lease = {m: f"eval:{st.keys[m]}:{ev.episodes}:{ev.seed}" for m in missing}
        mine = st.store.claim(lease.values(), pid, process_alive)
        claimed = {m: bs for m, bs in missing.items() if lease[m] in mine}
        heard = [time.monotonic()]

        def alive(_index, _payload) -> None:  # a job's heartbeat: Runs sees the stage at work between results
            if time.monotonic() - heard[0] >= 5.0:  # noqa: B023
                heard[0] = time.monotonic()  # noqa: B023
                st.progress("evaluate", done, total, steps_done, steps_done + (total - done) * upper)  # noqa: B023

        try:
            for rows in run_evaluations(st, claimed, alive, leases={m: lease[m] for m in claimed}):
                done += len(rows)
                steps_done += sum(row[-1] for row in rows)
                st.progress("evaluate", done, total, steps_done, steps_done + (total - done) * upper)
        finally:
            st.store.release([lease[m] for m in claimed], pid)
        if len(claimed) < len(missing):
            st.wait_for_others()


def run_evaluations(
    st: StageRun, missing: dict[tuple[int, tuple], list[tuple]], on_report=None, leases: dict | None = None
) -> Iterator[list[tuple]]:
    """Evaluate each model of ``missing`` on its combinations and store the rows; each job's rows as stored.

    ``on_report(index, payload)`` hears the jobs' heartbeats. With ``leases`` (each model's lease, held by
    this process), a model's rows are stored only while this process still holds its lease: a head paused
    past it, whose evaluations another head took over, drops them with one line."""
    from engine.training.jobs import EvalJob, Task

    evaluate_job = Task("engine.training.evaluation", "evaluate_job")

    ev = st.spec.evaluation
    order = list(missing)
    settings = st.job_settings()

    def jobs():  # a generator: each model is read only when its job is submitted
        for s, a in order:
            key = st.keys[(s, a)]
            yield EvalJob(
                training_key=key,
                model=st.store.read_model(key),
                environment=settings["environment"],
                algorithm=settings["algorithm"],
                combinations=[st.combination(b) for b in missing[(s, a)]],
                episodes=ev.episodes,
                seed=ev.seed,
            )

    for i, results in st.executor.run(evaluate_job, jobs(), should_stop=st.should_stop, on_report=on_report):
        s, a = order[i]
        rows = [
            (
                st.keys[(s, a)],
                combo_key(st.combination(b)),
                ev.episodes,
                ev.seed,
                float(np.mean(r)),
                r,
                sum(lengths),
            )
            for b, (r, lengths) in zip(missing[(s, a)], results, strict=True)
        ]
        lease = (leases or {}).get((s, a))
        if not st.store.put_evaluations(rows, lease, os.getpid() if lease else None):
            print(
                f"evaluations of training {st.keys[(s, a)][:12]} (seed {s}): another process took their lease "
                "over while this one was paused; these results are dropped",
                file=sys.stderr,
                flush=True,
            )
            continue
        yield rows


def evaluations(st: StageRun, seed: int) -> dict[tuple[tuple, tuple], float]:
    """One seed's stored evaluations as {(a, b): reward}."""
    ev = st.spec.evaluation
    keys = {st.keys[(seed, c)]: c for c in st.combos}
    by_key = {combo_key(st.combination(c)): c for c in st.combos}
    stored = st.store.evaluations(keys, ev.episodes, ev.seed)
    return {(keys[k], by_key[on]): r for (k, on), r in stored.items() if on in by_key}
