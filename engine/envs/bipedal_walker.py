"""BipedalWalker with editable gravity and initial push."""

from __future__ import annotations

from typing import Any

import Box2D
import numpy as np
from Box2D.b2 import revoluteJointDef
from gymnasium import Env
from gymnasium.envs.box2d.bipedal_walker import (
    HULL_FD,
    LEG_DOWN,
    LEG_FD,
    LEG_H,
    LOWER_FD,
    MOTORS_TORQUE,
    TERRAIN_HEIGHT,
    TERRAIN_STARTPAD,
    TERRAIN_STEP,
    BipedalWalker,
    ContactDetector,
)
from gymnasium.utils import EzPickle

from engine.envs.base import EnvFamily, Parameter, check_values

PARAMETERS = (
    Parameter("gravity", "vertical gravity (world units/s², negative pulls down)", -10.0, -20.0, -1.0),
    Parameter("initial_random", "largest horizontal random push on the hull at reset (N)", 5.0, 0.0, 50.0),
)


class _LidarCallback(Box2D.b2.rayCastCallback):
    """Gymnasium's lidar ray: keeps the closest hit on the terrain."""

    def ReportFixture(
        self, fixture: Box2D.b2Fixture, point: Box2D.b2Vec2, normal: Box2D.b2Vec2, fraction: float
    ) -> float:
        if (fixture.filterData.categoryBits & 1) == 0:
            return -1
        self.p2 = point
        self.fraction = fraction
        return fraction


class ParametrizedBipedalWalker(BipedalWalker):
    """Gymnasium's BipedalWalker-v3 (not hardcore) with gravity and initial push as arguments.

    Observation ``Box(24,)``: hull angle and angular velocity, horizontal and vertical
    speed, angle and speed of the four joints, contact of each foot, and ten lidar
    ranges. Action ``Box(-1, 1, (4,))``: speed and torque of the motors at both hips
    and knees. Reward: about 300 in total for walking to the far end, minus a small
    cost per unit of torque; falling ends the episode with -100. A return above 0 (the
    target here) means the walker gained more by moving forward than it paid in torque
    and in a fall. None of the parameters changes a space.

    Gymnasium's world has Box2D's default gravity, (0, -10), and its reset pushes the
    hull with a horizontal force drawn in ``[-INITIAL_RANDOM, INITIAL_RANDOM]``, a
    module constant. This class sets the gravity of its own world and draws the push
    in ``[-initial_random, initial_random]``, leaving the constant alone; the defaults
    give BipedalWalker-v3 exactly.

    Parameters
    ----------
    gravity, initial_random : float
        See ``PARAMETERS`` for units and ranges.
    render_mode : str or None
        As in BipedalWalker-v3.

    Version history
    ---------------
    v0: first version, on gymnasium 1.x's BipedalWalker-v3.
    """

    def __init__(self, render_mode: str | None = None, gravity: float = -10.0, initial_random: float = 5.0):
        values = check_values(PARAMETERS, {"gravity": gravity, "initial_random": initial_random})
        super().__init__(render_mode=render_mode, hardcore=False)
        self.gravity = values["gravity"]
        self.initial_random = values["initial_random"]
        self.world.gravity = (0, self.gravity)
        # Gymnasium's EzPickle records its own positional arguments; copies and unpickling
        # must call this class with this class's arguments.
        EzPickle.__init__(self, render_mode=render_mode, **values)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict]:
        """Gymnasium 1.4's ``BipedalWalker.reset``, with the push drawn from ``self.initial_random``.

        The random draws happen in the same order as gymnasium's, so with the default
        values the episodes are those of BipedalWalker-v3 for the same seed.
        """
        Env.reset(self, seed=seed)
        self._destroy()
        self.world.gravity = (0, self.gravity)
        self.world.contactListener_bug_workaround = ContactDetector(self)
        self.world.contactListener = self.world.contactListener_bug_workaround
        self.game_over = False
        self.prev_shaping = None
        self.scroll = 0.0
        self.lidar_render = 0

        self._generate_terrain(self.hardcore)
        self._generate_clouds()

        init_x = TERRAIN_STEP * TERRAIN_STARTPAD / 2
        init_y = TERRAIN_HEIGHT + 2 * LEG_H
        self.hull = self.world.CreateDynamicBody(position=(init_x, init_y), fixtures=HULL_FD)
        self.hull.color1 = (127, 51, 229)
        self.hull.color2 = (76, 76, 127)
        # The one change from gymnasium: the bound of the push is this instance's.
        self.hull.ApplyForceToCenter((self.np_random.uniform(-self.initial_random, self.initial_random), 0), True)

        self.legs: list[Box2D.b2Body] = []
        self.joints: list[Box2D.b2RevoluteJoint] = []
        for i in [-1, +1]:
            leg = self.world.CreateDynamicBody(
                position=(init_x, init_y - LEG_H / 2 - LEG_DOWN),
                angle=(i * 0.05),
                fixtures=LEG_FD,
            )
            leg.color1 = (153 - i * 25, 76 - i * 25, 127 - i * 25)
            leg.color2 = (102 - i * 25, 51 - i * 25, 76 - i * 25)
            rjd = revoluteJointDef(
                bodyA=self.hull,
                bodyB=leg,
                localAnchorA=(0, LEG_DOWN),
                localAnchorB=(0, LEG_H / 2),
                enableMotor=True,
                enableLimit=True,
                maxMotorTorque=MOTORS_TORQUE,
                motorSpeed=i,
                lowerAngle=-0.8,
                upperAngle=1.1,
            )
            self.legs.append(leg)
            self.joints.append(self.world.CreateJoint(rjd))

            lower = self.world.CreateDynamicBody(
                position=(init_x, init_y - LEG_H * 3 / 2 - LEG_DOWN),
                angle=(i * 0.05),
                fixtures=LOWER_FD,
            )
            lower.color1 = (153 - i * 25, 76 - i * 25, 127 - i * 25)
            lower.color2 = (102 - i * 25, 51 - i * 25, 76 - i * 25)
            rjd = revoluteJointDef(
                bodyA=leg,
                bodyB=lower,
                localAnchorA=(0, -LEG_H / 2),
                localAnchorB=(0, LEG_H / 2),
                enableMotor=True,
                enableLimit=True,
                maxMotorTorque=MOTORS_TORQUE,
                motorSpeed=1,
                lowerAngle=-1.6,
                upperAngle=-0.1,
            )
            lower.ground_contact = False
            self.legs.append(lower)
            self.joints.append(self.world.CreateJoint(rjd))

        self.drawlist = self.terrain + self.legs + [self.hull]
        self.lidar = [_LidarCallback() for _ in range(10)]
        if self.render_mode == "human":
            self.render()
        return self.step(np.array([0, 0, 0, 0]))[0], {}


FAMILY = EnvFamily(
    name="bipedal_walker",
    gym_id="currigraph/BipedalWalker-v0",
    env_class=ParametrizedBipedalWalker,
    parameters=PARAMETERS,
    summary="walk a two-legged robot over uneven ground to the far end by driving its hips and knees",
    target_reward=0.0,
    n_envs=32,
    max_episode_steps=1600,
    continuous=True,
    # RL Baselines3 Zoo's BipedalWalker-v3 settings (hyperparams/ppo.yml, a2c.yml, sac.yml, td3.yml),
    # with linear schedules taken at their start value, without PPO's and A2C's observation
    # normalisation, and without TD3's action noise (normal, σ = 0.1), which is an object, not a
    # value. The zoo trains TD3 once per episode on one environment; with several environments
    # side by side it trains once per step instead.
    hyperparameters={
        "PPO": {
            "n_steps": 2048,
            "batch_size": 64,
            "gae_lambda": 0.95,
            "gamma": 0.999,
            "n_epochs": 10,
            "ent_coef": 0.0,
            "learning_rate": 3e-4,
            "clip_range": 0.18,
        },
        "A2C": {
            "n_steps": 8,
            "gae_lambda": 0.9,
            "gamma": 0.99,
            "ent_coef": 0.0,
            "vf_coef": 0.4,
            "max_grad_norm": 0.5,
            "normalize_advantage": False,
            "learning_rate": 9.6e-4,
            "use_sde": True,
            "policy_kwargs": {"log_std_init": -2.0, "ortho_init": False},
        },
        "SAC": {
            "learning_rate": 7.3e-4,
            "buffer_size": 300_000,
            "batch_size": 256,
            "ent_coef": "auto",
            "gamma": 0.98,
            "tau": 0.02,
            "train_freq": 64,
            "gradient_steps": 64,
            "learning_starts": 10_000,
            "use_sde": True,
            "policy_kwargs": {"log_std_init": -3.0, "net_arch": [400, 300]},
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
