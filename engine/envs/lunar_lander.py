"""LunarLander, discrete and continuous, with editable gravity, initial push and wind."""

from __future__ import annotations

from typing import Any

import Box2D
import numpy as np
from Box2D.b2 import edgeShape, fixtureDef, polygonShape, revoluteJointDef
from gymnasium import Env
from gymnasium.envs.box2d.lunar_lander import (
    LANDER_POLY,
    LEG_AWAY,
    LEG_DOWN,
    LEG_H,
    LEG_SPRING_TORQUE,
    LEG_W,
    SCALE,
    VIEWPORT_H,
    VIEWPORT_W,
    ContactDetector,
    LunarLander,
)
from gymnasium.utils import EzPickle

from engine.envs.base import EnvFamily, Parameter, check_values

PARAMETERS = (
    Parameter("gravity", "vertical gravity (world units/s², negative pulls down)", -10.0, -11.9, -0.5),
    Parameter("initial_random", "largest component of the random push on the lander at reset (N)", 1000.0, 0.0, 3000.0),
    Parameter("wind_power", "largest wind force (N); 0 is calm, and turbulence scales with it", 0.0, 0.0, 20.0),
)

# Gymnasium's defaults pair wind_power 15 with turbulence_power 1.5; keeping that ratio makes
# the turbulence vanish with the wind and reach gymnasium's recommended 2.0 at wind_power 20.
_TURBULENCE_PER_WIND = 1.5 / 15.0


class ParametrizedLunarLander(LunarLander):
    """Gymnasium's LunarLander-v3 with gravity, initial push and wind as constructor arguments.

    Observation ``Box(8,)``: position and velocity of the lander relative to the pad,
    its angle and angular velocity, and whether each leg touches the ground. Action
    ``Discrete(4)``: do nothing, fire the left, the main or the right engine. Reward:
    shaping for moving towards the pad slowly and upright, +10 per leg on the ground,
    -0.3 per frame of main engine and -0.03 per frame of side engine, and -100 for a
    crash or +100 for coming to rest; gymnasium calls 200 solved. None of the
    parameters changes a space.

    At reset gymnasium pushes the lander with a force whose two components are drawn
    uniformly in ``[-INITIAL_RANDOM, INITIAL_RANDOM]``, a module constant; this class
    draws them in ``[-initial_random, initial_random]`` of its own instance and leaves
    the constant alone. Wind blows whenever ``wind_power > 0`` (gymnasium's
    ``enable_wind`` is derived from it), with gymnasium's turbulence scaled in
    proportion (``turbulence_power = wind_power / 10``), so ``wind_power=0`` is
    LunarLander-v3 exactly and ``wind_power=15`` is LunarLander-v3 with
    ``enable_wind=True`` and its default wind and turbulence.

    Parameters
    ----------
    gravity, initial_random, wind_power : float
        See ``PARAMETERS`` for units and ranges. The gravity range stays inside
        gymnasium's own open interval (-12, 0).
    render_mode : str or None
        As in LunarLander-v3.

    Version history
    ---------------
    v0: first version, on gymnasium 1.x's LunarLander-v3.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        gravity: float = -10.0,
        initial_random: float = 1000.0,
        wind_power: float = 0.0,
    ):
        self._build(render_mode, False, gravity, initial_random, wind_power)

    def _build(
        self, render_mode: str | None, continuous: bool, gravity: float, initial_random: float, wind_power: float
    ) -> None:
        values = check_values(
            PARAMETERS, {"gravity": gravity, "initial_random": initial_random, "wind_power": wind_power}
        )
        super().__init__(
            render_mode=render_mode,
            continuous=continuous,
            gravity=values["gravity"],
            enable_wind=values["wind_power"] > 0.0,
            wind_power=values["wind_power"],
            turbulence_power=values["wind_power"] * _TURBULENCE_PER_WIND,
        )
        self.initial_random = values["initial_random"]
        # Gymnasium's EzPickle records its own positional arguments; copies and unpickling
        # must call this class with this class's arguments.
        EzPickle.__init__(self, render_mode=render_mode, **values)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Gymnasium 1.4's ``LunarLander.reset``, with the push drawn from ``self.initial_random``.

        The random draws happen in the same order as gymnasium's, so with the default
        values the episodes are those of LunarLander-v3 for the same seed.
        """
        Env.reset(self, seed=seed)
        self._destroy()

        # A new world on every reset: gymnasium's workaround for its issue #728.
        self.world = Box2D.b2World(gravity=(0, self.gravity))
        self.world.contactListener_keepref = ContactDetector(self)
        self.world.contactListener = self.world.contactListener_keepref
        self.game_over = False
        self.prev_shaping = None

        W = VIEWPORT_W / SCALE
        H = VIEWPORT_H / SCALE

        chunks = 11
        height = self.np_random.uniform(0, H / 2, size=(chunks + 1,))
        chunk_x = [W / (chunks - 1) * i for i in range(chunks)]
        self.helipad_x1 = chunk_x[chunks // 2 - 1]
        self.helipad_x2 = chunk_x[chunks // 2 + 1]
        self.helipad_y = H / 4
        for i in range(chunks // 2 - 2, chunks // 2 + 3):
            height[i] = self.helipad_y
        smooth_y = [0.33 * (height[i - 1] + height[i + 0] + height[i + 1]) for i in range(chunks)]

        self.moon = self.world.CreateStaticBody(shapes=edgeShape(vertices=[(0, 0), (W, 0)]))
        self.sky_polys = []
        for i in range(chunks - 1):
            p1 = (chunk_x[i], smooth_y[i])
            p2 = (chunk_x[i + 1], smooth_y[i + 1])
            self.moon.CreateEdgeFixture(vertices=[p1, p2], density=0, friction=0.1)
            self.sky_polys.append([p1, p2, (p2[0], H), (p1[0], H)])
        self.moon.color1 = (0.0, 0.0, 0.0)
        self.moon.color2 = (0.0, 0.0, 0.0)

        initial_y = VIEWPORT_H / SCALE
        initial_x = VIEWPORT_W / SCALE / 2
        self.lander = self.world.CreateDynamicBody(
            position=(initial_x, initial_y),
            angle=0.0,
            fixtures=fixtureDef(
                shape=polygonShape(vertices=[(x / SCALE, y / SCALE) for x, y in LANDER_POLY]),
                density=5.0,
                friction=0.1,
                categoryBits=0x0010,
                maskBits=0x001,
                restitution=0.0,
            ),
        )
        self.lander.color1 = (128, 102, 230)
        self.lander.color2 = (77, 77, 128)

        # The one change from gymnasium: the bound of the push is this instance's.
        self.lander.ApplyForceToCenter(
            (
                self.np_random.uniform(-self.initial_random, self.initial_random),
                self.np_random.uniform(-self.initial_random, self.initial_random),
            ),
            True,
        )

        if self.enable_wind:
            self.wind_idx = self.np_random.integers(-9999, 9999)
            self.torque_idx = self.np_random.integers(-9999, 9999)

        self.legs = []
        for i in [-1, +1]:
            leg = self.world.CreateDynamicBody(
                position=(initial_x - i * LEG_AWAY / SCALE, initial_y),
                angle=(i * 0.05),
                fixtures=fixtureDef(
                    shape=polygonShape(box=(LEG_W / SCALE, LEG_H / SCALE)),
                    density=1.0,
                    restitution=0.0,
                    categoryBits=0x0020,
                    maskBits=0x001,
                ),
            )
            leg.ground_contact = False
            leg.color1 = (128, 102, 230)
            leg.color2 = (77, 77, 128)
            rjd = revoluteJointDef(
                bodyA=self.lander,
                bodyB=leg,
                localAnchorA=(0, 0),
                localAnchorB=(i * LEG_AWAY / SCALE, LEG_DOWN / SCALE),
                enableMotor=True,
                enableLimit=True,
                maxMotorTorque=LEG_SPRING_TORQUE,
                motorSpeed=+0.3 * i,
            )
            if i == -1:
                rjd.lowerAngle = +0.9 - 0.5
                rjd.upperAngle = +0.9
            else:
                rjd.lowerAngle = -0.9
                rjd.upperAngle = -0.9 + 0.5
            leg.joint = self.world.CreateJoint(rjd)
            self.legs.append(leg)

        self.drawlist = [self.lander, *self.legs]

        if self.render_mode == "human":
            self.render()
        return self.step(np.array([0, 0]) if self.continuous else 0)[0], {}


class ParametrizedLunarLanderContinuous(ParametrizedLunarLander):
    """LunarLanderContinuous: ``ParametrizedLunarLander`` with a throttle for each engine.

    Action ``Box(-1, 1, (2,))``: the main engine is off below 0 and throttles from 50%
    to 100% over [0, 1]; the side engines are off in (-0.5, 0.5) and fire left below
    -0.5 and right above 0.5, from 50% to 100%. The fuel cost scales with the throttle.
    Observation, reward, parameters and the treatment of the push and the wind are
    those of ``ParametrizedLunarLander``.

    Parameters
    ----------
    gravity, initial_random, wind_power : float
        See ``PARAMETERS`` for units and ranges.
    render_mode : str or None
        As in LunarLander-v3.

    Version history
    ---------------
    v0: first version, on gymnasium 1.x's LunarLander-v3 with ``continuous=True``.
    """

    def __init__(
        self,
        render_mode: str | None = None,
        gravity: float = -10.0,
        initial_random: float = 1000.0,
        wind_power: float = 0.0,
    ):
        self._build(render_mode, True, gravity, initial_random, wind_power)


_SUMMARY = "land a lander softly between the flags by firing its main and side engines"

FAMILY = EnvFamily(
    name="lunar_lander",
    gym_id="currigraph/LunarLander-v0",
    env_class=ParametrizedLunarLander,
    parameters=PARAMETERS,
    summary=_SUMMARY,
    target_reward=150.0,
    n_envs=16,
    max_episode_steps=1000,
    continuous=False,
    # RL Baselines3 Zoo's LunarLander-v2 settings (hyperparams/ppo.yml, a2c.yml), with its
    # linear schedules taken at their start value.
    hyperparameters={
        "PPO": {"n_steps": 1024, "batch_size": 64, "gae_lambda": 0.98, "gamma": 0.999, "n_epochs": 4, "ent_coef": 0.01},
        "A2C": {"n_steps": 5, "gamma": 0.995, "learning_rate": 8.3e-4, "ent_coef": 1e-5},
    },
)

FAMILY_CONTINUOUS = EnvFamily(
    name="lunar_lander_continuous",
    gym_id="currigraph/LunarLanderContinuous-v0",
    env_class=ParametrizedLunarLanderContinuous,
    parameters=PARAMETERS,
    summary=_SUMMARY + ", with a throttle on each",
    target_reward=150.0,
    n_envs=16,
    max_episode_steps=1000,
    continuous=True,
    # RL Baselines3 Zoo's LunarLanderContinuous settings (hyperparams/ppo.yml, a2c.yml, sac.yml,
    # td3.yml), with linear schedules taken at their start value, without A2C's observation
    # normalisation, and without TD3's action noise (normal, σ = 0.1), which is an object, not a
    # value. The zoo trains TD3 once per episode on one environment; with several environments
    # side by side it trains once per step instead.
    hyperparameters={
        "PPO": {"n_steps": 1024, "batch_size": 64, "gae_lambda": 0.98, "gamma": 0.999, "n_epochs": 4, "ent_coef": 0.01},
        "A2C": {
            "n_steps": 8,
            "gae_lambda": 0.9,
            "gamma": 0.99,
            "ent_coef": 0.0,
            "vf_coef": 0.4,
            "max_grad_norm": 0.5,
            "normalize_advantage": False,
            "learning_rate": 7e-4,
            "use_sde": True,
            "policy_kwargs": {"log_std_init": -2.0, "ortho_init": False},
        },
        "SAC": {
            "learning_rate": 7.3e-4,
            "buffer_size": 1_000_000,
            "batch_size": 256,
            "ent_coef": "auto",
            "gamma": 0.99,
            "tau": 0.01,
            "train_freq": 1,
            "gradient_steps": 1,
            "learning_starts": 10_000,
            "policy_kwargs": {"net_arch": [400, 300]},
        },
        "TD3": {
            "learning_rate": 1e-3,
            "gamma": 0.98,
            "buffer_size": 200_000,
            "learning_starts": 10_000,
            "train_freq": 1,
            "gradient_steps": 1,
            "policy_kwargs": {"net_arch": [400, 300]},
        },
    },
)
