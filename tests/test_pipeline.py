"""The pipeline's pure parts: training reward, the per-seed comparison, the summary, and which pairs a stage
evaluates. The stages themselves run end to end in tests/test_cli.py on real tiny trainings."""

from __future__ import annotations

import math

import pytest

from engine.errors import CurrigraphError
from engine.pipeline import RUN_KINDS, STAGES, compare_seed, summarize, training_reward


def test_stage_and_run_names():
    assert STAGES == ("grid", "evaluate", "plan", "curriculum", "vanilla", "compare")
    assert RUN_KINDS == ("curriculum", "vanilla", "vanilla_design_cost")


def test_training_reward_is_the_mean_of_the_last_episodes():
    curve = [[100, -900.0], [200, -700.0], [300, -400.0], [400, -200.0]]
    assert training_reward(curve, 2) == -300.0  # (-400 - 200) / 2, by hand
    assert training_reward(curve, 10) == -550.0  # fewer episodes than asked: all of them
    with pytest.raises(CurrigraphError, match=r"raise grid\.timesteps"):
        training_reward([], 2, "g=10")


def runs(cur: float, van: float, full: float, t: int = 1024) -> dict:
    return {
        "curriculum": {"eval_reward": cur, "timesteps": t},
        "vanilla": {"eval_reward": van},
        "vanilla_design_cost": {"eval_reward": full},
    }


def test_compare_seed_by_hand():
    # T = -200; vanilla at -600 is 400 away, the curriculum at -300 is 100 away: 3/4 of the gap closed
    row = compare_seed(3, runs(-300.0, -600.0, -400.0), grid_target=-350.0, target_reward=-200.0)
    assert row == {
        "seed": 3,
        "curriculum": -300.0,
        "vanilla": -600.0,
        "vanilla_design_cost": -400.0,
        "grid_target": -350.0,
        "timesteps": 1024,
        "improvement": 0.75,
        "improvement_design_cost": 0.5,  # (200 - 100) / 200
    }


def test_compare_seed_where_vanilla_is_at_the_target_is_undefined():
    row = compare_seed(0, runs(-300.0, -200.0, -250.0), grid_target=-350.0, target_reward=-200.0)
    assert math.isnan(row["improvement"])


def test_summarize_by_hand_and_skips_undefined_improvements():
    rows = [
        compare_seed(0, runs(-300.0, -600.0, -400.0), -350.0, -200.0),  # I = 0.75
        compare_seed(1, runs(-250.0, -300.0, -300.0, t=2048), -320.0, -200.0),  # I = 0.5
        compare_seed(2, runs(-300.0, -200.0, -200.0), -330.0, -200.0),  # I undefined
    ]
    summary = summarize(rows, -200.0, {0: 4096, 1: 4096, 2: 2048})
    assert summary["per_seed"] == rows
    assert summary["curriculum"] == pytest.approx(
        {"mean": -850 / 3, "std": math.sqrt(((50 / 3) ** 2 * 2 + (100 / 3) ** 2) / 3)}
    )
    assert summary["improvement"] == pytest.approx({"mean": 0.625, "std": 0.125})
    assert summary["timesteps"]["mean"] == pytest.approx(4096 / 3)
    assert summary["design_cost"] == {"mean": pytest.approx(10240 / 3)}
    assert summary["target_reward"] == -200.0
