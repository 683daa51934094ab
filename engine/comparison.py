"""The comparison on the target: each seed's row from its three runs, and the experiment's summary.

Pure functions of evaluation rewards (the statistics themselves are ``engine.stats``'s), so
the compare stage, the synthetic fixture and the tests compute one thing one way.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from engine import planning

__all__ = ["RUN_KINDS", "SUMMARY_FORMAT", "compare_seed", "summarize"]

RUN_KINDS = ("curriculum", "vanilla", "vanilla_design_cost")
"""The three training runs of the comparison: the curriculum run, vanilla for its t, vanilla for t + design cost."""


def compare_seed(
    seed: int, runs: Mapping[str, Mapping], grid_target: float, target_reward: float, design_cost: int
) -> dict:
    """One seed's row of the comparison: its three runs' rewards on the target, gains and improvements.

    ``runs`` maps ``RUN_KINDS`` to the stored runs; ``grid_target`` is the grid model's
    reward on the target. An undefined improvement (vanilla reached T) is None.

    >>> runs = {"curriculum": {"eval_reward": -300.0, "timesteps": 1024},
    ...         "vanilla": {"eval_reward": -400.0}, "vanilla_design_cost": {"eval_reward": -150.0}}
    >>> row = compare_seed(0, runs, grid_target=-350.0, target_reward=-200.0, design_cost=8192)
    >>> row["improvement"], row["improvement_design_cost"], row["gain"]
    (0.5, None, 100.0)
    """
    cur, van, full = (runs[kind]["eval_reward"] for kind in RUN_KINDS)
    return {
        "seed": seed,
        "curriculum": cur,
        "vanilla": van,
        "vanilla_design_cost": full,
        "grid_target": grid_target,
        "timesteps": runs["curriculum"]["timesteps"],
        "design_cost": design_cost,
        "gain": cur - van,
        "gain_design_cost": cur - full,
        "improvement": _defined(planning.improvement(target_reward, van, cur)),
        "improvement_design_cost": _defined(planning.improvement(target_reward, full, cur)),
    }


SUMMARY_FORMAT = 2
"""Summaries of this format hold the bootstrap comparisons; older ones only means and stds of per-seed figures."""


def summarize(per_seed: list[dict], target_reward: float, *, seed: int, plan: Mapping[str, Any]) -> dict:
    """The experiment's summary: every seed's row and, against each vanilla run, the paired comparison.

    ``seed`` seeds the bootstrap; ``plan`` holds the experiment's start, target and ordering.
    """
    from engine.stats import compare

    cur = [r["curriculum"] for r in per_seed]
    return {
        "format": SUMMARY_FORMAT,
        "target_reward": target_reward,
        **plan,
        "seeds": len(per_seed),
        "per_seed": per_seed,
        "vs_vanilla": compare(target_reward, cur, [r["vanilla"] for r in per_seed], seed),
        "vs_vanilla_design_cost": compare(target_reward, cur, [r["vanilla_design_cost"] for r in per_seed], seed),
        "timesteps": {"mean": float(np.mean([r["timesteps"] for r in per_seed]))},
        "design_cost": {"mean": float(np.mean([r["design_cost"] for r in per_seed]))},
    }


def _defined(x: float) -> float | None:
    return None if math.isnan(x) else x
