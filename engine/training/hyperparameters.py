"""A spec's algorithm and hyperparameters as stable-baselines3 takes them.

Apart from the trainings, so that the take-home ``Curriculum`` can build an agent's settings
(``Curriculum.model_kwargs``) without importing the training code.
"""

from __future__ import annotations

from typing import Any

import torch
from stable_baselines3 import A2C, PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm

__all__ = ["ACTIVATIONS", "ALGORITHM_CLASSES", "sb3_kwargs"]

ALGORITHM_CLASSES: dict[str, type[BaseAlgorithm]] = {"PPO": PPO, "A2C": A2C, "SAC": SAC, "TD3": TD3}
"""The algorithms a spec may name, as stable-baselines3 classes."""

ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU, "leaky_relu": torch.nn.LeakyReLU}
"""The activations a spec may name (``policy_kwargs.activation_fn``), as torch classes."""


def sb3_kwargs(hyperparameters: dict[str, Any]) -> dict[str, Any]:
    """A spec's hyperparameters as SB3's constructors take them: an activation's name becomes its torch class."""
    kwargs = dict(hyperparameters)
    policy_kwargs = dict(kwargs.pop("policy_kwargs", {}) or {})
    if "activation_fn" in policy_kwargs:
        policy_kwargs["activation_fn"] = ACTIVATIONS[policy_kwargs["activation_fn"]]
    return {**kwargs, "policy_kwargs": policy_kwargs or None}
