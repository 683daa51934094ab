"""Content keys: a grid training is named by everything that determines its numbers.

Light on purpose (no torch), so the dashboard can find an experiment's trainings.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Iterable
from typing import Any

from engine import planning
from engine.spec import ExperimentSpec

__all__ = ["CODE_VERSION", "MAX_BATCH", "SYNTHETIC_PREFIX", "batch_groups", "grid_keys", "split", "training_key"]

CODE_VERSION = "1"
"""Part of every training key: bump it when a change to training changes its numbers."""
SYNTHETIC_PREFIX = "[synthetic]"
"""The name prefix of experiments whose numbers are invented (the test fixtures' and benchmarks').

Their trainings get keys of their own, so no real experiment ever reuses an invented training.
"""


MAX_BATCH = 128
"""The most grid trainings in one batch of the batched trainer (its memory grows with the batch)."""


def split(items: list, most: int) -> list[list]:
    """``items`` in order, in the fewest contiguous groups of near-equal size with none over ``most``."""
    if not items:
        return []
    n = math.ceil(len(items) / most)
    size, extra = divmod(len(items), n)
    out, at = [], 0
    for k in range(n):
        step = size + (k < extra)
        out.append(items[at : at + step])
        at += step
    return out


def batch_groups(spec: ExperimentSpec) -> list[list[tuple]]:
    """The batched trainer's batches of one seed's grid: the spec's combinations, in order, ``MAX_BATCH`` at most.

    Fixed by the spec alone (never by the worker count, nor by what a store holds), because
    an agent's numbers depend on its batch-mates at the level of float rounding: the order
    of a reduction in a batched kernel changes with the batch, and training amplifies it.
    """
    return split(planning.combinations(spec.parameters), MAX_BATCH)


def training_key(
    spec: ExperimentSpec, combination: dict[str, float], seed: int, groups: list[list[tuple]] | None = None
) -> str:
    """The key of the grid training of ``combination`` with ``seed`` under ``spec``.

    Two specs that agree on the environment, algorithm, trainer (and, batched, the batch),
    resolved hyperparameters, ``n_envs``, grid steps and code version share the trainings
    of their common combinations and seeds. An experiment named with ``SYNTHETIC_PREFIX``
    shares none. ``groups`` is ``batch_groups(spec)``, when the caller has it at hand.
    """
    payload: dict[str, Any] = {
        "environment": spec.environment,
        "combination": {k: float(v) for k, v in sorted(combination.items())},
        "algorithm": spec.algorithm,
        "hyperparameters": spec.resolved_hyperparameters(),
        "n_envs": spec.resolved_n_envs(),
        "timesteps": spec.grid.timesteps,
        "seed": seed,
        "code": CODE_VERSION,
    }
    if spec.name.startswith(SYNTHETIC_PREFIX):
        payload["namespace"] = "synthetic"
    if spec.resolved_trainer() != "sb3":  # another trainer, other numbers; sb3 keys stay as they were
        payload["trainer"] = spec.resolved_trainer()
        mine = tuple(combination[n] for n in spec.names)
        payload["batch"] = next([list(c) for c in g] for g in groups or batch_groups(spec) if mine in g)
    if spec.grid.patience is not None:  # early stop changes the numbers; without it keys stay as they were
        payload["early_stop"] = [
            spec.grid.patience,
            spec.grid.min_timesteps,
            spec.grid.min_delta,
            spec.grid.last_episodes,
        ]
    return hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()[:32]


def grid_keys(spec: ExperimentSpec, seeds: Iterable[int] | None = None) -> dict[tuple[int, tuple], str]:
    """The key of every grid training of ``spec`` (or of ``seeds`` only), by (seed, combination tuple)."""
    combos = planning.combinations(spec.parameters)
    groups = batch_groups(spec) if spec.resolved_trainer() == "batched" else None
    return {
        (s, c): training_key(spec, planning.as_dict(spec.names, c), s, groups)
        for s in (spec.seeds if seeds is None else seeds)
        for c in combos
    }
