"""The read model: ``experiment_report`` of a real finished tiny experiment has exactly the typed shape."""

from __future__ import annotations

import typing

from engine.comparison import RUN_KINDS
from engine.results import ExperimentReport, Run, SeedEntry, SeedFigures, Summary, experiment_report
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
        for kind in RUN_KINDS:
            has_shape(entry[kind], Run)
        assert "phase_starts" in entry["curriculum"] and "phase_starts" not in entry["vanilla"]
    has_shape(report["summary"], Summary)
    for row, entry in zip(report["summary"]["per_seed"], report["seeds"], strict=True):
        has_shape(row, SeedFigures)
        assert row["grid_target"] == entry["grid_target"]
        assert row["curriculum"] == entry["curriculum"]["eval_reward"]
        assert row["vanilla_design_cost"] == entry["vanilla_design_cost"]["eval_reward"]


def test_every_typed_field_has_a_type():
    for typed in (ExperimentReport, SeedEntry, Run, SeedFigures, Summary):
        assert typing.get_type_hints(typed), typed.__name__
