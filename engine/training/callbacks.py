"""``CurriculumCallback``: a designed curriculum inside your own stable-baselines3 script.

SB3 has no curriculum of its own; its maintainers point users to a callback that swaps
environments. This is that callback, with the engine's own switching rule: it is the
engine's ``PhaseSwitcher``, fed from an exported ``Curriculum`` instead of a job.
"""

from __future__ import annotations

from collections.abc import Callable

from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.vec_env import VecEnv

from engine.training.curriculum import Curriculum
from engine.training.sb3 import PhaseSwitcher, learn_bound

__all__ = ["CurriculumCallback"]


class CurriculumCallback(PhaseSwitcher):
    """Moves an SB3 model through ``curriculum``'s phases at rollout ends, and stops it after the last.

    ``make_env(phase, parameters)`` returns the VecEnv of one phase (same spaces and
    ``num_envs`` for every phase). Pass ``total_timesteps(model)`` to ``learn``: the run
    stops itself when the curriculum is over, at ``timesteps`` steps. Build the model on
    ``make_env(0, curriculum.phases[0])`` and seed it and each phase's environments as the
    engine does (``curriculum.seed``, ``curriculum.phase_seed(i)``) to get the engine's run
    exactly. With ``curriculum.target_envs`` m > 0 the engine's earlier phases keep their last m
    environments on the target: build each phase's VecEnv from ``curriculum.env_combinations(phase)``,
    one environment per entry, or the run does not mix (the callback still leaves those last m
    environments' episodes out of the phase's threshold).
    """

    def __init__(self, curriculum: Curriculum, make_env: Callable[[int, dict[str, float]], VecEnv]) -> None:
        super().__init__(curriculum, lambda phase: make_env(phase, dict(curriculum.phases[phase])))
        self.curriculum = curriculum

    def total_timesteps(self, model: BaseAlgorithm) -> int:
        """What to pass to ``model.learn``: more than the curriculum can use (the callback ends the run)."""
        return learn_bound(model, self.curriculum)

    @property
    def timesteps(self) -> int:
        """The steps the run used, t (a warm start's ``initial_timesteps`` not included)."""
        return self.finished_at if self.finished_at is not None else self.num_timesteps
