"""The read model: ``experiment_report`` of a real finished tiny experiment has exactly the typed shape."""

from __future__ import annotations

import itertools
import math

import pytest

from engine.method.comparison import RUN_KINDS
from engine.reports.experiment import ExperimentReport, Run, SeedEntry, SeedFigures, Summary, experiment_report
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import TINY_SPEC


def keys_of(typed: type) -> tuple[set[str], set[str]]:
    """The required and the optional keys of a TypedDict."""
    return set(typed.__required_keys__), set(typed.__optional_keys__)


def has_shape(value: dict, typed: type) -> None:
    required, optional = keys_of(typed)
    assert required <= set(value), f"{typed.__name__} lacks {required - set(value)}"
    assert set(value) <= required | optional, f"{typed.__name__} has unknown keys {set(value) - required - optional}"


def test_a_finished_experiment_has_the_typed_shape(finished_store):
    with Store(finished_store) as store:
        report = experiment_report(store, 1)
    has_shape(report, ExperimentReport)
    assert report["status"] == "done" and [e["seed"] for e in report["seeds"]] == TINY_SPEC["seeds"]
    for entry in report["seeds"]:
        has_shape(entry, SeedEntry)
        assert len(entry["train_rewards"]) == 4, "a 2 × 2 grid"
        for kind in (*RUN_KINDS, "domain_randomization"):
            has_shape(entry[kind], Run)
        assert "phase_starts" in entry["curriculum"] and "phase_starts" not in entry["vanilla"]
    has_shape(report["summary"], Summary)
    for row, entry in zip(report["summary"]["per_seed"], report["seeds"], strict=True):
        has_shape(row, SeedFigures)
        assert row["grid_target"] == entry["grid_target"]
        assert row["curriculum"] == entry["curriculum"]["eval_reward"]
        assert row["vanilla_design_cost"] == entry["vanilla_design_cost"]["eval_reward"]


def test_a_summary_stored_before_todays_rules_is_recomputed_from_its_seeds_on_reading(tmp_path):
    rows = [
        {"seed": s, "curriculum": c, "vanilla": v, "vanilla_design_cost": w, "grid_target": -900.0, "timesteps": 1024,
         "design_cost": 8192, "gain": c - v, "gain_design_cost": c - w, "improvement": None,
         "improvement_design_cost": None}
        for s, (c, v, w) in enumerate([(-300.0, -400.0, -350.0), (-250.0, -380.0, -260.0), (-420.0, -290.0, -300.0)])
    ]  # fmt: skip
    old = {
        "format": 2,
        "target_reward": -200.0,
        "start": {"g": 10.0},
        "target": {"g": 12.0},
        "ordering": {"g": [10.0, 12.0]},
        "ordering_rule": "experiment",
        "seeds": 3,
        "per_seed": rows,
        "vs_vanilla": {"gain": {"value": 33.3, "low": -130.0, "high": 130.0}},  # the percentile bootstrap's [min, max]
    }
    spec = ExperimentSpec.parse({**TINY_SPEC, "parameters": {"g": [10.0, 12.0]}, "seeds": [0, 1, 2]})
    with Store(tmp_path / "s") as store:
        experiment_id = store.create_experiment(spec.to_dict(), spec.spec_hash, status="done")
        store.set_summary(experiment_id, old)
        report = experiment_report(store, experiment_id)
    summary = report["summary"]
    assert summary["held_out"] is False and "parts" not in summary["design_cost"]
    gains = [100.0, 130.0, -130.0]
    sd = math.sqrt(sum((g - 100 / 3) ** 2 for g in gains) / 2)
    half = 4.302653 * sd / math.sqrt(3)  # the printed t table's two-sided 95 % quantile at 2 degrees of freedom
    gain = summary["vs_vanilla"]["gain"]
    assert (gain["low"], gain["high"]) == (
        pytest.approx(100 / 3 - half, abs=1e-3),
        pytest.approx(100 / 3 + half, abs=1e-3),
    )
    flips = [
        abs(sum(sg * g for sg, g in zip(signs, gains, strict=True))) >= 100 - 1e-9
        for signs in itertools.product((1, -1), repeat=3)
    ]
    assert summary["vs_vanilla"]["p_value"] == sum(flips) / 8
    assert summary["vs_vanilla"]["seeds_won"] == 2 and summary["vs_vanilla_design_cost"]["seeds_won"] == 2


def test_an_experiment_trained_before_its_familys_vectorised_step_changed_keeps_its_grid_in_view(finished_store):
    """A new version of a family's vectorised step gives its batched trainings new keys. A store's finished
    experiment still shows the grid it trained (training rewards, evaluations, exports): read from its store,
    as today, under the keys they were stored with; a new training gets the new key."""
    from engine.envs import get_family
    from engine.reports.experiment import seed_rewards
    from engine.running.estimates import stored_work
    from engine.spec.keys import grid_keys

    with Store(finished_store) as store:
        spec = ExperimentSpec.parse(store.experiment(1)["spec"])
        assert spec.resolved_trainer() == "batched"
        before = experiment_report(store, 1), [seed_rewards(store, spec, s) for s in spec.seeds]
        work = stored_work(store, spec)
        stored = grid_keys(spec)
        family = get_family(spec.environment)
        object.__setattr__(family, "batch_env_version", family.batch_env_version + 1)  # as a release would
        try:
            assert not store.training_keys(grid_keys(spec).values()), "what trains now gets a key of its own"
            assert grid_keys(spec, held=store.training_keys) == stored
            after = experiment_report(store, 1), [seed_rewards(store, spec, s) for s in spec.seeds]
            assert after == before and all(rewards and evaluations for rewards, evaluations, _ in after[1])
            assert stored_work(store, spec) == work and work[0] == len(stored)
        finally:
            object.__setattr__(family, "batch_env_version", family.batch_env_version - 1)
