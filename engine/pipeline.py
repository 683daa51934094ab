"""The pipeline: grid -> ordering -> evaluate -> graph and path -> curriculum -> vanilla -> compare.

Each stage looks in the store first and does only what is missing, so re-running an
experiment resumes it, and a killed run loses at most the jobs that were in flight.
Results are written by this (the head) process as jobs finish; jobs themselves only
compute, so any executor can run them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from engine import planning
from engine.errors import CurrigraphError, SpecError
from engine.executors import Cancelled, Executor, make_executor
from engine.keys import training_key
from engine.spec import ExperimentSpec
from engine.store import POOLED_SEED, Store, combo_key

__all__ = ["STAGES", "Progress", "Stages", "preflight", "run_experiment", "training_reward"]

STAGES = ("grid", "evaluate", "plan", "curriculum", "vanilla", "compare")


@dataclass(frozen=True)
class Progress:
    """How far one stage has come: jobs and env steps, done out of total."""

    stage: str
    done: int
    total: int
    steps_done: int = 0
    steps_total: int = 0


Reporter = Callable[[Progress], None]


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
    from engine.training import check_can_build

    combos = [planning.as_dict(spec.names, c) for c in planning.combinations(spec.parameters)]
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
    reporter: Reporter | None = None,
) -> dict:
    """Run (or resume) every stage of one stored experiment and return its summary.

    The experiment's status becomes ``running``, then ``done``; ``failed`` with the error
    text if a stage raises; ``cancelled`` if someone asks it to stop. ``backend`` and
    ``address`` override the spec's ``executor`` and ``ray_address``.
    """
    own = executor is None
    store.set_status(experiment_id, "running")
    store.set_worker(experiment_id, os.getpid())
    try:
        if executor is None:
            executor = make_executor(workers, backend or spec.executor, address or spec.ray_address)
        summary = Stages(spec, store, experiment_id, executor, reporter).all()
    except Cancelled:
        store.set_status(experiment_id, "cancelled")
        raise
    except BaseException as err:
        import traceback

        store.set_status(experiment_id, "failed", error="".join(traceback.format_exception(err))[-8000:])
        raise
    finally:
        if own and executor is not None:
            executor.close()
        store.set_worker(experiment_id, None)
    store.set_status(experiment_id, "done")
    return summary


class Stages:
    """The stages of one stored experiment, each a method that does only what the store lacks.

    ``run_experiment`` calls them all through ``all()``; the benchmarks call single stages
    (``grid()``; or grid, evaluate and plan for the design cost) to time them alone.
    """

    def __init__(self, spec: ExperimentSpec, store: Store, experiment_id: int, executor: Executor, reporter):
        self.spec = spec
        self.store = store
        self.id = experiment_id
        self.executor = executor
        self.reporter = reporter
        self.names = spec.names
        self.combos = planning.combinations(spec.parameters)
        self.seeds = list(spec.seeds)
        self.keys = {
            (s, c): training_key(spec, planning.as_dict(self.names, c), s) for s in self.seeds for c in self.combos
        }

    def all(self) -> dict:
        self.grid()
        rewards = self.train_rewards()
        units = self.units(rewards)
        self.evaluate(units)
        plans = self.plan(units, rewards)
        self.curriculum(plans)
        self.vanilla(plans)
        return self.compare(plans)

    # --- helpers ----------------------------------------------------------------------

    def report(self, stage: str, done: int, total: int, steps_done: int = 0, steps_total: int = 0) -> None:
        self.store.set_progress(self.id, stage, done, total, steps_done, steps_total)
        if self.reporter is not None:
            self.reporter(Progress(stage, done, total, steps_done, steps_total))

    def should_stop(self) -> bool:
        return self.store.experiment(self.id)["status"] == "cancelling"

    def d(self, combo: tuple) -> dict[str, float]:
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
        """Train every (combination, seed) that the store does not hold yet."""
        from engine.training import TrainJob, train_grid

        stored = self.store.training_keys(self.keys.values())
        todo = [(s, c) for (s, c), k in self.keys.items() if k not in stored]
        per = self.spec.grid.timesteps
        total, done = len(self.keys), len(self.keys) - len(todo)
        self.store.set_tasks(
            self.id, "grid", [(s, combo_key(self.d(c))) for (s, c) in self.keys if (s, c) not in todo], "done"
        )
        self.store.set_tasks(self.id, "grid", [(s, combo_key(self.d(c))) for s, c in todo], "queued")
        self.report("grid", done, total, done * per, total * per)
        jobs = [
            TrainJob(
                key=self.keys[(s, c)],
                combination=self.d(c),
                timesteps=per,
                seed=s,
                patience=self.spec.grid.patience,
                min_timesteps=self.spec.grid.min_timesteps,
                min_delta=self.spec.grid.min_delta,
                last_episodes=self.spec.grid.last_episodes,
                **self.job_settings(),
            )
            for s, c in todo
        ]

        def started(i: int) -> None:
            s, c = todo[i]
            self.store.set_tasks(self.id, "grid", [(s, combo_key(self.d(c)))], "running")

        for i, result in self.executor.run(train_grid, jobs, on_start=started, should_stop=self.should_stop):
            job = jobs[i]
            self.store.put_training(
                job.key,
                environment=job.environment,
                combination=job.combination,
                algorithm=job.algorithm,
                seed=job.seed,
                timesteps=result.timesteps,
                curve=result.curve,
                seconds=result.seconds,
                model=result.model,
            )
            self.store.set_tasks(self.id, "grid", [(job.seed, combo_key(job.combination))], "done")
            done += 1
            self.report("grid", done, total, done * per, total * per)

    def train_rewards(self) -> dict[int, dict[tuple, float]]:
        """Each seed's training rewards, from the stored curves."""
        stored = self.store.trainings(self.keys.values())
        last = self.spec.grid.last_episodes
        return {
            s: {c: training_reward(stored[self.keys[(s, c)]]["curve"], last, str(self.d(c))) for c in self.combos}
            for s in self.seeds
        }

    def units(self, rewards: dict[int, dict[tuple, float]]) -> dict[int, list[tuple[tuple, tuple]]]:
        """The evaluation pairs each seed needs (pooled: every seed needs the pooled graph's pairs)."""
        spec = self.spec
        by_unit = (
            {POOLED_SEED: planning.mean_over_seeds([rewards[s] for s in self.seeds])}
            if spec.mode == "pooled"
            else rewards
        )
        needed: dict[int, list[tuple[tuple, tuple]]] = {}
        for unit, r in by_unit.items():
            if spec.evaluation.scope == "all":
                pairs = [(a, b) for a in self.combos for b in self.combos]
            else:
                plan = planning.make_plan(
                    spec.parameters,
                    r,
                    edges=spec.edges,
                    start=spec.combination_tuple("start"),
                    target=spec.combination_tuple("target"),
                )
                edges = [(e.source, e.target) for e in plan.edges]
                pairs = sorted(planning.required_evaluations(edges, self.combos) | {(plan.target, plan.target)})
            for s in self.seeds if unit == POOLED_SEED else [unit]:
                needed[s] = pairs
        return needed

    def evaluate(self, needed: dict[int, list[tuple[tuple, tuple]]]) -> None:
        """Evaluate every needed (trained on, evaluated on) pair that the store does not hold yet."""
        from engine.training import EvalJob, evaluate_job

        ev = self.spec.evaluation
        stored = self.store.evaluations(self.keys.values(), ev.episodes, ev.seed)
        missing: dict[tuple[int, tuple], list[tuple]] = {}
        total = 0
        for s, pairs in needed.items():
            for a, b in pairs:
                total += 1
                if (self.keys[(s, a)], combo_key(self.d(b))) not in stored:
                    missing.setdefault((s, a), []).append(b)
        done = total - sum(len(v) for v in missing.values())
        self.report("evaluate", done, total)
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
                    combinations=[self.d(b) for b in missing[(s, a)]],
                    episodes=ev.episodes,
                    seed=ev.seed,
                )

        for i, results in self.executor.run(evaluate_job, jobs(), should_stop=self.should_stop):
            s, a = order[i]
            rows = [
                (self.keys[(s, a)], combo_key(self.d(b)), ev.episodes, ev.seed, float(np.mean(r)), r, sum(lengths))
                for b, (r, lengths) in zip(missing[(s, a)], results, strict=True)
            ]
            self.store.put_evaluations(rows)
            done += len(rows)
            self.report("evaluate", done, total)

    def evaluations(self, seed: int) -> dict[tuple[tuple, tuple], float]:
        """One seed's stored evaluations as {(a, b): reward}."""
        ev = self.spec.evaluation
        keys = {self.keys[(seed, c)]: c for c in self.combos}
        by_key = {combo_key(self.d(c)): c for c in self.combos}
        stored = self.store.evaluations(keys, ev.episodes, ev.seed)
        return {(keys[k], by_key[on]): r for (k, on), r in stored.items() if on in by_key}

    def plan(self, needed, rewards) -> dict[int, planning.Plan]:
        """Each seed's plan (pooled: one plan shared by every seed)."""
        spec = self.spec
        kwargs = {
            "edges": spec.edges,
            "start": spec.combination_tuple("start"),
            "target": spec.combination_tuple("target"),
            "max_phases": spec.max_phases,
        }
        self.report("plan", 0, 1)
        if spec.mode == "pooled":
            pooled_rewards = planning.mean_over_seeds([rewards[s] for s in self.seeds])
            pooled_evals = planning.mean_over_seeds([self.evaluations(s) for s in self.seeds])
            plan = planning.make_plan(spec.parameters, pooled_rewards, pooled_evals, **kwargs)
            self.store.put_plan(self.id, POOLED_SEED, plan.to_json())
            plans = dict.fromkeys(self.seeds, plan)
        else:
            plans = {}
            for s in self.seeds:
                plans[s] = planning.make_plan(spec.parameters, rewards[s], self.evaluations(s), **kwargs)
                self.store.put_plan(self.id, s, plans[s].to_json())
        self.report("plan", 1, 1)
        return plans

    def curriculum_job(self, seed: int, plan: planning.Plan):
        from engine.training import CurriculumJob

        c, ev = self.spec.curriculum, self.spec.evaluation
        return CurriculumJob(
            phases=[self.d(p) for p in plan.path],
            seed=seed,
            phase_timesteps=c.phase_timesteps,
            reward_threshold=c.reward_threshold,
            window=c.window,
            min_episodes=c.min_episodes,
            total_timesteps=c.total_timesteps,
            eval_episodes=ev.episodes,
            eval_seed=ev.seed,
            **self.job_settings(),
        )

    def curriculum(self, plans: dict[int, planning.Plan]) -> None:
        """Train a fresh agent along each seed's path."""
        from engine.training import train_curriculum

        runs = self.store.runs(self.id)
        todo = [s for s in self.seeds if (s, "curriculum") not in runs]
        done = len(self.seeds) - len(todo)
        self.report("curriculum", done, len(self.seeds))
        jobs = [self.curriculum_job(s, plans[s]) for s in todo]
        for i, result in self.executor.run(train_curriculum, jobs, should_stop=self.should_stop):
            s = todo[i]
            self.store.put_run(self.id, s, "curriculum", _run_json(result, phases=jobs[i].phases))
            done += 1
            self.report("curriculum", done, len(self.seeds))

    def vanilla(self, plans: dict[int, planning.Plan]) -> None:
        """Train vanilla agents on the target for t, and for t plus the seed's grid steps."""
        runs = self.store.runs(self.id)
        grid_steps = self.grid_steps()
        wanted = []
        for s in self.seeds:
            t = runs[(s, "curriculum")]["timesteps"]
            wanted += [(s, "vanilla", t), (s, "vanilla_full_cost", t + grid_steps[s])]
        todo = [w for w in wanted if (w[0], w[1]) not in runs]
        done = len(wanted) - len(todo)
        self.report("vanilla", done, len(wanted))
        jobs = [(self.curriculum_job(s, plans[s]), steps) for s, _, steps in todo]
        for i, result in self.executor.run(_vanilla, jobs, should_stop=self.should_stop):
            s, kind, _ = todo[i]
            self.store.put_run(self.id, s, kind, _run_json(result))
            done += 1
            self.report("vanilla", done, len(wanted))

    def grid_steps(self) -> dict[int, int]:
        """The env steps each seed's grid trainings used: the cost of designing its curriculum."""
        stored = self.store.trainings(self.keys.values())
        return {s: sum(stored[self.keys[(s, c)]]["timesteps"] for c in self.combos) for s in self.seeds}

    def compare(self, plans: dict[int, planning.Plan]) -> dict:
        """Improvement per seed and aggregates over seeds, stored as the experiment's summary."""
        runs = self.store.runs(self.id)
        target_reward = self.spec.resolved_target_reward()
        per_seed = []
        for s in self.seeds:
            plan = plans[s]
            cur, van, full = (runs[(s, k)] for k in ("curriculum", "vanilla", "vanilla_full_cost"))
            per_seed.append(
                {
                    "seed": s,
                    "curriculum": cur["eval_reward"],
                    "vanilla": van["eval_reward"],
                    "vanilla_full_cost": full["eval_reward"],
                    "grid_target": self.evaluations(s)[(plan.target, plan.target)],
                    "timesteps": cur["timesteps"],
                    "improvement": planning.improvement(target_reward, van["eval_reward"], cur["eval_reward"]),
                    "improvement_full_cost": planning.improvement(
                        target_reward, full["eval_reward"], cur["eval_reward"]
                    ),
                }
            )
        summary = summarize(per_seed, target_reward, self.grid_steps())
        self.store.set_summary(self.id, summary)
        self.report("compare", 1, 1)
        return summary


def summarize(per_seed: list[dict], target_reward: float, grid_steps: dict[int, int]) -> dict:
    """Mean ± std over seeds of every per-seed figure."""

    def stats(key: str) -> dict[str, float]:
        values = [r[key] for r in per_seed if not math.isnan(r[key])]
        if not values:
            return {"mean": math.nan, "std": math.nan}
        return {"mean": float(np.mean(values)), "std": float(np.std(values))}

    keys = ("curriculum", "vanilla", "vanilla_full_cost", "grid_target", "timesteps", "improvement")
    out = {"target_reward": target_reward, "per_seed": per_seed, **{k: stats(k) for k in keys}}
    out["improvement_full_cost"] = stats("improvement_full_cost")
    out["design_timesteps"] = {"mean": float(np.mean(list(grid_steps.values())))}
    return out


def _vanilla(job_and_steps):
    from engine.training import train_vanilla

    job, steps = job_and_steps
    return train_vanilla(job, steps)


def _run_json(result, phases: list | None = None) -> dict:
    out = {
        "timesteps": result.timesteps,
        "eval_reward": result.eval_reward,
        "eval_returns": result.eval_returns,
        "curve": result.curve,
        "seconds": result.seconds,
    }
    if phases is not None:
        out["phase_starts"] = result.phase_starts
        out["phases"] = phases
    return out
