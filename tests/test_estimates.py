"""What a spec costs before it runs, and what the store already holds of it."""

from __future__ import annotations

import itertools

import pytest

from engine.running.estimates import (
    EVALUATION_SPEEDUP,
    ROUGH_STEPS_PER_SECOND,
    estimate,
    machine_estimate,
    run_rate,
    stored_work,
    unmeasured_trainers,
)
from engine.spec import ExperimentSpec
from engine.spec.keys import training_key
from engine.store import Store, combo_key
from tests.conftest import EPISODES, TINY_SPEC


def test_estimate_counts():
    spec = ExperimentSpec.parse(
        {
            **TINY_SPEC,
            "parameters": {"g": [10.0, 12.0, 14.0], "m": [1.0, 1.4]},
            "evaluation": {"episodes": 2, "scope": "edges"},
        }
    )
    e = estimate(spec, steps_per_second=1000.0, workers=2)
    assert (e.combinations, e.trainings) == (6, 12)
    positions = [range(3), range(2)]  # by brute force: pairs (a, b) with b at least as hard as a in every parameter
    pairs = [(a, b) for a in itertools.product(*positions) for b in itertools.product(*positions)]
    dominance = sum(all(ib >= ia for ia, ib in zip(a, b, strict=True)) for a, b in pairs)
    assert dominance == 18
    assert e.evaluations == dominance * 2, "per seed"
    assert e.steps["grid"] == 12 * 256
    assert e.steps["evaluate"] == 36 * 2 * 200
    assert e.seconds["grid"] == pytest.approx(12 * 256 / 2000.0)
    assert e.seconds["evaluate"] == pytest.approx(36 * 2 * 200 / (2000.0 * EVALUATION_SPEEDUP))


def test_stored_work_and_reuse_take_no_time(tmp_path):
    spec = ExperimentSpec.parse(TINY_SPEC)  # 2 x 2 combinations, 2 seeds
    with Store(tmp_path) as store:
        combos = [{"g": 10.0, "m": 1.0}, {"g": 14.0, "m": 1.0}]
        for c in combos:
            store.put_training(
                training_key(spec, c, 0), environment="pendulum", combination=c, algorithm="PPO", seed=0,
                timesteps=256, curve=[[200, -1000.0]], seconds=2.0, model=b"m",
            )  # fmt: skip
        key = training_key(spec, combos[0], 0)
        n, steps = EPISODES, EPISODES * 200
        store.put_evaluations([(key, combo_key(c), n, 100, -900.0, [-900.0] * n, steps) for c in combos])
        store.put_evaluations([(key, combo_key({"g": 99.0, "m": 1.0}), n, 100, -1.0, [-1.0] * n, steps)])
        assert stored_work(store, spec) == (2, 2), "an evaluation off the grid does not count"
        full, reused = estimate(spec, 1000.0, workers=1), estimate(spec, 1000.0, workers=1, reused=(2, 2))
        assert full.steps["grid"] - reused.steps["grid"] == 2 * 256
        assert full.steps["evaluate"] - reused.steps["evaluate"] == 2 * EPISODES * 200
        assert reused.steps["vanilla"] == full.steps["vanilla"], "vanilla still gets the whole design cost"
        assert (reused.reused_trainings, reused.reused_evaluations) == (2, 2)


def test_run_rate_counts_only_what_this_run_trained(tmp_path):
    spec = ExperimentSpec.parse(TINY_SPEC)
    with Store(tmp_path) as store:
        exp = store.create_experiment(spec.to_dict(), spec.spec_hash)
        assert run_rate(store, spec, exp) is None
        rows = [({"g": 10.0, "m": 1.0}, 512, 2.0, "done"), ({"g": 14.0, "m": 1.0}, 512, 6.0, "done")]
        rows.append(({"g": 10.0, "m": 1.4}, 512, 0.5, "reused"))
        for c, steps, seconds, state in rows:
            store.put_training(
                training_key(spec, c, 0), environment="pendulum", combination=c, algorithm="PPO", seed=0,
                timesteps=steps, curve=[[200, -1000.0]], seconds=seconds, model=b"m",
            )  # fmt: skip
            store.set_tasks(exp, "grid", [(0, combo_key(c))], state)
        rate = run_rate(store, spec, exp)
        assert rate.steps_per_second == pytest.approx(1024 / 8.0) and rate.measured
        assert "2 grid trainings" in rate.source


MIXED_SPEC = {**TINY_SPEC, "environment": "acrobot", "parameters": {"link_mass": [1.0, 1.3]}}
"""A batched grid whose runs train with sb3: acrobot's default, whose TOST pass has not held (pendulum's runs are
batched by default)."""


def store_training(store: Store, spec: ExperimentSpec) -> None:
    """One stored training of ``spec`` on its first combination: 40,000 steps in 1 s."""
    c = {n: float(vs[0]) for n, vs in spec.parameters.items()}
    store.put_training(
        training_key(spec, c, 0),
        environment=spec.environment,
        combination=c,
        algorithm="PPO",
        seed=0,
        timesteps=40_000,
        curve=[[200, -1000.0]],
        seconds=1.0,
        model=b"m",
    )


def test_runs_without_a_stored_run_go_at_the_grids_pace_only_where_one_trainer_trains_both(tmp_path):
    """A batched grid's pace is not an SB3 run's: runs go at the labelled rough default until one is stored."""
    batched = ExperimentSpec.parse(MIXED_SPEC)  # acrobot's default: a batched grid, SB3 runs
    both_sb3 = ExperimentSpec.parse({**MIXED_SPEC, "trainer": "sb3"})
    both_batched = ExperimentSpec.parse(TINY_SPEC)  # pendulum's default: both batched
    assert (batched.resolved_trainer(), batched.resolved_run_trainer()) == ("batched", "sb3")
    assert (both_batched.resolved_trainer(), both_batched.resolved_run_trainer()) == ("batched", "batched")
    with Store(tmp_path) as store:
        empty, _, _ = machine_estimate(store, batched)
        assert empty.rough == ("grid", "evaluate", "curriculum", "vanilla"), "nothing measured: every stage rough"
        store_training(store, batched)  # 40,000 steps/s, a batched grid's pace
        cost, grid, runs = machine_estimate(store, batched)
        assert grid.steps_per_second == pytest.approx(40_000.0)
        assert runs is not None and runs.steps_per_second == ROUGH_STEPS_PER_SECOND and not runs.measured
        assert "no acrobot run is stored yet" in runs.source
        # said once each: the figure, then where it comes from (the rough default's source names its figure)
        assert runs.described().count("2,000") == 1 and runs.described().startswith("a rough default of 2,000")
        assert grid.described().startswith("40,000 env steps/s per process, measured on this machine over 1 ")
        assert cost.rough == ("curriculum", "vanilla"), "the grid's pace is measured, the runs' a default"
        assert cost.seconds["vanilla"] == pytest.approx(cost.steps["vanilla"] / ROUGH_STEPS_PER_SECOND / cost.workers)
        cost, _, runs = machine_estimate(store, both_sb3)
        assert runs is None, "one trainer for the grid and the runs: the runs go at the grid's measured pace"
        assert cost.rough == ()
        assert cost.seconds["vanilla"] == pytest.approx(cost.steps["vanilla"] / 40_000.0 / cost.workers)
        store_training(store, both_batched)
        cost, grid, runs = machine_estimate(store, both_batched)
        assert runs is None and grid.steps_per_second == pytest.approx(40_000.0) and cost.rough == ()


def test_a_timed_probe_prices_what_no_stored_training_measures_and_stored_trainings_replace_it(tmp_path):
    """The estimate goes at a probe's pace (``engine probe``) before anything is stored, labelled as timed,
    and at the stored trainings' once there are some."""
    spec = ExperimentSpec.parse(MIXED_SPEC)  # a batched grid, SB3 runs
    with Store(tmp_path) as store:
        assert unmeasured_trainers(store, spec) == ["batched", "sb3"]
        assert unmeasured_trainers(store, ExperimentSpec.parse(TINY_SPEC)) == ["batched"], "pendulum: both batched"
        store.put_probe("acrobot", "PPO", "batched", 30_000, 2.0)  # 15,000 steps/s
        store.put_probe("acrobot", "PPO", "sb3", 3_000, 3.0)  # 1,000 steps/s
        store.put_probe("acrobot", "PPO", "sb3", 4_000, 2.0)  # the latest wins: 2,000 steps/s
        assert unmeasured_trainers(store, spec) == []
        cost, grid, runs = machine_estimate(store, spec)
        assert (grid.steps_per_second, runs.steps_per_second) == (15_000.0, 2_000.0)
        assert grid.measured and runs.measured and cost.rough == ()
        assert "timed on this machine over 2.0 s of batched acrobot training" in grid.source
        assert cost.seconds["vanilla"] == pytest.approx(cost.steps["vanilla"] / 2_000.0 / cost.workers)
        assert store.probe("acrobot", "PPO", "batched") == (15_000.0, 2.0)
        assert store.probe("cartpole", "PPO", "sb3") is None
        store_training(store, spec)
        _, grid, _ = machine_estimate(store, spec)
        assert grid.steps_per_second == 40_000.0 and "stored" in grid.source
        for steps, seconds in ((0, 1.0), (10, 0.0), (10, float("inf")), (10, float("nan"))):
            with pytest.raises(ValueError, match="a probe needs"):
                store.put_probe("acrobot", "PPO", "sb3", steps, seconds)
        assert store.probe("acrobot", "PPO", "sb3") == (2_000.0, 2.0), "a refused probe changes nothing"
