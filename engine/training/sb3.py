"""Training and evaluation with stable-baselines3: grid trainings, curriculum runs, vanilla runs.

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
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from engine.envs import get_family
from engine.method.phases import phase_env_combinations, phase_over
from engine.training.curriculum import Curriculum
from engine.training.hyperparameters import sb3_kwargs
from engine.training.reporting import report_steps

__all__ = [
    "ALGORITHM_CLASSES",
    "CurriculumJob",
    "EvalJob",
    "PhaseSwitcher",
    "RunResult",
    "TrainJob",
    "TrainingMetrics",
    "build_model",
    "check_can_build",
    "check_environments",
    "deterministic_actions",
    "evaluate_combinations",
    "evaluate_episodes",
    "evaluate_job",
    "evaluate_policy_on",
    "learn_bound",
    "make_randomized_vec_env",
    "make_vec_env",
    "model_bytes",
    "set_single_thread",
    "train_curriculum",
    "train_grid",
    "train_vanilla",
]

ALGORITHM_CLASSES: dict[str, type[BaseAlgorithm]] = {"PPO": PPO, "A2C": A2C, "SAC": SAC, "TD3": TD3}

Combination = dict[str, float]


def set_single_thread() -> None:
    """One torch thread per worker: parallelism comes from running trainings side by side."""
    torch.set_num_threads(1)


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


def make_vec_env(environment: str, combination: Combination, n_envs: int, seed: int) -> VecEnv:
    """``n_envs`` monitored copies of one combination, seeded ``seed``, ``seed + 1``, ..."""
    return make_mixed_vec_env(environment, [combination] * n_envs, seed)


def make_mixed_vec_env(environment: str, combinations: Sequence[Combination], seed: int) -> VecEnv:
    """One monitored environment per entry of ``combinations``, seeded ``seed``, ``seed + 1``, ..."""
    family = get_family(environment)
    env = DummyVecEnv([lambda c=c: Monitor(family.make(c)) for c in combinations])
    env.seed(seed)
    return env


def build_model(
    algorithm: str, env: VecEnv, hyperparameters: dict[str, Any], seed: int, policy: str = "MlpPolicy"
) -> BaseAlgorithm:
    """A fresh agent with the spec's hyperparameters and the family's ``policy``, on CPU, seeded."""
    return ALGORITHM_CLASSES[algorithm](policy, env, seed=seed, device="cpu", verbose=0, **sb3_kwargs(hyperparameters))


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
    it. ``offset`` is added to the steps, as ``LiveSteps`` does.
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
        row = {"step": float(steps + self.offset), **train, "time/fps": (steps - self._first) / elapsed}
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
        model = ALGORITHM_CLASSES[job.algorithm].load(io.BytesIO(job.initial_model), env=env, device="cpu")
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
    env = DummyVecEnv([lambda: Monitor(RandomizedEnv(family.make, combinations)) for _ in range(n_envs)])
    env.seed(seed)
    return env


def evaluate_policy_on(
    model: BaseAlgorithm, environment: str, combination: Combination, episodes: int, seed: int
) -> list[float]:
    """The returns of ``episodes`` deterministic episodes; episode i resets with ``seed + i``."""
    return evaluate_episodes(model, environment, combination, episodes, seed)[0]


def evaluate_episodes(
    model: BaseAlgorithm, environment: str, combination: Combination, episodes: int, seed: int
) -> tuple[list[float], list[int]]:
    """The returns and lengths of ``episodes`` deterministic episodes; episode i resets with ``seed + i``.

    All episodes run at once, and the policy acts on the batch of the observations of the
    episodes still running: one forward pass per step instead of one per episode and step
    (``evaluate_combinations``, with this one combination).
    """
    return evaluate_combinations(model, environment, [combination], episodes, seed)[0]


def _evaluate_in_gymnasium(
    model: BaseAlgorithm, family, combination: Combination, episodes: int, seed: int
) -> tuple[list[float], list[int]]:
    """``evaluate_episodes`` with one gymnasium environment per episode (a family without an exact vector step)."""
    act = deterministic_actions(model)
    envs = [family.make(combination) for _ in range(episodes)]
    obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(envs)]
    returns = [0.0] * episodes
    lengths = [0] * episodes
    running = list(range(episodes))
    while running:
        actions = act(np.stack([obs[i] for i in running]))
        still = []
        for i, action in zip(running, actions, strict=True):
            obs[i], reward, terminated, truncated, _ = envs[i].step(action)
            returns[i] += float(reward)
            lengths[i] += 1
            if not (terminated or truncated):
                still.append(i)
        running = still
    for env in envs:
        env.close()
    return returns, lengths


def evaluate_combinations(
    model: BaseAlgorithm, environment: str, combinations: Sequence[Combination], episodes: int, seed: int
) -> list[tuple[list[float], list[int]]]:
    """``evaluate_episodes`` on each of ``combinations``, the same numbers to the bit, in less time.

    Where the family has a vectorised step that steps each instance as its gymnasium twin does, to
    the bit (``EnvFamily.batch_env_exact``), every episode of every combination steps at once, in one
    numpy step, instead of one gymnasium step per episode. The policy still acts on each
    combination's running episodes as one batch, as ``evaluate_episodes`` does, because a batch's
    actions can differ in the last bit with the batch's size. Elsewhere, one combination at a time.
    """
    family = get_family(environment)
    if family.batch_env is None or not family.batch_env_exact or not combinations or episodes < 1:
        return [_evaluate_in_gymnasium(model, family, c, episodes, seed) for c in combinations]
    act = deterministic_actions(model)
    env = family.batch_env([c for c in combinations for _ in range(episodes)])
    obs = env.reset([seed + i for _ in combinations for i in range(episodes)])
    returns = [0.0] * (len(combinations) * episodes)
    lengths = [0] * len(returns)
    alive = np.arange(len(returns))  # which episode each instance of ``env`` plays, in order
    while len(alive):
        group = alive // episodes  # each episode's combination: the running ones stay in order
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        actions = np.concatenate([act(part) for part in np.split(obs, starts[1:])])
        obs, rewards, terminated, truncated, _ = env.step(actions)
        for i, reward in zip(alive.tolist(), rewards.tolist(), strict=True):
            returns[i] += reward
            lengths[i] += 1
        going = ~(terminated | truncated)
        if not going.all():
            alive, obs = alive[going], obs[going]
            env.keep(np.flatnonzero(going))
    env.close()
    return [
        (returns[k * episodes : (k + 1) * episodes], lengths[k * episodes : (k + 1) * episodes])
        for k in range(len(combinations))
    ]


def deterministic_actions(model: BaseAlgorithm) -> Callable[[np.ndarray], np.ndarray]:
    """``model.predict(observations, deterministic=True)[0]`` for a batch of observations, bit for bit.

    For an actor-critic policy with a Gaussian or categorical head it runs SB3's own layers as
    ``get_distribution`` does (``obs_to_tensor``, the actor's features, ``forward_actor``,
    ``action_net``) and takes the mode as SB3 does (the mean, clipped to the action space; the
    argmax of the probabilities), without building a distribution object per call: about a third
    of ``predict``'s time, which is most of an evaluation's. Any other policy (SAC's, gSDE's, a
    squashed one) goes through ``predict``.
    """
    from gymnasium import spaces
    from stable_baselines3.common.distributions import CategoricalDistribution, DiagGaussianDistribution
    from stable_baselines3.common.policies import ActorCriticPolicy, BaseModel

    policy = model.policy
    head = type(getattr(policy, "action_dist", None))
    if (
        not isinstance(policy, ActorCriticPolicy)
        or head not in (DiagGaussianDistribution, CategoricalDistribution)
        or policy.squash_output
    ):
        return lambda observations: model.predict(observations, deterministic=True)[0]
    policy.set_training_mode(False)
    space = policy.action_space
    layers = _plain_layers(policy)

    def act(observations: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            if layers is not None:  # the same layers' forward, without nn.Module's per-call machinery
                out = torch.as_tensor(np.asarray(observations).reshape((-1, *policy.observation_space.shape)))
                out = out.float().flatten(1)  # preprocess_obs of a Box, then FlattenExtractor
                for layer in layers:
                    out = layer.forward(out)
            else:
                tensor, _ = policy.obs_to_tensor(observations)
                features = BaseModel.extract_features(policy, tensor, policy.pi_features_extractor)
                out = policy.action_net(policy.mlp_extractor.forward_actor(features))  # as get_distribution
            if not torch.isfinite(out).all():  # as SB3's distributions refuse them (predict raises)
                raise ValueError(f"the policy's action outputs are not all finite: {out[~torch.isfinite(out)][:3]}")
            if head is CategoricalDistribution:  # SB3's mode: the argmax of the probabilities
                # Categorical(logits=out).probs without building the distribution: its own two operations
                out = torch.argmax(torch.softmax(out - out.logsumexp(dim=-1, keepdim=True), dim=-1), dim=1)
        actions = out.cpu().numpy().reshape((-1, *space.shape))
        if isinstance(space, spaces.Box):
            actions = np.clip(actions, space.low, space.high)
        return actions

    return act


def _plain_layers(policy) -> list[torch.nn.Module] | None:
    """The actor's layers in order (``policy_net``'s, then ``action_net``), where SB3's forward is only them: a
    flat Box observation, ``FlattenExtractor``, ``MlpExtractor`` and no hooks. None elsewhere."""
    from gymnasium import spaces
    from stable_baselines3.common.preprocessing import is_image_space
    from stable_baselines3.common.torch_layers import FlattenExtractor, MlpExtractor

    space = policy.observation_space
    if (
        not isinstance(space, spaces.Box)
        or is_image_space(space)
        or type(policy.pi_features_extractor) is not FlattenExtractor
        or type(policy.mlp_extractor) is not MlpExtractor
        or not isinstance(policy.mlp_extractor.policy_net, torch.nn.Sequential)
    ):
        return None
    layers = [*policy.mlp_extractor.policy_net, policy.action_net]
    modules = [policy, policy.pi_features_extractor, policy.mlp_extractor, policy.mlp_extractor.policy_net, *layers]
    if any(m._forward_hooks or m._forward_pre_hooks for m in modules) or any(
        list(layer.children()) for layer in layers
    ):
        return None
    return layers


def evaluate_job(job: EvalJob) -> list[tuple[list[float], list[int]]]:
    """Evaluate one stored model on each of ``job.combinations``; (returns, lengths) per combination."""
    model = ALGORITHM_CLASSES[job.algorithm].load(io.BytesIO(job.model), device="cpu")
    return evaluate_combinations(model, job.environment, job.combinations, job.episodes, job.seed)


def check_environments(environment: str, combinations: Sequence[Combination]) -> None:
    """Build every combination's environment, reset it and take one random step (seeded), then close it.

    Raises whatever the environment raises, for the caller to name the field.
    """
    family = get_family(environment)
    for combination in combinations:
        e = family.make(combination)
        try:
            e.reset(seed=0)
            e.action_space.seed(0)
            e.step(e.action_space.sample())
        finally:
            e.close()


def check_can_build(
    environment: str, combinations: Sequence[Combination], algorithm: str, hyperparameters: dict[str, Any], n_envs: int
) -> None:
    """Build every combination's environment and one agent, so bad settings fail before any training.

    Raises whatever gymnasium or stable-baselines3 raises, for the caller to name the field.
    """
    check_environments(environment, combinations)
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
