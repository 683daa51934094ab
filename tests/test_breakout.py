"""Breakout end to end with SB3's CnnPolicy: a tiny grid, its evaluations, the curriculum and vanilla runs."""

from __future__ import annotations

import io

import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.policies import ActorCriticCnnPolicy

from engine.errors import SpecError
from engine.spec import ExperimentSpec
from engine.spec.keys import grid_keys
from engine.store import Store
from tests.conftest import run_here, write_spec

TINY_BREAKOUT = {
    "name": "tiny breakout",
    "environment": "breakout",
    "parameters": {"paddle_width": [12.0, 6.0]},
    "n_envs": 1,
    "hyperparameters": {"n_steps": 64, "batch_size": 64, "n_epochs": 1},
    "grid": {"timesteps": 128, "last_episodes": 1},
    "evaluation": {"episodes": 1, "seed": 100},
    "curriculum": {"phase_timesteps": 64},
    "seeds": [0],
}


def test_a_tiny_breakout_experiment_trains_cnn_policies_through_every_stage(tmp_path):
    store = tmp_path / "store"
    run_here("run", str(write_spec(tmp_path, TINY_BREAKOUT)), "--store", str(store), "--workers", "1")
    keys = grid_keys(ExperimentSpec.parse(TINY_BREAKOUT))
    with Store(store) as s:
        exp = s.experiment(1)
        assert exp["status"] == "done", exp.get("error")
        runs = s.runs(1)
        assert {kind for _, kind in runs} == {"curriculum", "vanilla", "vanilla_design_cost", "domain_randomization"}
        assert runs[(0, "vanilla")]["timesteps"] == runs[(0, "curriculum")]["timesteps"]
        assert len(s.trainings(keys.values())) == 2
        model = PPO.load(io.BytesIO(s.read_model(next(iter(keys.values())))), device="cpu")
    assert isinstance(model.policy, ActorCriticCnnPolicy)  # the grid trained CNN policies
    assert model.observation_space.shape == (4, 84, 84)
    assert exp["summary"]["seeds"] == 1


def test_the_batched_trainer_refuses_breakouts_cnn_policy():
    with pytest.raises(SpecError) as err:
        ExperimentSpec.parse({**TINY_BREAKOUT, "trainer": "batched"})
    assert [f for f, _ in err.value.issues] == ["trainer"] and "CnnPolicy" in err.value.issues[0][1]
    assert ExperimentSpec.parse(TINY_BREAKOUT).resolved_trainer() == "sb3"
