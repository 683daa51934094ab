"""The registry of parametrized environments.

Importing this package registers every family as a gymnasium id, the way gymnasium
registers its own environments, so ``gym.make("currigraph/Pendulum-v0", g=12.0, m=1.2)``
works outside the tool (``import engine.envs`` first, or use the id
``"engine.envs:currigraph/Pendulum-v0"``).
"""

from __future__ import annotations

import gymnasium as gym

from engine.envs import acrobot, bipedal_walker, breakout, cartpole, lunar_lander, pendulum
from engine.envs.base import EnvFamily, Parameter, check_values
from engine.errors import SpecError

__all__ = ["EnvFamily", "Parameter", "check_values", "families", "get_family"]

_FAMILIES: dict[str, EnvFamily] = {
    f.name: f
    for f in (
        pendulum.FAMILY,
        acrobot.FAMILY,
        acrobot.FAMILY_CONTINUOUS,
        cartpole.FAMILY,
        lunar_lander.FAMILY,
        lunar_lander.FAMILY_CONTINUOUS,
        bipedal_walker.FAMILY,
        breakout.FAMILY,
    )
}


def families() -> list[EnvFamily]:
    """Every registered family, in registry order."""
    return list(_FAMILIES.values())


def get_family(name: str) -> EnvFamily:
    """The family registered as ``name``.

    Raises
    ------
    SpecError
        If no family has that name; the message lists the known ones.
    """
    try:
        return _FAMILIES[name]
    except (KeyError, TypeError) as err:
        known = ", ".join(_FAMILIES)
        raise SpecError([("environment", f"unknown environment {name!r}; known: {known}")]) from err


for _family in _FAMILIES.values():
    if _family.gym_id not in gym.registry:
        gym.register(
            id=_family.gym_id,
            entry_point=_family.env_class,
            max_episode_steps=_family.max_episode_steps,
        )
