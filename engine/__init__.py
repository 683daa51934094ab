"""Currigraph's engine: automatic curriculum design over an environment's parameters.

Where each concern lives, from the bottom layer up (imports only go down; docs/architecture.md):

- ``errors``, ``inputs``: the exceptions, and reading what users hand in, safely;
- ``envs/``: the parametrised environment families;
- ``method/``: the method's maths, pure and torch-free (planning, phase rules, comparison, statistics);
- ``spec/``: what an experiment is (the spec model, PPO's settings, the content keys of trainings);
- ``store/``: where results live (SQLite and model files);
- ``training/``: training and evaluating agents (SB3 and the batched trainer), and the take-home curriculum;
- ``running/``: the pipeline and its stages, executors, an experiment's life, estimates, studies;
- ``reports/``: what results say (one experiment's report, a study's report, TensorBoard files);
- ``cli``: ``python -m engine``.

The public API is small: the planning functions and the improvement, and a designed
curriculum to train along in your own code (``Curriculum``, ``CurriculumCallback`` for
stable-baselines3, ``CurriculumEnv`` for any other loop). Everything that needs torch is
imported on use, so importing ``engine`` does not import torch.
"""

from engine.method.planning import improvement, make_plan

__all__ = ["Curriculum", "CurriculumCallback", "CurriculumEnv", "improvement", "make_plan"]

_LAZY = {
    "Curriculum": "engine.training.curriculum",
    "CurriculumEnv": "engine.training.curriculum",
    "CurriculumCallback": "engine.training.callbacks",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'engine' has no attribute {name!r}")
