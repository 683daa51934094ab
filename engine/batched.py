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
import itertools
import math
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from engine.envs import get_family
from engine.executors import report_steps
from engine.ppo import PPOSettings, Unsupported
from engine.training import CurriculumJob, RunResult, TrainJob, build_model, make_vec_env, model_bytes

# The leaf views' gradients are views of ``flat_grad`` by design; autograd warns that their strides
# are not the dense ones it prefers, and accumulates into them in place all the same.
warnings.filterwarnings("ignore", message="grad and param do not obey the gradient layout contract")

__all__ = [
    "MAX_BATCH",
    "BatchedAgents",
    "PPOSettings",
    "RunJob",
    "Schedule",
    "Unsupported",
    "make_batch_env",
    "run_schedule",
    "train_batch",
    "train_jobs",
    "train_runs",
    "train_schedules",
]

_ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "tanh": torch.tanh,
    "relu": torch.relu,
    "elu": torch.nn.functional.elu,
    "leaky_relu": torch.nn.functional.leaky_relu,
}
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))
MAX_BATCH = 128
"""The most agents the pipeline puts in one batch (memory grows with the batch)."""


# --- the agents ---------------------------------------------------------------------------


def _orthogonal(shape_out_in: tuple[int, int], gain: float, generator: torch.Generator) -> torch.Tensor:
    """SB3's init of one ``nn.Linear`` weight (``(out, in)``), returned as ``(in, out)`` for ``x @ W``."""
    w = torch.empty(shape_out_in)
    torch.nn.init.orthogonal_(w, gain=gain, generator=generator)
    return w.T.contiguous()


class BatchedAgents:
    """N actor-critics with one architecture, their weights stacked along a leading agent axis.

    The policy and value networks are separate MLPs (SB3's ``MlpPolicy`` for PPO), with a
    linear action head (Gaussian means with a state-independent log-std, or categorical
    logits) and a linear value head.
    """

    def __init__(self, settings: PPOSettings, obs_dim: int, action_space: gym.Space, seeds: Sequence[int]) -> None:
        self.settings = settings
        self.n = len(seeds)
        self.continuous = isinstance(action_space, gym.spaces.Box)
        if not self.continuous and not isinstance(action_space, gym.spaces.Discrete):
            raise Unsupported("environment", f"action space {action_space} is neither Box nor Discrete")
        self.action_dim = int(np.prod(action_space.shape)) if self.continuous else int(action_space.n)
        if settings.activation not in _ACTIVATIONS:
            raise Unsupported("hyperparameters.policy_kwargs.activation_fn", f"{settings.activation!r} is not known")
        self.act = _ACTIVATIONS[settings.activation]
        generators = [torch.Generator().manual_seed(int(s)) for s in seeds]

        def layers(sizes: Sequence[int], gains: Sequence[float]) -> list[tuple[torch.Tensor, torch.Tensor]]:
            out = []
            for (i, o), gain in zip(itertools.pairwise(sizes), gains, strict=True):
                if settings.ortho_init:
                    w = torch.stack([_orthogonal((o, i), gain, g) for g in generators])
                else:  # torch's default nn.Linear init
                    bound = 1 / math.sqrt(i)
                    w = torch.stack([torch.empty(i, o).uniform_(-bound, bound, generator=g) for g in generators])
                out.append((w, torch.zeros(self.n, 1, o)))
            return out

        root2 = math.sqrt(2)
        pi_sizes = [obs_dim, *settings.pi]
        vf_sizes = [obs_dim, *settings.vf]
        # SB3's gains: √2 for hidden layers, 0.01 for the action head, 1 for the value head
        pi = layers(pi_sizes, [root2] * len(settings.pi))
        vf = layers(vf_sizes, [root2] * len(settings.vf))
        heads = [layers([pi_sizes[-1], self.action_dim], [0.01])[0], layers([vf_sizes[-1], 1], [1.0])[0]]
        log_std = [torch.full((self.n, 1, self.action_dim), float(settings.log_std_init))] if self.continuous else []
        tensors = log_std + [t for wb in pi + vf + heads for t in wb]
        # Every agent's weights are one row of ``flat`` and its gradient one row of ``flat_grad``: the
        # network's tensors are leaf views into them, so autograd accumulates straight into ``flat_grad``,
        # clipping takes one norm per row, and Adam is a handful of operations on two tensors.
        self.flat = torch.cat([t.reshape(self.n, -1) for t in tensors], 1)
        self._shapes = [t.shape[1:] for t in tensors]
        self._layers = (len(settings.pi), len(settings.vf))
        self._adam = (torch.zeros_like(self.flat), torch.zeros_like(self.flat))
        self._adam_steps = 0
        self._wire()

    def _wire(self) -> None:
        """The network's tensors as leaf views of ``flat``, their gradients views of a fresh ``flat_grad``."""
        self.flat_grad = torch.zeros_like(self.flat)
        views = self._views(self.flat)
        for view, grad in zip(views, self._views(self.flat_grad), strict=True):
            view.requires_grad_(True)
            view.grad = grad
        if self.continuous:
            self.log_std, views = views[0], views[1:]
        pairs = [(views[k], views[k + 1]) for k in range(0, len(views), 2)]
        n_pi, n_vf = self._layers
        self.pi_layers, self.vf_layers = pairs[:n_pi], pairs[n_pi : n_pi + n_vf]
        self.action_head, self.value_head = pairs[n_pi + n_vf], pairs[n_pi + n_vf + 1]

    def keep(self, rows: Sequence[int]) -> None:
        """Only agents ``rows`` go on, in that order: the others leave the batch and its arithmetic.

        Each agent's weights and Adam moments move with it, so it trains on as it would have.
        """
        index = torch.tensor(list(rows), dtype=torch.long)
        self.n = len(index)
        self.flat = self.flat.detach()[index].clone()
        self._adam = (self._adam[0][index].clone(), self._adam[1][index].clone())
        self._wire()

    def _views(self, source: torch.Tensor) -> list[torch.Tensor]:
        views, at = [], 0
        for shape in self._shapes:
            size = math.prod(shape)
            views.append(source[:, at : at + size].view(self.n, *shape))
            at += size
        return views

    def parameters(self) -> list[torch.Tensor]:
        """Every stacked tensor (views of ``flat``), agent axis first, in SB3's ``policy.parameters()`` order."""
        ps = [t for wb in self.pi_layers + self.vf_layers for t in wb]
        ps += [*self.action_head, *self.value_head]
        return ([self.log_std] if self.continuous else []) + ps

    def grads(self) -> list[torch.Tensor]:
        """The gradients of ``parameters()``, in the same order (views of ``flat_grad``)."""
        return self._views(self.flat_grad)

    def adam_step(self, lr: float, betas: tuple[float, float] = (0.9, 0.999), eps: float = 1e-5) -> None:
        """``torch.optim.Adam``'s step (its single-tensor code, operation for operation) on ``flat``."""
        exp_avg, exp_avg_sq = self._adam
        self._adam_steps += 1
        beta1, beta2 = betas
        with torch.no_grad():
            exp_avg.lerp_(self.flat_grad, 1 - beta1)
            exp_avg_sq.mul_(beta2).addcmul_(self.flat_grad, self.flat_grad, value=1 - beta2)
            step_size = lr / (1 - beta1**self._adam_steps)
            denom = (exp_avg_sq.sqrt() / (1 - beta2**self._adam_steps) ** 0.5).add_(eps)
            self.flat.addcdiv_(exp_avg, denom, value=-step_size)

    def _mlp(self, x: torch.Tensor, stack: list[tuple[torch.Tensor, torch.Tensor]]) -> torch.Tensor:
        for w, b in stack:
            x = self.act(torch.baddbmm(b, x, w))
        return x

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Action-head output (means or logits) and values for ``obs`` of shape ``(N, B, obs_dim)``."""
        head = torch.baddbmm(self.action_head[1], self._mlp(obs, self.pi_layers), self.action_head[0])
        values = torch.baddbmm(self.value_head[1], self._mlp(obs, self.vf_layers), self.value_head[0])
        return head, values.squeeze(-1)

    def values(self, obs: torch.Tensor) -> torch.Tensor:
        """The value estimates of ``obs`` ``(N, B, obs_dim)``: ``(N, B)``."""
        return torch.baddbmm(self.value_head[1], self._mlp(obs, self.vf_layers), self.value_head[0]).squeeze(-1)

    def log_prob_entropy(self, head: torch.Tensor, actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The log-probability of ``actions`` and the entropy, each ``(N, B)``, as torch's distributions give them."""
        if self.continuous:
            log_std = self.log_std.expand_as(head)
            var = torch.exp(log_std) ** 2
            log_prob = (-((actions - head) ** 2) / (2 * var) - log_std - _LOG_SQRT_2PI).sum(-1)
            entropy = (0.5 + _LOG_SQRT_2PI + log_std).sum(-1)
            return log_prob, entropy
        logits = head - head.logsumexp(-1, keepdim=True)
        log_prob = logits.gather(-1, actions.long().unsqueeze(-1)).squeeze(-1)
        probs = logits.exp()
        min_real = torch.finfo(logits.dtype).min
        entropy = -(torch.clamp(logits, min=min_real) * probs).sum(-1)
        return log_prob, entropy

    def sample(self, head: torch.Tensor, rngs: Sequence[np.random.Generator]) -> torch.Tensor:
        """One action per row of ``head`` ``(N, E, ·)``; agent i draws from ``rngs[i]`` alone."""
        e = head.shape[1]
        if self.continuous:
            noise = np.stack([r.standard_normal((e, self.action_dim), dtype=np.float32) for r in rngs])
            return head + torch.exp(self.log_std) * torch.from_numpy(noise)
        u = np.stack([r.random(e, dtype=np.float32) for r in rngs])
        cdf = torch.softmax(head, -1).cumsum(-1)
        return (torch.from_numpy(u).unsqueeze(-1) > cdf).sum(-1).clamp_(max=self.action_dim - 1)

    def update(self, batch: dict[str, torch.Tensor], permutations: Callable[[], np.ndarray]) -> dict[str, torch.Tensor]:
        """PPO's ``n_epochs`` passes of minibatch steps over one rollout per agent (SB3's ``PPO.train``).

        ``batch`` holds ``(N, R, ...)`` tensors (R = n_steps × n_envs, SB3's flattened order);
        ``permutations()`` gives each epoch's ``(N, R)`` index order. Returns the
        loss terms of every minibatch step, each ``(steps, N)``.
        """
        s = self.settings
        n, size = batch["advantages"].shape
        rows = torch.arange(n).unsqueeze(-1)
        terms: list[dict[str, torch.Tensor]] = []
        for _ in range(s.n_epochs):
            order = torch.from_numpy(permutations())
            for start in range(0, size, s.batch_size):
                idx = order[:, start : start + s.batch_size]
                terms.append(self.step({k: v[rows, idx] for k, v in batch.items()}))
        return {k: torch.stack([t[k] for t in terms]) for k in terms[0]}

    def step(self, mb: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """One minibatch step for every agent: the loss, per-agent gradient clipping, one Adam step."""
        s = self.settings
        head, values = self.forward(mb["observations"])
        log_prob, entropy = self.log_prob_entropy(head, mb["actions"])
        advantages = mb["advantages"]
        if s.normalize_advantage and advantages.shape[1] > 1:
            advantages = (advantages - advantages.mean(1, keepdim=True)) / (advantages.std(1, keepdim=True) + 1e-8)
        ratio = torch.exp(log_prob - mb["log_probs"])
        surrogate = torch.min(advantages * ratio, advantages * torch.clamp(ratio, 1 - s.clip_range, 1 + s.clip_range))
        policy_loss = -surrogate.mean(1)
        if s.clip_range_vf is not None:
            old = mb["values"]
            values = old + torch.clamp(values - old, -s.clip_range_vf, s.clip_range_vf)
        value_loss = ((mb["returns"] - values) ** 2).mean(1)
        entropy_loss = -entropy.mean(1)
        loss = policy_loss + s.ent_coef * entropy_loss + s.vf_coef * value_loss
        self.flat_grad.zero_()
        loss.sum().backward()  # agent i's loss depends on its weights only: each gets its own gradient
        with torch.no_grad():  # clip_grad_norm_ per agent: its row of flat_grad
            norms = self.flat_grad.pow(2).sum(1).sqrt()
            self.flat_grad.mul_(torch.clamp(s.max_grad_norm / (norms + 1e-6), max=1.0).unsqueeze(1))
        self.adam_step(s.learning_rate)
        with torch.no_grad():  # SB3's approx_kl and clip_fraction of this minibatch, per agent
            log_ratio = (log_prob - mb["log_probs"]).detach()
            approx_kl = ((torch.exp(log_ratio) - 1) - log_ratio).mean(1)
            clipped = ((ratio.detach() - 1).abs() > s.clip_range).float().mean(1)
        return {
            "loss": loss.detach(),
            "policy": policy_loss.detach(),
            "value": value_loss.detach(),
            "entropy": entropy_loss.detach(),
            "norm": norms,
            "approx_kl": approx_kl,
            "clip_fraction": clipped,
        }


# --- the environments -------------------------------------------------------------------


class LoopBatchEnv:
    """Every agent's environments as one vector env, stepped one by one (any gymnasium env).

    Resets happen in the same step as the end of an episode, as in SB3's ``DummyVecEnv``;
    the last observation of a finished episode comes back in ``final_obs``.
    """

    def __init__(self, envs: list[gym.Env], make: Callable[[Mapping[str, float]], gym.Env] | None = None) -> None:
        self.envs = envs
        self.make = make
        self.num_envs = len(envs)
        self.playing: dict[int, tuple] = {}  # slot: the combination it plays, once reconfigured
        self.kept: dict[int, dict[tuple, gym.Env]] = {}  # slot: its environment of each combination (``reuse``)
        self.manual: set[int] = set()
        """Slots whose next episode the trainer starts itself (``reconfigure``): a finished episode is not reset."""
        self.single_observation_space = envs[0].observation_space
        self.single_action_space = envs[0].action_space

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        return np.stack([env.reset(seed=int(s))[0] for env, s in zip(self.envs, seeds, strict=True)])

    def keep(self, indices: Sequence[int]) -> None:
        """Only environments ``indices`` go on, in that order; the others are closed."""
        going_on = set(indices)
        for i, env in enumerate(self.envs):
            if i not in going_on:
                env.close()
                for other in self.kept.get(i, {}).values():
                    other.close()
        self.envs = [self.envs[i] for i in indices]
        self.playing = {new: self.playing[old] for new, old in enumerate(indices) if old in self.playing}
        self.manual = {new for new, old in enumerate(indices) if old in self.manual}
        self.kept = {new: self.kept[old] for new, old in enumerate(indices) if old in self.kept}
        self.num_envs = len(self.envs)

    def reconfigure(
        self,
        indices: Sequence[int],
        combinations: Sequence[Mapping[str, float]],
        seeds: Sequence[int],
        reuse: bool = False,
    ) -> np.ndarray:
        """Environments ``indices`` become ones of ``combinations``, reset with ``seeds``; their observations.

        New ones (a phase switch, as ``PhaseSwitcher`` builds new environments), or with ``reuse``
        the one this slot had for that combination before (domain randomization, as
        ``RandomizedEnv`` keeps one per combination).
        """
        if self.make is None:
            raise ValueError("this batch env was made without a way to make environments")
        out = []
        for i, combination, seed in zip(indices, combinations, seeds, strict=True):
            name = tuple(sorted(combination.items()))
            if reuse:
                kept = self.kept.setdefault(i, {})
                kept.setdefault(self.playing.get(i, ()), self.envs[i])
                self.envs[i] = kept.get(name) or self.make(combination)
                kept[name] = self.envs[i]
            else:
                self.envs[i].close()
                self.envs[i] = self.make(combination)
            self.playing[i] = name
            out.append(self.envs[i].reset(seed=int(seed))[0])
        return np.stack(out)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        obs, rewards = [], np.empty(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        final = None
        for i, (env, action) in enumerate(zip(self.envs, actions, strict=True)):
            o, r, term, trunc, _ = env.step(action)
            rewards[i], terminated[i], truncated[i] = r, term, trunc
            if term or trunc:
                if final is None:
                    final = np.zeros((self.num_envs, *np.shape(o)), dtype=np.float32)
                final[i] = o
                if i not in self.manual:
                    o, _ = env.reset()
            obs.append(o)
        return np.stack(obs), rewards, terminated, truncated, final

    def close(self) -> None:
        for env in {id(e): e for e in [*self.envs, *(e for k in self.kept.values() for e in k.values())]}.values():
            env.close()


def make_batch_env(environment: str, combinations: Sequence[Mapping[str, float]], n_envs: int) -> LoopBatchEnv:
    """``n_envs`` environments of each combination, agent by agent, as one vector env.

    A family with a vectorised step (``EnvFamily.batch_env``) steps all instances at once.
    """
    family = get_family(environment)
    vectorised = getattr(family, "batch_env", None)
    if vectorised is not None:
        return vectorised([c for c in combinations for _ in range(n_envs)])
    return LoopBatchEnv([family.make(c) for c in combinations for _ in range(n_envs)], family.make)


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
) -> list[AgentRun]:
    """Train one agent per schedule, all at once; each agent's record, its model exported as an SB3 PPO zip.

    ``initial[i]`` is an SB3 PPO zip whose weights agent i starts from (a warm start).
    ``offsets[i]`` is added to agent i's steps in the live reports (a warm start's grid steps).
    Only the first ``reported`` agents (default: all) are in the live reports: a twin is not.
    """
    if len(schedules) == 1:
        # torch's bmm takes another path for a batch of one, which rounds differently; a twin
        # keeps the agent's numbers those it has in any batch (tests/test_batched.py)
        warm = {0: initial[0], 1: initial[0]} if initial and initial.get(0) else None
        shift = [offsets[0]] * 2 if offsets is not None else None
        return train_schedules(environment, [schedules[0]] * 2, hyperparameters, n_envs, export, warm, shift, 1)[:1]
    settings = PPOSettings.parse(hyperparameters)
    n, e, steps = len(schedules), n_envs, settings.n_steps
    seeds = [sch.seed for sch in schedules]
    offsets = list(offsets) if offsets is not None else [0] * n
    env = _instances_env(environment, [c for sch in schedules for c in sch.phases[0]])
    obs_dim = int(np.prod(env.single_observation_space.shape))
    agents = BatchedAgents(settings, obs_dim, env.single_action_space, seeds)
    for i, model in (initial or {}).items():
        if model:
            load_state_dict(agents, i, _policy_state(model))
    rngs = [np.random.default_rng([int(s), 1]) for s in seeds]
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
                actions = agents.sample(head, rngs)
                log_prob, _ = agents.log_prob_entropy(head, actions)
            a = actions.numpy()
            if agents.continuous:
                a = np.clip(a, low, high)
            new_obs, reward, terminated, truncated, final = env.step(a.reshape(n * e, *a.shape[2:]))
            done_steps += e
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
        )
        stopping, switching = _rollout_end(live, planned, done_steps, e)
        training = [i for i, r in enumerate(live) if not r.stopped]
        terms = agents.update(batch, lambda: np.stack([r.permutation(e * steps) for r in rngs]))  # noqa: B023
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
            live, planned, rngs = [live[i] for i in kept], [planned[i] for i in kept], [rngs[i] for i in kept]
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
    return LoopBatchEnv([family.make(c) for c in instances], family.make)


def _policy_state(model: bytes) -> dict[str, torch.Tensor]:
    """The policy weights of an SB3 PPO zip, by SB3's names."""
    from stable_baselines3 import PPO

    return PPO.load(io.BytesIO(model), device="cpu").policy.state_dict()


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
    fps = step / max(time.perf_counter() - began, 1e-9)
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


def agent_state_dict(agents: BatchedAgents, i: int) -> dict[str, torch.Tensor]:
    """Agent ``i``'s weights under the names of SB3's ``ActorCriticPolicy``."""
    state: dict[str, torch.Tensor] = {}
    for net, stack in (("policy_net", agents.pi_layers), ("value_net", agents.vf_layers)):
        for k, (w, b) in enumerate(stack):
            state[f"mlp_extractor.{net}.{2 * k}.weight"] = w[i].T.detach().clone()
            state[f"mlp_extractor.{net}.{2 * k}.bias"] = b[i, 0].detach().clone()
    state["action_net.weight"] = agents.action_head[0][i].T.detach().clone()
    state["action_net.bias"] = agents.action_head[1][i, 0].detach().clone()
    state["value_net.weight"] = agents.value_head[0][i].T.detach().clone()
    state["value_net.bias"] = agents.value_head[1][i, 0].detach().clone()
    if agents.continuous:
        state["log_std"] = agents.log_std[i, 0].detach().clone()
    return state


def load_state_dict(agents: BatchedAgents, i: int, state: Mapping[str, torch.Tensor]) -> None:
    """Set agent ``i``'s weights from an SB3 ``ActorCriticPolicy`` state dict (the inverse of ``agent_state_dict``)."""
    with torch.no_grad():
        for net, stack in (("policy_net", agents.pi_layers), ("value_net", agents.vf_layers)):
            for k, (w, b) in enumerate(stack):
                w[i] = state[f"mlp_extractor.{net}.{2 * k}.weight"].T
                b[i, 0] = state[f"mlp_extractor.{net}.{2 * k}.bias"]
        agents.action_head[0][i] = state["action_net.weight"].T
        agents.action_head[1][i, 0] = state["action_net.bias"]
        agents.value_head[0][i] = state["value_net.weight"].T
        agents.value_head[1][i, 0] = state["value_net.bias"]
        if agents.continuous:
            agents.log_std[i, 0] = state["log_std"]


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

    from engine.training import evaluate_policy_on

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
