"""What a spec costs before it runs: trainings, evaluations, env steps and seconds.

Pure arithmetic on the spec and the throughput stored trainings measured; no torch. The
Setup, Experiments and Runs pages show these figures.
"""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass

from engine.method import planning
from engine.spec.keys import grid_keys
from engine.spec.model import ExperimentSpec
from engine.store.database import Store
from engine.store.rows import combo_key

__all__ = [
    "EVALUATION_SPEEDUP",
    "LONGEST_RUN_SECONDS",
    "PROCESS_BYTES",
    "ROUGH_STEPS_PER_SECOND",
    "VANILLA_PARTS",
    "Estimate",
    "Rate",
    "duration_text",
    "estimate",
    "machine_estimate",
    "machine_memory",
    "measured_rate",
    "measured_run_rate",
    "memory_bytes",
    "probed_rate",
    "rounded_budgets",
    "run_rate",
    "stage_parts",
    "stored_work",
    "too_big",
    "unmeasured_trainers",
]

ROUGH_STEPS_PER_SECOND = 2000.0
"""Env steps per second of one training process when the store has no measurement yet (PPO, small MLP)."""


EVALUATION_SPEEDUP = 10.0
"""How many evaluation steps (inference only) cost one training step; about 15 measured here, 10 to be safe."""

LONGEST_RUN_SECONDS = 7 * 86_400.0
"""A run estimated to take longer than this (a week) starts only when asked twice (``engine run --yes``)."""

PROCESS_BYTES = 350 * 2**20
"""One worker process with torch, SB3 and the environments loaded, before its buffers (295-342 MB measured)."""


@dataclass(frozen=True)
class Rate:
    """Env steps per second of one training process, and where the figure comes from."""

    steps_per_second: float
    source: str
    measured: bool

    def described(self) -> str:
        """The pace and where it comes from, in words. An unmeasured rate is a rough default, whose source already
        says its figure."""
        if not self.measured:
            return self.source
        return f"{self.steps_per_second:,.0f} env steps/s per process, {self.source}"


def probed_rate(store: Store, environment: str, algorithm: str, trainer: str) -> Rate | None:
    """The pace a timed probe measured here (``engine.training.probe``, ``engine probe``); None if none."""
    found = store.probe(environment, algorithm, trainer)
    if found is None:
        return None
    rate, seconds = found
    return Rate(rate, f"timed on this machine over {seconds:.1f} s of {trainer} {environment} training", True)


def measured_rate(store: Store, environment: str, algorithm: str, trainer: str | None = None) -> Rate:
    """The throughput of this machine's stored trainings of the environment; else a timed probe of ``trainer``;
    else a labelled rough default."""
    found = store.throughput(environment, algorithm)
    if found is not None:
        rate, n = found
        return Rate(rate, f"measured on this machine over {n} stored {environment} {algorithm} trainings", True)
    found = store.throughput(environment)
    if found is not None:
        rate, n = found
        return Rate(rate, f"measured over {n} stored {environment} trainings of other algorithms", True)
    if trainer is not None and (probed := probed_rate(store, environment, algorithm, trainer)) is not None:
        return probed
    return Rate(
        ROUGH_STEPS_PER_SECOND,
        f"a rough default of {ROUGH_STEPS_PER_SECOND:,.0f} steps/s: no {environment} training is stored yet",
        False,
    )


def measured_run_rate(store: Store, environment: str, algorithm: str, trainer: str | None = None) -> Rate | None:
    """The throughput of this machine's stored curriculum and vanilla runs of the environment; else a timed probe
    of ``trainer``; None if neither.

    Runs can train slower than the grid (one SB3 agent per process beside a batched grid), so
    the estimate prices their stages at this pace when the store has one.
    """
    found = store.run_throughput(environment, algorithm)
    if found is None:
        return None if trainer is None else probed_rate(store, environment, algorithm, trainer)
    rate, n = found
    return Rate(rate, f"measured on this machine over {n} stored {environment} {algorithm} runs", True)


def unmeasured_trainers(store: Store, spec: ExperimentSpec) -> list[str]:
    """The trainers whose pace the estimate of ``spec`` would take at a rough default: what a probe should time."""
    out = []
    if not measured_rate(store, spec.environment, spec.algorithm, spec.resolved_trainer()).measured:
        out.append(spec.resolved_trainer())
    run_trainer = spec.resolved_run_trainer()
    differs = run_trainer != spec.resolved_trainer() and run_trainer not in out
    if differs and measured_run_rate(store, spec.environment, spec.algorithm, run_trainer) is None:
        out.append(run_trainer)
    return out


def run_rate(store: Store, spec: ExperimentSpec, experiment_id: int) -> Rate | None:
    """The throughput of the grid trainings this experiment trained itself (not reused); None before the first."""
    trained = {(t["seed"], t["combination"]) for t in store.tasks(experiment_id, "grid") if t["state"] == "done"}
    held = grid_keys(spec, held=store.training_keys)
    keys = [k for (s, c), k in held.items() if (s, combo_key(planning.as_dict(spec.names, c))) in trained]
    rows = [(steps, seconds) for steps, seconds in store.training_costs(keys).values() if seconds > 0]
    if not rows:
        return None
    steps, seconds = sum(r[0] for r in rows), sum(r[1] for r in rows)
    return Rate(steps / seconds, f"measured in this run over {len(rows)} grid trainings", True)


@dataclass(frozen=True)
class Estimate:
    """What a spec implies before anything runs; curriculum figures are upper bounds.

    ``steps`` and ``seconds`` are per pipeline stage (``grid``, ``evaluate``,
    ``curriculum``, ``vanilla``); an evaluation step costs ``1 / EVALUATION_SPEEDUP`` of a training step.
    """

    combinations: int
    trainings: int
    evaluations: int
    evaluation_episodes: int
    steps: dict[str, int]
    seconds: dict[str, float]
    workers: int
    reused_trainings: int = 0
    """Grid trainings the store holds already: they cost nothing now (their steps still count as design cost)."""
    reused_evaluations: int = 0
    """Evaluations the store holds already."""
    rough: tuple[str, ...] = ()
    """The stages priced at a rough default (``ROUGH_STEPS_PER_SECOND``): nothing of theirs is measured here yet."""
    vanilla_parts: dict[str, int] = dataclasses.field(default_factory=dict)
    """The vanilla stage's env steps by the run they train (``VANILLA_PARTS``): vanilla at t + design cost is
    usually most of it, and most of a whole small experiment."""

    @property
    def total_steps(self) -> int:
        return sum(self.steps.values())

    @property
    def total_seconds(self) -> float:
        return sum(self.seconds.values())


def stored_work(store: Store, spec: ExperimentSpec) -> tuple[int, int]:
    """How many of the spec's grid trainings, and of their evaluations on its combinations, the store holds."""
    keys = list(grid_keys(spec, held=store.training_keys).values())
    trainings = len(store.training_keys(keys))
    on = {combo_key(planning.as_dict(spec.names, c)) for c in planning.combinations(spec.parameters)}
    stored = store.evaluations(keys, spec.evaluation.episodes, spec.evaluation.seed)
    return trainings, sum(1 for _, b in stored if b in on)


def estimate(
    spec: ExperimentSpec,
    steps_per_second: float,
    workers: int | None = None,
    reused: tuple[int, int] = (0, 0),
    run_steps_per_second: float | None = None,
) -> Estimate:
    """Trainings, evaluations, env steps and seconds a spec implies, with ``workers`` processes side by side.

    ``reused`` (from ``stored_work``) is the trainings and evaluations the store holds
    already: they take no time, so ``steps`` and ``seconds`` count only the rest, while the
    vanilla runs still get the whole design cost. ``run_steps_per_second`` prices the curriculum
    and vanilla stages (``measured_run_rate``); without it they go at ``steps_per_second``.

    >>> spec = ExperimentSpec.parse({"name": "x", "environment": "pendulum", "parameters": {"g": [10.0, 12.0]},
    ...     "seeds": [0, 1], "n_envs": 1, "hyperparameters": {"n_steps": 100}, "grid": {"timesteps": 250}})
    >>> e = estimate(spec, 1000.0, workers=2)
    >>> e.combinations, e.trainings, e.evaluations, e.steps["grid"]
    (2, 4, 8, 1200)
    """
    workers = workers or os.cpu_count() or 1
    family = spec.family
    n_combos, n_seeds = spec.n_combinations, len(spec.seeds)
    sizes = [len(v) for v in spec.parameters.values()]
    per_training = spec.trained_steps(spec.grid.timesteps)
    pairs = planning.needed_evaluation_count(sizes, edges=spec.edges, scope=spec.evaluation.scope)
    longest = sum(n - 1 for n in sizes) + 1 if spec.edges == "dominance" else n_combos
    phases = min(longest, spec.max_phases or longest)
    cur = spec.curriculum
    t = max(cur.total_timesteps or 0, phases * spec.trained_steps(cur.phase_timesteps))
    if cur.warm_start == "grid" and cur.total_timesteps is None:
        t += per_training  # the grid model's steps open the run and count in t
    per_evaluation = spec.evaluation.episodes * family.max_episode_steps
    reused_trainings = min(reused[0], n_combos * n_seeds)
    reused_evaluations = min(reused[1], pairs * n_seeds)
    episodes = (pairs * n_seeds - reused_evaluations) * spec.evaluation.episodes
    episodes += 3 * n_seeds * spec.evaluation.final_episodes  # each run scored on the held-out episodes
    # what each seed is charged (comparison.design_cost_parts): every seed's grid under the experiment's
    # ordering, its own under per-seed; pooled, every seed's grid and evaluations
    grid_read = n_combos * per_training * (1 if spec.ordering == "per-seed" and spec.mode != "pooled" else n_seeds)
    design_cost = grid_read + pairs * per_evaluation * (n_seeds if spec.mode == "pooled" else 1)
    steps = {
        "grid": (n_combos * n_seeds - reused_trainings) * per_training,
        "evaluate": (pairs * n_seeds - reused_evaluations) * per_evaluation,
        "curriculum": n_seeds * t,
        # vanilla at t and at t + design cost, and the domain-randomization baseline at t
        "vanilla": n_seeds * (2 * t + design_cost + (t if spec.domain_randomization else 0)),
    }
    parallel = {
        "grid": min(workers, n_combos * n_seeds),
        "evaluate": min(workers, n_combos * n_seeds),
        "curriculum": min(workers, n_seeds),
        "vanilla": min(workers, (3 if spec.domain_randomization else 2) * n_seeds),
    }
    speed = {"evaluate": steps_per_second * EVALUATION_SPEEDUP}
    if run_steps_per_second is not None:
        speed |= {"curriculum": run_steps_per_second, "vanilla": run_steps_per_second}
    seconds = {stage: steps[stage] / (speed.get(stage, steps_per_second) * parallel[stage]) for stage in steps}
    vanilla_parts = {"vanilla": n_seeds * t, "vanilla_design_cost": n_seeds * (t + design_cost)}
    vanilla_parts |= {"domain_randomization": n_seeds * t} if spec.domain_randomization else {}
    return Estimate(
        n_combos,
        n_combos * n_seeds,
        pairs * n_seeds,
        episodes,
        steps,
        seconds,
        workers,
        reused_trainings,
        reused_evaluations,
        vanilla_parts=vanilla_parts,
    )


VANILLA_PARTS = {
    "vanilla": "vanilla run (same t)",
    "vanilla_design_cost": "vanilla run (t + design cost)",
    "domain_randomization": "domain randomization (same t)",
}
"""The runs the vanilla stage trains, as ``Estimate.vanilla_parts`` keys them and people read them."""


def stage_parts(planned: Estimate) -> list[tuple[str, int, float]]:
    """Each pipeline stage, and under the vanilla stage each run it trains, as (label, env steps, seconds); a
    run's seconds are its share of its stage's by steps. What Setup and ``engine run --dry-run`` list.

    >>> e = Estimate(1, 1, 1, 1, {"grid": 10, "vanilla": 40}, {"grid": 1.0, "vanilla": 8.0}, 1,
    ...     vanilla_parts={"vanilla": 10, "vanilla_design_cost": 30})
    >>> for row in stage_parts(e):
    ...     print(row)
    ('grid', 10, 1.0)
    ('vanilla', 40, 8.0)
    ('  vanilla run (same t)', 10, 2.0)
    ('  vanilla run (t + design cost)', 30, 6.0)
    """
    rows = []
    for stage, steps in planned.steps.items():
        rows.append((stage, steps, planned.seconds[stage]))
        if stage == "vanilla" and steps:
            share = planned.seconds[stage] / steps
            rows += [(f"  {VANILLA_PARTS[k]}", n, n * share) for k, n in planned.vanilla_parts.items()]
    return rows


def machine_estimate(
    store: Store,
    spec: ExperimentSpec,
    reused: tuple[int, int] = (0, 0),
    rate: Rate | None = None,
    workers: int | None = None,
) -> tuple[Estimate, Rate, Rate | None]:
    """``estimate`` with ``workers`` processes at this machine's measured pace: the grid at ``rate`` (default
    ``measured_rate``), the curriculum and vanilla runs at ``measured_run_rate`` where the store has runs.

    Before the store has runs, they go at the grid's rate where one trainer trains both; where
    the grid is batched and the runs are SB3's (the default), a batched grid's pace says nothing
    of theirs (it was 9-19x as fast per core), so they go at ``ROUGH_STEPS_PER_SECOND``, labelled.

    The estimate's ``rough`` names the stages priced at a rough default, with no measurement behind them.

    Returns (estimate, the grid's rate, the runs' rate or None where they go at the grid's)."""
    rate = rate or measured_rate(store, spec.environment, spec.algorithm, spec.resolved_trainer())
    trainers_differ = spec.resolved_trainer() != spec.resolved_run_trainer()
    runs = measured_run_rate(
        store, spec.environment, spec.algorithm, spec.resolved_run_trainer() if trainers_differ else None
    )
    if runs is None and trainers_differ:
        runs = Rate(
            ROUGH_STEPS_PER_SECOND,
            f"a rough default of {ROUGH_STEPS_PER_SECOND:,.0f} steps/s: no {spec.environment} run is stored yet,"
            f" and the {spec.resolved_trainer()} grid's pace is not the {spec.resolved_run_trainer()} runs'",
            False,
        )
    speed = None if runs is None else runs.steps_per_second
    planned = estimate(spec, rate.steps_per_second, workers, reused=reused, run_steps_per_second=speed)
    rough = [] if rate.measured else ["grid", "evaluate"]
    if not (rate.measured if runs is None else runs.measured):
        rough += ["curriculum", "vanilla"]
    return dataclasses.replace(planned, rough=tuple(rough)), rate, runs


def memory_bytes(spec: ExperimentSpec, obs_size: int, action_size: int, workers: int) -> int:
    """The most memory the run's worker processes hold at once: each process, and its largest rollout buffer.

    A batched job holds up to ``MAX_BATCH`` agents' rollouts (observations, actions and four
    floats a step, float32, twice over: the rollout and its minibatch copies); an SB3 job one
    agent's. ``obs_size`` and ``action_size`` are the floats of one observation and one action.
    """
    from engine.training.jobs import MAX_BATCH

    per_step = (obs_size + action_size + 4) * 4 * 2
    agents = 1
    if "batched" in (spec.resolved_trainer(), spec.resolved_run_trainer()):
        jobs = spec.n_combinations * len(spec.seeds)
        agents = min(MAX_BATCH, math.ceil(jobs / max(workers, 1)))
    buffer = agents * spec.rollout() * per_step
    return workers * (PROCESS_BYTES + buffer)


def machine_memory() -> int:
    """This machine's memory, in bytes."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def too_big(planned: Estimate, memory: int | None = None, machine_memory: int | None = None) -> str | None:
    """Why a run should not start without being asked twice: longer than ``LONGEST_RUN_SECONDS``, or more
    memory than the machine has; None if neither.

    >>> e = Estimate(1, 1, 0, 0, {"grid": 10**14}, {"grid": 5e10}, 2)
    >>> too_big(e)
    'it is estimated at 1,584 years (100,000,000,000,000 env steps with 2 worker processes), over the bound of 7 days'
    >>> too_big(e, memory=48 * 2**30, machine_memory=24 * 2**30).split(";")[1].strip()
    'it needs about 48.0 GB of memory, and this machine has 24.0 GB'
    """
    reasons = []
    if planned.total_seconds > LONGEST_RUN_SECONDS:
        reasons.append(
            f"it is estimated at {duration_text(planned.total_seconds)} ({planned.total_steps:,} env steps with "
            f"{planned.workers} worker processes), over the bound of {duration_text(LONGEST_RUN_SECONDS)}"
        )
    if memory is not None and machine_memory is not None and memory > machine_memory:
        gb = 2**30
        reasons.append(
            f"it needs about {memory / gb:.1f} GB of memory, and this machine has {machine_memory / gb:.1f} GB"
        )
    return "; ".join(reasons) or None


def duration_text(seconds: float) -> str:
    """``45 s``, ``12 min``, ``3.5 h``, ``4.2 days``, ``1,584 years``.

    >>> [duration_text(s) for s in (45, 720, 12_600, 7 * 86_400, 3.2e9)]
    ['45 s', '12 min', '3.5 h', '7 days', '101 years']
    """
    if not math.isfinite(seconds):
        return "forever"
    if seconds < 90:
        return f"{max(seconds, 0):.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    days = seconds / 86_400
    if days < 365:
        return f"{days:.1f} days".replace(".0 days", " days")
    return f"{days / 365.25:,.0f} years"


def rounded_budgets(spec: ExperimentSpec) -> str | None:
    """The budgets a spec asks for that training rounds up to whole rollouts, said in one sentence; None where
    none is rounded. Setup and ``engine run --dry-run`` show it before a run.

    >>> spec = ExperimentSpec.parse({"name": "x", "environment": "pendulum", "parameters": {"g": [10.0]},
    ...     "n_envs": 4, "hyperparameters": {"n_steps": 1024}, "grid": {"timesteps": 2048},
    ...     "curriculum": {"phase_timesteps": 1024}})
    >>> import textwrap
    >>> print(textwrap.fill(rounded_budgets(spec), 100))
    Trainings stop at whole rollouts of 4,096 env steps (n_steps 1,024 × 4 environments), so grid steps
    per training 2,048 train 4,096 and phase steps k 1,024 train 4,096.
    """
    cur = spec.curriculum
    asked = [("grid steps per training", spec.grid.timesteps), ("phase steps k", cur.phase_timesteps)]
    asked += [("total steps B", cur.total_timesteps)] if cur.total_timesteps else []
    rounded = [f"{name} {steps:,} train {spec.trained_steps(steps):,}" for name, steps in asked]
    rounded = [text for text, (_, steps) in zip(rounded, asked, strict=True) if spec.trained_steps(steps) != steps]
    if not rounded:
        return None
    per = "n_steps" if spec.algorithm in ("PPO", "A2C") else "train_freq"
    unit = spec.rollout() // spec.resolved_n_envs()
    envs = spec.resolved_n_envs()
    return (
        f"Trainings stop at whole rollouts of {spec.rollout():,} env steps ({per} {unit:,} × {envs} "
        f"environment{'s' if envs != 1 else ''}), so " + " and ".join(rounded) + "."
    )
