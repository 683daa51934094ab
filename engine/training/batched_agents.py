"""The batched trainer's agents: N small actor-critic networks stacked into one set of tensors.

Each weight matrix is one ``(N, in, out)`` tensor, a forward pass is one ``torch.baddbmm`` per
layer for all agents, and one Adam step updates every agent's weights. Nothing is shared but the
arithmetic: each agent's loss depends on its own weights only, so the gradient of the summed loss
is, for each agent, the gradient of its own loss (``engine.training.batched`` trains them).
"""

from __future__ import annotations

import io
import itertools
import math
import warnings
from collections.abc import Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np
import torch

from engine.spec.ppo import PPOSettings, Unsupported

__all__ = ["BatchedAgents", "Streams", "agent_state_dict", "load_state_dict", "policy_state"]

_ACTIVATIONS: dict[str, Callable[[torch.Tensor], torch.Tensor]] = {
    "tanh": torch.tanh,
    "relu": torch.relu,
    "elu": torch.nn.functional.elu,
    "leaky_relu": torch.nn.functional.leaky_relu,
}
_LOG_SQRT_2PI = math.log(math.sqrt(2 * math.pi))


class Streams:
    """The batch's random numbers: each agent's actions and each epoch's minibatch order.

    Agent i draws from its own numpy generator, seeded ``[seed_i, 1]``, so what it draws does
    not depend on the batch it is in. SB3 draws the same distributions from torch's and numpy's
    global generators: a subclass that draws as SB3 does (``tests/test_batched.py``) makes the
    batched trainer reproduce an SB3 run to float rounding.
    """

    def __init__(self, seeds: Sequence[int]) -> None:
        self.rngs = [np.random.default_rng([int(s), 1]) for s in seeds]

    def gaussian(self, mean: torch.Tensor, std: torch.Tensor) -> torch.Tensor:
        """One draw per row of ``mean`` ``(N, E, A)``, with ``std`` ``(N, 1, A)``."""
        e, a = mean.shape[1:]
        noise = np.stack([r.standard_normal((e, a), dtype=np.float32) for r in self.rngs])
        return mean + std * torch.from_numpy(noise)

    def categorical(self, logits: torch.Tensor) -> torch.Tensor:
        """One action per row of ``logits`` ``(N, E, K)``, by the inverse CDF of a uniform draw."""
        e, k = logits.shape[1:]
        u = np.stack([r.random(e, dtype=np.float32) for r in self.rngs])
        cdf = torch.softmax(logits, -1).cumsum(-1)
        return (torch.from_numpy(u).unsqueeze(-1) > cdf).sum(-1).clamp_(max=k - 1)

    def orders(self, size: int) -> np.ndarray:
        """One epoch's minibatch order for every agent, ``(N, size)``."""
        return np.stack([r.permutation(size) for r in self.rngs])

    def keep(self, rows: Sequence[int]) -> None:
        """Only agents ``rows`` go on, in that order (``BatchedAgents.keep``)."""
        self.rngs = [self.rngs[i] for i in rows]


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
                    b = torch.zeros(self.n, 1, o)
                else:  # torch's default nn.Linear init: weights and biases uniform in ±1/√fan_in
                    bound = 1 / math.sqrt(i)
                    w = torch.stack([torch.empty(i, o).uniform_(-bound, bound, generator=g) for g in generators])
                    b = torch.stack([torch.empty(1, o).uniform_(-bound, bound, generator=g) for g in generators])
                out.append((w, b))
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

    def sample(self, head: torch.Tensor, streams: Streams) -> torch.Tensor:
        """One action per row of ``head`` ``(N, E, ·)``, drawn from ``streams``."""
        if self.continuous:
            return streams.gaussian(head, torch.exp(self.log_std))
        return streams.categorical(head)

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
        with warnings.catch_warnings():
            # the leaf views' gradients are views of ``flat_grad`` by design; autograd warns that their strides
            # are not the dense ones it prefers, and accumulates into them in place all the same
            warnings.filterwarnings("ignore", message="grad and param do not obey the gradient layout contract")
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


def policy_state(model: bytes) -> dict[str, torch.Tensor]:
    """The policy weights of an SB3 PPO zip, by SB3's names."""
    from stable_baselines3 import PPO

    return PPO.load(io.BytesIO(model), device="cpu").policy.state_dict()
