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
from engine.envs.custom import configured_families, entry_point_families, family_from_key
from engine.errors import SpecError
from engine.inputs import CUSTOM_PREFIX

__all__ = [
    "EnvFamily",
    "Parameter",
    "check_values",
    "families",
    "get_family",
    "refresh_published",
]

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


_BUILT_IN = tuple(_FAMILIES)
_entry_points_loaded = False


def _load_entry_points() -> None:
    """Add, once per process, the families installed packages publish (entry points ``currigraph.environments``)
    and those the server's ``CURRIGRAPH_ENVIRONMENTS`` file declares."""
    global _entry_points_loaded
    if not _entry_points_loaded:
        _entry_points_loaded = True
        import os

        published = entry_point_families()
        if path := os.environ.get("CURRIGRAPH_ENVIRONMENTS"):
            published += configured_families(path)
        for family in published:
            _FAMILIES.setdefault(family.name, family)


def refresh_published() -> None:
    """Forget the published families, so that the next look reads the entry points and the config file again."""
    global _entry_points_loaded
    for name in [n for n in _FAMILIES if n not in _BUILT_IN]:
        del _FAMILIES[name]
    _entry_points_loaded = False


def families() -> list[EnvFamily]:
    """Every known family: the built-ins, then those installed packages publish, in registry order."""
    _load_entry_points()
    return list(_FAMILIES.values())


def get_family(name: str) -> EnvFamily:
    """The family registered as ``name``, or the custom one a ``gym:…`` name describes (``envs.custom``).

    Raises
    ------
    SpecError
        If no family has that name; the message lists the known ones.
    """
    if isinstance(name, str) and name.startswith(CUSTOM_PREFIX):
        return family_from_key(name)
    if name not in _BUILT_IN:
        _load_entry_points()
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
