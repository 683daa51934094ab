"""The pipeline: grid -> evaluate -> plan (ordering, graph, path) -> curriculum -> vanilla -> compare.

Each stage looks in the store first and does only what is missing, so re-running an
experiment resumes it, and a killed run loses at most the jobs that were in flight.
Results are written by this (the head) process as jobs finish; jobs themselves only
compute, so any executor can run them.

The stages themselves live in ``engine.running.stages``, one module per stage or group of
stages, each a function of one experiment's shared state (``stages.state.StageRun``); this
module runs them in order, for one experiment or several together, and records how each ends.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3

from engine.errors import JobFailed, SpecError
from engine.method import planning
from engine.running.executors import Cancelled, Executor, LocalExecutor, make_executor
from engine.running.launcher import LOG_NAME, process_alive
from engine.running.stages import compare, curriculum, evaluate, grid, plan, vanilla
from engine.running.stages.grid import training_reward
from engine.running.stages.state import Progress, ProgressCallback, StageRun
from engine.spec.model import ExperimentSpec
from engine.store.database import Store, disk_full, is_disk_full
from engine.store.rows import POOLED_SEED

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


def preflight(spec: ExperimentSpec, executor: Executor | None = None) -> None:
    """Build every combination's environment and one agent before anything is stored.

    Given a local pool, the check runs in one of its processes, which load torch and SB3 for
    the jobs anyway; the head then never loads them. Elsewhere it runs here.

    Raises
    ------
    SpecError
        Naming ``hyperparameters`` (or ``parameters``) when stable-baselines3 or the
        environment refuses the settings.
    """
    if isinstance(executor, LocalExecutor):
        from engine.training.jobs import Task

        for _ in executor.run(Task("engine.running.pipeline", "preflight"), [spec]):
            pass
        return
    from engine.spec.keys import environment_label
    from engine.training.env_checks import check_environments
    from engine.training.sb3 import check_can_build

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
    stages = [StageRun(spec, store, experiment_id, executor, on_progress) for spec, experiment_id in experiments]
    for st in stages:  # each stage's jobs stop on a cancel of any of them, not only when that one's turn comes
        st.group = [s.id for s in stages]
    pid = os.getpid()
    finished: list[dict] = []
    try:
        for st in stages:
            store.set_status(st.id, "running")
            store.set_worker(st.id, pid)
        prepared = [_prepare(st) for st in stages]
        plans = [p[1] for p in prepared]
        if len(stages) > 1 and shares_batches([st.spec for st in stages]):
            curriculum.curricula(stages, plans)
        else:
            for st, pl in zip(stages, plans, strict=True):
                curriculum.curricula([st], [pl])
        for st, (needed, pl) in zip(stages, prepared, strict=True):
            if st.should_stop():  # its runs may all be reused, so nothing in finish would ask
                raise Cancelled("stopped on request")
            summary = _finish(st, needed, pl)
            store.set_status(st.id, "done")
            store.release_dead(process_alive)  # a killed process's leases outlive it: none stays past a done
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
        if isinstance(err, JobFailed):  # one line says it whole; the traceback goes to the worker log only
            _log_traceback(store, [st.id for st in stages[len(finished) :]], err)
        for st in stages[len(finished) :]:
            text = str(err) if isinstance(err, JobFailed) else "".join(traceback.format_exception(err))[-8000:]
            store.set_status(st.id, "failed", error=text)
        raise
    finally:
        for st in stages[len(finished) :]:
            with contextlib.suppress(sqlite3.Error, OSError):  # a full disk must not mask the error raised above
                store.set_worker(st.id, None)
    return finished


def _log_traceback(store: Store, experiment_ids: list[int], err: BaseException) -> None:
    """Append ``err``'s whole traceback to the store's worker log (``worker.log``), where the one line points."""
    import time
    import traceback

    with contextlib.suppress(OSError), open(store.root / LOG_NAME, "a") as log:
        ids = ", ".join(map(str, experiment_ids))
        log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} experiment {ids} failed: {err}\n")
        log.write("".join(traceback.format_exception(err)))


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
    stages = StageRun(spec, store, experiment_id, None, None)  # type: ignore[arg-type]  # no executor: nothing runs
    job = curriculum.curriculum_job(stages, seed, SimpleNamespace(path=path))  # type: ignore[arg-type]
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


def _all(st: StageRun) -> dict:
    """Every stage of one experiment on its own, in order; its summary (``run_experiments`` runs the same
    stages, with the curriculum runs of experiments that share batches trained together)."""
    needed, plans = _prepare(st)
    curriculum.curriculum(st, plans)
    return _finish(st, needed, plans)


def _prepare(st: StageRun) -> tuple[dict[int, list[tuple[tuple, tuple]]], dict[int, planning.Plan]]:
    """The stages up to the plans: the grid, its evaluations, each seed's plan; (needed evaluations, plans)."""
    from engine.store.check import drop_damaged

    drop_damaged(st.store, st.id, st.keys.values())  # recomputed below, as a missing row is
    st.store.clear_live(st.id)  # an earlier session's unfinished jobs start again
    grid.grid(st)
    rewards = grid.train_rewards(st)
    needed = plan.needed_evaluations(st, rewards)
    evaluate.evaluate(st, needed)
    return needed, plan.plan(st, rewards)


def _finish(st: StageRun, needed: dict[int, list[tuple[tuple, tuple]]], plans: dict[int, planning.Plan]) -> dict:
    """The stages after the curriculum runs: the vanilla runs and the comparison; the summary."""
    design_cost = vanilla.design_cost(st, needed, plans)
    vanilla.vanilla(st, plans, design_cost)
    return compare.compare(st, plans, design_cost)
