"""A spec's hyperparameters as stable-baselines3's constructors take them.

Apart from the trainings, so that the take-home ``Curriculum`` can build an agent's settings
(``Curriculum.model_kwargs``) without importing the training code.
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["ACTIVATIONS", "sb3_kwargs"]

ACTIVATIONS = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU, "elu": torch.nn.ELU, "leaky_relu": torch.nn.LeakyReLU}
"""The activations a spec may name (``policy_kwargs.activation_fn``), as torch classes."""


def sb3_kwargs(hyperparameters: dict[str, Any]) -> dict[str, Any]:
    """A spec's hyperparameters as SB3's constructors take them: an activation's name becomes its torch class."""
    kwargs = dict(hyperparameters)
    policy_kwargs = dict(kwargs.pop("policy_kwargs", {}) or {})
    if "activation_fn" in policy_kwargs:
        policy_kwargs["activation_fn"] = ACTIVATIONS[policy_kwargs["activation_fn"]]
    return {**kwargs, "policy_kwargs": policy_kwargs or None}
