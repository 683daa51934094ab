"""Currigraph's engine: automatic curriculum design over an environment's parameters.

The public API is small: the planning functions and the improvement, and a designed
curriculum to train along in your own code (``Curriculum``, ``CurriculumCallback`` for
stable-baselines3, ``CurriculumEnv`` for any other loop). Training lives in
``engine.training`` and ``engine.pipeline``; everything that needs torch is imported on
use, so importing ``engine`` does not import torch.
"""

from engine.planning import improvement, make_plan

__all__ = ["Curriculum", "CurriculumCallback", "CurriculumEnv", "improvement", "make_plan"]

_LAZY = {
    "Curriculum": "engine.curriculum",
    "CurriculumEnv": "engine.curriculum",
    "CurriculumCallback": "engine.callbacks",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'engine' has no attribute {name!r}")
