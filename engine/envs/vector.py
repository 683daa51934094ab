"""Vectorised numpy steps of the classic-control families: every instance stepped at once.

The batched trainer steps hundreds of environments per step; a Python loop over them
costs more than the dynamics. Each class here is one family's dynamics, copied from
gymnasium 1.x's ``step`` and ``reset``, applied to arrays of states and parameters. Each
instance has its own ``np.random.Generator``, made by gymnasium's own ``seeding.np_random``
on a seeded reset, so instance i starts where the gymnasium environment seeded alike
starts, and each step does gymnasium's arithmetic in its order, so instance i goes on as that
environment does, to the bit (``_pow2``). Episodes end and restart in the same step, as in
SB3's ``DummyVecEnv``, and the family's time limit applies. ``tests/test_envs.py`` steps each
against its gymnasium twin.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding

__all__ = ["AcrobotBatch", "AcrobotContinuousBatch", "CartPoleBatch", "PendulumBatch"]


def _pow2(x: np.ndarray) -> np.ndarray:
    """``x ** 2`` as gymnasium's scalar maths computes it, to the bit, on every CPU.

    On a numpy scalar (or a Python float) ``** 2`` is C's ``pow``, which differs from ``x * x`` in
    the last bit for about 1 value in 1,000. On an array, ``**`` and ``np.power`` with a scalar 2
    square instead; with an array of 2s, ``np.power`` runs its own vector loop, which on a CPU with
    AVX-512 is not C's ``pow``: 2,683 of 100,000 values in the last bit on an AMD EPYC here. So each
    element is raised as a numpy scalar of its dtype, as gymnasium's step raises it (``np.float32``:
    ``powf``; ``np.float64``: ``pow``). The arrays here hold one value per environment.
    """
    x = np.asarray(x)
    return np.fromiter((v**2 for v in x.ravel()), dtype=x.dtype, count=x.size).reshape(x.shape)


class _ClassicBatch:
    """Shared bookkeeping: per-instance generators, the time limit, same-step resets."""

    max_episode_steps: int
    observation_space: spaces.Box
    action_space: spaces.Space
    state_size: int

    def __init__(self, combinations: Sequence[Mapping[str, float]], defaults: Mapping[str, float]) -> None:
        self.num_envs = len(combinations)
        self.defaults = dict(defaults)
        self.params = {k: np.array([float(c.get(k, d)) for c in combinations]) for k, d in defaults.items()}
        self.single_observation_space = self.observation_space
        self.single_action_space = self.action_space
        self.rngs: list[np.random.Generator] = [np.random.default_rng() for _ in range(self.num_envs)]
        self.state = np.zeros((self.num_envs, self.state_size))
        self.elapsed = np.zeros(self.num_envs, dtype=np.int64)

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        for i, seed in enumerate(seeds):
            self.rngs[i], _ = seeding.np_random(int(seed))
            self.state[i] = self._initial(self.rngs[i])
        self.elapsed[:] = 0
        return self._obs(self.state)

    def reconfigure(
        self,
        indices: Sequence[int],
        combinations: Sequence[Mapping[str, float]],
        seeds: Sequence[int],
        reuse: bool = False,
    ) -> np.ndarray:
        """Instances ``indices`` play ``combinations`` from now on, reset with ``seeds``; their first observations.

        A curriculum's phase switch, or a domain-randomized episode: as a gymnasium environment of
        the combination starts when reset with that seed (its state is all in the seed, so ``reuse``
        changes nothing). The other instances go on where they are.
        """
        for i, combination in zip(indices, combinations, strict=True):
            for name, default in self.defaults.items():
                self.params[name][i] = float(combination.get(name, default))
        self._derive()
        for i, seed in zip(indices, seeds, strict=True):
            self.rngs[i], _ = seeding.np_random(int(seed))
            self.state[i] = self._initial(self.rngs[i])
            self.elapsed[i] = 0
        return self._obs(self.state[list(indices)])

    def keep(self, indices: Sequence[int]) -> None:
        """Only instances ``indices`` go on, in that order, each where it is."""
        index = np.asarray(list(indices), dtype=np.int64)
        self.params = {k: v[index].copy() for k, v in self.params.items()}
        self.rngs = [self.rngs[i] for i in index]
        self.state = self.state[index].copy()
        self.elapsed = self.elapsed[index].copy()
        self.num_envs = len(index)
        self._derive()

    def _derive(self) -> None:
        """Quantities a family computes once from its parameters (none by default)."""

    def step(self, actions: np.ndarray):
        reward, terminated = self._advance(actions)
        self.elapsed += 1
        truncated = self.elapsed >= self.max_episode_steps
        done = terminated | truncated
        obs = self._obs(self.state)
        final = None
        if done.any():
            final = obs.copy()
            for i in np.flatnonzero(done):
                self.state[i] = self._initial(self.rngs[i])
                self.elapsed[i] = 0
            obs[done] = self._obs(self.state[done])
        return obs, reward, terminated, truncated, final

    def close(self) -> None:
        pass

    def _initial(self, rng: np.random.Generator) -> np.ndarray:
        raise NotImplementedError

    def _obs(self, state: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _advance(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        raise NotImplementedError


class PendulumBatch(_ClassicBatch):
    """``ParametrizedPendulum`` (gymnasium's Pendulum-v1 with g, m and l), vectorised."""

    max_episode_steps = 200
    observation_space = spaces.Box(np.array([-1.0, -1.0, -8.0], np.float32), np.array([1.0, 1.0, 8.0], np.float32))
    action_space = spaces.Box(-2.0, 2.0, (1,), np.float32)
    state_size = 2

    def __init__(self, combinations: Sequence[Mapping[str, float]]) -> None:
        super().__init__(combinations, {"g": 10.0, "m": 1.0, "l": 1.0})

    def _initial(self, rng):
        high = np.array([np.pi, 1.0])
        return rng.uniform(low=-high, high=high)

    def _obs(self, state):
        th, thdot = state[:, 0], state[:, 1]
        return np.stack([np.cos(th), np.sin(th), thdot], axis=1).astype(np.float32)

    def _advance(self, actions):
        g, m, l = self.params["g"], self.params["m"], self.params["l"]  # noqa: E741
        th, thdot = self.state[:, 0], self.state[:, 1]
        u = np.clip(np.asarray(actions, np.float32).reshape(self.num_envs), -2.0, 2.0)
        normalized = ((th + np.pi) % (2 * np.pi)) - np.pi
        costs = _pow2(normalized) + 0.1 * _pow2(thdot) + (np.float32(0.001) * _pow2(u)).astype(np.float64)
        torque = ((3.0 / (m * _pow2(l))).astype(np.float32) * u).astype(np.float64)  # float32, as gymnasium's scalar
        newthdot = np.clip(thdot + (3 * g / (2 * l) * np.sin(th) + torque) * 0.05, -8.0, 8.0)
        self.state = np.stack([th + newthdot * 0.05, newthdot], axis=1)
        return -costs, np.zeros(self.num_envs, dtype=bool)


class CartPoleBatch(_ClassicBatch):
    """``ParametrizedCartPole`` (gymnasium's CartPole-v1 with gravity, masspole, length, force_mag), vectorised."""

    max_episode_steps = 500
    _high = np.array([2.4 * 2, np.finfo(np.float32).max, 12 * 2 * np.pi / 360 * 2, np.finfo(np.float32).max])
    observation_space = spaces.Box(-_high.astype(np.float32), _high.astype(np.float32))
    action_space = spaces.Discrete(2)
    state_size = 4

    def __init__(self, combinations: Sequence[Mapping[str, float]]) -> None:
        super().__init__(combinations, {"gravity": 9.8, "masspole": 0.1, "length": 0.5, "force_mag": 10.0})
        self._derive()

    def _derive(self) -> None:
        self.total_mass = self.params["masspole"] + 1.0
        self.polemass_length = self.params["masspole"] * self.params["length"]

    def _initial(self, rng):
        return rng.uniform(low=-0.05, high=0.05, size=(4,))

    def _obs(self, state):
        return state.astype(np.float32)

    def _advance(self, actions):
        p = self.params
        x, x_dot, theta, theta_dot = self.state.T
        force = np.where(np.asarray(actions).reshape(self.num_envs) == 1, p["force_mag"], -p["force_mag"])
        cos, sin = np.cos(theta), np.sin(theta)
        temp = (force + self.polemass_length * np.square(theta_dot) * sin) / self.total_mass
        thetaacc = (p["gravity"] * sin - cos * temp) / (
            p["length"] * (4.0 / 3.0 - p["masspole"] * np.square(cos) / self.total_mass)
        )
        xacc = temp - self.polemass_length * thetaacc * cos / self.total_mass
        x, x_dot = x + 0.02 * x_dot, x_dot + 0.02 * xacc
        theta, theta_dot = theta + 0.02 * theta_dot, theta_dot + 0.02 * thetaacc
        self.state = np.stack([x, x_dot, theta, theta_dot], axis=1)
        terminated = (x < -2.4) | (x > 2.4) | (theta < -12 * 2 * np.pi / 360) | (theta > 12 * 2 * np.pi / 360)
        return np.ones(self.num_envs), terminated


class AcrobotBatch(_ClassicBatch):
    """``ParametrizedAcrobot`` (gymnasium's Acrobot-v1, "book" dynamics, with torque and link mass), vectorised."""

    max_episode_steps = 500
    _high = np.array([1.0, 1.0, 1.0, 1.0, 4 * np.pi, 9 * np.pi], np.float32)
    observation_space = spaces.Box(-_high, _high)
    action_space = spaces.Discrete(3)
    state_size = 4

    def __init__(self, combinations: Sequence[Mapping[str, float]]) -> None:
        super().__init__(combinations, {"torque_multiplier": 1.0, "link_mass": 1.0})

    def _initial(self, rng):
        return rng.uniform(low=-0.1, high=0.1, size=(4,)).astype(np.float32)

    def _obs(self, state):
        s0, s1 = state[:, 0], state[:, 1]
        return np.stack([np.cos(s0), np.sin(s0), np.cos(s1), np.sin(s1), state[:, 2], state[:, 3]], 1).astype(
            np.float32
        )

    def _dsdt(self, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        m1 = m2 = self.params["link_mass"]
        l1, lc1, lc2, i1, i2, g = 1.0, 0.5, 0.5, 1.0, 1.0, 9.8
        theta1, theta2, dtheta1, dtheta2 = s.T
        d1 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * np.cos(theta2)) + i1 + i2
        d2 = m2 * (lc2**2 + l1 * lc2 * np.cos(theta2)) + i2
        phi2 = m2 * lc2 * g * np.cos(theta1 + theta2 - np.pi / 2.0)
        phi1 = (
            -m2 * l1 * lc2 * _pow2(dtheta2) * np.sin(theta2)
            - 2 * m2 * l1 * lc2 * dtheta2 * dtheta1 * np.sin(theta2)
            + (m1 * lc1 + m2 * l1) * g * np.cos(theta1 - np.pi / 2)
            + phi2
        )
        ddtheta2 = (a + d2 / d1 * phi1 - m2 * l1 * lc2 * _pow2(dtheta1) * np.sin(theta2) - phi2) / (
            m2 * lc2**2 + i2 - _pow2(d2) / d1
        )
        ddtheta1 = -(d2 * ddtheta2 + phi1) / d1
        return np.stack([dtheta1, dtheta2, ddtheta1, ddtheta2], axis=1)

    def _torques(self, actions) -> np.ndarray:
        tau = self.params["torque_multiplier"]
        a = np.asarray(actions).reshape(self.num_envs)
        return np.where(a == 0, -tau, np.where(a == 2, tau, 0.0))

    def _advance(self, actions):
        torque = self._torques(actions)
        y0, dt = self.state.astype(np.float64), 0.2
        k1 = self._dsdt(y0, torque)
        k2 = self._dsdt(y0 + dt / 2.0 * k1, torque)
        k3 = self._dsdt(y0 + dt / 2.0 * k2, torque)
        k4 = self._dsdt(y0 + dt * k3, torque)
        ns = y0 + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        for j in (0, 1):  # gymnasium's wrap into [-π, π]
            while (ns[:, j] > np.pi).any() or (ns[:, j] < -np.pi).any():
                ns[:, j] = np.where(ns[:, j] > np.pi, ns[:, j] - 2 * np.pi, ns[:, j])
                ns[:, j] = np.where(ns[:, j] < -np.pi, ns[:, j] + 2 * np.pi, ns[:, j])
        ns[:, 2] = np.clip(ns[:, 2], -4 * np.pi, 4 * np.pi)
        ns[:, 3] = np.clip(ns[:, 3], -9 * np.pi, 9 * np.pi)
        self.state = ns
        terminated = -np.cos(ns[:, 0]) - np.cos(ns[:, 1] + ns[:, 0]) > 1.0
        return np.where(terminated, 0.0, -1.0), terminated


class AcrobotContinuousBatch(AcrobotBatch):
    """``ParametrizedAcrobotContinuous``: a torque u ∈ [-1, 1] (clipped) times the torque multiplier."""

    action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

    def _torques(self, actions) -> np.ndarray:
        u = np.clip(np.asarray(actions, np.float32).reshape(self.num_envs), -1.0, 1.0).astype(np.float64)
        return u * self.params["torque_multiplier"]
