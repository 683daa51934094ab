"""CartPole with editable gravity, pole mass, pole length and push force."""

from __future__ import annotations

from gymnasium.envs.classic_control.cartpole import CartPoleEnv

from engine.envs.base import EnvFamily, Parameter, check_values
from engine.envs.vector import CartPoleBatch

PARAMETERS = (
    Parameter("gravity", "gravitational acceleration (m/s²)", 9.8, 0.5, 30.0),
    Parameter("masspole", "mass of the pole (kg)", 0.1, 0.01, 2.0),
    Parameter("length", "half the pole's length (m)", 0.5, 0.1, 3.0),
    Parameter("force_mag", "force of one push (N)", 10.0, 1.0, 40.0),
)


class ParametrizedCartPole(CartPoleEnv):
    """Gymnasium's CartPole-v1 with gravity, pole mass, length and push force as arguments.

    Observation ``Box(4,)``: cart position, cart velocity, pole angle and angular
    velocity. Action ``Discrete(2)``: push left or right with ``force_mag``. Reward +1
    per step the pole stays up, at most 500 per episode. The total mass and the pole's
    mass·length are derived from the parameters and rebuilt here; the spaces do not
    depend on them.

    Parameters
    ----------
    gravity, masspole, length, force_mag : float
        See ``PARAMETERS`` for units and ranges.
    render_mode : str or None
        As in CartPole-v1.

    Version history
    ---------------
    v0: first version, on gymnasium 1.x's CartPole-v1.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        gravity: float = 9.8,
        masspole: float = 0.1,
        length: float = 0.5,
        force_mag: float = 10.0,
    ):
        values = check_values(
            PARAMETERS, {"gravity": gravity, "masspole": masspole, "length": length, "force_mag": force_mag}
        )
        super().__init__(render_mode=render_mode)
        self.gravity = values["gravity"]
        self.masspole = values["masspole"]
        self.length = values["length"]
        self.force_mag = values["force_mag"]
        self.total_mass = self.masspole + self.masscart
        self.polemass_length = self.masspole * self.length


FAMILY = EnvFamily(
    name="cartpole",
    gym_id="currigraph/CartPole-v0",
    env_class=ParametrizedCartPole,
    parameters=PARAMETERS,
    summary="keep a pole balanced on a cart by pushing it left or right",
    target_reward=475.0,
    n_envs=8,
    max_episode_steps=500,
    batch_env=CartPoleBatch,
    batch_env_exact=True,
    continuous=False,
    # RL Baselines3 Zoo's CartPole-v1 settings, with its linear schedules taken at their start value.
    hyperparameters={
        "PPO": {
            "n_steps": 32,
            "batch_size": 256,
            "gae_lambda": 0.8,
            "gamma": 0.98,
            "n_epochs": 20,
            "ent_coef": 0.0,
            "learning_rate": 1e-3,
            "clip_range": 0.2,
        },
        "A2C": {"ent_coef": 0.0},
    },
)
