"""Domain randomization: every episode on a combination drawn uniformly from a grid's combinations.

The baseline automatic-curriculum work is judged against (TeachMyAgent's Random teacher,
Syllabus's ``DomainRandomization``): the same budget as a curriculum run, but no order at all.
``RandomizedEnv`` is one environment slot of a vector env. Its draws come from its own
generator, seeded by the first reset's seed (``DummyVecEnv.seed`` gives slot j the run's seed
plus j): at each reset it draws a combination and a reset seed, and resets that
combination's environment with it. One environment is kept per combination drawn, so a
Box2D world is built once per combination, not once per episode.

``Draws`` is the same stream on its own, for the batched trainer, which keeps its
environments itself: slot j of a run seeded s draws what ``RandomizedEnv`` seeded s + j draws.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = ["DRAW_STREAM", "Draws", "RandomizedEnv"]

DRAW_STREAM = 0x0D12
"""Mixed into each slot's generator seed, so its draws are a stream of their own (not the env's)."""


class Draws:
    """The combinations and reset seeds one slot of a domain-randomized run draws, episode after episode."""

    def __init__(self, combinations: Sequence[Mapping[str, float]], seed: int) -> None:
        if not combinations:
            raise ValueError("domain randomization needs at least one combination")
        self.combinations = [dict(c) for c in combinations]
        self.rng = np.random.default_rng([int(seed), DRAW_STREAM])

    def next(self) -> tuple[int, int]:
        """The next episode's combination (its index) and reset seed."""
        index = int(self.rng.integers(len(self.combinations)))
        return index, int(self.rng.integers(2**31 - 1))


class RandomizedEnv(gym.Env):
    """An environment slot whose every episode plays a combination drawn uniformly (``Draws``).

    ``make(combination)`` builds one of the family's environments; the spaces are the
    family's, which do not depend on the parameter values.
    """

    def __init__(self, make: Callable[[Mapping[str, float]], gym.Env], combinations: Sequence[Mapping[str, float]]):
        self.make = make
        self.combinations = [dict(c) for c in combinations]
        first = make(self.combinations[0])
        self.observation_space, self.action_space = first.observation_space, first.action_space
        self.metadata = getattr(first, "metadata", {})
        self.envs: dict[int, gym.Env] = {0: first}
        self.draws: Draws | None = None
        self.current: gym.Env = first
        self.combination: dict[str, float] = self.combinations[0]

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None):
        if seed is not None or self.draws is None:
            self.draws = Draws(self.combinations, 0 if seed is None else seed)
        index, reset_seed = self.draws.next()
        if index not in self.envs:
            self.envs[index] = self.make(self.combinations[index])
        self.current, self.combination = self.envs[index], self.combinations[index]
        obs, info = self.current.reset(seed=reset_seed, options=options)
        return obs, {**info, "combination": dict(self.combination)}

    def step(self, action):
        return self.current.step(action)

    def render(self):
        return self.current.render()

    def close(self) -> None:
        for env in self.envs.values():
            env.close()
