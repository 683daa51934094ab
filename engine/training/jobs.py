"""The jobs a worker runs, and what a training returns: plain, picklable, torch-free.

A job holds everything its training or evaluation needs, seeds included, so it runs the same
in process, in a local pool or as a Ray task (``engine.running.executors``); the head builds
them (``engine.running.stages``) and the trainers run them (``sb3``, ``batched``).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from engine.method.phases import phase_env_combinations, phase_over

__all__ = ["MAX_BATCH", "Combination", "CurriculumJob", "EvalJob", "RunResult", "Task", "TrainJob"]

Combination = dict[str, float]

MAX_BATCH = 128
"""The most agents the pipeline puts in one batched job (memory grows with the batch: ``engine.training.batched``)."""


@dataclass(frozen=True)
class Task:
    """A trainer's function named by its module and name, imported where the job runs.

    The head hands these to its executor, so that torch, SB3 and the environments are loaded
    in the worker processes only: a head that plans, stores and reports never imports them.
    """

    module: str
    name: str

    def __call__(self, payload: Any) -> Any:
        return getattr(importlib.import_module(self.module), self.name)(payload)


@dataclass(frozen=True)
class TrainJob:
    """One grid training: a fresh agent on one combination for ``timesteps`` steps."""

    key: str
    environment: str
    combination: Combination
    algorithm: str
    hyperparameters: dict[str, Any]
    n_envs: int
    timesteps: int
    seed: int
    patience: int | None = None
    min_timesteps: int = 0
    min_delta: float = 0.0
    last_episodes: int = 10


@dataclass(frozen=True)
class EvalJob:
    """Evaluate the model of one grid training on several combinations."""

    training_key: str
    model: bytes
    environment: str
    algorithm: str
    combinations: list[Combination]
    episodes: int
    seed: int


@dataclass(frozen=True)
class CurriculumJob:
    """Train one fresh agent along a path of combinations, one phase per combination.

    ``total_timesteps`` (B), when set, makes the last phase train until the run has used B
    steps; otherwise it ends like the others, at ``phase_timesteps`` or the threshold.
    """

    environment: str
    phases: list[Combination]
    algorithm: str
    hyperparameters: dict[str, Any]
    n_envs: int
    seed: int
    phase_timesteps: int
    reward_threshold: float | None
    window: int
    min_episodes: int
    total_timesteps: int | None
    eval_episodes: int
    eval_seed: int
    phase_thresholds: tuple[float | None, ...] | None = None
    """Each phase's early-exit reward (``planning.phase_thresholds``); None: ``reward_threshold`` for all."""
    initial_model: bytes = b""
    """Warm start: the model to begin from (a grid model of the first phase); empty: a fresh agent."""
    initial_timesteps: int = 0
    """The steps that model was trained for; they count in t and in B."""
    initial_curve: tuple[tuple[float, float], ...] = ()
    """That model's training curve, which begins this run's curve."""
    initial_metrics: tuple[dict[str, float], ...] = ()
    """That model's training metrics, which begin this run's."""
    target_envs: int = 0
    """How many of each earlier phase's ``n_envs`` environments play the target instead (the last ones)."""

    def threshold(self, phase: int) -> float | None:
        """The reward at which ``phase`` may end early."""
        return self.reward_threshold if self.phase_thresholds is None else self.phase_thresholds[phase]

    def phase_over(self, phase: int, used: int, run_steps: int, returns: Sequence[float]) -> bool:
        """Whether ``phase`` ends now, after ``used`` steps of it and ``run_steps`` of the run (``phase_over``),
        as ``Curriculum.phase_over`` says it: a warm start's steps count in the run's."""
        return phase_over(
            used=used,
            run_steps=self.initial_timesteps + run_steps,
            last=phase == len(self.phases) - 1,
            returns=returns,
            phase_timesteps=self.phase_timesteps,
            threshold=self.threshold(phase),
            window=self.window,
            min_episodes=self.min_episodes,
            total_timesteps=self.total_timesteps,
        )

    def env_combinations(self, phase: int) -> list[Combination]:
        """The combination each of ``phase``'s environments plays (``phase_env_combinations``)."""
        return phase_env_combinations(self.phases, phase, self.n_envs, self.target_envs)


@dataclass
class RunResult:
    """What a training returns: steps used, the curve, and optionally the model and evaluation."""

    timesteps: int
    curve: list[list[float]]
    seconds: float
    model: bytes = b""
    phase_starts: list[int] = field(default_factory=list)
    eval_returns: list[float] = field(default_factory=list)
    metrics: list[dict[str, float]] = field(default_factory=list)
    """One row per update: ``step`` and the training metrics by SB3 tag (``TrainingMetrics``)."""

    @property
    def eval_reward(self) -> float:
        """The mean evaluation return (NaN when not evaluated)."""
        return float(np.mean(self.eval_returns)) if self.eval_returns else math.nan
