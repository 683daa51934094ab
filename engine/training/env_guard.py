"""Environments guarded during the work: a misbehaving one fails its job with one line, not a traceback wall.

Preflight (``engine.training.env_checks``) steps each combination a few times before a run; an
environment can still raise at step 300, or return NaN once its physics blows up. ``Guarded``
wraps each instance a job makes, and ``check_batch`` checks a vectorised batch's arrays, so that
an exception, a non-finite observation or reward, or an observation of the wrong shape fails the
job with an ``EnvironmentFailed`` naming the environment, the combination, the step and the value.
The job's full traceback still reaches the worker log.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

from engine.errors import EnvironmentFailed, printable
from engine.spec.keys import combination_label, environment_label
from engine.training.reporting import heartbeat

__all__ = ["REWARD_LIMIT", "Guarded", "check_batch", "guarded_make", "playing"]

REWARD_LIMIT = float(np.finfo(np.float32).max)
"""The largest reward magnitude training can hold: rollout buffers keep rewards as float32."""


def _where(environment: str, combination: Mapping[str, float] | None) -> str:
    shown = combination_label(dict(combination or {})) or "its defaults"
    return f"environment {environment_label(environment)} at {shown}"


def _raised(err: BaseException) -> str:
    text = " ".join(str(err).split())[:200]
    return printable(f"{type(err).__name__}: {text}" if text else type(err).__name__)


class Guarded(gym.Wrapper):
    """One environment instance whose ``reset`` and ``step`` fail with an ``EnvironmentFailed`` line.

    Its observations must be finite (and of the observation space's shape, for a Box space) and its
    rewards finite numbers; whatever ``reset`` or ``step`` raises becomes that line too.
    """

    def __init__(self, env: gym.Env, environment: str, combination: Mapping[str, float] | None) -> None:
        super().__init__(env)
        self._environment, self._combination = environment, dict(combination or {})
        self._steps = 0
        space = env.observation_space
        self._box = space.shape if isinstance(space, gym.spaces.Box) else None

    def _fail(self, what: str) -> None:
        raise EnvironmentFailed(f"{_where(self._environment, self._combination)}: {what}")

    def _observation(self, obs: Any, where: str) -> None:
        if self._box is None:
            return
        values = np.asarray(obs)
        if values.shape != self._box:
            self._fail(f"{where} returned an observation of shape {values.shape}, where its space has {self._box}")
        if values.dtype.kind in "fc" and not np.isfinite(values).all():
            bad = float(values[~np.isfinite(values)][0])
            self._fail(f"{where} returned an observation holding {bad!r}: it must be finite")

    def reset(self, **kwargs: Any):
        self._steps = 0
        try:
            obs, info = self.env.reset(**kwargs)
        except EnvironmentFailed:
            raise
        except Exception as err:
            self._fail(f"reset() raised {_raised(err)}")
        self._observation(obs, "reset()")
        return obs, info

    def step(self, action: Any):
        self._steps += 1
        heartbeat()
        try:
            obs, reward, terminated, truncated, info = self.env.step(action)
        except EnvironmentFailed:
            raise
        except Exception as err:
            self._fail(f"step() raised {_raised(err)} at step {self._steps:,}")
        self._observation(obs, f"step {self._steps:,}")
        try:
            value = float(reward)
        except (TypeError, ValueError, OverflowError):
            value = float("nan")
        if not abs(value) <= REWARD_LIMIT:
            self._fail(f"step {self._steps:,} returned the reward {_reward(reward)}")
        return obs, reward, terminated, truncated, info


def _reward(reward: Any) -> str:
    """The reward as the refusal quotes it, and why it is refused."""
    try:
        value = float(reward)
    except (TypeError, ValueError, OverflowError):
        return f"{printable(repr(reward))[:60]}: it must be a finite number"
    if np.isfinite(value):
        return f"{value!r}: beyond ±{REWARD_LIMIT:.1e}, the float32 range training keeps rewards in"
    return f"{value!r}: it must be finite"


def guarded_make(environment: str, make: Callable[..., gym.Env]) -> Callable[..., gym.Env]:
    """``make(combination, **kwargs)``, each instance ``Guarded`` under ``environment``'s name."""

    def made(combination: Mapping[str, float] | None = None, **kwargs: Any) -> gym.Env:
        return Guarded(make(combination, **kwargs), environment, combination)

    return made


def playing(env: Any, i: int) -> dict[str, float]:
    """The combination instance ``i`` of a vectorised batch plays (its ``params``); empty where it keeps none."""
    params = getattr(env, "params", None)
    return {k: float(v[i]) for k, v in params.items()} if isinstance(params, dict) else {}


def check_batch(
    environment: str,
    combinations: Sequence[Mapping[str, float]] | Callable[[int], Mapping[str, float]],
    obs: np.ndarray,
    rewards: np.ndarray,
    step: int,
) -> None:
    """Fail with an ``EnvironmentFailed`` line where a vectorised batch's step returned a non-finite value.

    ``combinations[i]`` (or ``combinations(i)``) is the combination instance ``i`` plays. One
    ``isfinite`` over each array: nothing is checked per instance unless something is wrong.
    """
    rewards_ok = bool((np.abs(rewards) <= REWARD_LIMIT).all())  # False for a NaN too
    if rewards_ok and (obs.dtype.kind not in "fc" or np.isfinite(obs).all()):
        return
    if not rewards_ok:
        i = int(np.flatnonzero(~(np.abs(rewards) <= REWARD_LIMIT))[0])
        what = f"step {step:,} returned the reward {_reward(rewards[i])}"
    else:
        rows = ~np.isfinite(obs.reshape(len(obs), -1)).all(axis=1)
        i = int(np.flatnonzero(rows)[0])
        value = float(obs[i][~np.isfinite(obs[i])][0])
        what = f"step {step:,} returned an observation holding {value!r}: it must be finite"
    combination = combinations(i) if callable(combinations) else combinations[i]
    raise EnvironmentFailed(f"{_where(environment, combination)}: {what}")
