"""The experiment spec: valid specs round-trip; every kind of bad input is named in one error."""

from __future__ import annotations

import inspect

import pytest
from pydantic import ValidationError

from engine.envs import families
from engine.errors import SpecError
from engine.spec import HYPERPARAMETERS, ExperimentSpec
from engine.spec.checks import _hyperparameter_issues

BASE = {"name": "t", "environment": "pendulum", "parameters": {"g": [10.0, 12.0], "m": [1.0, 1.5]}}


def issues_of(data: dict) -> list[tuple[str, str]]:
    with pytest.raises(SpecError) as info:
        ExperimentSpec.parse(data)
    return info.value.issues


def test_valid_spec_round_trips_through_yaml_and_is_frozen():
    spec = ExperimentSpec.parse({**BASE, "target": {"g": 12.0, "m": 1.0}, "seeds": [3, 1]})
    again = ExperimentSpec.from_yaml(spec.to_yaml())
    assert again == spec and again.spec_hash == spec.spec_hash
    assert spec.n_combinations == 4 and spec.names == ("g", "m")
    assert spec.resolved_target_reward() == -200.0 and spec.resolved_n_envs() == 4
    with pytest.raises(ValidationError):
        spec.name = "other"  # type: ignore[misc]


def test_a_reward_floor_is_the_familys_unless_the_spec_names_one_below_t_and_leaves_older_hashes_alone():
    acro = {**BASE, "environment": "acrobot", "parameters": {"torque_multiplier": [1.0, 0.6]}}
    assert ExperimentSpec.parse(acro).resolved_reward_floor() == -500.0  # -1 a step for 500 steps
    assert ExperimentSpec.parse(BASE).resolved_reward_floor() is None  # pendulum's return has no such floor
    named = ExperimentSpec.parse({**BASE, "reward_floor": -1600.0})
    assert named.resolved_reward_floor() == -1600.0
    # unnamed, it is not hashed: a spec stored before the field existed resumes its experiment
    assert ExperimentSpec.parse({**BASE, "reward_floor": None}).spec_hash == ExperimentSpec.parse(BASE).spec_hash
    assert named.spec_hash != ExperimentSpec.parse(BASE).spec_hash
    for bad, said in (
        (-100.0, "reward_floor: -100.0 is not allowed: a floor is the least return an episode can score, so it "
         "must be below the target reward T = -200"),
        (1e308, "must be below the target reward T = -200"),
        (float("inf"), "reward_floor: Input should be a finite number"),
        (True, "reward_floor: Input should be a valid number"),
        ("low", "reward_floor: Input should be a valid number"),
    ):  # fmt: skip
        assert any(said in f"{path}: {why}" for path, why in issues_of({**BASE, "reward_floor": bad})), bad
    # against a target the spec names, too
    assert issues_of({**BASE, "target_reward": -1700.0, "reward_floor": -1600.0})[0][0] == "reward_floor"


def test_hyperparameters_override_the_environment_defaults():
    spec = ExperimentSpec.parse({**BASE, "hyperparameters": {"n_steps": 64}})
    resolved = spec.resolved_hyperparameters()
    assert resolved["n_steps"] == 64 and resolved["gamma"] == 0.9


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"parameters": {"g": [10.0], "zz": [1.0]}}, "parameters.zz", "no such parameter"),
        ({"parameters": {"g": [10.0, 99.0]}}, "parameters.g.1", "[0.5, 30]"),
        ({"parameters": {"g": []}}, "parameters.g", "empty"),
        ({"parameters": {"g": [10.0, 10.0]}}, "parameters.g", "duplicate"),
        ({"parameters": {"g": [float("nan")]}}, "parameters.g.0", "finite"),
        ({"parameters": {"g": ["ten"]}}, "parameters.g.0", "valid number"),
        ({"parameters": {"g bad": [10.0]}}, "parameters.g bad", "identifier"),
        ({"grid": {"timesteps": "many"}}, "grid.timesteps", "valid integer"),
        ({"grid": {"timesteps": 0}}, "grid.timesteps", "greater than 0"),
        ({"colour": "red"}, "colour", "Extra inputs"),
        ({"environment": "doom"}, "environment", "unknown environment"),
        ({"target": {"g": 11.0, "m": 1.0}}, "target.g", "not one of the values"),
        ({"start": {"g": 10.0}}, "start", "exactly the parameters"),
        ({"edges": "random"}, "edges", "dominance"),
        ({"hyperparameters": {"n_stepz": 5}}, "hyperparameters.n_stepz", "allowed"),
        ({"hyperparameters": {"learning_rate": "fast"}}, "hyperparameters.learning_rate", "number"),
        ({"seeds": [1, 1]}, "seeds", "duplicate"),
        ({"seeds": []}, "seeds", "at least 1"),
        ({"evaluation": {"scope": "some"}}, "evaluation.scope", "edges"),
    ],
)
def test_each_kind_of_bad_input_is_named(change, field, words):
    issues = issues_of({**BASE, **change})
    assert any(path == field and words in reason for path, reason in issues), issues


def test_one_error_lists_every_problem():
    data = {**BASE, "parameters": {"g": [10.0, 99.0], "zz": [1.0]}, "bogus": 1, "grid": {"timesteps": -1}}
    with pytest.raises(SpecError) as info:
        ExperimentSpec.parse(data)
    paths = {p for p, _ in info.value.issues}
    assert {"parameters.g.1", "parameters.zz", "bogus", "grid.timesteps"} <= paths
    assert "4 problems" in str(info.value)
    assert "value 99.0 is out of range" in str(info.value)


def test_grid_over_the_limit_states_the_count():
    params = {"g": [float(x) for x in range(1, 30)], "m": [0.1 * i + 0.1 for i in range(40)]}
    issues = issues_of({**BASE, "parameters": params})
    assert ("parameters", "the grid has 1,160 combinations, over the limit of 1,024 (max_combinations)") in issues
    assert ExperimentSpec.parse({**BASE, "parameters": params, "max_combinations": 2000}).n_combinations == 1160


def test_algorithm_must_fit_the_action_space():
    issues = issues_of({**BASE, "environment": "cartpole", "parameters": {"gravity": [9.8]}, "algorithm": "SAC"})
    assert any(p == "algorithm" and "discrete" in r for p, r in issues)
    assert ExperimentSpec.parse({**BASE, "algorithm": "SAC"}).algorithm == "SAC"


def test_yaml_is_read_as_data_only():
    with pytest.raises(SpecError, match="mapping"):
        ExperimentSpec.from_yaml("- just\n- a list\n")
    with pytest.raises(SpecError, match="YAML"):
        ExperimentSpec.from_yaml("name: !!python/object/apply:os.system ['echo hacked']")


@pytest.mark.parametrize("algorithm", sorted(HYPERPARAMETERS))
def test_hyperparameter_table_matches_stable_baselines3(algorithm):
    import stable_baselines3

    accepted = set(inspect.signature(getattr(stable_baselines3, algorithm).__init__).parameters)
    assert set(HYPERPARAMETERS[algorithm]) <= accepted


@pytest.mark.parametrize("family", families(), ids=lambda f: f.name)
def test_every_familys_default_hyperparameters_pass_the_spec_check(family):
    for algorithm, hparams in family.hyperparameters.items():
        assert algorithm in family.algorithms
        assert _hyperparameter_issues(algorithm, hparams) == []


def test_per_seed_ordering_needs_a_named_target_and_no_pooling():
    issues = dict(issues_of({**BASE, "ordering": "per-seed", "seeds": [0, 1]}))
    assert "different target; name target" in issues["ordering"] and "ordering: experiment" in issues["ordering"]
    target_only = {**BASE, "ordering": "per-seed", "target": {"g": 12.0, "m": 1.5}}
    assert ExperimentSpec.parse(target_only).start is None, "each seed starts at its own easiest"
    both = {"start": {"g": 10.0, "m": 1.0}, "target": {"g": 12.0, "m": 1.5}}
    assert ExperimentSpec.parse({**BASE, "ordering": "per-seed", **both}).ordering == "per-seed"
    issues = dict(issues_of({**BASE, "ordering": "per-seed", "mode": "pooled", **both}))
    assert "pooled" in issues["ordering"]
    assert ExperimentSpec.parse(BASE).ordering == "experiment"


@pytest.mark.parametrize(
    ("evaluation", "refused"),
    [
        ({"seed": 100, "episodes": 5, "final_seed": 104}, True),  # 104 is the design's fifth episode
        ({"seed": 100, "episodes": 5, "final_seed": 95, "final_episodes": 6}, True),  # 95-100 meets 100
        ({"seed": 100, "episodes": 5, "final_seed": 105}, False),
        ({"seed": 100, "episodes": 5, "final_seed": 90, "final_episodes": 10}, False),  # 90-99
        ({"seed": 1_000_000}, True),  # the default final seed
    ],
)
def test_the_final_episodes_must_be_held_out_from_the_designs(evaluation, refused):
    data = {**BASE, "evaluation": evaluation}
    if refused:
        (issue,) = [r for p, r in issues_of(data) if p == "evaluation.final_seed"]
        assert "meet the design's evaluation seeds" in issue
    else:
        assert ExperimentSpec.parse(data).evaluation.final_seed == evaluation["final_seed"]


def test_a_yaml_merge_key_still_reads_and_a_repeated_key_does_not():
    from engine.inputs import read_spec_data

    assert read_spec_data("a: 1\n<<: {b: 2}\n") == {"a": 1, "b": 2}
    with pytest.raises(SpecError, match="'a' is given twice"):
        read_spec_data("a: 1\nb: 2\na: 3\n")
