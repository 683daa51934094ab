"""The declaration every parametrized environment makes: its parameters and its defaults.

A family is one environment made editable through named parameters. Each parameter is
declared once, with its meaning, its default and its valid range (CARL's idea); the
environment class takes the values as constructor arguments, checks them up front and
applies them to its own instance only (never to module or class constants).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

from engine.errors import ParameterError

__all__ = ["EnvFamily", "Parameter", "check_values"]


@dataclass(frozen=True)
class Parameter:
    """One editable physical quantity of an environment.

    Attributes
    ----------
    name : str
        The constructor argument that sets it (``g``, ``masspole``, ...).
    description : str
        What it means, with its unit, for the CLI and the dashboard.
    default : float
        The value of the original environment.
    low, high : float
        The closed range of values the environment stays well defined on.
    """

    name: str
    description: str
    default: float
    low: float
    high: float

    @property
    def allowed(self) -> str:
        """The allowed range, in words."""
        return f"allowed: a number in [{self.low:g}, {self.high:g}] (default {self.default:g})"

    def check(self, value: object) -> float:
        """Return ``value`` as a float, or raise ParameterError naming this parameter.

        Any real number is accepted (NumPy's ``float32`` and ``int64`` too); a bool is not.
        """
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            raise ParameterError(self.name, value, self.allowed)
        number = float(value)
        if not math.isfinite(number) or not self.low <= number <= self.high:
            raise ParameterError(self.name, value, self.allowed)
        return number


def check_values(parameters: tuple[Parameter, ...], values: Mapping[str, object]) -> dict[str, float]:
    """Check every value against its declared parameter; raise on the first bad one.

    Raises
    ------
    ParameterError
        If a name is not a declared parameter or a value is out of its range.
    """
    declared = {p.name: p for p in parameters}
    checked = {}
    for name, value in values.items():
        if name not in declared:
            raise ParameterError(name, value, f"unknown parameter; known: {', '.join(declared)}")
        checked[name] = declared[name].check(value)
    return checked


@dataclass(frozen=True)
class EnvFamily:
    """A registered parametrized environment.

    Attributes
    ----------
    name : str
        The registry key used in specs (``pendulum``).
    gym_id : str
        The gymnasium id it is registered under, so ``gym.make(gym_id, **values)`` works.
    env_class : callable
        The environment class; takes every parameter as a keyword argument.
    parameters : tuple of Parameter
        The declared parameters, in display order.
    summary : str
        One line on what the agent must do.
    target_reward : float
        The return that counts as solved: T in the improvement.
    n_envs : int
        How many environments a training runs side by side by default.
    hyperparameters : mapping
        Default keyword arguments per algorithm name (``PPO``, ``A2C``, ``SAC``, ``TD3``).
    max_episode_steps : int
        The time limit gymnasium applies.
    continuous : bool
        Whether the action space is a Box (SAC and TD3 need one).
    trainer : str
        How a PPO grid trains by default: ``sb3`` or ``batched`` (see ``docs/benchmarks.md``).
    batched_runs : bool
        Whether the curriculum, vanilla and domain-randomized runs train batched by default too, where
        the grid does: only for a family whose TOST pass of ``docs/trainer-equivalence-protocol.md``
        holds for every run kind and outcome (``docs/benchmarks.md``, "Trainer equivalence (TOST)";
        ``tests/test_envs.py`` checks each family's flag against that pass's committed record).
    policy : str
        The stable-baselines3 policy: ``MlpPolicy``, or ``CnnPolicy`` for image observations.
    batch_env : callable or None
        A vectorised numpy version for the batched trainer and the evaluations: called with
        one combination per instance, it steps them all at once, each instance as its
        gymnasium twin steps, to the bit (``engine/envs/vector.py``).
    batch_env_version : int
        Bump it when a change to ``batch_env`` changes its numbers: the family's batched
        trainings then get keys of their own (``engine.spec.keys``), and the stored ones stay.
    batch_env_exact : bool
        Whether ``batch_env`` steps each instance as its gymnasium twin does, to the bit
        (``tests/test_envs.py`` checks every family that says so). Only then do evaluations
        step it (``training.evaluate_combinations``): their numbers are the gymnasium ones.
    reward_floor : float or None
        The least return an episode can score, where a run that learns nothing scores it exactly
        (acrobot: −1 for each of its 500 steps); None where the return has no such floor. A
        comparison whose vanilla seeds sit at it prints intervals that keep their word there
        (``engine.method.floors``, ``docs/study-protocol.md``).
    """

    name: str
    gym_id: str
    env_class: Callable[..., gym.Env]
    parameters: tuple[Parameter, ...]
    summary: str
    target_reward: float
    n_envs: int
    max_episode_steps: int
    continuous: bool
    hyperparameters: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    trainer: str = "sb3"
    batched_runs: bool = False
    policy: str = "MlpPolicy"
    batch_env: Callable[[list[Mapping[str, float]]], Any] | None = None
    batch_env_version: int = 1
    batch_env_exact: bool = False
    reward_floor: float | None = None

    def parameter(self, name: str) -> Parameter:
        """The declared parameter called ``name``.

        Raises
        ------
        ParameterError
            If the family declares no such parameter.
        """
        for p in self.parameters:
            if p.name == name:
                return p
        known = ", ".join(p.name for p in self.parameters)
        raise ParameterError(name, None, f"{self.name} has no such parameter; known: {known}")

    @property
    def algorithms(self) -> tuple[str, ...]:
        """The algorithms whose action space fits this environment."""
        return ("PPO", "A2C", "SAC", "TD3") if self.continuous else ("PPO", "A2C")

    def make(self, values: Mapping[str, float] | None = None, **kwargs: Any) -> gym.Env:
        """A new, time-limited instance with the given parameter values (defaults elsewhere).

        Raises
        ------
        ParameterError
            If a name is not a declared parameter or a value is out of its range.
        """
        return gym.make(self.gym_id, **check_values(self.parameters, values or {}), **kwargs)

    def space_sizes(self, values: Mapping[str, float] | None = None) -> tuple[int, int]:
        """How many numbers one observation and one action hold (a discrete action: one), from an instance."""
        env = self.make(values)
        try:
            obs = math.prod(env.observation_space.shape or (1,))
            action = math.prod(env.action_space.shape or (1,))
        finally:
            env.close()
        return int(obs), int(action)
