"""Bring your own environment: any gymnasium id, with some of its constructor arguments declared as parameters.

A spec's ``environment`` may be a mapping instead of a family name::

    environment:
      gym_id: LunarLander-v3            # anything gym.make accepts, "my_pkg.envs:MyEnv-v0" too (CLI only)
      parameters:
        gravity: {low: -11.99, high: -0.01, default: -10.0, description: "gravity (m/s²)"}
        wind_power: {low: 0.0, high: 20.0, default: 15.0}
        config.lanes_count: {low: 2, high: 6, default: 4, integer: true}   # a key of the config kwarg
      kwargs: {enable_wind: true}       # fixed keyword arguments
      wrappers: [FlattenObservation]    # from WRAPPERS

``declaration`` validates it, and ``family_key`` turns it into the text that names the
family everywhere (jobs, workers, the store): ``gym:`` and its canonical JSON. So a worker
process, or a Ray node, rebuilds the same family from the name alone (``family_from_key``).

Packages publish whole families through the entry-point group ``currigraph.environments``:
each entry point loads a mapping like the one above plus ``name``, ``summary``,
``target_reward``, ``reward_floor`` (optional), ``n_envs`` and ``hyperparameters`` (per algorithm), or an
``EnvFamily``. A declared environment's floor, if any, is the spec's ``reward_floor``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any, Literal

import gymnasium as gym
from pydantic import Field, ValidationError

from engine.envs.base import EnvFamily, Parameter, check_values
from engine.errors import ParameterError, SpecError
from engine.inputs import CUSTOM_PREFIX, FrozenModel, is_finite_number

__all__ = [
    "CUSTOM_PREFIX",
    "ENTRY_POINT_GROUP",
    "PUBLISH_ERRORS",
    "WRAPPERS",
    "CustomEnvironment",
    "CustomFamily",
    "configured_families",
    "declaration",
    "entry_point_families",
    "family_from_key",
    "family_key",
    "published_family",
]

PUBLISH_ERRORS: list[str] = []
"""Why a published family could not be loaded (``python -m engine envs`` prints them); it is left out."""
ENTRY_POINT_GROUP = "currigraph.environments"
WRAPPERS = ("FlattenObservation", "ImgObsWrapper", "FlatObsWrapper", "RGBImgObsWrapper")
"""The observation wrappers a spec may name: gymnasium's ``FlattenObservation`` and minigrid's three."""
MAX_PARAMETERS = 32


class CustomParameter(FrozenModel):
    """One constructor argument (or a key of a dict argument, ``config.x``) declared as a parameter."""

    low: float
    high: float
    default: float
    description: str = Field("", max_length=200)
    integer: bool = False
    """Pass the value as an int (for arguments such as a grid size or a lane count)."""


class CustomEnvironment(FrozenModel):
    """A gymnasium id and the constructor arguments that are its parameters."""

    gym_id: str = Field(min_length=1, max_length=200)
    parameters: dict[str, CustomParameter] = Field(min_length=1, max_length=MAX_PARAMETERS)
    kwargs: dict[str, Any] = Field(default_factory=dict)
    wrappers: list[Literal["FlattenObservation", "ImgObsWrapper", "FlatObsWrapper", "RGBImgObsWrapper"]] = Field(
        default_factory=list, max_length=4
    )
    policy: Literal["MlpPolicy", "CnnPolicy", "MultiInputPolicy"] = "MlpPolicy"
    max_episode_steps: int | None = Field(None, gt=0, le=10**7)
    """The time limit; default the one the id is registered with."""


def declaration(data: object, path: str = "environment") -> CustomEnvironment:
    """Validate a custom environment mapping; raises ``SpecError`` naming ``environment.…`` fields."""
    try:
        env = CustomEnvironment.model_validate(data)
    except ValidationError as err:
        raise SpecError([(".".join([path, *(str(p) for p in e["loc"])]), e["msg"]) for e in err.errors()]) from None
    issues = []
    for name, p in env.parameters.items():
        where = f"{path}.parameters.{name}"
        parts = name.split(".")
        if len(parts) > 2 or not all(part.isidentifier() for part in parts):
            issues.append((where, "a parameter is a keyword argument (gravity) or a key of one (config.lanes_count)"))
        if not p.low <= p.default <= p.high:
            issues.append((where, f"needs low ≤ default ≤ high; got {p.low:g}, {p.default:g}, {p.high:g}"))
        if p.integer and not all(float(x).is_integer() for x in (p.low, p.high, p.default)):
            issues.append((where, "an integer parameter needs whole low, high and default"))
        if parts[0] in env.kwargs and len(parts) == 1:
            issues.append((where, f"{name!r} is also in kwargs; a value is either fixed or a parameter"))
        if len(parts) == 2 and parts[0] in env.kwargs and not isinstance(env.kwargs[parts[0]], Mapping):
            issues.append((where, f"kwargs.{parts[0]} must be a mapping for {name!r} to be a key of it"))
    if issues:
        raise SpecError(issues)
    return env


def family_key(env: CustomEnvironment) -> str:
    """The name a custom environment goes by in jobs and the store: ``gym:`` and its canonical JSON."""
    return CUSTOM_PREFIX + json.dumps(env.model_dump(mode="json"), sort_keys=True, separators=(",", ":"))


@dataclass(frozen=True)
class CustomFamily(EnvFamily):
    """A family made from a gymnasium id: ``make`` routes each parameter to its argument, then wraps."""

    kwargs: Mapping[str, Any] = field(default_factory=dict)
    wrappers: tuple[str, ...] = ()
    integers: frozenset[str] = frozenset()
    label: str = ""

    def make(self, values: Mapping[str, float] | None = None, **extra: Any) -> gym.Env:
        checked = {p.name: p.default for p in self.parameters}
        checked.update(check_values(self.parameters, values or {}))
        kwargs: dict[str, Any] = json.loads(json.dumps(dict(self.kwargs)))  # a deep copy of plain data
        for name, value in checked.items():
            v = int(value) if name in self.integers else value
            head, _, key = name.partition(".")
            if key:
                kwargs.setdefault(head, {})[key] = v
            else:
                kwargs[head] = v
        if self.max_episode_steps:
            extra.setdefault("max_episode_steps", self.max_episode_steps)
        env = gym.make(self.gym_id, **kwargs, **extra)
        for name in self.wrappers:
            env = _wrapper(name)(env)
        return env


def _wrapper(name: str):
    if name == "FlattenObservation":
        return gym.wrappers.FlattenObservation
    try:
        import minigrid.wrappers
    except ImportError as err:
        raise SpecError([("environment.wrappers", f"{name} is minigrid's: pip install minigrid")]) from err
    return getattr(minigrid.wrappers, name)


@lru_cache(maxsize=64)
def family_from_key(key: str) -> CustomFamily:
    """The family a ``gym:…`` name describes, built once per process (a worker rebuilds it from the name).

    Raises
    ------
    SpecError
        If the id is not registered, cannot be built with its defaults, or the name is not one.
    """
    try:
        env = declaration(json.loads(key[len(CUSTOM_PREFIX) :]))
    except (ValueError, TypeError) as err:
        raise SpecError([("environment", f"not a custom environment name: {err}")]) from None
    return _build(env, name=key, summary=f"{env.gym_id} with declared parameters", target_reward=math.nan)


def _build(
    env: CustomEnvironment,
    *,
    name: str,
    summary: str,
    target_reward: float,
    n_envs: int = 1,
    hyperparameters: Mapping[str, Mapping[str, Any]] | None = None,
) -> CustomFamily:
    try:
        module, _, env_id = env.gym_id.rpartition(":")
        if module:  # "my_pkg.envs:MyEnv-v0": gym.make imports my_pkg.envs, which registers MyEnv-v0
            import importlib

            importlib.import_module(module)
        registered = gym.spec(env_id)
    except Exception as err:  # gymnasium raises its own Error subclasses, or ModuleNotFoundError for "pkg:Id"
        raise SpecError(
            [("environment.gym_id", f"{env.gym_id!r} is not a gymnasium id gym.make knows: {err}")]
        ) from None
    parameters = tuple(
        Parameter(n, p.description or f"{n} of {env.gym_id}", p.default, p.low, p.high)
        for n, p in env.parameters.items()
    )
    family = CustomFamily(
        name=name,
        gym_id=env.gym_id,
        env_class=lambda **kw: gym.make(env.gym_id, **kw),
        parameters=parameters,
        summary=summary,
        target_reward=target_reward,
        n_envs=n_envs,
        max_episode_steps=env.max_episode_steps or registered.max_episode_steps or 0,
        continuous=False,
        hyperparameters=dict(hyperparameters or {}),
        policy=env.policy,
        kwargs=dict(env.kwargs),
        wrappers=tuple(env.wrappers),
        integers=frozenset(n for n, p in env.parameters.items() if p.integer),
        label=env.gym_id,
    )
    try:
        probe = family.make()
    except ParameterError:
        raise
    except Exception as err:
        raise SpecError(
            [("environment", f"{env.gym_id} cannot be built with its parameters' defaults: {err}")]
        ) from None
    continuous = isinstance(probe.action_space, gym.spaces.Box)
    probe.close()
    return replace(family, continuous=continuous)


def entry_point_families() -> list[EnvFamily]:
    """The families installed packages publish under ``currigraph.environments``, each checked like a spec."""
    from importlib.metadata import entry_points

    out = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            obj = ep.load()
            if isinstance(obj, EnvFamily):
                out.append(obj)
            elif isinstance(obj, Mapping):
                out.append(published_family(ep.name, obj, f"entry point {ep.name}"))
            else:
                raise SpecError([(f"entry point {ep.name}", "must load an EnvFamily or a mapping")])
        except Exception as err:  # a broken package must not take the built-ins down with it
            PUBLISH_ERRORS.append(f"entry point {ep.name} ({ep.value}): {type(err).__name__}: {err}")
    return out


def configured_families(path: str) -> list[EnvFamily]:
    """The families a server's config file declares (``CURRIGRAPH_ENVIRONMENTS``): name -> declaration.

    This is the dashboard's allow-list of third-party environments: a browser picks one by
    name, and never names a module to import.
    """
    from engine.inputs import decode_text, read_bounded, read_spec_data

    data = read_spec_data(decode_text(read_bounded(path, "environments file"), f"environments file {path!r}"))
    return [published_family(str(name), d, f"{path}: {name}") for name, d in data.items()]


def published_family(name: str, data: object, where: str) -> CustomFamily:
    """A family from a published declaration: a custom environment plus ``summary``, ``target_reward``,
    ``reward_floor``, ``n_envs`` and ``hyperparameters`` (per algorithm)."""
    if not isinstance(data, Mapping):
        raise SpecError([(where, "must be a mapping: gym_id, parameters, and optionally kwargs, wrappers, ...")])
    data = dict(data)
    keys = ("summary", "target_reward", "reward_floor", "n_envs", "hyperparameters")
    meta = {k: data.pop(k) for k in keys if k in data}
    env = declaration(data, where)
    floor = meta.get("reward_floor")
    if floor is not None and not is_finite_number(floor):
        raise SpecError([(f"{where}.reward_floor", f"{floor!r} is not allowed; it must be a finite number")])
    family = _build(
        env,
        name=name,
        summary=str(meta.get("summary", f"{env.gym_id}, published with declared parameters")),
        target_reward=float(meta.get("target_reward", math.nan)),
        n_envs=int(meta.get("n_envs", 1)),
        hyperparameters=meta.get("hyperparameters"),
    )
    return family if floor is None else replace(family, reward_floor=float(floor))
