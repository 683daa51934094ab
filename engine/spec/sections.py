"""The spec's sections and limits: grid, evaluation and curriculum settings, the algorithms and what each takes.

``ExperimentSpec`` (``model``) is built of these; ``checks`` judges a spec's raw data against them.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from engine.inputs import FrozenModel

__all__ = [
    "ACTIVATIONS",
    "ALGORITHMS",
    "HYPERPARAMETERS",
    "MAX_COMBINATIONS",
    "MAX_SEED",
    "MAX_TRAININGS",
    "CurriculumSpec",
    "EvaluationSpec",
    "GridSpec",
]

ALGORITHMS = ("PPO", "A2C", "SAC", "TD3")
MAX_COMBINATIONS = 100_000
"""The most ``max_combinations`` may allow: grids past this are refused however the spec is written."""
MAX_TRAININGS = 100_000
"""The most grid trainings (combinations × seeds) one spec may ask for."""
MAX_SEED = 2**32 - 1
"""Seeds are 32-bit: numpy and gymnasium take no larger."""

# What each algorithm's constructor accepts from a spec, and of what kind. Checked against
# stable-baselines3's signatures by tests/test_spec.py, so a drift fails a test.
_COMMON = {"learning_rate": "number", "gamma": "number", "policy_kwargs": "policy_kwargs"}
_ON_POLICY = {
    **_COMMON,
    "n_steps": "int",
    "gae_lambda": "number",
    "ent_coef": "number",
    "vf_coef": "number",
    "max_grad_norm": "number",
    "use_sde": "bool",
    "sde_sample_freq": "int",
    "normalize_advantage": "bool",
    "stats_window_size": "int",
}
_OFF_POLICY = {
    **_COMMON,
    "buffer_size": "int",
    "learning_starts": "int",
    "batch_size": "int",
    "tau": "number",
    "train_freq": "int",
    "gradient_steps": "int",
    "stats_window_size": "int",
}
HYPERPARAMETERS: dict[str, dict[str, str]] = {
    "PPO": {
        **_ON_POLICY,
        "batch_size": "int",
        "n_epochs": "int",
        "clip_range": "number",
        "clip_range_vf": "number",
        "target_kl": "number",
    },
    "A2C": {**_ON_POLICY, "rms_prop_eps": "number", "use_rms_prop": "bool"},
    "SAC": {
        **_OFF_POLICY,
        "ent_coef": "number_or_auto",
        "target_update_interval": "int",
        "target_entropy": "number_or_auto",
        "use_sde": "bool",
        "sde_sample_freq": "int",
        "use_sde_at_warmup": "bool",
    },
    "TD3": {**_OFF_POLICY, "policy_delay": "int", "target_policy_noise": "number", "target_noise_clip": "number"},
}
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")


class GridSpec(FrozenModel):
    """How each combination is trained in the grid stage."""

    timesteps: int = Field(8192, gt=0, le=10**9)
    """Env steps per grid training (rounded up to whole rollouts)."""
    last_episodes: int = Field(10, gt=0, le=10**6)
    """The training reward is the mean return over this many last finished episodes."""
    patience: int | None = Field(None, gt=0, le=10**6)
    """Early stop: end a training after this many rollouts without a gain in smoothed reward."""
    min_timesteps: int = Field(0, ge=0, le=10**9)
    """Early stop never ends a training before this many steps."""
    min_delta: float = Field(0.0, ge=0)
    """Early stop: the least rise of the smoothed reward that counts as a gain."""


class EvaluationSpec(FrozenModel):
    """How a model is evaluated on a combination."""

    episodes: int = Field(5, gt=0, le=1000)
    """Episodes per evaluation, with deterministic actions (each is an environment of its own while it runs)."""
    seed: int = Field(10_000, ge=0, le=2**32 - 1 - 1000)
    """Episode i of every evaluation resets with seed + i, so all models meet the same episodes."""
    scope: Literal["all", "edges"] = "all"
    """``all``: every pair (a, b); ``edges``: only the pairs the graph's edges need."""
    final_episodes: int = Field(10, gt=0, le=1000)
    """Episodes of the final comparison on the target: each curriculum and vanilla run's score. It is what
    the headline rests on, and cheap against training."""
    final_seed: int = Field(1_000_000, ge=0, le=2**32 - 1 - 1000)
    """Final episode i resets with final_seed + i: held-out episodes that the design (the evaluations
    that chose the path) never saw. Its range must not meet ``seed``'s."""


class CurriculumSpec(FrozenModel):
    """When the curriculum run moves from one phase to the next."""

    phase_timesteps: int = Field(8192, gt=0, le=10**9)
    """k: the most env steps per phase (phases switch at whole rollouts)."""
    reward_threshold: float | None = None
    """R: switch early once the smoothed training reward reaches it."""
    window: int = Field(10, gt=0, le=10**6)
    """Episodes in the smoothed training reward."""
    min_episodes: int = Field(10, ge=0, le=10**6)
    """Episodes a phase must finish before the threshold can end it."""
    total_timesteps: int | None = Field(None, gt=0, le=10**10)
    """B: when set, the target phase trains until the whole run has used B steps (t = B)."""
    policy: Literal["threshold", "fixed", "grid-matched"] = "threshold"
    """How long a phase lasts: ``threshold``, k steps or until the smoothed reward reaches R (the thesis;
    no R: k steps); ``fixed``, k steps; ``grid-matched``, k steps or until the smoothed reward reaches
    what the grid model reached on that node, Eval(M_a, a), so the design data set every threshold.
    With B, the target phase gets the rest of B under any of them."""
    warm_start: Literal["grid"] | None = None
    """``grid``: begin from the stored grid model of the path's first node, not a fresh agent. Its grid
    steps count in the curriculum's t (so vanilla gets them too); the design has paid for it already."""
    target_share: float = Field(0.0, ge=0, lt=1)
    """The share of each earlier phase's ``n_envs`` environments that play the target instead, rounded to
    whole environments (0.25 of 4 is 1): the agent keeps meeting the target on the way. Only the phase's
    own environments' episodes count towards its threshold. 0: every environment plays the phase."""
