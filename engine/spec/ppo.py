"""PPO's hyperparameters as stable-baselines3 names them, and what the batched trainer takes of them.

Torch-free, so that a spec can be checked for ``trainer: batched`` without loading torch.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from engine.errors import CurrigraphError

__all__ = ["TRAINERS", "PPOSettings", "Unsupported"]

TRAINERS = ("sb3", "batched")
"""``sb3``: one stable-baselines3 agent per job; ``batched``: every agent of a grid stage at once (PPO)."""


class Unsupported(CurrigraphError):
    """A setting the batched trainer does not implement; ``field`` names it."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(f"{field}: {message}")
        self.field, self.reason = field, message

    def __reduce__(self):
        return type(self), (self.field, self.reason)


@dataclass(frozen=True)
class PPOSettings:
    """PPO's hyperparameters, with stable-baselines3's names and defaults."""

    learning_rate: float = 3e-4
    n_steps: int = 2048
    batch_size: int = 64
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    clip_range_vf: float | None = None
    normalize_advantage: bool = True
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    pi: tuple[int, ...] = (64, 64)
    vf: tuple[int, ...] = (64, 64)
    activation: str = "tanh"
    ortho_init: bool = True
    log_std_init: float = 0.0

    @classmethod
    def parse(cls, hyperparameters: Mapping[str, Any]) -> PPOSettings:
        """Settings from a spec's resolved PPO hyperparameters; raise ``Unsupported`` naming the field."""
        hp = dict(hyperparameters)
        if hp.pop("use_sde", False):
            raise Unsupported(
                "hyperparameters.use_sde", "gSDE is only in the sb3 trainer; set use_sde: false or trainer: sb3"
            )
        hp.pop("sde_sample_freq", None)
        hp.pop("stats_window_size", None)  # SB3's logging window; nothing here logs
        if hp.pop("target_kl", None) is not None:
            raise Unsupported(
                "hyperparameters.target_kl", "early stopping on KL is only in the sb3 trainer; leave it unset"
            )
        kwargs = dict(hp.pop("policy_kwargs", None) or {})
        settings: dict[str, Any] = {}
        arch = kwargs.pop("net_arch", None)
        if isinstance(arch, Mapping):
            settings["pi"], settings["vf"] = tuple(arch.get("pi", ())), tuple(arch.get("vf", ()))
        elif arch is not None:
            settings["pi"] = settings["vf"] = tuple(arch)
        if "activation_fn" in kwargs:
            settings["activation"] = kwargs.pop("activation_fn")
        for key in ("ortho_init", "log_std_init"):
            if key in kwargs:
                settings[key] = kwargs.pop(key)
        if kwargs.pop("squash_output", False):
            raise Unsupported("hyperparameters.policy_kwargs.squash_output", "needs gSDE; only in the sb3 trainer")
        for key in kwargs:
            raise Unsupported(f"hyperparameters.policy_kwargs.{key}", "not supported by the batched trainer")
        known = {f for f in cls.__dataclass_fields__ if f not in ("pi", "vf", "activation")}
        for key, value in hp.items():
            if key not in known:
                raise Unsupported(f"hyperparameters.{key}", "not supported by the batched trainer")
            settings[key] = value
        return cls(**settings)
