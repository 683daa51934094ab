"""What an experiment is: the spec model and its checks, PPO's settings, and the content keys of trainings.

- ``model``: ``ExperimentSpec`` (validated, frozen), read from YAML or JSON;
- ``sections``: its grid, evaluation and curriculum sections, the algorithms and their settings, the limits;
- ``checks``: what a spec's raw data is checked for beyond its types (ranges, combinations, memory, the trainer);
- ``ppo``: PPO's hyperparameters as stable-baselines3 names them, and what the batched trainer takes;
- ``keys``: the content keys of grid trainings and vanilla runs (what makes two specs share one).

Torch-free. The spec's public names are re-exported here: ``from engine.spec import ExperimentSpec``.
"""

from engine.spec.model import ExperimentSpec
from engine.spec.sections import (
    ALGORITHMS,
    HYPERPARAMETERS,
    MAX_SEED,
    CurriculumSpec,
    EvaluationSpec,
    GridSpec,
)

__all__ = [
    "ALGORITHMS",
    "HYPERPARAMETERS",
    "MAX_SEED",
    "CurriculumSpec",
    "EvaluationSpec",
    "ExperimentSpec",
    "GridSpec",
]
