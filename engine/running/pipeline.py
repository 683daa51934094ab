"""The pipeline: grid -> evaluate -> plan (ordering, graph, path) -> curriculum -> vanilla -> compare.

Each stage looks in the store first and does only what is missing, so re-running an
experiment resumes it, and a killed run loses at most the jobs that were in flight.
Results are written by this (the head) process as jobs finish; jobs themselves only
compute, so any executor can run them.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from engine.errors import CurrigraphError, NoPath, SpecError, StoreError
from engine.method import planning
from engine.method.comparison import BASELINES, RUN_KINDS, compare_seed, design_cost_parts, summarize
from engine.running.executors import Cancelled, Executor, make_executor, split_even
from engine.running.launcher import process_alive
from engine.running.live import Fanout, LiveSteps
from engine.spec.keys import grid_keys, randomized_key, vanilla_key
from engine.spec.model import ExperimentSpec
from engine.store.database import POOLED_SEED, Store, combo_key, disk_full, is_disk_full, worked_seconds

__all__ = [
    "STAGES",
    "Progress",
    "exported_curriculum",
    "preflight",
    "run_experiment",
    "run_experiments",
    "shares_batches",
    "training_reward",
]

STAGES = ("grid", "evaluate", "plan", "curriculum", "vanilla", "compare")
"""The pipeline's stages, in the order they run; progress rows are keyed by these names."""


@dataclass(frozen=True)
class Progress:
    """How far one stage has come: jobs and env steps, done out of total."""

    stage: str
    done: int
    total: int
    steps_done: int = 0
    steps_total: int = 0


ProgressCallback = Callable[[Progress], None]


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


def preflight(spec: ExperimentSpec) -> None:
    """Build every combination's environment and one agent before anything is stored.

    Raises
    ------
    SpecError
        Naming ``hyperparameters`` (or ``parameters``) when stable-baselines3 or the
        environment refuses the settings.
    """
    from engine.spec.keys import environment_label
    from engine.training.sb3 import check_can_build, check_environments

    combos = [planning.as_dict(spec.names, c) for c in planning.combinations(spec.parameters)]
    try:
        check_environments(spec.environment, combos)
    except SpecError:
        raise
    except Exception as err:  # whatever a third-party environment raises on a value it cannot take
        raise SpecError(
            [
                (
                    "environment",
                    f"{environment_label(spec.environment)} failed to build or step: {type(err).__name__}: {err}",
                )
            ]
        ) from err
    try:
        check_can_build(
            spec.environment, combos, spec.algorithm, spec.resolved_hyperparameters(), spec.resolved_n_envs()
        )
    except (TypeError, ValueError, AssertionError, KeyError) as err:
        raise SpecError([("hyperparameters", f"{spec.algorithm} refused these settings: {err}")]) from err


def run_experiment(
    spec: ExperimentSpec,
    store: Store,
    experiment_id: int,
    *,
    executor: Executor | None = None,
    workers: int | None = None,
    backend: str | None = None,
    address: str | None = None,
    on_progress: ProgressCallback | None = None,
) -> dict:
    """Run (or resume) every stage of one stored experiment and return its summary.

    The experiment's status becomes ``running``, then ``done``; ``failed`` with the error
    text if a stage raises; ``cancelled`` if someone asks it to stop. ``backend`` and
    ``address`` override the spec's ``executor`` and ``ray_address``.
    """
    own = executor is None
    try:
        if executor is None:
            store.set_status(experiment_id, "running")
            executor = make_executor(workers, backend or spec.executor, address or spec.ray_address)
        return run_experiments([(spec, experiment_id)], store, executor=executor, on_progress=on_progress)[0]
    except (Cancelled, KeyboardInterrupt):
        if own and executor is None:  # stopped before its executor started
            store.set_status(experiment_id, "cancelled")
        raise
    except BaseException as err:
        if own and executor is None:
            import traceback

            store.set_status(experiment_id, "failed", error="".join(traceback.format_exception(err))[-8000:])
        raise
    finally:
        if own and executor is not None:
            executor.close()


def shares_batches(specs: list[ExperimentSpec]) -> bool:
    """Whether these experiments' curriculum runs can train in one batch: batched runs of one environment,
    algorithm, hyperparameters and n_envs (a study's policies of one environment)."""
    keys = {
        (
            s.resolved_run_trainer(),
            s.environment,
            s.algorithm,
            json.dumps(s.resolved_hyperparameters(), sort_keys=True, default=str),
            s.resolved_n_envs(),
        )
        for s in specs
    }
    return len(keys) == 1 and next(iter(keys))[0] == "batched"


def run_experiments(
    experiments: list[tuple[ExperimentSpec, int]],
    store: Store,
    *,
    executor: Executor,
    on_progress: ProgressCallback | None = None,
) -> list[dict]:
    """Run (or resume) several stored experiments together on ``executor``; their summaries, in order.

    Each runs its own stages up to its plans, one after the other. Where their curriculum runs
    can share batches (``shares_batches``: a study's policies of one environment, with batched
    runs), they then train together, one batch per worker for all of them, as a grid stage's
    trainings do; otherwise each experiment's curriculum runs train on their own. Then each
    finishes (vanilla runs, shared through their keys, and the comparison). An agent trains the
    same whatever shares its batch, so the stored runs are those each experiment makes alone.

    Every experiment's status becomes ``running``, then ``done``; on an error all that are not
    done become ``failed`` with its text; on a cancel of any of them (or Ctrl-C), ``cancelled``.
    """
    stages = [_Stages(spec, store, experiment_id, executor, on_progress) for spec, experiment_id in experiments]
    for st in stages:  # each stage's jobs stop on a cancel of any of them, not only when that one's turn comes
        st.group = [s.id for s in stages]
    pid = os.getpid()
    finished: list[dict] = []
    try:
        for st in stages:
            store.set_status(st.id, "running")
            store.set_worker(st.id, pid)
        prepared = [st.prepare() for st in stages]
        plans = [p[1] for p in prepared]
        if len(stages) > 1 and shares_batches([st.spec for st in stages]):
            _Stages.curricula(stages, plans)
        else:
            for st, pl in zip(stages, plans, strict=True):
                _Stages.curricula([st], [pl])
        for st, (needed, pl) in zip(stages, prepared, strict=True):
            if st.should_stop():  # its runs may all be reused, so nothing in finish would ask
                raise Cancelled("stopped on request")
            summary = st.finish(needed, pl)
            store.set_status(st.id, "done")
            finished.append(summary)
            with contextlib.suppress(sqlite3.Error, OSError):
                store.set_worker(st.id, None)
    except (Cancelled, KeyboardInterrupt):  # a cancel request, Ctrl-C, or SIGTERM (which the CLI turns into one)
        for st in stages[len(finished) :]:
            store.set_status(st.id, "cancelled")
        executor.abort()
        raise
    except BaseException as err:
        import traceback

        if is_disk_full(err):  # the reserve's room records why, and nothing half-written stays behind
            full = disk_full(store.root)
            store.release_reserve()
            for st in stages[len(finished) :]:
                with contextlib.suppress(sqlite3.Error, OSError):
                    store.set_status(st.id, "failed", error=str(full))
            raise full from err
        for st in stages[len(finished) :]:
            store.set_status(st.id, "failed", error="".join(traceback.format_exception(err))[-8000:])
        raise
    finally:
        for st in stages[len(finished) :]:
            with contextlib.suppress(sqlite3.Error, OSError):  # a full disk must not mask the error raised above
                store.set_worker(st.id, None)
    return finished


def exported_curriculum(store: Store, experiment_id: int, seed: int | None = None):
    """The curriculum one seed of a stored experiment was (or will be) trained along, as a ``Curriculum``.

    It is built by the very code that builds the engine's curriculum job, so a script that
    trains along it with ``CurriculumCallback`` runs what the engine runs.

    Raises
    ------
    SpecError
        If the seed is not the experiment's, or the experiment has no path for it yet.
    """
    from types import SimpleNamespace

    from engine.training.curriculum import Curriculum

    exp = store.experiment(experiment_id)
    spec = ExperimentSpec.parse(exp["spec"])
    seed = spec.seeds[0] if seed is None else seed
    if seed not in spec.seeds:
        raise SpecError([("--seed", f"{seed} is not allowed; experiment {experiment_id} has seeds {spec.seeds}")])
    plan = store.plans(experiment_id).get(POOLED_SEED if spec.mode == "pooled" else seed)
    if not plan or not plan.get("path"):
        raise SpecError(
            [
                (
                    "experiment",
                    f"experiment {experiment_id} has no path for seed {seed} yet ({exp['status']}); run it first",
                )
            ]
        )
    path = [tuple(float(c[n]) for n in spec.names) for c in plan["path"]]
    stages = _Stages(spec, store, experiment_id, None, None)  # type: ignore[arg-type]  # no executor: nothing runs
    job = stages.curriculum_job(seed, SimpleNamespace(path=path))  # type: ignore[arg-type]
    source = {
        "experiment_id": experiment_id,
        "name": spec.name,
        "seed": seed,
        "target_reward": spec.resolved_target_reward(),
    }
    if job.initial_model:
        source["warm_start_model"] = f"models/{stages.keys[(seed, path[0])]}.zip"
    return Curriculum(
        environment=spec.environment,
        phases=tuple(job.phases),
        thresholds=tuple(job.threshold(i) for i in range(len(job.phases))),
        phase_timesteps=job.phase_timesteps,
        window=job.window,
        min_episodes=job.min_episodes,
        total_timesteps=job.total_timesteps,
        seed=seed,
        n_envs=job.n_envs,
        algorithm=job.algorithm,
        hyperparameters=job.hyperparameters,
        rule=spec.curriculum.policy,
        initial_timesteps=job.initial_timesteps,
        source=source,
        target_envs=job.target_envs,
    )


_KIND_LABELS = {"vanilla": "t", "vanilla_design_cost": "t + design cost", "domain_randomization": "randomized"}


def _combo_text(combination: dict[str, float]) -> str:
    """``g=10, m=1``: a combination as a live curve's label names it."""
    return ", ".join(f"{name}={value:g}" for name, value in combination.items())


class _Stages:
    """The stages of one stored experiment, each a method that does only what the store lacks.

    ``run_experiment`` calls them all through ``all()``. Private: the benchmarks alone call
    single stages, to time them on their own.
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

    def all(self) -> dict:
        needed, plans = self.prepare()
        self.curriculum(plans)
        return self.finish(needed, plans)

    def prepare(self) -> tuple[dict[int, list[tuple[tuple, tuple]]], dict[int, planning.Plan]]:
        """The stages up to the plans: the grid, its evaluations, each seed's plan; (needed evaluations, plans)."""
        from engine.store.check import drop_damaged

        drop_damaged(self.store, self.id, self.keys.values())  # recomputed below, as a missing row is
        self.store.clear_live(self.id)  # an earlier session's unfinished jobs start again
        self.grid()
        rewards = self.train_rewards()
        needed = self.needed_evaluations(rewards)
        self.evaluate(needed)
        return needed, self.plan(rewards)

    def finish(self, needed: dict[int, list[tuple[tuple, tuple]]], plans: dict[int, planning.Plan]) -> dict:
        """The stages after the curriculum runs: the vanilla runs and the comparison; the summary."""
        design_cost = self.design_cost(needed, plans)
        self.vanilla(plans, design_cost)
        return self.compare(plans, design_cost)

    # --- helpers ----------------------------------------------------------------------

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
        s = self.spec
        return {
            "environment": s.environment,
            "algorithm": s.algorithm,
            "hyperparameters": s.resolved_hyperparameters(),
            "n_envs": s.resolved_n_envs(),
        }

    # --- stages -----------------------------------------------------------------------

    def grid(self) -> None:
        """Train every (combination, seed) that the store does not hold yet, and no other live process trains."""
        stored = self.store.training_keys(self.keys.values())
        for (s, c), k in self.keys.items():
            if k in stored and not self.store.model_ok(k):  # truncated or replaced: retrain rather than wedge
                print(
                    f"training of {self.combination(c)}, seed {s}: its model file is unreadable or not the one "
                    "stored; training it again",
                    file=sys.stderr,
                )
                self.store.forget_training(k)
                stored.discard(k)
        todo = [(s, c) for (s, c), k in self.keys.items() if k not in stored]
        per = self.spec.grid.timesteps
        total, done = len(self.keys), len(self.keys) - len(todo)
        # a stored training this experiment did not train itself is reused (from another experiment)
        own = {(t["seed"], t["combination"]) for t in self.store.tasks(self.id, "grid") if t["state"] == "done"}
        held = [(s, combo_key(self.combination(c))) for (s, c) in self.keys if (s, c) not in todo]
        self.store.set_tasks(self.id, "grid", [t for t in held if t in own], "done")
        self.store.set_tasks(self.id, "grid", [t for t in held if t not in own], "reused")
        self.store.set_tasks(self.id, "grid", [(s, combo_key(self.combination(c))) for s, c in todo], "queued")
        self.progress("grid", done, total, done * per, total * per)
        pid = os.getpid()
        while todo:
            # train what no other live process is training; wait for the rest, or take it over if its owner dies
            mine = self.store.claim([self.keys[t] for t in todo], pid, process_alive)
            # a training another head stored (and released) after ``todo`` was read is not trained again
            meanwhile = self.store.training_keys(mine)
            self.store.release(meanwhile, pid)
            mine -= meanwhile
            claimed = [t for t in todo if self.keys[t] in mine]
            waiting = [(s, combo_key(self.combination(c))) for s, c in todo if self.keys[(s, c)] not in mine]
            self.store.set_tasks(self.id, "grid", waiting, "waiting")

            def publish(extra: int, critical: int) -> None:  # the counters as they are when a report comes
                self.progress("grid", done, total, done * per + extra, total * per, critical=critical)  # noqa: B023

            live = LiveSteps(publish, {}, store=self.store, experiment_id=self.id, stage="grid")  # train() fills it
            for seed, combo in self.train(claimed, live):
                self.store.set_tasks(self.id, "grid", [(seed, combo_key(self.combination(combo)))], "done")
                done += 1
                live.flush()
            if len(claimed) < len(todo):
                self.wait_for_others()
            stored = self.store.training_keys(self.keys[t] for t in todo)
            arrived = [t for t in todo if t not in claimed and self.keys[t] in stored]
            self.store.set_tasks(self.id, "grid", [(s, combo_key(self.combination(c))) for s, c in arrived], "reused")
            done += len(arrived)
            self.progress("grid", done, total, done * per, total * per)
            todo = [t for t in todo if self.keys[t] not in stored]

    def wait_for_others(self, seconds: float = 1.0) -> None:
        """Pause while another process trains or evaluates what this run needs; stop if cancelled."""
        self.store.heartbeat(os.getpid())
        if self.should_stop():
            raise Cancelled("stopped on request")
        time.sleep(seconds)

    def train(self, todo: list[tuple[int, tuple]], live: LiveSteps | None = None) -> Iterator[tuple[int, tuple]]:
        """Train and store the grid trainings ``todo`` (leased to this process); each (seed, combination) as stored.

        The jobs' step reports go to ``live``.
        """
        from engine.training.sb3 import train_grid

        jobs = [self.train_job(s, c) for s, c in todo]
        groups, fn, payloads = self.batches(jobs, self.spec.resolved_trainer() == "batched", "train_jobs", train_grid)

        def started(i: int) -> None:
            tasks = [(todo[j][0], combo_key(self.combination(todo[j][1]))) for j in groups[i]]
            self.store.set_tasks(self.id, "grid", tasks, "running")

        try:
            reports = live.report if live is not None else None
            if live is not None:  # a job trains its group's trainings, each of the spec's grid steps
                live.budgets.update({i: len(g) * self.spec.grid.timesteps for i, g in enumerate(groups)})
                live.labels.update(
                    {
                        i: [f"seed {todo[j][0]} · {_combo_text(self.combination(todo[j][1]))}" for j in g]
                        for i, g in enumerate(groups)
                    }
                )
            for i, result in self.executor.run(
                fn, payloads, on_start=started, should_stop=self.should_stop, on_report=reports
            ):
                if live is not None:
                    live.end(i)
                for j, run in zip(groups[i], result if isinstance(result, list) else [result], strict=True):
                    job = jobs[j]
                    self.store.put_training(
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
                    )
                    self.store.release([job.key], os.getpid())
                    yield todo[j]
        finally:
            self.store.release([j.key for j in jobs], os.getpid())

    def batches(
        self, jobs: list[Any], batched: bool, batch: str, single: Callable[[Any], Any]
    ) -> tuple[list[list[int]], Callable[[Any], Any], list[Any]]:
        """How ``jobs`` go to the executor: (each payload's job indices, the function, the payloads).

        One job per payload for ``single`` (sb3), or, ``batched``, one batch per worker for
        ``engine.training.batched``'s function named ``batch`` (128 agents at most: ``batched.MAX_BATCH``),
        split as evenly as the workers allow. Torch is imported only then.
        """
        if not batched:
            return [[j] for j in range(len(jobs))], single, jobs
        from engine.training import batched as module

        groups = split_even(list(range(len(jobs))), self.executor.workers, module.MAX_BATCH)
        return groups, getattr(module, batch), [[jobs[j] for j in g] for g in groups]

    def train_job(self, seed: int, combo: tuple):
        """The grid training of ``combo`` with ``seed``."""
        from engine.training.sb3 import TrainJob

        return TrainJob(
            key=self.keys[(seed, combo)],
            combination=self.combination(combo),
            timesteps=self.spec.grid.timesteps,
            seed=seed,
            patience=self.spec.grid.patience,
            min_timesteps=self.spec.grid.min_timesteps,
            min_delta=self.spec.grid.min_delta,
            last_episodes=self.spec.grid.last_episodes,
            **self.job_settings(),
        )

    def train_rewards(self) -> dict[int, dict[tuple, float]]:
        """Each seed's training rewards, from the stored curves."""
        stored = self.store.trainings(self.keys.values())
        last = self.spec.grid.last_episodes
        return {
            s: {
                c: training_reward(stored[self.keys[(s, c)]]["curve"], last, str(self.combination(c)))
                for c in self.combos
            }
            for s in self.seeds
        }

    def plan_inputs(self, rewards: dict[int, dict[tuple, float]]) -> dict[int, dict[str, Any]]:
        """Each seed's rewards and keyword arguments for ``planning.make_plan``.

        Pooled: the seed-averaged rewards for every seed. Independent, with the experiment's
        ordering: each seed's own rewards, ordered by the seed-averaged ones, so every seed
        shares one graph shape, start and target. Per-seed ordering: each seed on its own.
        """
        spec = self.spec
        kwargs: dict[str, Any] = {
            "edges": spec.edges,
            "start": spec.combination_tuple("start"),
            "target": spec.combination_tuple("target"),
        }
        mean = planning.mean_over_seeds([rewards[s] for s in self.seeds])
        if spec.mode == "pooled":
            return {s: {"train_rewards": mean, **kwargs} for s in self.seeds}
        by = mean if spec.ordering == "experiment" else None
        return {s: {"train_rewards": rewards[s], "ordering_rewards": by, **kwargs} for s in self.seeds}

    def needed_evaluations(self, rewards: dict[int, dict[tuple, float]]) -> dict[int, list[tuple[tuple, tuple]]]:
        """The evaluation pairs each seed needs; refuses, before any evaluation, seeds with no path.

        Raises
        ------
        NoPath
            Naming every seed whose graph has no path from the start to the target.
        """
        spec = self.spec
        needed, stuck = {}, []
        for s, inputs in self.plan_inputs(rewards).items():
            try:
                needed[s] = planning.needed_evaluations(spec.parameters, scope=spec.evaluation.scope, **inputs)
            except NoPath as err:
                stuck.append(f"seed {s}: {err}")
        if stuck:
            raise NoPath("; ".join(stuck))
        return needed

    def evaluate(self, needed: dict[int, list[tuple[tuple, tuple]]]) -> None:
        """Evaluate every needed (trained on, evaluated on) pair that the store does not hold yet.

        The evaluations of one model form one job, leased like a training, so two processes
        that need the same model's evaluations never both run them.
        """
        ev = self.spec.evaluation
        total = sum(len(pairs) for pairs in needed.values())
        upper = ev.episodes * self.spec.family.max_episode_steps  # an episode ends by its step limit at the latest
        pid = os.getpid()
        while True:
            stored = self.store.evaluation_steps(self.keys.values(), ev.episodes, ev.seed)
            missing: dict[tuple[int, tuple], list[tuple]] = {}
            steps_done = 0
            for s, pairs in needed.items():
                for a, b in pairs:
                    pair = (self.keys[(s, a)], combo_key(self.combination(b)))
                    if pair in stored:
                        steps_done += stored[pair]
                    else:
                        missing.setdefault((s, a), []).append(b)
            done = total - sum(len(v) for v in missing.values())
            self.progress("evaluate", done, total, steps_done, steps_done + (total - done) * upper)
            if not missing:
                return
            lease = {m: f"eval:{self.keys[m]}:{ev.episodes}:{ev.seed}" for m in missing}
            mine = self.store.claim(lease.values(), pid, process_alive)
            claimed = {m: bs for m, bs in missing.items() if lease[m] in mine}
            try:
                for rows in self.run_evaluations(claimed):
                    done += len(rows)
                    steps_done += sum(row[-1] for row in rows)
                    self.progress("evaluate", done, total, steps_done, steps_done + (total - done) * upper)
            finally:
                self.store.release([lease[m] for m in claimed], pid)
            if len(claimed) < len(missing):
                self.wait_for_others()

    def run_evaluations(self, missing: dict[tuple[int, tuple], list[tuple]]) -> Iterator[list[tuple]]:
        """Evaluate each model of ``missing`` on its combinations and store the rows; each job's rows as stored."""
        from engine.training.sb3 import EvalJob, evaluate_job

        ev = self.spec.evaluation
        order = list(missing)
        settings = self.job_settings()

        def jobs():  # a generator: each model is read only when its job is submitted
            for s, a in order:
                key = self.keys[(s, a)]
                yield EvalJob(
                    training_key=key,
                    model=self.store.read_model(key),
                    environment=settings["environment"],
                    algorithm=settings["algorithm"],
                    combinations=[self.combination(b) for b in missing[(s, a)]],
                    episodes=ev.episodes,
                    seed=ev.seed,
                )

        for i, results in self.executor.run(evaluate_job, jobs(), should_stop=self.should_stop):
            s, a = order[i]
            rows = [
                (
                    self.keys[(s, a)],
                    combo_key(self.combination(b)),
                    ev.episodes,
                    ev.seed,
                    float(np.mean(r)),
                    r,
                    sum(lengths),
                )
                for b, (r, lengths) in zip(missing[(s, a)], results, strict=True)
            ]
            self.store.put_evaluations(rows)
            yield rows

    def evaluations(self, seed: int) -> dict[tuple[tuple, tuple], float]:
        """One seed's stored evaluations as {(a, b): reward}."""
        ev = self.spec.evaluation
        keys = {self.keys[(seed, c)]: c for c in self.combos}
        by_key = {combo_key(self.combination(c)): c for c in self.combos}
        stored = self.store.evaluations(keys, ev.episodes, ev.seed)
        return {(keys[k], by_key[on]): r for (k, on), r in stored.items() if on in by_key}

    def plan(self, rewards: dict[int, dict[tuple, float]]) -> dict[int, planning.Plan]:
        """Each seed's plan (pooled: one plan shared by every seed)."""
        self.progress("plan", 0, 1)
        inputs = self.plan_inputs(rewards)
        if self.spec.mode == "pooled":
            evaluations = planning.mean_over_seeds([self.evaluations(s) for s in self.seeds])
            plan = self.make_plan(inputs[self.seeds[0]], evaluations)
            self.store.put_plan(self.id, POOLED_SEED, plan.to_json())
            plans = dict.fromkeys(self.seeds, plan)
        else:
            plans = {s: self.make_plan(inputs[s], self.evaluations(s)) for s in self.seeds}
            for s, plan in plans.items():
                self.store.put_plan(self.id, s, plan.to_json())
        self.progress("plan", 1, 1)
        return plans

    def make_plan(self, inputs: dict[str, Any], evaluations) -> planning.Plan:
        kwargs = {k: v for k, v in inputs.items() if k != "train_rewards"}
        return planning.make_plan(
            self.spec.parameters, inputs["train_rewards"], evaluations, max_phases=self.spec.max_phases, **kwargs
        )

    def curriculum_job(self, seed: int, plan: planning.Plan):
        from engine.training.sb3 import CurriculumJob

        c, ev = self.spec.curriculum, self.spec.evaluation
        own = {a: r for (a, b), r in self.evaluations(seed).items() if a == b} if c.policy == "grid-matched" else {}
        warm: dict[str, Any] = {}
        if c.warm_start == "grid":  # the grid model of the path's first node, with its steps and curve
            key = self.keys[(seed, plan.path[0])]
            stored = self.store.trainings([key])[key]
            warm = {
                "initial_model": self.store.read_model(key),
                "initial_timesteps": stored["timesteps"],
                "initial_curve": tuple(tuple(p) for p in stored["curve"]),
                "initial_metrics": tuple(stored["metrics"]),
            }
        return CurriculumJob(
            phases=[self.combination(p) for p in plan.path],
            seed=seed,
            phase_timesteps=c.phase_timesteps,
            reward_threshold=c.reward_threshold,
            window=c.window,
            min_episodes=c.min_episodes,
            total_timesteps=c.total_timesteps,
            eval_episodes=ev.final_episodes,  # the final comparison scores on held-out episodes
            eval_seed=ev.final_seed,
            phase_thresholds=tuple(planning.phase_thresholds(c.policy, plan.path, c.reward_threshold, own)),
            target_envs=self.spec.target_envs(),
            **warm,
            **self.job_settings(),
        )

    def curriculum(self, plans: dict[int, planning.Plan]) -> None:
        """Train a fresh agent along each seed's path."""
        _Stages.curricula([self], [plans])

    @staticmethod
    def curricula(stages: list[_Stages], plans: list[dict[int, planning.Plan]]) -> None:
        """Train a fresh agent along each seed's path, for every experiment in ``stages`` at once.

        Their runs go to the executor together (``stages[0].run_jobs``): with batched runs, one
        batch per worker for all of them. Each experiment reports its own progress and live
        curves, and each run is stored under its own experiment as it comes back. Each counts
        its share of the stage's working time, in proportion to the steps its runs have left,
        so that the experiments' times add up to the stage's and each one's pace is the batch's.
        """
        items, labels, budgets, owner = [], [], [], []
        states = [st.curriculum_state(pl) for st, pl in zip(stages, plans, strict=True)]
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
            stages[k].store_curriculum(states[k], i, result)

    def curriculum_state(self, plans: dict[int, planning.Plan]) -> dict[str, Any]:
        """This experiment's curriculum runs to train, their jobs and budgets, and its progress so far."""
        runs = self.store.runs(self.id)
        todo = [s for s in self.seeds if (s, "curriculum") not in runs]
        jobs = [self.curriculum_job(s, plans[s]) for s in todo]
        c = self.spec.curriculum  # the most a run can take: every phase to k, or B
        upper = {
            s: c.total_timesteps or len(plans[s].path) * c.phase_timesteps + jobs[i].initial_timesteps
            for i, s in enumerate(todo)
        }
        state: dict[str, Any] = {
            "todo": todo,
            "jobs": jobs,
            "upper": upper,
            "done": len(self.seeds) - len(todo),
            "steps_done": sum(runs[(s, "curriculum")]["timesteps"] for s in self.seeds if s not in todo),
        }
        state["steps_total"] = state["steps_done"] + sum(upper.values())
        self.progress("curriculum", state["done"], len(self.seeds), state["steps_done"], state["steps_total"])
        state["live"] = LiveSteps(
            lambda extra, critical: self.progress(
                "curriculum",
                state["done"],
                len(self.seeds),
                state["steps_done"] + extra,
                state["steps_total"],
                critical=critical,
            ),
            {},
            store=self.store,
            experiment_id=self.id,
            stage="curriculum",
        )
        return state

    def store_curriculum(self, state: dict[str, Any], i: int, result: Any) -> None:
        """Store the curriculum run of ``state``'s ``i``-th seed to train, and count it in the progress."""
        s = state["todo"][i]
        run = _run_json(result, self.scored, self.spec.resolved_run_trainer(), phases=state["jobs"][i].phases)
        if result.model:
            run.update(self.store.put_run_model(f"curriculum-{self.id}-{s}", result.model))
        self.store.put_run(self.id, s, "curriculum", run)
        state["done"] += 1
        state["steps_done"] += result.timesteps
        state["steps_total"] += result.timesteps - state["upper"][s]
        state["live"].flush()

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
        groups, fn, payloads = self.batches(items, batched, "train_runs", _sb3_run)
        live.assign(
            {i: [labels[j] for j in g] for i, g in enumerate(groups)},
            {i: sum(budgets[j] for j in g) for i, g in enumerate(groups)},
        )
        stop = should_stop or self.should_stop
        for i, result in self.executor.run(fn, payloads, should_stop=stop, on_report=live.report):
            live.end(i)
            yield from zip(groups[i], result if isinstance(result, list) else [result], strict=True)

    def vanilla(self, plans: dict[int, planning.Plan], design_cost: dict[int, dict[str, int]]) -> None:
        """Train vanilla agents on the target for t, and for t plus the seed's design cost; and, with
        ``domain_randomization``, an agent for t on combinations drawn uniformly from the grid's.

        A run another experiment already made (same target, seed, settings and steps, as a
        study's policies at one budget ask for) is copied, not trained again.
        """
        runs = self.store.runs(self.id)
        wanted = []
        for s in self.seeds:
            t = runs[(s, "curriculum")]["timesteps"]
            # the curriculum's whole cost: the design, and its own steps past the grid model it may start from
            whole = t + design_cost[s]["total"] - design_cost[s]["warm_start"]
            wanted += [(s, "vanilla", t), (s, "vanilla_design_cost", whole)]
            if self.spec.domain_randomization:
                wanted.append((s, "domain_randomization", t))
        # a stored run short of its budget was trained for a smaller design cost (before every step the plan
        # read was charged): it is trained again, as is one that lacks its run
        todo = [w for w in wanted if (w[0], w[1]) not in runs or runs[(w[0], w[1])]["timesteps"] < w[2]]
        keyed = {"domain_randomization": randomized_key}
        keys = {
            w: keyed.get(w[1], vanilla_key)(self.spec, self.combination(plans[w[0]].target), w[0], w[2]) for w in todo
        }
        every = tuple(self.combination(c) for c in self.combos)  # what a domain-randomized episode draws from
        steps_done = sum(runs[(s, kind)]["timesteps"] for s, kind, _ in wanted if (s, kind, _) not in todo)
        steps_total = steps_done + sum(steps for _, _, steps in todo)  # runs end at whole rollouts: a little more
        done = len(wanted) - len(todo)
        pid = os.getpid()
        while todo:
            # a run stored by another experiment (or another head, meanwhile) is copied, not trained again
            stored = self.store.vanilla_runs(keys[w] for w in todo)  # a key names its budget: stored runs have it
            for w in [w for w in todo if keys[w] in stored]:
                self.store.put_run(self.id, w[0], w[1], stored[keys[w]])
                done += 1
                steps_done += stored[keys[w]]["timesteps"]
                steps_total += stored[keys[w]]["timesteps"] - w[2]
            todo = [w for w in todo if keys[w] not in stored]
            self.progress("vanilla", done, len(wanted), steps_done, steps_total)
            if not todo:
                return
            # train what no other live process trains now (the same key in another experiment): leased by key
            lease = {w: f"vanilla:{keys[w]}" for w in todo}
            mine = self.store.claim(lease.values(), pid, process_alive)
            # a run another head stored (and released) since ``stored`` was read is copied next time round
            meanwhile = {f"vanilla:{k}" for k in self.store.vanilla_runs(keys[w] for w in todo if lease[w] in mine)}
            self.store.release(meanwhile, pid)
            mine -= meanwhile
            claimed = [w for w in todo if lease[w] in mine]
            jobs = [
                (self.curriculum_job(s, plans[s]), steps, every if kind == "domain_randomization" else None)
                for s, kind, steps in claimed
            ]

            def publish(extra: int, critical: int) -> None:  # the counters as they are when a report comes
                self.progress("vanilla", done, len(wanted), steps_done + extra, steps_total, critical=critical)  # noqa: B023

            live = LiveSteps(publish, {}, store=self.store, experiment_id=self.id, stage="vanilla")
            labels = [f"seed {s} · {_KIND_LABELS[kind]}" for s, kind, _ in claimed]
            try:
                for i, result in self.run_jobs(jobs, live, labels, [steps for _, _, steps in claimed]):
                    s, kind, steps = claimed[i]
                    run = {**_run_json(result, self.scored, self.spec.resolved_run_trainer()), "key": keys[claimed[i]]}
                    if result.model:  # named by its key: the experiments that share the run share the file
                        run.update(self.store.put_run_model(f"vanilla-{keys[claimed[i]]}", result.model))
                    self.store.put_run(self.id, s, kind, run)
                    done += 1
                    steps_done += result.timesteps
                    steps_total += result.timesteps - steps
                    live.flush()
            finally:
                self.store.release([lease[w] for w in claimed], pid)
            todo = [w for w in todo if w not in claimed]
            if todo:
                self.wait_for_others()

    def design_cost(
        self, needed: dict[int, list[tuple[tuple, tuple]]], plans: dict[int, planning.Plan]
    ) -> dict[int, dict[str, int]]:
        """Each seed's design cost in parts (``comparison.design_cost_parts``): what its plan read."""
        stored = self.store.trainings(self.keys.values())
        ev = self.spec.evaluation
        steps = self.store.evaluation_steps(self.keys.values(), ev.episodes, ev.seed)
        grid = {s: sum(stored[self.keys[(s, c)]]["timesteps"] for c in self.combos) for s in self.seeds}
        evaluations = {
            s: sum(steps[(self.keys[(s, a)], combo_key(self.combination(b)))] for a, b in needed[s]) for s in self.seeds
        }
        warm = dict.fromkeys(self.seeds, 0)
        if self.spec.curriculum.warm_start == "grid":  # the grid model the run starts from: in t as well
            warm = {s: stored[self.keys[(s, plans[s].path[0])]]["timesteps"] for s in self.seeds}
        rule = "pooled" if self.spec.mode == "pooled" else self.spec.ordering
        return design_cost_parts(rule, grid, evaluations, warm)

    def rescore(self, plans: dict[int, planning.Plan]) -> None:
        """Score again, on the held-out episodes, every run stored with other episodes (or none recorded).

        Runs made before held-out scoring were scored on the design's own episodes; a resumed
        experiment could pair such a run with one scored on the held-out ones. Only evaluation
        episodes are spent: each run's stored model is evaluated, not trained again.

        Raises
        ------
        CurrigraphError
            If such a run has no stored model to score.
        """
        from engine.training.sb3 import EvalJob, evaluate_job

        runs = self.store.runs(self.id)
        stale = [k for k, r in runs.items() if (r.get("eval_episodes"), r.get("eval_seed")) != self.scored]
        if not stale:
            return
        jobs = []
        for s, kind in stale:
            try:
                model = self.store.read_run_model(runs[(s, kind)])
            except StoreError as err:
                raise CurrigraphError(
                    f"the {kind} run of seed {s} was scored on other episodes than evaluation.final_episodes and "
                    f"final_seed, and cannot be scored again: {err}"
                ) from err
            target = self.combination(plans[s].target)
            settings = self.job_settings()
            jobs.append(EvalJob(kind, model, settings["environment"], settings["algorithm"], [target], *self.scored))
        for i, ((returns, _),) in self.executor.run(evaluate_job, jobs, should_stop=self.should_stop):
            s, kind = stale[i]
            run = {**runs[(s, kind)], "eval_returns": returns, "eval_reward": float(np.mean(returns))}
            self.store.put_run(self.id, s, kind, {**run, "eval_episodes": self.scored[0], "eval_seed": self.scored[1]})

    def compare(self, plans: dict[int, planning.Plan], design_cost: dict[int, dict[str, int]]) -> dict:
        """The comparison on the experiment's one target, stored as the experiment's summary."""
        self.rescore(plans)
        runs = self.store.runs(self.id)
        target_reward = self.spec.resolved_target_reward()
        targets = {plans[s].target for s in self.seeds}
        if len(targets) != 1:  # every mode and ordering gives one target; a change that breaks that must not pass
            raise CurrigraphError(f"the seeds' paths end at different targets {sorted(targets)}")
        per_seed = [
            compare_seed(
                s,
                {kind: runs[(s, kind)] for kind in (*RUN_KINDS, *BASELINES) if (s, kind) in runs},
                self.evaluations(s)[(plans[s].target, plans[s].target)],
                target_reward,
                design_cost[s],
            )
            for s in self.seeds
        ]
        first = plans[self.seeds[0]]
        summary = summarize(
            per_seed,
            target_reward,
            seed=self.spec.evaluation.seed,
            plan={
                # per-seed orderings with no start named: each seed starts at its own easiest
                "start": self.combination(first.start) if len({plans[s].start for s in self.seeds}) == 1 else None,
                "target": self.combination(first.target),
                "ordering": first.ordering,
                "ordering_rule": "pooled" if self.spec.mode == "pooled" else self.spec.ordering,
            },
        )
        self.store.set_summary(self.id, summary)
        if self.spec.videos:  # a few seconds of each run's agent on the target; failures become notes
            from engine.training.videos import record_grid_models, record_runs

            summary["video_notes"] = record_runs(self.store, self.id) + record_grid_models(self.store, self.id)
            self.store.set_summary(self.id, summary)
        self.progress("compare", 1, 1)
        return summary


def _sb3_run(item):
    """One curriculum run (``(job, None, None)``) or vanilla run (``(job, steps, randomize)``) with SB3."""
    from engine.training.sb3 import train_curriculum, train_vanilla

    job, steps, randomize = item
    return train_curriculum(job) if steps is None else train_vanilla(job, steps, randomize)


def _run_json(result, scored: tuple[int, int], trainer: str, phases: list | None = None) -> dict:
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
