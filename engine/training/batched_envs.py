"""The batched trainer's environments: every agent's environments as one vector env, stepped in a loop.

For any gymnasium environment (Box2D, Atari, a user's own); the classic-control families step as
numpy arrays instead (``engine.envs.vector``). ``engine.training.batched`` trains on either.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np

from engine.envs import get_family
from engine.training.env_guard import guarded_make

__all__ = ["LoopBatchEnv", "make_batch_env"]


class LoopBatchEnv:
    """Every agent's environments as one vector env, stepped one by one (any gymnasium env).

    Resets happen in the same step as the end of an episode, as in SB3's ``DummyVecEnv``;
    the last observation of a finished episode comes back in ``final_obs``.
    """

    def __init__(self, envs: list[gym.Env], make: Callable[[Mapping[str, float]], gym.Env] | None = None) -> None:
        self.envs = envs
        self.make = make
        self.num_envs = len(envs)
        self.playing: dict[int, tuple] = {}  # slot: the combination it plays, once reconfigured
        self.kept: dict[int, dict[tuple, gym.Env]] = {}  # slot: its environment of each combination (``reuse``)
        self.manual: set[int] = set()
        """Slots whose next episode the trainer starts itself (``reconfigure``): a finished episode is not reset."""
        self.single_observation_space = envs[0].observation_space
        self.single_action_space = envs[0].action_space

    def reset(self, seeds: Sequence[int]) -> np.ndarray:
        return np.stack([env.reset(seed=int(s))[0] for env, s in zip(self.envs, seeds, strict=True)])

    def keep(self, indices: Sequence[int]) -> None:
        """Only environments ``indices`` go on, in that order; the others are closed."""
        going_on = set(indices)
        for i, env in enumerate(self.envs):
            if i not in going_on:
                env.close()
                for other in self.kept.get(i, {}).values():
                    other.close()
        self.envs = [self.envs[i] for i in indices]
        self.playing = {new: self.playing[old] for new, old in enumerate(indices) if old in self.playing}
        self.manual = {new for new, old in enumerate(indices) if old in self.manual}
        self.kept = {new: self.kept[old] for new, old in enumerate(indices) if old in self.kept}
        self.num_envs = len(self.envs)

    def reconfigure(
        self,
        indices: Sequence[int],
        combinations: Sequence[Mapping[str, float]],
        seeds: Sequence[int],
        reuse: bool = False,
    ) -> np.ndarray:
        """Environments ``indices`` become ones of ``combinations``, reset with ``seeds``; their observations.

        New ones (a phase switch, as ``PhaseSwitcher`` builds new environments), or with ``reuse``
        the one this slot had for that combination before (domain randomization, as
        ``RandomizedEnv`` keeps one per combination).
        """
        if self.make is None:
            raise ValueError("this batch env was made without a way to make environments")
        out = []
        for i, combination, seed in zip(indices, combinations, seeds, strict=True):
            name = tuple(sorted(combination.items()))
            if reuse:
                kept = self.kept.setdefault(i, {})
                kept.setdefault(self.playing.get(i, ()), self.envs[i])
                self.envs[i] = kept.get(name) or self.make(combination)
                kept[name] = self.envs[i]
            else:
                self.envs[i].close()
                self.envs[i] = self.make(combination)
            self.playing[i] = name
            out.append(self.envs[i].reset(seed=int(seed))[0])
        return np.stack(out)

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        obs, rewards = [], np.empty(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        final = None
        for i, (env, action) in enumerate(zip(self.envs, actions, strict=True)):
            o, r, term, trunc, _ = env.step(action)
            rewards[i], terminated[i], truncated[i] = r, term, trunc
            if term or trunc:
                if final is None:
                    final = np.zeros((self.num_envs, *np.shape(o)), dtype=np.float32)
                final[i] = o
                if i not in self.manual:
                    o, _ = env.reset()
            obs.append(o)
        return np.stack(obs), rewards, terminated, truncated, final

    def close(self) -> None:
        for env in {id(e): e for e in [*self.envs, *(e for k in self.kept.values() for e in k.values())]}.values():
            env.close()


def make_batch_env(environment: str, combinations: Sequence[Mapping[str, float]], n_envs: int) -> LoopBatchEnv:
    """``n_envs`` environments of each combination, agent by agent, as one vector env.

    A family with a vectorised step (``EnvFamily.batch_env``) steps all instances at once.
    """
    family = get_family(environment)
    vectorised = getattr(family, "batch_env", None)
    if vectorised is not None:
        return vectorised([c for c in combinations for _ in range(n_envs)])
    make = guarded_make(environment, family.make)
    return LoopBatchEnv([make(c) for c in combinations for _ in range(n_envs)], make)
