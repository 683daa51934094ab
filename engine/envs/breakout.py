"""Breakout, the thesis's sixth environment, in numpy: paddle width, paddle speed and ball speed.

No ALE and no pygame: the game state is a few floats and a brick grid, and each frame is
drawn straight into an 84 × 84 uint8 array. An observation is the last 4 frames, so the
ball's velocity is observable, and the family trains with SB3's ``CnnPolicy``.
"""

from __future__ import annotations

from typing import ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from engine.envs.base import EnvFamily, Parameter, check_values

__all__ = ["FAMILY", "ParametrizedBreakout"]

PARAMETERS = (
    Parameter("paddle_width", "width of the paddle (pixels of 84)", 12.0, 4.0, 40.0),
    Parameter("paddle_speed", "how far the paddle moves per step (pixels)", 3.0, 1.0, 8.0),
    Parameter("ball_speed", "how far the ball moves per step (pixels)", 2.0, 0.5, 4.0),
)

SIZE = 84
STACK = 4
ROWS, COLUMNS = 6, 12
BRICK_TOP, BRICK_HEIGHT = 12, 3
BRICK_WIDTH = SIZE / COLUMNS  # 7 pixels
PADDLE_Y, PADDLE_HEIGHT = 78, 2
ROW_REWARDS = (6, 5, 4, 3, 2, 1)  # top row first (thesis §5.2.6)
ROW_SHADES = (200, 180, 160, 140, 120, 100)


class ParametrizedBreakout(gym.Env):
    """A one-ball Breakout with paddle width, paddle speed and ball speed as arguments.

    Observation ``Box(0, 255, (4, 84, 84), uint8)``: the last 4 frames, oldest first (after a
    reset, 4 copies of the first); a frame shows the bricks in shades by row, the paddle and
    the ball in white. Actions ``Discrete(3)``: stay, left, right. A brick gives
    6, 5, 4, 3, 2 or 1 by row, counted from the top (thesis §5.2.6), so clearing all 72
    returns 252. The episode ends when the ball passes the paddle or every brick is gone;
    the family adds a time limit. Where the ball meets the paddle sets its outgoing angle.

    Version history
    ---------------
    v0: first version.
    """

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        render_mode: str | None = None,
        paddle_width: float = 12.0,
        paddle_speed: float = 3.0,
        ball_speed: float = 2.0,
    ):
        values = check_values(
            PARAMETERS, {"paddle_width": paddle_width, "paddle_speed": paddle_speed, "ball_speed": ball_speed}
        )
        self.paddle_width = values["paddle_width"]
        self.paddle_speed = values["paddle_speed"]
        self.ball_speed = values["ball_speed"]
        self.render_mode = render_mode
        self.observation_space = spaces.Box(0, 255, (STACK, SIZE, SIZE), np.uint8)
        self.frames = np.zeros((STACK, SIZE, SIZE), dtype=np.uint8)
        self.action_space = spaces.Discrete(3)
        self.bricks = np.ones((ROWS, COLUMNS), dtype=bool)
        self.paddle = SIZE / 2
        self.ball = np.zeros(2)
        self.velocity = np.zeros(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.bricks[:] = True
        self.paddle = SIZE / 2
        self.ball = np.array([SIZE / 2 + self.np_random.uniform(-10, 10), 50.0])
        angle = self.np_random.uniform(np.pi / 4, 3 * np.pi / 4)  # downwards, at most 45° off vertical
        self.velocity = self.ball_speed * np.array([np.cos(angle), np.sin(angle)])
        self.frames[:] = self._frame()
        return self.frames.copy(), {}

    def step(self, action):
        move = (0.0, -self.paddle_speed, self.paddle_speed)[int(action)]
        half = self.paddle_width / 2
        self.paddle = float(np.clip(self.paddle + move, half, SIZE - half))
        reward = 0.0
        x, y = self.ball + self.velocity
        vx, vy = self.velocity
        if x < 0 or x >= SIZE:  # side walls
            vx, x = -vx, float(np.clip(x, 0, SIZE - 1e-6))
        if y < 0:  # ceiling
            vy, y = -vy, 0.0
        row = int((y - BRICK_TOP) // BRICK_HEIGHT)
        if 0 <= row < ROWS:
            column = int(x // BRICK_WIDTH)
            if self.bricks[row, column]:
                self.bricks[row, column] = False
                reward = float(ROW_REWARDS[row])
                vy = -vy
        if vy > 0 and PADDLE_Y <= y < PADDLE_Y + PADDLE_HEIGHT + self.ball_speed and abs(x - self.paddle) <= half + 1:
            offset = (x - self.paddle) / (half + 1)  # -1 at the left end, +1 at the right
            angle = -np.pi / 2 + offset * np.pi / 3  # straight up in the middle, 60° off at the ends
            vx, vy = self.ball_speed * np.cos(angle), self.ball_speed * np.sin(angle)
            y = PADDLE_Y - 1.0
        self.ball = np.array([x, y])
        self.velocity = np.array([vx, vy])
        terminated = bool(y >= SIZE or not self.bricks.any())
        self.frames[:-1] = self.frames[1:]
        self.frames[-1] = self._frame()
        return self.frames.copy(), reward, terminated, False, {}

    def _frame(self) -> np.ndarray:
        frame = np.zeros((SIZE, SIZE), dtype=np.uint8)
        for r in range(ROWS):
            top = BRICK_TOP + r * BRICK_HEIGHT
            for c in np.flatnonzero(self.bricks[r]):
                left = int(c * BRICK_WIDTH)
                frame[top : top + BRICK_HEIGHT - 1, left : int(left + BRICK_WIDTH) - 1] = ROW_SHADES[r]
        half = self.paddle_width / 2
        frame[PADDLE_Y : PADDLE_Y + PADDLE_HEIGHT, int(self.paddle - half) : int(np.ceil(self.paddle + half))] = 255
        bx, by = int(self.ball[0]), int(self.ball[1])
        if 0 <= by < SIZE:
            frame[by : by + 2, max(bx - 1, 0) : bx + 1] = 255
        return frame

    def render(self):
        if self.render_mode == "rgb_array":
            return np.repeat(self._frame()[:, :, None], 3, axis=2)
        return None


FAMILY = EnvFamily(
    name="breakout",
    gym_id="currigraph/Breakout-v0",
    env_class=ParametrizedBreakout,
    parameters=PARAMETERS,
    summary="break the bricks with a ball kept in play by a paddle, from the last 4 frames",
    target_reward=200.0,
    reward_floor=0.0,  # a brick scores 1 to 6, nothing else scores: an episode that breaks none scores 0
    n_envs=8,
    max_episode_steps=5_000,
    continuous=False,
    policy="CnnPolicy",
    # RL Baselines3 Zoo's Atari PPO settings, with their linear schedules at their start values.
    hyperparameters={
        "PPO": {
            "n_steps": 128,
            "n_epochs": 4,
            "batch_size": 256,
            "learning_rate": 2.5e-4,
            "clip_range": 0.1,
            "vf_coef": 0.5,
            "ent_coef": 0.01,
        },
        "A2C": {"ent_coef": 0.01, "vf_coef": 0.25},
    },
)
