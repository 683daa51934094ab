"""Content keys: a grid training is named by everything that determines its numbers.

Light on purpose (no torch), so the dashboard can find an experiment's trainings.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from engine.inputs import CUSTOM_PREFIX
from engine.method import planning
from engine.spec.model import ExperimentSpec

__all__ = [
    "CODE_VERSION",
    "SYNTHETIC_PREFIX",
    "combination_label",
    "environment_label",
    "grid_keys",
    "identity",
    "randomized_key",
    "training_key",
    "vanilla_key",
]

CODE_VERSION = "1"
"""Part of every training key: bump it when a change to training changes its numbers."""
SYNTHETIC_PREFIX = "[synthetic]"
"""The name prefix of experiments whose numbers are invented (the test fixtures' and benchmarks').

Their trainings get keys of their own, so no real experiment ever reuses an invented training.
"""


def identity(environment: str) -> str:
    """What of an environment's name decides training numbers: a custom one's, without its parameters' ranges and words.

    So a clearer description or a wider range keeps the stored trainings.
    """
    if not environment.startswith(CUSTOM_PREFIX):
        return environment
    data = json.loads(environment[len(CUSTOM_PREFIX) :])
    data["parameters"] = {n: {"integer": p["integer"]} for n, p in sorted(data["parameters"].items())}
    return CUSTOM_PREFIX + json.dumps(data, sort_keys=True, separators=(",", ":"))


def environment_label(environment: object) -> str:
    """How people read an environment's name: a family's name, or a custom one's gymnasium id."""
    if isinstance(environment, str) and environment.startswith(CUSTOM_PREFIX):
        try:
            return f"{json.loads(environment[len(CUSTOM_PREFIX) :])['gym_id']} (custom)"
        except (ValueError, KeyError, TypeError):
            return environment[:60]
    return str(environment)


def combination_label(combination: Mapping[str, float]) -> str:
    """How people read a combination: ``g=10, m=1.4`` (``%g`` of each value, in the spec's order).

    >>> combination_label({"g": 10.0, "m": 1.4})
    'g=10, m=1.4'
    """
    return ", ".join(f"{name}={value:g}" for name, value in combination.items())


def _common(spec: ExperimentSpec, combination: dict[str, float], seed: int, timesteps: int) -> dict[str, Any]:
    payload: dict[str, Any] = {
        "environment": identity(spec.environment),
        "combination": {k: float(v) for k, v in sorted(combination.items())},
        "algorithm": spec.algorithm,
        "hyperparameters": spec.resolved_hyperparameters(),
        "n_envs": spec.resolved_n_envs(),
        "timesteps": timesteps,
        "seed": seed,
        "code": CODE_VERSION,
    }
    if spec.name.startswith(SYNTHETIC_PREFIX):
        payload["namespace"] = "synthetic"
    return payload


def _digest(payload: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:32]


def _batch_env_version(spec: ExperimentSpec, trainer: str) -> int:
    """The version of the vectorised step a ``trainer`` training of ``spec`` steps (1 where it steps none)."""
    family = spec.family
    if trainer != "batched" or getattr(family, "batch_env", None) is None:
        return 1
    return getattr(family, "batch_env_version", 1)


def _name_trainer(payload: dict[str, Any], spec: ExperimentSpec, trainer: str, version: int | None = None) -> None:
    """Name a trainer other than sb3 in ``payload`` (sb3 keys stay as they were before trainers existed), and,
    for the batched trainer, the version of the family's vectorised step where it is not the first
    (``version``: an earlier one, for the key such a training had then)."""
    if trainer == "sb3":
        return
    payload["trainer"] = trainer
    version = version or _batch_env_version(spec, trainer)
    if version != 1:
        payload["batch_env"] = version
    if (spec.resolved_hyperparameters().get("policy_kwargs") or {}).get("ortho_init") is False:
        payload["batched_bias_init"] = 2  # biases drawn as torch's nn.Linear draws them, where they were zeros


def training_key(
    spec: ExperimentSpec, combination: dict[str, float], seed: int, *, batch_env_version: int | None = None
) -> str:
    """The key of the grid training of ``combination`` with ``seed`` under ``spec``.

    Two specs that agree on the environment, algorithm, trainer, resolved hyperparameters,
    ``n_envs``, grid steps and code version share the trainings of their common
    combinations and seeds. An experiment named with ``SYNTHETIC_PREFIX`` shares none.
    (A batched agent trains the same whatever shares its batch: ``tests/test_batched.py``.)
    """
    payload = _common(spec, combination, seed, spec.grid.timesteps)
    _name_trainer(payload, spec, spec.resolved_trainer(), batch_env_version)
    if spec.grid.patience is not None:  # early stop changes the numbers; without it keys stay as they were
        payload["early_stop"] = [
            spec.grid.patience,
            spec.grid.min_timesteps,
            spec.grid.min_delta,
            spec.grid.last_episodes,
        ]
    return _digest(payload)


def vanilla_key(spec: ExperimentSpec, target: dict[str, float], seed: int, timesteps: int) -> str:
    """The key of a vanilla run: a fresh agent trained on ``target`` for ``timesteps``, then evaluated; it names
    the runs' trainer.

    Experiments that differ only in how their curriculum runs (a study's policies, at one
    budget) ask for the same vanilla runs; this key lets them train each once.
    """
    payload = _common(spec, target, seed, timesteps)
    payload["run"] = "vanilla"
    _name_trainer(payload, spec, spec.resolved_run_trainer())
    payload["evaluation"] = [spec.evaluation.final_episodes, spec.evaluation.final_seed]  # the held-out episodes
    return _digest(payload)


def randomized_key(spec: ExperimentSpec, target: dict[str, float], seed: int, timesteps: int) -> str:
    """The key of a domain-randomization run: a vanilla run's, over every combination of the grid.

    Its episodes are drawn from every combination of ``spec.parameters``; it is scored on ``target``.
    """
    payload = _common(spec, target, seed, timesteps)
    payload["run"] = "domain_randomization"
    payload["randomize"] = [
        {k: float(v) for k, v in sorted(planning.as_dict(spec.names, c).items())}
        for c in planning.combinations(spec.parameters)
    ]
    payload["evaluation"] = [spec.evaluation.final_episodes, spec.evaluation.final_seed]
    _name_trainer(payload, spec, spec.resolved_run_trainer())
    return _digest(payload)


def grid_keys(
    spec: ExperimentSpec,
    seeds: Iterable[int] | None = None,
    *,
    held: Callable[[Iterable[str]], set[str]] | None = None,
) -> dict[tuple[int, tuple], str]:
    """The key of every grid training of ``spec`` (or of ``seeds`` only), by (seed, combination tuple).

    With ``held`` (a store's ``training_keys``), the keys of what a store holds: where it holds a
    training under the key it had before the family's vectorised step changed (an experiment that
    finished before), and none under today's, that older key. So what was trained stays in view;
    a new training always gets today's key (``pipeline`` asks without ``held``).
    """
    combos = planning.combinations(spec.parameters)
    seeds = list(spec.seeds if seeds is None else seeds)

    def keys_at(version: int | None) -> dict[tuple[int, tuple], str]:
        return {
            (s, c): training_key(spec, planning.as_dict(spec.names, c), s, batch_env_version=version)
            for s in seeds
            for c in combos
        }

    keys = keys_at(None)
    current = _batch_env_version(spec, spec.resolved_trainer())
    if held is None or current == 1:
        return keys
    older = [keys_at(v) for v in range(current - 1, 0, -1)]  # the latest first
    present = held([k for ks in (keys, *older) for k in ks.values()])
    for k, key in keys.items():
        if key not in present:
            keys[k] = next((ks[k] for ks in older if ks[k] in present), key)
    return keys
