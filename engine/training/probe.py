"""A few seconds of real training, timed: the pace a first estimate uses before anything is stored.

Before the first run of an environment on a machine, the store has no training to measure, and
the estimate would go at a rough default (``estimates.ROUGH_STEPS_PER_SECOND``). That can be off
several times over (issue 34: 2,000 assumed, 573 measured). ``time_training`` trains the spec's
own agent, on its own first combination, with its hyperparameters and environments, for a few
whole rollouts, and returns the pace of one training process. The first rollout is not timed:
it pays for building the networks and the first environments, which a long training pays once.

``python -m engine probe SPEC`` (``engine.cli``) stores the result (``Store.put_probe``), and the
estimate reads it (``estimates.measured_rate``) until stored trainings replace it.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from engine.envs import get_family
from engine.method import planning
from engine.spec.model import ExperimentSpec
from engine.training.jobs import MAX_BATCH

__all__ = ["DEFAULT_SECONDS", "Timed", "time_training"]

DEFAULT_SECONDS = 3.0
"""How long the timed part of a probe trains, at least one rollout."""


@dataclass(frozen=True)
class Timed:
    """What a probe measured: env steps of one training process over ``seconds`` of its training."""

    trainer: str
    steps: int
    seconds: float
    agents: int = 1

    @property
    def steps_per_second(self) -> float:
        return self.steps / self.seconds


def time_training(spec: ExperimentSpec, trainer: str, seconds: float = DEFAULT_SECONDS, workers: int = 1) -> Timed:
    """Train ``spec``'s agent with ``trainer`` (``sb3`` or ``batched``) for about ``seconds`` after one untimed
    rollout, and return its pace per training.

    A batched probe trains as many agents at once as one worker's batch of the grid holds (its
    trainings shared over ``workers``, at most ``MAX_BATCH``): the pace per agent grows with the batch.
    """
    from engine.training.sb3 import set_single_thread

    set_single_thread()
    combination = planning.as_dict(spec.names, planning.combinations(spec.parameters)[0])
    if trainer == "batched":
        return _time_batched(spec, combination, seconds, workers)
    return _time_sb3(spec, combination, seconds)


def _time_sb3(spec: ExperimentSpec, combination: dict[str, float], seconds: float) -> Timed:
    from engine.training.sb3 import build_model, make_vec_env

    env = make_vec_env(spec.environment, combination, spec.resolved_n_envs(), 0)
    model = build_model(spec.algorithm, env, spec.resolved_hyperparameters(), 0, get_family(spec.environment).policy)
    rollout = spec.rollout()
    model.learn(total_timesteps=rollout)  # untimed: the first rollout builds what a long training builds once
    began, start = time.perf_counter(), model.num_timesteps
    while True:
        model.learn(total_timesteps=rollout, reset_num_timesteps=False)
        elapsed = time.perf_counter() - began
        if elapsed >= seconds:
            break
    env.close()
    return Timed("sb3", model.num_timesteps - start, elapsed)


def _time_batched(spec: ExperimentSpec, combination: dict[str, float], seconds: float, workers: int) -> Timed:
    from engine.training.batched import train_batch

    agents = min(MAX_BATCH, max(1, math.ceil(spec.n_combinations * len(spec.seeds) / max(1, workers))))
    hp, n_envs, rollout = spec.resolved_hyperparameters(), spec.resolved_n_envs(), spec.rollout()

    def train(rollouts: int) -> float:
        began = time.perf_counter()
        train_batch(spec.environment, [combination] * agents, list(range(agents)), hp, n_envs, rollouts * rollout)
        return time.perf_counter() - began

    train(1)  # untimed: the first batch builds what a long training builds once
    one = train(1)  # a start and one rollout, as every timed run pays them
    rollouts = max(2, math.ceil(seconds / max(one, 1e-3)) + 1)
    while True:  # until rollouts − 1 rollouts, less that start, last the seconds asked for
        elapsed = train(rollouts) - one
        if elapsed >= seconds or rollouts >= 1024:
            break
        rollouts = max(2 * rollouts, math.ceil(rollouts * seconds / max(elapsed, 1e-3)) + 1)
    return Timed("batched", agents * (rollouts - 1) * rollout, max(elapsed, 1e-6), agents)
