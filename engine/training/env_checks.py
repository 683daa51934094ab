"""The environments' check before a run: each combination built, reset and stepped a few times.

A third-party environment that returns NaN or wrongly shaped observations, or rewards that are
not finite numbers, is refused here, naming the environment, the combination and the value,
before anything is stored; without it the run failed minutes later in a traceback wall.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np

from engine.envs import get_family
from engine.errors import SpecError
from engine.spec.keys import combination_label, environment_label
from engine.training.jobs import Combination
from engine.training.reporting import heartbeat

__all__ = ["PREFLIGHT_STEPS", "check_environments"]


PREFLIGHT_STEPS = 10
"""Steps ``check_environments`` takes in each combination (resetting where an episode ends); 1 past 200 combinations."""


def check_environments(environment: str, combinations: Sequence[Combination]) -> None:
    """Build every combination's environment, reset it and take a few random steps (seeded), then close it.

    Each observation must have the observation space's shape and finite values, and each reward
    must be a finite number.

    Raises
    ------
    SpecError
        Naming ``environment``, the combination and the value, where an observation or reward is not so.
    Exception
        Whatever the environment raises, for the caller to name the field.
    """
    family = get_family(environment)
    for n, combination in enumerate(combinations):
        heartbeat()
        e = family.make(combination)
        try:
            obs, _ = e.reset(seed=0)
            _check_observation(environment, combination, e.observation_space, obs, "reset()")
            e.action_space.seed(0)
            for step in range(1, (PREFLIGHT_STEPS if n < 200 else 1) + 1):
                obs, reward, terminated, truncated, _ = e.step(e.action_space.sample())
                _check_observation(environment, combination, e.observation_space, obs, f"step {step}")
                if not isinstance(reward, (int, float, np.number)) or not np.isfinite(float(reward)):
                    _refuse(environment, combination, f"step {step} returned the reward {reward!r}: it must be finite")
                if terminated or truncated:
                    e.reset()
        finally:
            e.close()


def _check_observation(environment: str, combination: Combination, space, obs, where: str) -> None:
    if not isinstance(space, gym.spaces.Box):  # a discrete or image space: gymnasium's own check
        if not space.contains(obs):
            _refuse(environment, combination, f"{where} returned an observation outside {space}")
        return
    values = np.asarray(obs)
    if values.shape != space.shape:
        _refuse(
            environment,
            combination,
            f"{where} returned an observation of shape {values.shape}, where the observation space has {space.shape}",
        )
    if not np.issubdtype(values.dtype, np.number) or not np.isfinite(values).all():
        bad = values[~np.isfinite(values)] if np.issubdtype(values.dtype, np.number) else values.dtype
        _refuse(environment, combination, f"{where} returned an observation holding {bad!r}: it must be finite")


def _refuse(environment: str, combination: Combination, reason: str) -> None:
    shown = combination_label(combination) or "its defaults"
    raise SpecError([("environment", f"{environment_label(environment)} at {shown}: {reason}")])
