"""Scoring a trained model: deterministic episodes on combinations, as fast as the bit allows.

Where a family steps each instance as its gymnasium twin does, to the bit
(``EnvFamily.batch_env_exact``), every episode of every combination steps at once in one
numpy step; elsewhere each episode has its own gymnasium environment. Either way episode i
resets with ``seed + i`` and the numbers are SB3's own ``predict``'s.
"""

from __future__ import annotations

import io
from collections.abc import Callable, Sequence

import numpy as np
import torch
from stable_baselines3.common.base_class import BaseAlgorithm

from engine.envs import get_family
from engine.training.env_guard import Guarded, check_batch
from engine.training.hyperparameters import ALGORITHM_CLASSES
from engine.training.jobs import Combination, EvalJob
from engine.training.reporting import heartbeat

__all__ = [
    "deterministic_actions",
    "evaluate_combinations",
    "evaluate_episodes",
    "evaluate_job",
    "evaluate_policy_on",
]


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
    envs = [Guarded(family.make(combination), family.name, combination) for _ in range(episodes)]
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
    steps = 0
    while len(alive):
        group = alive // episodes  # each episode's combination: the running ones stay in order
        starts = np.flatnonzero(np.r_[True, group[1:] != group[:-1]])
        actions = np.concatenate([act(part) for part in np.split(obs, starts[1:])])
        obs, rewards, terminated, truncated, _ = env.step(actions)
        steps += 1
        check_batch(environment, lambda k, on=alive: combinations[int(on[k]) // episodes], obs, rewards, steps)
        heartbeat()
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
