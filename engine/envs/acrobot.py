"""Acrobot with editable torque and link mass, with discrete torques (Acrobot-v1) or a continuous one (the thesis's)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.envs.classic_control.acrobot import AcrobotEnv

from engine.envs.base import EnvFamily, Parameter, check_values
from engine.envs.vector import AcrobotBatch, AcrobotContinuousBatch

ZOO_PPO = {"n_steps": 256, "gae_lambda": 0.94, "gamma": 0.99, "n_epochs": 4, "ent_coef": 0.0}
"""RL Baselines3 Zoo's Acrobot-v1 PPO settings (without its observation normalisation)."""

PARAMETERS = (
    Parameter("torque_multiplier", "scale of the available torque (× 1 N·m)", 1.0, 0.1, 5.0),
    Parameter("link_mass", "mass of each of the two links (kg)", 1.0, 0.1, 5.0),
)


class ParametrizedAcrobot(AcrobotEnv):
    """Gymnasium's Acrobot-v1 with the torque scale and the link masses as arguments.

    Observation ``Box(6,)``: cos and sin of both joint angles and both angular
    velocities. Action ``Discrete(3)``: torque ``-τ, 0, +τ`` on the joint between the
    links, with τ = ``torque_multiplier``. Reward -1 per step until the free end swings
    above the bar, at most 500 steps. Gymnasium keeps the masses and the torques as
    class attributes (``LINK_MASS_1``, ``AVAIL_TORQUE``); this class sets them on the
    instance, so two instances with different values never interfere.

    Parameters
    ----------
    torque_multiplier, link_mass : float
        See ``PARAMETERS`` for units and ranges.
    render_mode : str or None
        As in Acrobot-v1.

    Version history
    ---------------
    v0: first version, on gymnasium 1.x's Acrobot-v1.
    """

    def __init__(self, render_mode: str | None = None, torque_multiplier: float = 1.0, link_mass: float = 1.0):
        values = check_values(PARAMETERS, {"torque_multiplier": torque_multiplier, "link_mass": link_mass})
        super().__init__(render_mode=render_mode)
        self.tau = tau = values["torque_multiplier"]
        self.AVAIL_TORQUE = [-tau, 0.0, tau]
        self.LINK_MASS_1 = values["link_mass"]
        self.LINK_MASS_2 = values["link_mass"]


FAMILY = EnvFamily(
    name="acrobot",
    gym_id="currigraph/Acrobot-v0",
    env_class=ParametrizedAcrobot,
    parameters=PARAMETERS,
    summary="swing the end of a two-link chain above a bar by torquing the middle joint",
    target_reward=-50.0,
    reward_floor=-500.0,  # −1 a step for 500 steps: every episode that never swings up
    n_envs=16,
    max_episode_steps=500,
    # batched learns what sb3 learns here (docs/benchmarks.md, the 10-seed equivalence); gSDE stays sb3
    trainer="batched",
    batch_env=AcrobotBatch,
    batch_env_exact=True,
    batch_env_version=2,  # 2: x ** 2 as gymnasium's pow, to the bit (was x * x, off by an ulp at times)
    continuous=False,
    # RL Baselines3 Zoo's Acrobot-v1 settings (without its observation normalisation).
    hyperparameters={
        "PPO": ZOO_PPO,
        "A2C": {"ent_coef": 0.0},
    },
)


class ParametrizedAcrobotContinuous(ParametrizedAcrobot):
    """The same acrobot driven by a continuous torque, as in the thesis.

    Action ``Box(-1, 1, (1,))``: u, clipped to [-1, 1]; the torque is u × ``torque_multiplier``.
    The dynamics are gymnasium's own ``AcrobotEnv.step``, given that one torque, so the
    actions -1, 0 and +1 reproduce Acrobot-v1's three actions exactly.

    Version history
    ---------------
    v0: first version, on gymnasium 1.x's Acrobot-v1.
    """

    def __init__(self, render_mode: str | None = None, torque_multiplier: float = 1.0, link_mass: float = 1.0):
        super().__init__(render_mode=render_mode, torque_multiplier=torque_multiplier, link_mass=link_mass)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def step(self, action):
        u = float(np.clip(np.asarray(action, dtype=np.float32).reshape(-1)[0], -1.0, 1.0))
        self.AVAIL_TORQUE = [u * self.tau]
        return super().step(0)


FAMILY_CONTINUOUS = EnvFamily(
    name="acrobot_continuous",
    gym_id="currigraph/AcrobotContinuous-v0",
    env_class=ParametrizedAcrobotContinuous,
    parameters=PARAMETERS,
    summary="swing the end of a two-link chain above a bar with a continuous torque on the middle joint",
    target_reward=-50.0,
    reward_floor=-500.0,  # −1 a step for 500 steps: every episode that never swings up
    n_envs=16,
    max_episode_steps=500,
    batch_env=AcrobotContinuousBatch,
    batch_env_exact=True,
    batch_env_version=2,  # 2: x ** 2 as gymnasium's pow, to the bit (was x * x, off by an ulp at times)
    continuous=True,
    # Acrobot-v1's zoo PPO settings; no zoo entry exists for a continuous acrobot.
    hyperparameters={
        "PPO": ZOO_PPO,
    },
)
