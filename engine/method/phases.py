"""The phase rules of every curriculum run: when a phase ends, and what each of its environments plays.

Pure functions, called by both trainers (``engine.training.sb3``'s ``PhaseSwitcher`` and the batched
trainer), by a curriculum job, and by the take-home ``Curriculum`` with its callback and
wrapper, so that all of them switch phases by one rule.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = ["PHASE_SEED_STRIDE", "phase_env_combinations", "phase_over"]

PHASE_SEED_STRIDE = 1_000
"""The engine seeds phase i's environments with ``seed + PHASE_SEED_STRIDE * i``."""


def phase_over(
    *,
    used: int,
    run_steps: int,
    last: bool,
    returns: Sequence[float],
    phase_timesteps: int,
    threshold: float | None,
    window: int,
    min_episodes: int,
    total_timesteps: int | None,
) -> bool:
    """Whether a phase ends now: the switching rule of every curriculum run, as a pure function.

    ``used``: the phase's steps so far; ``run_steps``: the run's (a warm start's grid steps
    included); ``returns``: the phase's finished episodes. The target phase with a budget B
    ends once the run has used B. Any other phase ends after ``phase_timesteps``, or once it
    has ``min_episodes`` episodes (at least 1) whose last ``window`` average ``threshold``.
    """
    if last and total_timesteps is not None:
        return run_steps >= total_timesteps
    if used >= phase_timesteps:
        return True
    if threshold is None or len(returns) < max(min_episodes, 1):
        return False
    return float(np.mean(returns[-window:])) >= threshold


def phase_env_combinations(phases: Sequence[Mapping[str, float]], phase: int, n_envs: int, target_envs: int) -> list:
    """The combination each of a phase's ``n_envs`` environments plays.

    In an earlier phase the last ``target_envs`` of them play the target (the last phase's
    combination) and the rest the phase's own; the target phase plays the target in all.
    """
    own = phases[phase]
    mixed = 0 if phase == len(phases) - 1 else target_envs
    return [own] * (n_envs - mixed) + [phases[-1]] * mixed
