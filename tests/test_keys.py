"""Training keys: what names a grid training, and a pinned key that must not drift silently."""

from __future__ import annotations

import copy

import pytest

from engine.spec import ExperimentSpec
from engine.spec.keys import CODE_VERSION, training_key
from tests.conftest import PINNED_TINY_SPEC as TINY_SPEC

COMBINATION = {"g": 10.0, "m": 1.0}


def spec_with(**changes) -> ExperimentSpec:
    """``TINY_SPEC`` with top-level fields replaced (``grid`` merged), parsed."""
    data = copy.deepcopy(TINY_SPEC)
    grid = changes.pop("grid", None)
    data.update(changes)
    if grid is not None:
        data["grid"] = {**data["grid"], **grid}
    return ExperimentSpec.parse(data)


def test_the_key_of_the_tiny_spec_is_pinned():
    """The one place in the suite where a pinned value is right.

    Stores find their grid trainings by this key. A change to how it is computed, made
    without meaning to, silently orphans every training already stored, and a change to
    training that keeps the key would silently reuse stale numbers. So a deliberate change
    to the key (or to the numbers training gives) must bump ``CODE_VERSION`` and update
    the value here; a failure here that nobody meant is a bug.
    """
    assert CODE_VERSION == "1"
    sb3 = ExperimentSpec.parse({**TINY_SPEC, "trainer": "sb3"})
    assert training_key(sb3, COMBINATION, 0) == "2e0872da8d8f61944254527dd195d95a"  # as before trainer existed
    # pendulum without gSDE trains batched by default since the batched trainer (docs/benchmarks.md)
    assert ExperimentSpec.parse(TINY_SPEC).resolved_trainer() == "batched"
    # 2026-12-23: pendulum's vectorised step squares as gymnasium does (batch_env_version 2), so its batched
    # trainings changed in the last bits and have new keys; before, "261e19fafbec4a678aabe912d65e5fd0"
    assert training_key(ExperimentSpec.parse(TINY_SPEC), COMBINATION, 0) == "8bcb1bc00747325bbd23bcbf9b77881e"


def test_a_new_version_of_a_familys_vectorised_step_renames_its_batched_trainings_only():
    from engine.envs import get_family
    from engine.spec import keys

    # acrobot: a batched grid whose runs train with sb3 by default (pendulum's runs are batched by default)
    mixed = {**TINY_SPEC, "environment": "acrobot", "parameters": {"link_mass": [1.0, 1.3]}}
    batched, sb3 = ExperimentSpec.parse(mixed), ExperimentSpec.parse({**mixed, "trainer": "sb3"})
    family = get_family("acrobot")
    combo = {"link_mass": 1.0}

    def grid_and_sb3_run() -> tuple[str, str, str]:
        return (
            training_key(batched, combo, 0),
            training_key(sb3, combo, 0),
            keys.vanilla_key(batched, combo, 0, 2048),  # a batched grid's runs train with sb3
        )

    before = grid_and_sb3_run()
    runs = ExperimentSpec.parse({**mixed, "trainer": "batched"})
    run_before = keys.vanilla_key(runs, combo, 0, 2048), keys.randomized_key(runs, combo, 0, 2048)
    object.__setattr__(family, "batch_env_version", family.batch_env_version + 1)
    try:
        after = grid_and_sb3_run()
        run_after = keys.vanilla_key(runs, combo, 0, 2048), keys.randomized_key(runs, combo, 0, 2048)
    finally:
        object.__setattr__(family, "batch_env_version", family.batch_env_version - 1)
    assert after[0] != before[0], "a batched grid training of another step is another training"
    assert after[1:] == before[1:], "sb3 trainings (and sb3 runs of a batched grid) keep their keys"
    assert all(a != b for a, b in zip(run_after, run_before, strict=True)), "batched runs too"


def test_the_key_is_32_lowercase_hex_digits():
    key = training_key(spec_with(), COMBINATION, 0)
    assert len(key) == 32 and set(key) <= set("0123456789abcdef")


def test_the_key_ignores_the_order_of_names_and_int_versus_float():
    spec = spec_with()
    key = training_key(spec, {"g": 10.0, "m": 1.0}, 0)
    assert training_key(spec, {"m": 1.0, "g": 10.0}, 0) == key
    assert training_key(spec, {"g": 10, "m": 1}, 0) == key
    assert training_key(spec, {"m": 1, "g": 10.0}, 0) == key


def test_the_key_ignores_what_does_not_change_a_grid_training():
    key = training_key(spec_with(), COMBINATION, 0)
    unchanged = [
        spec_with(name="another name"),
        spec_with(seeds=[0, 1, 2]),
        spec_with(evaluation={"episodes": 3, "seed": 7}),
        spec_with(curriculum={"phase_timesteps": 1024}),
        spec_with(parameters={"g": [10.0, 12.0, 14.0], "m": [1.0]}),  # shares combination (10, 1)
    ]
    for spec in unchanged:
        assert training_key(spec, COMBINATION, 0) == key


def test_the_key_changes_with_the_combination():
    spec = spec_with()
    assert training_key(spec, {"g": 14.0, "m": 1.0}, 0) != training_key(spec, COMBINATION, 0)
    assert training_key(spec, {"g": 10.0, "m": 1.4}, 0) != training_key(spec, COMBINATION, 0)


def test_the_key_changes_with_the_seed():
    spec = spec_with()
    assert training_key(spec, COMBINATION, 1) != training_key(spec, COMBINATION, 0)


def test_the_key_changes_with_the_grid_timesteps():
    base = training_key(spec_with(), COMBINATION, 0)
    assert training_key(spec_with(grid={"timesteps": 1024}), COMBINATION, 0) != base


def test_the_key_changes_with_a_hyperparameter():
    base = training_key(spec_with(), COMBINATION, 0)
    hyperparameters = {**TINY_SPEC["hyperparameters"], "n_epochs": 3}
    assert training_key(spec_with(hyperparameters=hyperparameters), COMBINATION, 0) != base


def test_the_key_changes_with_n_envs():
    base = training_key(spec_with(), COMBINATION, 0)
    assert training_key(spec_with(n_envs=2), COMBINATION, 0) != base


def test_the_key_changes_with_the_algorithm_alone():
    # Pendulum's SAC defaults overridden to equal its TD3 defaults, so only the algorithm differs.
    td3 = spec_with(algorithm="TD3", hyperparameters={})
    sac = spec_with(algorithm="SAC", hyperparameters=dict(td3.family.hyperparameters["TD3"]))
    assert sac.resolved_hyperparameters() == td3.resolved_hyperparameters()
    assert training_key(sac, COMBINATION, 0) != training_key(td3, COMBINATION, 0)


def test_the_key_changes_with_the_environment_alone():
    # The two lunar landers share their parameters, PPO defaults and n_envs.
    data = {"name": "lander", "parameters": {"gravity": [-10.0]}, "grid": {"timesteps": 512}}
    discrete = ExperimentSpec.parse({**data, "environment": "lunar_lander"})
    continuous = ExperimentSpec.parse({**data, "environment": "lunar_lander_continuous"})
    assert discrete.resolved_hyperparameters() == continuous.resolved_hyperparameters()
    assert discrete.resolved_n_envs() == continuous.resolved_n_envs()
    combination = {"gravity": -10.0}
    assert training_key(discrete, combination, 0) != training_key(continuous, combination, 0)


@pytest.mark.parametrize("grid", [{"min_timesteps": 256}, {"min_delta": 0.5}, {"last_episodes": 5}])
def test_early_stop_settings_do_not_enter_the_key_without_patience(grid):
    assert training_key(spec_with(grid=grid), COMBINATION, 0) == training_key(spec_with(), COMBINATION, 0)


def test_patience_enters_the_key():
    assert training_key(spec_with(grid={"patience": 3}), COMBINATION, 0) != training_key(spec_with(), COMBINATION, 0)


@pytest.mark.parametrize(
    "grid", [{"patience": 4}, {"min_timesteps": 256}, {"min_delta": 0.5}, {"last_episodes": 5}], ids=str
)
def test_with_patience_each_early_stop_setting_enters_the_key(grid):
    base = training_key(spec_with(grid={"patience": 3}), COMBINATION, 0)
    assert training_key(spec_with(grid={"patience": 3, **grid}), COMBINATION, 0) != base


def test_the_held_out_episodes_name_a_vanilla_run_and_leave_the_spec_hash_at_their_defaults():
    from engine.spec.keys import vanilla_key

    plain = ExperimentSpec.parse(TINY_SPEC)
    at_defaults = ExperimentSpec.parse(
        {**TINY_SPEC, "evaluation": {**TINY_SPEC["evaluation"], "final_episodes": 10, "final_seed": 1_000_000}}
    )
    moved = ExperimentSpec.parse({**TINY_SPEC, "evaluation": {**TINY_SPEC["evaluation"], "final_seed": 2_000_000}})
    assert plain.spec_hash == at_defaults.spec_hash != moved.spec_hash, "stored experiments still resume"
    target = {"g": 14.0, "m": 1.4}
    assert vanilla_key(plain, target, 0, 1024) == vanilla_key(at_defaults, target, 0, 1024)
    assert vanilla_key(plain, target, 0, 1024) != vanilla_key(moved, target, 0, 1024), "scored on other episodes"
    assert training_key(plain, target, 0) == training_key(moved, target, 0), "the grid never sees them"
