"""Training with stable-baselines3: grid trainings, curriculum runs, vanilla runs.

Every function here takes plain, picklable job objects and returns plain results, so
the same code runs in-process, in a local process pool or as a Ray task. Each job seeds
everything it uses from its own ``seed``, so its numbers do not depend on which worker
runs it or on how many run side by side.

A reader can follow one curriculum run top to bottom: ``train_curriculum`` builds the
first phase's environments, and ``PhaseSwitcher`` moves the same agent to the next
phase's environments at the end of a rollout once the phase has used its steps or
reached the reward threshold.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from engine.envs import get_family
from engine.training.curriculum import Curriculum
from engine.training.env_guard import guarded_make
from engine.training.evaluation import evaluate_policy_on
from engine.training.hyperparameters import ALGORITHM_CLASSES, sb3_kwargs
from engine.training.jobs import Combination, CurriculumJob, RunResult, TrainJob
from engine.training.metrics import ELAPSED
from engine.training.reporting import report_steps

__all__ = [
    "PhaseSwitcher",
    "TrainingMetrics",
    "build_model",
    "check_can_build",
    "learn_bound",
    "make_randomized_vec_env",
    "make_vec_env",
    "model_bytes",
    "set_single_thread",
    "train_curriculum",
    "train_grid",
    "train_vanilla",
]


def set_single_thread() -> None:
    """One torch thread per worker: parallelism comes from running trainings side by side."""
    torch.set_num_threads(1)


def make_vec_env(environment: str, combination: Combination, n_envs: int, seed: int) -> VecEnv:
    """``n_envs`` monitored copies of one combination, seeded ``seed``, ``seed + 1``, ..."""
    return make_mixed_vec_env(environment, [combination] * n_envs, seed)


def make_mixed_vec_env(environment: str, combinations: Sequence[Combination], seed: int) -> VecEnv:
    """One monitored environment per entry of ``combinations``, seeded ``seed``, ``seed + 1``, ..."""
    family = get_family(environment)
    make = guarded_make(environment, family.make)
    env = DummyVecEnv([lambda c=c: Monitor(make(c)) for c in combinations])
    env.seed(seed)
    return env


def build_model(
    algorithm: str, env: VecEnv, hyperparameters: dict[str, Any], seed: int, policy: str = "MlpPolicy"
) -> BaseAlgorithm:
    """A fresh agent with the spec's hyperparameters and the family's ``policy``, on CPU, seeded."""
    model = ALGORITHM_CLASSES[algorithm](policy, env, seed=seed, device="cpu", verbose=0, **sb3_kwargs(hyperparameters))
    return quiet(model)


def quiet(model: BaseAlgorithm) -> BaseAlgorithm:
    """``model`` with a logger that keeps each update's values in memory and writes nothing.

    Without one, every ``learn`` call configures SB3's own, which makes an empty folder
    ``SB3-<date and time>`` in the system's temporary folder, even at ``verbose=0``: one per
    training, thousands a study. ``TrainingMetrics`` reads the same values from it.
    """
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


class EpisodeRecorder(BaseCallback):
    """Records (step, return) of every episode that finishes during training."""

    def __init__(self) -> None:
        super().__init__()
        self.curve: list[list[float]] = []

    def _on_step(self) -> bool:
        for info in self.locals.get("infos", ()):
            episode = info.get("episode")
            if episode is not None:
                self.curve.append([self.num_timesteps, float(episode["r"])])
        return True


class EarlyStop(EpisodeRecorder):
    """Stops a grid training once its smoothed reward has plateaued.

    After each rollout the smoothed reward (the mean of the last ``last_episodes``
    returns) is compared with the best so far; after ``patience`` rollouts without a gain
    of more than ``min_delta``, and once ``min_timesteps`` steps are used, training stops.
    """

    def __init__(self, patience: int, min_timesteps: int, min_delta: float, last_episodes: int) -> None:
        super().__init__()
        self.patience = patience
        self.min_timesteps = min_timesteps
        self.min_delta = min_delta
        self.last_episodes = last_episodes
        self.best = -math.inf
        self.stale = 0
        self.stopped_at: int | None = None

    def _on_step(self) -> bool:
        return self.stopped_at is None and super()._on_step()

    def _on_rollout_end(self) -> None:
        if not self.curve:
            return
        smoothed = float(np.mean([r for _, r in self.curve[-self.last_episodes :]]))
        if smoothed > self.best + self.min_delta:
            self.best, self.stale = smoothed, 0
        else:
            self.stale += 1
        if self.stale >= self.patience and self.num_timesteps >= self.min_timesteps:
            self.stopped_at = self.num_timesteps


class PhaseSwitcher(EpisodeRecorder):
    """Moves the agent through the curriculum's phases at rollout ends; stops after the last.

    A phase ends when it has used ``phase_timesteps`` steps, or when it has finished
    ``min_episodes`` episodes and the mean return of its last ``window`` reaches the
    phase's threshold (``CurriculumJob.threshold``; the rule is ``phase_over``). With
    ``total_timesteps`` set, the last phase ends once the run has used that many steps
    instead, a warm start's included. SB3 can only be stopped from a step, so the run
    ends at the first step after the last rollout; that step is not trained on and not
    counted in t. With ``target_envs`` m, the last m environments of an earlier phase play
    the target; their episodes are in the curve but do not count towards the threshold.
    """

    def __init__(self, job: CurriculumJob | Curriculum, make_env: Callable[[int], VecEnv]) -> None:
        super().__init__()
        self.job = job
        self.make_env = make_env
        self.phase = 0
        self.phase_starts = [0]
        self.phase_returns: list[float] = []
        """The episodes that count towards the phase's threshold: those of its own environments."""
        self.finished_at: int | None = None

    def _on_step(self) -> bool:
        if self.finished_at is not None:
            return False
        job = self.job
        mixed = 0 if self.phase == len(job.phases) - 1 else job.target_envs
        infos = self.locals.get("infos", ())
        for i, info in enumerate(infos):
            episode = info.get("episode")
            if episode is not None:
                self.curve.append([self.num_timesteps, float(episode["r"])])
                if i < len(infos) - mixed:  # the last ``mixed`` environments play the target
                    self.phase_returns.append(float(episode["r"]))
        return True

    def _on_rollout_end(self) -> None:
        job = self.job
        last = self.phase == len(job.phases) - 1
        done = job.phase_over(
            self.phase, self.num_timesteps - self.phase_starts[-1], self.num_timesteps, self.phase_returns
        )
        if not done:
            return
        if last:
            self.finished_at = self.num_timesteps
            return
        self.phase += 1
        self.phase_starts.append(self.num_timesteps)
        self.phase_returns = []
        old = self.model.env
        new = self.make_env(self.phase)
        self.model.env = new
        self.model._last_obs = new.reset()  # type: ignore[assignment]
        self.model._last_episode_starts = np.ones((new.num_envs,), dtype=bool)
        old.close()


_SETTINGS = ("train/n_updates", "train/clip_range", "train/clip_range_vf", "train/learning_rate")
"""Logger tags that are counters or settings, not measurements of an update."""


class TrainingMetrics(BaseCallback):
    """What SB3's logger records at each update, one row per update: ``step`` and every ``train/*`` tag, and fps.

    ``PPO.train`` records its ``train/*`` values after a rollout, and the learn loop dumps (clears)
    them before the next update, so they are read at the start of the next rollout and at the
    end of training. ``time/fps`` is SB3's own: env steps of this ``learn`` call per second of
    it; ``time/time_elapsed`` its seconds so far. ``offset`` is added to the steps, as ``LiveSteps`` does.
    """

    def __init__(self, offset: int = 0) -> None:
        super().__init__()
        self.offset = offset
        self.rows: list[dict[str, float]] = []
        self._began = time.perf_counter()
        self._first = 0
        self._seen: dict[str, float] = {}

    def _on_training_start(self) -> None:
        self._began = time.perf_counter()
        self._first = self.model.num_timesteps

    def _on_step(self) -> bool:
        return True

    def _read(self) -> None:
        values = self.model.logger.name_to_value
        train = {k: float(v) for k, v in values.items() if k.startswith("train/") and k not in _SETTINGS}
        steps = self.model.num_timesteps
        if not train or train == self._seen:  # the same update's values, read again at the end
            return
        self._seen = train
        elapsed = max(time.perf_counter() - self._began, 1e-9)
        row = {
            "step": float(steps + self.offset),
            **train,
            "time/fps": (steps - self._first) / elapsed,
            ELAPSED: elapsed,
        }
        self.rows.append({k: v for k, v in row.items() if math.isfinite(v)})

    def _on_rollout_start(self) -> None:
        self._read()

    def _on_training_end(self) -> None:
        self._read()


class LiveSteps(BaseCallback):
    """Tells the head how far this training has come, at rollout ends (``executors.report_steps``).

    Each report holds the env steps so far and the episodes of ``recorder``'s curve since the
    last report. ``offset`` is added to both: a warm-started curriculum run's grid steps
    count in its t.
    """

    def __init__(self, recorder: EpisodeRecorder, offset: int = 0) -> None:
        super().__init__()
        self.recorder = recorder
        self.offset = offset
        self.sent = 0

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        def new_points() -> list[list[float]]:
            points = [[s + self.offset, r] for s, r in self.recorder.curve[self.sent :]]
            self.sent = len(self.recorder.curve)
            return points

        report_steps(self.offset + self.num_timesteps, curve=new_points)


def train_grid(job: TrainJob) -> RunResult:
    """Train a fresh agent on one combination; return its curve and model."""
    began = time.perf_counter()
    env = make_vec_env(job.environment, job.combination, job.n_envs, job.seed)
    model = build_model(job.algorithm, env, job.hyperparameters, job.seed, get_family(job.environment).policy)
    if job.patience is None:
        recorder = EpisodeRecorder()
    else:
        recorder = EarlyStop(job.patience, job.min_timesteps, job.min_delta, job.last_episodes)
    metrics = TrainingMetrics()
    model.learn(total_timesteps=job.timesteps, callback=CallbackList([recorder, LiveSteps(recorder), metrics]))
    env.close()
    seconds = time.perf_counter() - began
    return RunResult(model.num_timesteps, recorder.curve, seconds, model=model_bytes(model), metrics=metrics.rows)


def train_curriculum(job: CurriculumJob) -> RunResult:
    """Train one agent along ``job.phases``; evaluate it on the last phase (the target)."""
    began = time.perf_counter()

    def make_env(phase: int) -> VecEnv:
        return make_mixed_vec_env(job.environment, job.env_combinations(phase), job.seed + 1_000 * phase)

    env = make_env(0)
    if job.initial_model:  # warm start: the grid model of the first phase, trained on
        model = quiet(ALGORITHM_CLASSES[job.algorithm].load(io.BytesIO(job.initial_model), env=env, device="cpu"))
        model.set_random_seed(job.seed)
    else:
        model = build_model(job.algorithm, env, job.hyperparameters, job.seed, get_family(job.environment).policy)
    switcher = PhaseSwitcher(job, make_env)
    live = LiveSteps(switcher, job.initial_timesteps)
    metrics = TrainingMetrics(job.initial_timesteps)
    model.learn(
        total_timesteps=learn_bound(model, job),
        callback=CallbackList([switcher, live, metrics]),
        reset_num_timesteps=True,
    )
    model.env.close()
    t = switcher.finished_at if switcher.finished_at is not None else model.num_timesteps
    returns = evaluate_policy_on(model, job.environment, job.phases[-1], job.eval_episodes, job.eval_seed)
    g = job.initial_timesteps  # a warm start's grid steps open the run: its curve and its t include them
    curve = [list(p) for p in job.initial_curve] + [[s + g, r] for s, r in switcher.curve]
    starts = [0] + [s + g for s in switcher.phase_starts[1:]]
    seconds = time.perf_counter() - began
    rows = [dict(m) for m in job.initial_metrics] + metrics.rows
    return RunResult(
        t + g, curve, seconds, phase_starts=starts, eval_returns=returns, model=model_bytes(model), metrics=rows
    )


def train_vanilla(job: CurriculumJob, timesteps: int, randomize: Sequence[Combination] | None = None) -> RunResult:
    """Train a fresh agent on the target (the path's last combination) alone for ``timesteps`` steps.

    With ``randomize`` (domain randomization), every episode plays one of those combinations,
    drawn uniformly (``envs.randomized.RandomizedEnv``); the agent is still scored on the target.
    """
    began = time.perf_counter()
    target = job.phases[-1]
    if randomize:
        env = make_randomized_vec_env(job.environment, randomize, job.n_envs, job.seed)
    else:
        env = make_vec_env(job.environment, target, job.n_envs, job.seed)
    model = build_model(job.algorithm, env, job.hyperparameters, job.seed, get_family(job.environment).policy)
    recorder = EpisodeRecorder()
    metrics = TrainingMetrics()
    model.learn(total_timesteps=timesteps, callback=CallbackList([recorder, LiveSteps(recorder), metrics]))
    env.close()
    returns = evaluate_policy_on(model, job.environment, target, job.eval_episodes, job.eval_seed)
    seconds = time.perf_counter() - began
    return RunResult(
        model.num_timesteps,
        recorder.curve,
        seconds,
        eval_returns=returns,
        model=model_bytes(model),
        metrics=metrics.rows,
    )


def make_randomized_vec_env(environment: str, combinations: Sequence[Combination], n_envs: int, seed: int) -> VecEnv:
    """``n_envs`` monitored domain-randomized slots (``RandomizedEnv``), seeded ``seed``, ``seed + 1``, ..."""
    from engine.envs.randomized import RandomizedEnv

    family = get_family(environment)
    make = guarded_make(environment, family.make)
    env = DummyVecEnv([lambda: Monitor(RandomizedEnv(make, combinations)) for _ in range(n_envs)])
    env.seed(seed)
    return env


def check_can_build(
    environment: str, combinations: Sequence[Combination], algorithm: str, hyperparameters: dict[str, Any], n_envs: int
) -> None:
    """Build one agent on the first combination, so bad settings fail before any training (after
    ``env_checks.check_environments`` has checked every combination's environment).

    Raises whatever gymnasium or stable-baselines3 raises, for the caller to name the field.
    """
    env = make_vec_env(environment, combinations[0], n_envs, 0)
    build_model(algorithm, env, hyperparameters, 0, get_family(environment).policy)
    env.close()


def _rollout_size(model: BaseAlgorithm) -> int:
    n_steps = getattr(model, "n_steps", None)
    if n_steps is None:  # off-policy: one rollout is train_freq steps per env
        freq = model.train_freq.frequency if hasattr(model, "train_freq") else 1
        n_steps = freq
    return int(n_steps) * model.n_envs


def learn_bound(model: BaseAlgorithm, job: CurriculumJob) -> int:
    """The ``total_timesteps`` a curriculum run passes to ``learn``: more than it can use (``PhaseSwitcher`` ends it).

    Part of what makes a run reproducible: SB3's progress (and so any schedule) is relative to it.
    """
    per_phase = _whole_rollouts(model, job.phase_timesteps)
    return max(job.total_timesteps or 0, len(job.phases) * per_phase) + 2 * _rollout_size(model)


def _whole_rollouts(model: BaseAlgorithm, steps: int) -> int:
    size = _rollout_size(model)
    return math.ceil(steps / size) * size


def model_bytes(model: BaseAlgorithm) -> bytes:
    buffer = io.BytesIO()
    model.save(buffer)
    return buffer.getvalue()
