"""What a spec costs before it runs: trainings, evaluations, env steps and seconds.

Pure arithmetic on the spec and the throughput stored trainings measured; no torch. The
Setup, Experiments and Runs pages show these figures.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

from engine import planning
from engine.spec import ExperimentSpec
from engine.store import Store

__all__ = [
    "EVALUATION_SPEEDUP",
    "ROUGH_STEPS_PER_SECOND",
    "Estimate",
    "Rate",
    "estimate",
    "measured_rate",
]

ROUGH_STEPS_PER_SECOND = 2000.0
"""Env steps per second of one training process when the store has no measurement yet (PPO, small MLP)."""


EVALUATION_SPEEDUP = 10.0
"""How many evaluation steps (inference only) cost one training step; about 15 measured here, 10 to be safe."""


@dataclass(frozen=True)
class Rate:
    """Env steps per second of one training process, and where the figure comes from."""

    steps_per_second: float
    source: str
    measured: bool


def measured_rate(store: Store, environment: str, algorithm: str) -> Rate:
    """The throughput of this machine's stored trainings of the environment; a labelled rough default if none."""
    found = store.throughput(environment, algorithm)
    if found is not None:
        rate, n = found
        return Rate(rate, f"measured on this machine over {n} stored {environment} {algorithm} trainings", True)
    found = store.throughput(environment)
    if found is not None:
        rate, n = found
        return Rate(rate, f"measured over {n} stored {environment} trainings of other algorithms", True)
    return Rate(
        ROUGH_STEPS_PER_SECOND,
        f"a rough default of {ROUGH_STEPS_PER_SECOND:,.0f} steps/s: no {environment} training is stored yet",
        False,
    )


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

    @property
    def total_steps(self) -> int:
        return sum(self.steps.values())

    @property
    def total_seconds(self) -> float:
        return sum(self.seconds.values())


def estimate(spec: ExperimentSpec, steps_per_second: float, workers: int | None = None) -> Estimate:
    """Trainings, evaluations, env steps and seconds a spec implies, with ``workers`` processes side by side.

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
    rollout = _rollout(spec)
    per_training = math.ceil(spec.grid.timesteps / rollout) * rollout
    pairs = planning.needed_evaluation_count(sizes, edges=spec.edges, scope=spec.evaluation.scope)
    longest = sum(n - 1 for n in sizes) + 1 if spec.edges == "dominance" else n_combos
    phases = min(longest, spec.max_phases or longest)
    cur = spec.curriculum
    t = max(cur.total_timesteps or 0, phases * math.ceil(cur.phase_timesteps / rollout) * rollout)
    episodes = pairs * n_seeds * spec.evaluation.episodes + 3 * n_seeds * spec.evaluation.episodes
    steps = {
        "grid": n_combos * n_seeds * per_training,
        "evaluate": pairs * n_seeds * spec.evaluation.episodes * family.max_episode_steps,
        "curriculum": n_seeds * t,
        "vanilla": n_seeds * (2 * t + n_combos * per_training),
    }
    parallel = {
        "grid": min(workers, n_combos * n_seeds),
        "evaluate": min(workers, n_combos * n_seeds),
        "curriculum": min(workers, n_seeds),
        "vanilla": min(workers, 2 * n_seeds),
    }
    speed = {"evaluate": steps_per_second * EVALUATION_SPEEDUP}
    seconds = {stage: steps[stage] / (speed.get(stage, steps_per_second) * parallel[stage]) for stage in steps}
    return Estimate(n_combos, n_combos * n_seeds, pairs * n_seeds, episodes, steps, seconds, workers)


def _rollout(spec: ExperimentSpec) -> int:
    """Env steps per rollout: trainings and phases stop at whole rollouts."""
    hp = spec.resolved_hyperparameters()
    if spec.algorithm in ("PPO", "A2C"):
        n_steps = hp.get("n_steps", 2048 if spec.algorithm == "PPO" else 5)
    else:
        n_steps = hp.get("train_freq", 1)
    return int(n_steps) * spec.resolved_n_envs()
