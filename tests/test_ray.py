"""The Ray backend on a local ``ray.init(num_cpus=2)``: same numbers as local, and a killed worker's job is retried."""

from __future__ import annotations

import json
import threading
import time

import psutil
import pytest

from engine.executors import RayExecutor
from engine.pipeline import run_experiment
from engine.results import experiment_report
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import TINY_SPEC, run_cli, write_spec


def strip(entry: dict) -> dict:
    """A seed's results without wall-clock figures."""
    out = {}
    for key, value in entry.items():
        out[key] = {k: v for k, v in value.items() if k != "seconds"} if isinstance(value, dict) else value
    return out


def test_ray_gives_exactly_the_numbers_of_the_local_backend(finished_store, tmp_path):
    spec_file = write_spec(tmp_path, TINY_SPEC)
    store = tmp_path / "ray"
    run_cli("run", str(spec_file), "--store", str(store), "--executor", "ray", "--workers", "2")
    on_ray = json.loads(run_cli("show", "1", "--store", str(store), "--json").stdout)
    local = json.loads(run_cli("show", "1", "--store", str(finished_store), "--json").stdout)
    assert on_ray["status"] == "done"
    for a, b in zip(on_ray["seeds"], local["seeds"], strict=True):
        a, b = strip(a), strip(b)
        for field in ("train_rewards", "evaluations", "ordering", "edges", "path", "curriculum", "vanilla"):
            assert json.dumps(a[field], sort_keys=True) == json.dumps(b[field], sort_keys=True), field


def test_a_killed_ray_worker_has_its_job_retried_and_nothing_is_lost_or_doubled(tmp_path):
    spec = ExperimentSpec.parse({**TINY_SPEC, "grid": {"timesteps": 2048, "last_episodes": 2}, "seeds": [0]})
    killed: list[int] = []
    stop = threading.Event()

    def kill_one_busy_worker() -> None:
        while not stop.is_set() and not killed:
            for proc in psutil.process_iter(["pid", "cmdline"]):
                cmdline = " ".join(proc.info["cmdline"] or [])
                if cmdline.startswith("ray::_ray_call"):
                    time.sleep(1.0)  # let it get into the training
                    proc.kill()
                    killed.append(proc.info["pid"])
                    return
            time.sleep(0.1)

    killer = threading.Thread(target=kill_one_busy_worker, daemon=True)
    killer.start()
    executor = RayExecutor(workers=2)
    try:
        with Store(tmp_path / "s") as store:
            experiment_id = store.create_experiment(spec.to_dict(), spec.spec_hash)
            run_experiment(spec, store, experiment_id, executor=executor)
            report = experiment_report(store, experiment_id)
            grid = next(p for p in store.progress(experiment_id) if p["stage"] == "grid")
            n_trainings = store._db.execute("SELECT COUNT(*) FROM trainings").fetchone()[0]
            tasks = store.tasks(experiment_id, "grid")
    finally:
        stop.set()
        executor.close()
    assert killed, "no Ray worker was killed, so the retry was not exercised"
    assert report["status"] == "done"
    assert n_trainings == 4 and len(report["seeds"][0]["train_rewards"]) == 4
    assert (grid["done"], grid["total"]) == (4, 4)
    assert sorted(t["state"] for t in tasks) == ["done"] * 4
    assert report["seeds"][0]["curriculum"]["timesteps"] > 0


def test_unknown_executor_is_refused():
    from engine.executors import make_executor

    with pytest.raises(ValueError, match="executor"):
        make_executor(2, "slurm")
