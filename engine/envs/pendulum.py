"""Pendulum with editable gravity, mass and length."""

from __future__ import annotations

from gymnasium.envs.classic_control.pendulum import PendulumEnv

from engine.envs.base import EnvFamily, Parameter, check_values
from engine.envs.vector import PendulumBatch

PARAMETERS = (
    Parameter("g", "gravitational acceleration (m/s²)", 10.0, 0.5, 30.0),
    Parameter("m", "mass of the pendulum bob (kg)", 1.0, 0.1, 5.0),
    Parameter("l", "length of the pendulum (m)", 1.0, 0.2, 3.0),
)


class ParametrizedPendulum(PendulumEnv):
    """Gymnasium's Pendulum-v1 with gravity, mass and length as constructor arguments.

    The observation space ``Box([-1, -1, -8], [1, 1, 8])`` holds cos θ, sin θ and the
    angular velocity; the action space ``Box(-2, 2, (1,))`` the torque. The reward is
    ``-(θ² + 0.1·θ̇² + 0.001·u²)`` per step, so an episode of 200 steps returns in
    about [-1600, 0]. None of the parameters changes a space, so the spaces are those
    of Pendulum-v1 whatever the values.

    Parameters
    ----------
    g, m, l : float
        Gravity (m/s²), bob mass (kg) and length (m); ranges in ``PARAMETERS``.
    render_mode : str or None
        As in Pendulum-v1.

    Version history
    ---------------
    v0: first version, on gymnasium 1.x's Pendulum-v1.
    """

    def __init__(self, render_mode: str | None = None, g: float = 10.0, m: float = 1.0, l: float = 1.0):  # noqa: E741
        values = check_values(PARAMETERS, {"g": g, "m": m, "l": l})
        super().__init__(render_mode=render_mode, g=values["g"])
        self.m = values["m"]
        self.l = values["l"]


FAMILY = EnvFamily(
    name="pendulum",
    gym_id="currigraph/Pendulum-v0",
    env_class=ParametrizedPendulum,
    parameters=PARAMETERS,
    summary="swing a pendulum up and keep it upright with limited torque",
    target_reward=-200.0,
    n_envs=4,
    max_episode_steps=200,
    # batched learns what sb3 learns here (docs/benchmarks.md, the 10-seed equivalence); gSDE stays sb3
    trainer="batched",
    # and its runs: the TOST pass of docs/trainer-equivalence-protocol.md holds 8 of 8 (amendment 1's values)
    batched_runs=True,
    batch_env=PendulumBatch,
    batch_env_exact=True,
    batch_env_version=2,  # 2: x ** 2 as gymnasium's pow, to the bit (was x * x, off by an ulp at times)
    continuous=True,
    # RL Baselines3 Zoo's tuned Pendulum-v1 settings (hyperparams/ppo.yml, a2c.yml, sac.yml, td3.yml).
    hyperparameters={
        "PPO": {
            "n_steps": 1024,
            "gae_lambda": 0.95,
            "gamma": 0.9,
            "n_epochs": 10,
            "ent_coef": 0.0,
            "learning_rate": 1e-3,
            "clip_range": 0.2,
            "use_sde": True,
            "sde_sample_freq": 4,
        },
        "A2C": {"n_steps": 8, "gae_lambda": 0.9, "gamma": 0.9, "ent_coef": 0.0, "use_sde": True, "learning_rate": 7e-4},
        "SAC": {"learning_rate": 1e-3},
        "TD3": {"learning_rate": 1e-3, "gamma": 0.98, "buffer_size": 200000, "learning_starts": 1000},
    },
)
