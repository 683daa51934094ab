"""One experiment's run through the stages: its shared state, and the helpers every stage uses.

``StageRun`` holds what the stages of one stored experiment share (its spec, store, id,
executor, progress callback, the experiments run with it, the working clocks, its grid's
combinations, seeds and keys) and the helpers they all call: progress, cancel checks, and
how jobs go to the executor (``batches``, ``run_jobs``). The stages themselves are
functions of it, one module per stage or group of stages (``engine.running.stages``); this
module is the bottom of their imports: each of them imports it, and it imports none of them.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

from engine.method import planning
from engine.running.executors import Cancelled, Executor, split_even
from engine.running.live import Fanout, LiveSteps
from engine.spec.keys import grid_keys
from engine.spec.model import ExperimentSpec
from engine.store.database import Store
from engine.store.live import worked_seconds

__all__ = ["Progress", "ProgressCallback", "StageRun", "run_json", "sb3_run"]


@dataclass(frozen=True)
class Progress:
    """How far one stage has come: jobs and env steps, done out of total."""

    stage: str
    done: int
    total: int
    steps_done: int = 0
    steps_total: int = 0


ProgressCallback = Callable[[Progress], None]


class StageRun:
    """One stored experiment's run through the stages: what they share, and the helpers they all use.

    Each stage is a function of it that does only what the store lacks (``grid.grid(st)``,
    ..., ``compare.compare(st, ...)``); ``pipeline.run_experiments`` calls them in order.
    The benchmarks alone call single stages, to time them on their own.
    """

    def __init__(
        self,
        spec: ExperimentSpec,
        store: Store,
        experiment_id: int,
        executor: Executor,
        on_progress: ProgressCallback | None,
    ):
        self.spec = spec
        self.store = store
        self.id = experiment_id
        self.executor = executor
        self.on_progress = on_progress
        self._last_heartbeat = time.monotonic()
        self.group = [experiment_id]  # the experiments run together (run_experiments): a cancel of any stops all
        self._clock: dict[str, tuple[float, float]] = {}  # stage: (seconds worked before, this session's start)
        self._opening: dict[str, int] = {}  # stage: its steps done at this session's first report
        self._paced: dict[str, tuple[float, int]] = {}  # stage: (seconds worked, steps done) at its first steps
        self._share: dict[str, float] = {}  # stage: this experiment's share of the time of jobs it shares (curricula)
        self.names = spec.names
        self.combos = planning.combinations(spec.parameters)
        self.seeds = list(spec.seeds)
        self.keys = grid_keys(spec)

    @property
    def scored(self) -> tuple[int, int]:
        """The held-out episodes every curriculum and vanilla run is scored on: (count, first reset seed)."""
        ev = self.spec.evaluation
        return ev.final_episodes, ev.final_seed

    def progress(
        self, stage: str, done: int, total: int, steps_done: int = 0, steps_total: int = 0, critical: int | None = None
    ) -> None:
        # working seconds: what earlier sessions stored, plus this session's time since it first reported the
        # stage, so a pause between a cancel and a resume is not counted
        if stage not in self._clock:
            before = {r["stage"]: r for r in self.store.progress(self.id)}.get(stage)
            worked = 0.0 if before is None else worked_seconds(before)
            self._clock[stage] = (worked, time.monotonic())
            self._opening[stage] = steps_done
        base, since = self._clock[stage]
        worked = base + (time.monotonic() - since) * self._share.get(stage, 1.0)
        # the pace is measured from this session's first live report of steps (one with ``critical``, from jobs
        # in flight): what came before it was processes starting and models being built, which the steps left
        # do not pay again. Not from a job's result: in a stage that reports only those (the evaluations) the
        # other workers' jobs, mostly done before it, would end just after it and read as a fast pace
        if stage not in self._paced and critical is not None and steps_done > self._opening[stage]:
            self._paced[stage] = (worked, steps_done)
        self.store.set_progress(
            self.id,
            stage,
            done,
            total,
            steps_done,
            steps_total,
            worked=worked,
            critical=critical,
            paced=self._paced.get(stage),
        )
        if self.on_progress is not None:
            self.on_progress(Progress(stage, done, total, steps_done, steps_total))

    def should_stop(self) -> bool:
        """Whether someone asked this run, or one run with it (``group``), to stop; also renews this
        process's leases, as it is asked often."""
        now = time.monotonic()
        if now - self._last_heartbeat > 5.0:
            self.store.heartbeat(os.getpid())
            self._last_heartbeat = now
        return any(self.store.experiment(i)["status"] == "cancelling" for i in self.group)

    def combination(self, combo: tuple) -> dict[str, float]:
        return planning.as_dict(self.names, combo)

    def job_settings(self) -> dict[str, Any]:
        return self.spec.job_settings()

    def wait_for_others(self, seconds: float = 1.0) -> None:
        """Pause while another process trains or evaluates what this run needs; stop if cancelled."""
        self.store.heartbeat(os.getpid())
        if self.should_stop():
            raise Cancelled("stopped on request")
        time.sleep(seconds)

    def batches(
        self, jobs: list[Any], batched: bool, batch: str, single: Callable[[Any], Any]
    ) -> tuple[list[list[int]], Callable[[Any], Any], list[Any]]:
        """How ``jobs`` go to the executor: (each payload's job indices, the function, the payloads).

        One job per payload for ``single`` (sb3), or, ``batched``, one batch per worker for
        ``engine.training.batched``'s function named ``batch`` (128 agents at most: ``batched.MAX_BATCH``),
        split as evenly as the workers allow. The functions are named (``Task``): torch is imported where
        they run, not here.
        """
        if not batched:
            return [[j] for j in range(len(jobs))], single, jobs
        from engine.training.jobs import MAX_BATCH, Task

        groups = split_even(list(range(len(jobs))), self.executor.workers, MAX_BATCH)
        return groups, Task("engine.training.batched", batch), [[jobs[j] for j in g] for g in groups]

    def run_jobs(
        self,
        items: list[tuple[Any, int | None, Any]],
        live: LiveSteps | Fanout,
        labels: list[Any],
        budgets: list[int],
        should_stop: Callable[[], bool] | None = None,
    ) -> Iterator[tuple[int, Any]]:
        """Train curriculum runs (``(job, None, None)``) and vanilla runs (``(job, steps, randomize)``, as
        ``batched.RunJob``); yield (item index, result).

        One job per run (``trainer`` sb3), or per batch (batched: one batch per worker, 128 agents
        at most, as the grid). Their reports go to ``live``, under ``labels``, with ``budgets``.
        """
        batched = self.spec.resolved_run_trainer() == "batched"
        groups, fn, payloads = self.batches(items, batched, "train_runs", sb3_run)
        live.assign(
            {i: [labels[j] for j in g] for i, g in enumerate(groups)},
            {i: sum(budgets[j] for j in g) for i, g in enumerate(groups)},
        )
        stop = should_stop or self.should_stop
        for i, result in self.executor.run(fn, payloads, should_stop=stop, on_report=live.report):
            live.end(i)
            yield from zip(groups[i], result if isinstance(result, list) else [result], strict=True)


def sb3_run(item):
    """One curriculum run (``(job, None, None)``) or vanilla run (``(job, steps, randomize)``) with SB3."""
    from engine.training.sb3 import train_curriculum, train_vanilla

    job, steps, randomize = item
    return train_curriculum(job) if steps is None else train_vanilla(job, steps, randomize)


def run_json(result, scored: tuple[int, int], trainer: str, phases: list | None = None) -> dict:
    """A curriculum or vanilla run's stored row: ``result``, scored on the ``scored`` episodes, trained by
    ``trainer``; with ``phases``, a curriculum run's phases and the step each began at."""
    out = {
        "trainer": trainer,
        "timesteps": result.timesteps,
        "eval_reward": result.eval_reward,
        "eval_returns": result.eval_returns,
        "eval_episodes": scored[0],  # the episodes that scored it: (count, first reset seed)
        "eval_seed": scored[1],
        "curve": result.curve,
        "seconds": result.seconds,
        "metrics": result.metrics,
    }
    if phases is not None:
        out["phase_starts"] = result.phase_starts
        out["phases"] = phases
    return out
