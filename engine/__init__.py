"""Currigraph's engine: automatic curriculum design over an environment's parameters.

The public API is small: the validated spec, the planning functions and the improvement.
Training lives in ``engine.training`` and ``engine.pipeline`` and is imported on use, so
importing ``engine`` does not import torch.
"""

from engine.planning import improvement, make_plan

__all__ = ["improvement", "make_plan"]
