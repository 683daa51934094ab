"""The synthetic fixture's data is unmistakable: its own keys, no measured time, a marked name, no built-in win."""

from __future__ import annotations

import numpy as np

from engine.method import planning
from engine.reports.experiment import experiment_report
from engine.running.estimates import measured_rate
from engine.spec import ExperimentSpec
from engine.spec.keys import training_key
from engine.store import Store
from tests.fixtures.synthetic import add_synthetic_experiment, synthetic_spec


def test_synthetic_trainings_have_keys_no_real_spec_has(tmp_path):
    with Store(tmp_path) as store:
        exp = add_synthetic_experiment(store, 2, 2)
        stored = store.experiment(exp)
        assert stored["name"].startswith("[synthetic] ")
        fake = ExperimentSpec.parse(stored["spec"])
        real = ExperimentSpec.parse({**stored["spec"], "name": "my cartpole"})  # the same spec, a user's name
        combos = [planning.as_dict(fake.names, c) for c in planning.combinations(fake.parameters)]
        fake_keys = {training_key(fake, c, s) for c in combos for s in fake.seeds}
        real_keys = {training_key(real, c, s) for c in combos for s in real.seeds}
        assert store.training_keys(fake_keys) == fake_keys
        assert store.training_keys(real_keys) == set(), "a real run of the same spec reuses nothing invented"


def test_synthetic_trainings_do_not_count_as_measured_throughput(tmp_path):
    with Store(tmp_path) as store:
        add_synthetic_experiment(store, 2, 2)
        assert not measured_rate(store, "cartpole", "PPO").measured


def test_no_built_in_win_unless_asked(tmp_path):
    seeds = tuple(range(12))
    with Store(tmp_path) as store:
        fair = experiment_report(store, add_synthetic_experiment(store, 2, 2, seeds=seeds))
        tilted = experiment_report(store, add_synthetic_experiment(store, 2, 2, seeds=seeds, name="x", effect=40.0))
    gain = lambda rep: np.array([r["curriculum"] - r["vanilla"] for r in rep["summary"]["per_seed"]])  # noqa: E731
    # C and V are each drawn with std 5, so C - V has std about 7: 12 seeds put its mean within ±7 almost surely
    assert abs(gain(fair).mean()) < 7.0
    assert abs(gain(tilted).mean() - 40.0) < 7.0


def test_the_name_prefix_is_forced():
    assert synthetic_spec(2, 1, name="mine").name == "[synthetic] mine"
