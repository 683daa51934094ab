"""A batched PPO trainer: every grid training of a stage learns at once, in one process.

A grid stage is many independent trainings of small networks, and stable-baselines3 spends
most of each one in per-call overhead of tiny matrix products. Here N agents are stacked:
each weight matrix is one ``(N, in, out)`` tensor, a forward pass is one ``torch.baddbmm``
per layer for all agents, and one Adam step updates every agent's weights.

Nothing is shared but the arithmetic. Each agent has its own weights, Adam moments,
environments and random streams (``numpy`` generators seeded from its own seed), and its
loss depends on its own weights only, so the gradient of the summed loss is, for each
agent, the gradient of its own loss. Gradient-norm clipping is per agent. An agent trains
the same whether it shares a batch with 80 others or runs alone (``tests/test_batched.py``).

PPO is SB3's (``PPO.train`` and ``collect_rollouts`` in stable-baselines3 2.x): clipped
surrogate, GAE(λ), optional value clipping, entropy bonus, advantage normalisation per
minibatch, a value bootstrap at time-limit truncations, Adam with ``eps=1e-5``, orthogonal
initialisation with SB3's gains, and the same hyperparameter names and defaults. What it
does not do (gSDE, ``target_kl``) is refused by ``PPOSettings.parse`` with the field named.
The trained agent leaves as an SB3 ``PPO`` zip, which evaluation loads like any other.
"""

from __future__ import annotations

import io
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
import torch

from engine.envs import get_family
from engine.spec.ppo import PPOSettings, Unsupported
from engine.training.batched_agents import BatchedAgents, Streams, agent_state_dict, load_state_dict, policy_state
from engine.training.batched_envs import LoopBatchEnv, make_batch_env
from engine.training.env_guard import check_batch, guarded_make, playing
from engine.training.jobs import MAX_BATCH, CurriculumJob, RunResult, TrainJob
from engine.training.metrics import ELAPSED
from engine.training.reporting import report_steps
from engine.training.sb3 import build_model, make_vec_env, model_bytes

__all__ = [
    "MAX_BATCH",
    "BatchedAgents",
    "LoopBatchEnv",
    "PPOSettings",
    "RunJob",
    "Schedule",
    "Streams",
    "Unsupported",
    "agent_state_dict",
    "load_state_dict",
    "make_batch_env",
    "run_schedule",
    "train_batch",
    "train_jobs",
    "train_runs",
    "train_schedules",
]


# --- training -----------------------------------------------------------------------------


PHASE_SEED_STRIDE = 1_000
"""Phase p of a curriculum run resets its environments with seeds ``seed + 1000 p``, ``+ 1``, ... as the sb3 path."""


@dataclass(frozen=True)
class Schedule:
    """What one agent of a batch trains on, and when it moves on or stops: a grid training or a run.

    ``phases[p]`` is the combination of each of the agent's environments in phase p, which
    reset with seeds ``seed + 1000 p``, ``+ 1``, ... (``PHASE_SEED_STRIDE``). ``budget`` is the
    most env steps it takes (SB3's ``learn(total_timesteps=...)``: whole rollouts, at least
    that many). ``early_stop`` is the grid's plateau rule; ``job``, a curriculum run's, whose
    phases end by ``curriculum.phase_over`` as ``training.PhaseSwitcher`` ends them.
    """

    phases: tuple[tuple[Mapping[str, float], ...], ...]
    seed: int
    budget: int
    early_stop: tuple[int, int, float, int] | None = None
    job: CurriculumJob | None = None
    randomize: tuple[Mapping[str, float], ...] | None = None
    """Domain randomization: every episode of environment j plays a combination of these drawn by
    ``envs.randomized.Draws`` seeded ``seed + j``, as ``RandomizedEnv`` draws it (``phases`` is unused)."""

    def counted(self, phase: int) -> int:
        """How many of the phase's environments count towards its threshold: the first, not the target's mixed in."""
        if self.job is None or phase == len(self.phases) - 1:
            return len(self.phases[phase])
        return len(self.phases[phase]) - self.job.target_envs


@dataclass
class AgentRun:
    """One agent's record: its curve, metrics and steps, its phase, and where early stopping ended it."""

    curve: list[list[float]]
    metrics: list[dict[str, float]] = field(default_factory=list)
    timesteps: int = 0
    best: float = -math.inf
    stale: int = 0
    stopped: bool = False
    model: bytes = b""
    phase: int = 0
    phase_starts: list[int] = field(default_factory=lambda: [0])
    phase_returns: list[float] = field(default_factory=list)
    """The episodes that count towards the phase's threshold (``Schedule.counted``)."""


def train_batch(
    environment: str,
    combinations: Sequence[Mapping[str, float]],
    seeds: Sequence[int],
    hyperparameters: Mapping[str, Any],
    n_envs: int,
    timesteps: int,
    early_stop: tuple[int, int, float, int] | None = None,
    export: bool = True,
) -> list[tuple[int, list[list[float]], bytes, list[dict[str, float]]]]:
    """Train agent i on ``combinations[i]`` with ``seeds[i]`` for ``timesteps`` steps each, all at once.

    Returns each agent's (steps used, curve of ``[step, return]``, SB3 PPO zip, training metrics
    per update under SB3's logger tags). The
    environments of agent i reset with seeds ``seeds[i]``, ``seeds[i] + 1``, ... as SB3's
    ``DummyVecEnv.seed`` does. ``early_stop`` is ``(patience, min_timesteps, min_delta,
    last_episodes)``, the grid's plateau rule, applied to each agent on its own.
    """
    schedules = [
        Schedule(((dict(c),) * n_envs,), int(s), timesteps, early_stop)
        for c, s in zip(combinations, seeds, strict=True)
    ]
    runs = train_schedules(environment, schedules, hyperparameters, n_envs, export=export)
    return [(r.timesteps, r.curve, r.model, r.metrics) for r in runs]


def train_schedules(
    environment: str,
    schedules: Sequence[Schedule],
    hyperparameters: Mapping[str, Any],
    n_envs: int,
    export: bool = True,
    initial: Mapping[int, bytes] | None = None,
    offsets: Sequence[int] | None = None,
    reported: int | None = None,
    streams: Callable[[Sequence[int]], Streams] = Streams,
) -> list[AgentRun]:
    """Train one agent per schedule, all at once; each agent's record, its model exported as an SB3 PPO zip.

    ``initial[i]`` is an SB3 PPO zip whose weights agent i starts from (a warm start).
    ``offsets[i]`` is added to agent i's steps in the live reports (a warm start's grid steps).
    Only the first ``reported`` agents (default: all) are in the live reports: a twin is not.
    ``streams(seeds)`` gives the agents' random numbers (``Streams``: each its own generator).
    """
    if len(schedules) == 1:
        # torch's bmm takes another path for a batch of one, which rounds differently; a twin
        # keeps the agent's numbers those it has in any batch (tests/test_batched.py)
        warm = {0: initial[0], 1: initial[0]} if initial and initial.get(0) else None
        shift = [offsets[0]] * 2 if offsets is not None else None
        twins = [schedules[0]] * 2
        return train_schedules(environment, twins, hyperparameters, n_envs, export, warm, shift, 1, streams)[:1]
    settings = PPOSettings.parse(hyperparameters)
    n, e, steps = len(schedules), n_envs, settings.n_steps
    seeds = [sch.seed for sch in schedules]
    offsets = list(offsets) if offsets is not None else [0] * n
    env = _instances_env(environment, [c for sch in schedules for c in sch.phases[0]])
    vectorised = not isinstance(env, LoopBatchEnv)
    obs_dim = int(np.prod(env.single_observation_space.shape))
    agents = BatchedAgents(settings, obs_dim, env.single_action_space, seeds)
    for i, model in (initial or {}).items():
        if model:
            load_state_dict(agents, i, policy_state(model))
    draw = streams(seeds)
    space = env.single_action_space
    low = high = None
    if agents.continuous:
        low, high = space.low.astype(np.float32), space.high.astype(np.float32)
    runs = [AgentRun([]) for _ in range(n)]
    export_zip = _Exporter(environment, schedules[0].phases[0][0], hyperparameters, n_envs)
    obs = env.reset([s + j for s in seeds for j in range(e)]).reshape(n, e, obs_dim).astype(np.float32)
    draws = [_draws(sch, e) for sch in schedules]
    if hasattr(env, "manual"):  # randomized slots start each episode on a new draw, not on a reset of the old
        env.manual = {i * e + j for i, slots in enumerate(draws) if slots for j in range(e)}
    for i, slots in enumerate(draws):  # a randomized agent's first episodes: drawn, as RandomizedEnv's first reset
        for j, slot in enumerate(slots or []):
            obs[i, j] = _redraw(env, slot, i * e + j).reshape(obs_dim)
    starts = np.ones((n, e), dtype=np.float32)
    ep_return = np.zeros((n, e))
    shape_a = (n, e, agents.action_dim) if agents.continuous else (n, e)
    buf = {
        "observations": torch.zeros(n, e, steps, obs_dim),
        "actions": torch.zeros(*shape_a[:2], steps, *shape_a[2:]),
        "values": torch.zeros(n, e, steps),
        "log_probs": torch.zeros(n, e, steps),
    }
    rewards = np.zeros((n, e, steps), dtype=np.float32)
    episode_starts = np.zeros((n, e, steps), dtype=np.float32)
    done_steps = 0
    began = time.perf_counter()
    sent = [0] * n  # each agent's curve points reported so far

    # the batch's rows: the agents still in it, in order (those that end leave it, ``agents.keep``)
    live, planned = list(runs), list(schedules)

    def ended(i: int, timesteps: int) -> None:
        live[i].stopped, live[i].timesteps = True, timesteps
        if export:
            live[i].model = export_zip(agents, i, timesteps)

    while any(not r.stopped for r in live):
        for t in range(steps):
            with torch.no_grad():
                obs_t = torch.from_numpy(obs)
                head, values = agents.forward(obs_t)
                actions = agents.sample(head, draw)
                log_prob, _ = agents.log_prob_entropy(head, actions)
            a = actions.numpy()
            if agents.continuous:
                a = np.clip(a, low, high)
            new_obs, reward, terminated, truncated, final = env.step(a.reshape(n * e, *a.shape[2:]))
            done_steps += e
            if vectorised:  # a LoopBatchEnv's instances are guarded one by one
                check_batch(environment, partial(playing, env), new_obs, reward, done_steps // e)
            ep_return += reward.reshape(n, e)  # the raw reward, as SB3's Monitor sums it
            reward = reward.reshape(n, e).astype(np.float32)
            done = (terminated | truncated).reshape(n, e)
            for i, j in zip(*np.nonzero(done), strict=True):
                run = live[i]
                if not run.stopped:
                    run.curve.append([done_steps, round(float(ep_return[i, j]), 6)])
                    if j < planned[i].counted(run.phase):
                        run.phase_returns.append(float(ep_return[i, j]))
                ep_return[i, j] = 0.0
                if draws[i] is not None:  # the next episode on a newly drawn combination
                    new_obs[i * e + j] = _redraw(env, draws[i][j], i * e + j)
            cut = (truncated & ~terminated).reshape(n, e)
            if cut.any():  # SB3 bootstraps a time-limit cut with the value of the last observation
                with torch.no_grad():
                    v = agents.values(torch.from_numpy(final.reshape(n, e, obs_dim).astype(np.float32))).numpy()
                reward = reward + settings.gamma * np.where(cut, v, 0.0).astype(np.float32)
            buf["observations"][:, :, t] = obs_t
            buf["actions"][:, :, t] = actions
            buf["values"][:, :, t] = values
            buf["log_probs"][:, :, t] = log_prob
            rewards[:, :, t] = reward
            episode_starts[:, :, t] = starts
            obs = new_obs.reshape(n, e, obs_dim).astype(np.float32)
            starts = done.astype(np.float32)
        with torch.no_grad():
            last_values = agents.values(torch.from_numpy(obs)).numpy()
        advantages = _gae(rewards, buf["values"].numpy(), episode_starts, last_values, starts, settings)
        batch = {k: v.reshape(n, e * steps, *v.shape[3:]) for k, v in buf.items()}
        batch["advantages"] = torch.from_numpy(advantages.reshape(n, e * steps))
        batch["returns"] = batch["advantages"] + batch["values"]
        for run in live:
            if not run.stopped:
                run.timesteps = done_steps
        # the head's live progress: every agent's steps so far, and each agent's episodes since the last report
        shown = runs[:reported]
        report_steps(
            sum(r.timesteps + o for r, o in zip(shown, offsets, strict=False)),
            curve=lambda: _new_points(shown, sent, offsets),  # noqa: B023
            agents=lambda: [r.timesteps + o for r, o in zip(shown, offsets, strict=False)],  # noqa: B023
        )
        stopping, switching = _rollout_end(live, planned, done_steps, e)
        training = [i for i, r in enumerate(live) if not r.stopped]
        terms = agents.update(batch, lambda: draw.orders(e * steps))
        for i, row in zip(training, _metric_rows(agents, terms, batch, training, done_steps, began), strict=True):
            live[i].metrics.append(row)
        for i, timesteps in stopping.items():  # trained on this rollout, then ended
            ended(i, timesteps)
        for i in switching:  # the next phase's environments, fresh, as PhaseSwitcher makes them
            run, schedule = live[i], planned[i]
            run.phase += 1
            run.phase_starts.append(done_steps)
            run.phase_returns = []
            first = schedule.seed + PHASE_SEED_STRIDE * run.phase
            fresh = env.reconfigure(
                range(i * e, (i + 1) * e), schedule.phases[run.phase], [first + j for j in range(e)]
            )
            obs[i] = np.asarray(fresh, dtype=np.float32).reshape(e, obs_dim)
            starts[i] = 1.0
            ep_return[i] = 0.0
        for i, run in enumerate(live):
            if not run.stopped and done_steps >= planned[i].budget:
                ended(i, done_steps)
        kept = [i for i, r in enumerate(live) if not r.stopped]
        if len(kept) == 1:  # a lone agent keeps an ended one as its twin: bmm rounds a batch of one otherwise
            kept = sorted([*kept, next(i for i, r in enumerate(live) if r.stopped)])
        if kept and len(kept) < len(live):  # the agents that ended leave the batch's arithmetic
            index = np.asarray(kept)
            agents.keep(kept)
            env.keep([i * e + j for i in kept for j in range(e)])
            live, planned = [live[i] for i in kept], [planned[i] for i in kept]
            draw.keep(kept)
            draws = [draws[i] for i in kept]
            obs, starts, ep_return = obs[index], starts[index], ep_return[index]
            rewards, episode_starts = rewards[index], episode_starts[index]
            buf = {k: v[torch.from_numpy(index)] for k, v in buf.items()}
            n = len(kept)
    env.close()
    return runs


def _rollout_end(
    runs: Sequence[AgentRun], schedules: Sequence[Schedule], steps: int, n_envs: int
) -> tuple[dict[int, int], list[int]]:
    """At a rollout end: the agents that stop after this update (with their steps) and those that switch phase.

    A grid agent stops once its smoothed reward has plateaued (``training.EarlyStop``: it ends
    at the next step, which counts, unless its budget is used). A curriculum agent's phase
    ends by ``curriculum.phase_over``, as ``training.PhaseSwitcher`` ends it: the last phase's
    end is the run's, at this step.
    """
    stopping, switching = {}, []
    for i, (run, schedule) in enumerate(zip(runs, schedules, strict=True)):
        if run.stopped:
            continue
        if schedule.early_stop is not None:
            if _plateaued(run, steps, schedule.early_stop):
                stopping[i] = steps + n_envs if steps < schedule.budget else steps
            continue
        job = schedule.job
        if job is None:
            continue
        last = run.phase == len(schedule.phases) - 1
        over = job.phase_over(run.phase, steps - run.phase_starts[-1], steps, run.phase_returns)
        if over and last:
            stopping[i] = steps
        elif over:
            switching.append(i)
    return stopping, switching


def _draws(schedule: Schedule, n_envs: int) -> list | None:
    """A domain-randomized agent's draws, one ``Draws`` per environment (seeded ``seed + j``); None otherwise."""
    if not schedule.randomize:
        return None
    from engine.envs.randomized import Draws

    return [Draws(schedule.randomize, schedule.seed + j) for j in range(n_envs)]


def _redraw(env, slot, index: int) -> np.ndarray:
    """Environment ``index`` reset on the next combination and seed ``slot`` draws; its first observation."""
    combination, seed = slot.next()
    fresh = env.reconfigure([index], [slot.combinations[combination]], [seed], reuse=True)
    return np.asarray(fresh[0], dtype=np.float32)


def _instances_env(environment: str, instances: Sequence[Mapping[str, float]]):
    """One environment per entry of ``instances`` (each its combination), as one vector env."""
    family = get_family(environment)
    vectorised = getattr(family, "batch_env", None)
    if vectorised is not None:
        return vectorised(list(instances))
    make = guarded_make(environment, family.make)
    return LoopBatchEnv([make(c) for c in instances], make)


def _metric_rows(
    agents: BatchedAgents,
    terms: Mapping[str, torch.Tensor],
    batch: Mapping[str, torch.Tensor],
    rows: Sequence[int],
    step: int,
    began: float,
) -> list[dict[str, float]]:
    """Agents ``rows``' training metrics of one update, under SB3's logger tags and as ``PPO.train`` computes them.

    Means over the update's minibatch steps (``train/approx_kl``: over the last epoch's, as SB3
    starts its list again each epoch), ``train/loss`` of the last one, the explained
    variance of the rollout's values (``1 − Var(returns − values) / Var(returns)``, NaN when the
    returns do not vary: left out), the action std after the update, and env steps per second.
    """
    values = batch["values"].numpy().astype(np.float64)
    returns = batch["returns"].numpy().astype(np.float64)
    elapsed = max(time.perf_counter() - began, 1e-9)
    fps = step / elapsed
    last_epoch = len(terms["approx_kl"]) // agents.settings.n_epochs
    out = []
    for i in rows:
        row = {
            "step": float(step),
            "train/entropy_loss": float(terms["entropy"][:, i].mean()),
            "train/policy_gradient_loss": float(terms["policy"][:, i].mean()),
            "train/value_loss": float(terms["value"][:, i].mean()),
            "train/approx_kl": float(terms["approx_kl"][-last_epoch:, i].mean()),
            "train/clip_fraction": float(terms["clip_fraction"][:, i].mean()),
            "train/loss": float(terms["loss"][-1, i]),
            "time/fps": fps,
            ELAPSED: elapsed,
        }
        spread = np.var(returns[i])
        if spread > 0:
            row["train/explained_variance"] = float(1 - np.var(returns[i] - values[i]) / spread)
        if agents.continuous:
            row["train/std"] = float(torch.exp(agents.log_std[i].detach()).mean())
        out.append(row)
    return out


def _new_points(runs: Sequence[Any], sent: list[int], offsets: Sequence[int] | None = None) -> dict[int, list]:
    """Each agent's curve points since the last report, by its index in the batch (``sent`` moves on).

    ``offsets[i]`` is added to agent i's steps (a warm start's grid steps open its curve).
    """
    out = {}
    for i, run in enumerate(runs):
        if len(run.curve) > sent[i]:
            shift = offsets[i] if offsets is not None else 0
            out[i] = [[s + shift, r] for s, r in run.curve[sent[i] :]] if shift else run.curve[sent[i] :]
            sent[i] = len(run.curve)
    return out


def _gae(rewards, values, starts, last_values, last_starts, settings: PPOSettings) -> np.ndarray:
    """SB3's ``compute_returns_and_advantage`` over ``(N, E, S)`` arrays."""
    steps = rewards.shape[-1]
    advantages = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[:2], dtype=np.float32)
    g, lam = settings.gamma, settings.gae_lambda
    for t in reversed(range(steps)):
        if t == steps - 1:
            non_terminal, next_values = 1.0 - last_starts, last_values
        else:
            non_terminal, next_values = 1.0 - starts[:, :, t + 1], values[:, :, t + 1]
        delta = rewards[:, :, t] + g * next_values * non_terminal - values[:, :, t]
        last = delta + g * lam * non_terminal * last
        advantages[:, :, t] = last
    return advantages


def _plateaued(run: AgentRun, steps: int, early_stop: tuple[int, int, float, int]) -> bool:
    """Whether the agent's smoothed reward stopped rising at this rollout end (``training.EarlyStop``'s rule)."""
    patience, min_timesteps, min_delta, last_episodes = early_stop
    if not run.curve:
        return False
    smoothed = float(np.mean([r for _, r in run.curve[-last_episodes:]]))
    if smoothed > run.best + min_delta:
        run.best, run.stale = smoothed, 0
    else:
        run.stale += 1
    return run.stale >= patience and steps >= min_timesteps


class _Exporter:
    """Agents as stable-baselines3 ``PPO`` zips, loadable with ``PPO.load``, through one template model.

    A family's spaces do not depend on its parameter values, so one template serves every agent.
    """

    def __init__(self, environment: str, combination: Mapping[str, float], hyperparameters, n_envs: int) -> None:
        self.environment, self.combination = environment, dict(combination)
        self.hyperparameters, self.n_envs = dict(hyperparameters), n_envs
        self.model = None

    def __call__(self, agents: BatchedAgents, i: int, timesteps: int) -> bytes:
        if self.model is None:
            env = make_vec_env(self.environment, self.combination, self.n_envs, 0)
            self.model = build_model("PPO", env, self.hyperparameters, 0)
            env.close()
        self.model.policy.load_state_dict(agent_state_dict(agents, i))
        self.model.num_timesteps = timesteps
        return model_bytes(self.model)


def train_jobs(jobs: Sequence[TrainJob]) -> list[RunResult]:
    """Grid trainings that share everything but their combination and seed, as one batch.

    Each result is what ``training.train_grid`` returns for its job; ``seconds`` is the
    batch's time shared evenly, so throughput estimates stay per training.
    """
    first = jobs[0]
    shared = (
        "environment",
        "algorithm",
        "hyperparameters",
        "n_envs",
        "timesteps",
        "patience",
        "min_timesteps",
        "min_delta",
        "last_episodes",
    )
    for job in jobs:
        for name in shared:
            if getattr(job, name) != getattr(first, name):
                raise ValueError(f"a batch shares {name}; {job.key} has {getattr(job, name)!r}")
    if first.algorithm != "PPO":
        raise Unsupported("algorithm", f"the batched trainer trains PPO, not {first.algorithm}")
    began = time.perf_counter()
    early = None
    if first.patience is not None:
        early = (first.patience, first.min_timesteps, first.min_delta, first.last_episodes)
    out = train_batch(
        first.environment,
        [j.combination for j in jobs],
        [j.seed for j in jobs],
        first.hyperparameters,
        first.n_envs,
        first.timesteps,
        early_stop=early,
    )
    share = (time.perf_counter() - began) / len(jobs)
    return [RunResult(steps, curve, share, model=model, metrics=metrics) for steps, curve, model, metrics in out]


RunJob = tuple[CurriculumJob, int | None, tuple[Mapping[str, float], ...] | None]
"""A curriculum run (``(job, None, None)``), a vanilla run on the job's target for so many steps
(``(job, steps, None)``), or a domain-randomized one over those combinations (``(job, steps, combinations)``)."""


def run_schedule(
    job: CurriculumJob, steps: int | None, rollout: int, randomize: Sequence[Mapping[str, float]] | None = None
) -> Schedule:
    """The schedule of a curriculum run (``steps`` None) or of a vanilla run of ``steps`` (on its target, or
    domain-randomized over ``randomize``).

    A curriculum run's budget is ``training.learn_bound``'s, more than it can use: its phases
    end it. A vanilla run is one phase, seeded as ``training.train_vanilla`` seeds it.
    """
    if steps is not None:
        drawn = tuple(dict(c) for c in randomize) if randomize else None
        return Schedule(((dict(job.phases[-1]),) * job.n_envs,), job.seed, steps, randomize=drawn)
    phases = tuple(tuple(dict(c) for c in job.env_combinations(p)) for p in range(len(job.phases)))
    per_phase = math.ceil(job.phase_timesteps / rollout) * rollout
    bound = max(job.total_timesteps or 0, len(job.phases) * per_phase) + 2 * rollout
    return Schedule(phases, job.seed, bound, job=job)


def train_runs(jobs: Sequence[RunJob]) -> list[RunResult]:
    """Curriculum and vanilla runs that share everything but their paths, seeds and budgets, as one batch.

    Each result is what ``training.train_curriculum`` (``(job, None, None)``) or
    ``training.train_vanilla`` (``(job, steps, randomize)``) returns for its job, evaluated the same way
    (``training.evaluate_policy_on`` on the target, on the job's held-out episodes). A warm
    start's grid model opens the agent's weights, curve, metrics and t. ``seconds`` is the
    batch's time shared evenly.
    """
    from stable_baselines3 import PPO

    from engine.training.evaluation import evaluate_policy_on

    first = jobs[0][0]
    for job, _, _ in jobs:
        for name in ("environment", "algorithm", "hyperparameters", "n_envs"):
            if getattr(job, name) != getattr(first, name):
                raise ValueError(f"a batch of runs shares {name}; seed {job.seed} has {getattr(job, name)!r}")
    if first.algorithm != "PPO":
        raise Unsupported("algorithm", f"the batched trainer trains PPO, not {first.algorithm}")
    began = time.perf_counter()
    rollout = PPOSettings.parse(first.hyperparameters).n_steps * first.n_envs
    schedules = [run_schedule(job, steps, rollout, randomize) for job, steps, randomize in jobs]
    warm = {i: job.initial_model for i, (job, steps, _) in enumerate(jobs) if steps is None and job.initial_model}
    offsets = [job.initial_timesteps if steps is None else 0 for job, steps, _ in jobs]
    runs = train_schedules(first.environment, schedules, first.hyperparameters, first.n_envs, True, warm, offsets)
    share = (time.perf_counter() - began) / len(jobs)
    out = []
    for (job, steps, _), run, g in zip(jobs, runs, offsets, strict=True):
        model = PPO.load(io.BytesIO(run.model), device="cpu")
        returns = evaluate_policy_on(model, job.environment, job.phases[-1], job.eval_episodes, job.eval_seed)
        if steps is not None:  # a vanilla run
            out.append(
                RunResult(run.timesteps, run.curve, share, model=run.model, eval_returns=returns, metrics=run.metrics)
            )
            continue
        curve = [list(p) for p in job.initial_curve] + [[s + g, r] for s, r in run.curve]
        metrics = [dict(m) for m in job.initial_metrics] + [{**m, "step": m["step"] + g} for m in run.metrics]
        starts = [0] + [s + g for s in run.phase_starts[1:]]
        out.append(
            RunResult(
                run.timesteps + g,
                curve,
                share,
                model=run.model,
                phase_starts=starts,
                eval_returns=returns,
                metrics=metrics,
            )
        )
    return out
