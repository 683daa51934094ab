"""The Ray backend: same numbers as local (a local Ray, and a real 2-node cluster with a token), and retries."""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import psutil
import pytest

from engine.reports.experiment import experiment_report
from engine.running.executors import RayExecutor
from engine.running.pipeline import run_experiment
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import ROOT, TINY_SPEC, run_here, without_clock, write_spec
from tests.fixtures.server import free_port

pytestmark = pytest.mark.xdist_group("ray")  # one Ray test at a time, even with pytest -n


@pytest.fixture(scope="module")
def local_ray():
    """One local Ray for this module's in-process tests, started as ``RayExecutor`` starts one (its workers'
    niceness, one torch thread each). Each test's own ``RayExecutor`` joins it: its workers, torch loaded,
    serve every test, where a Ray per test started one and loaded torch in its workers each time."""
    owner = RayExecutor(workers=2)
    yield
    owner.close()


def strip(entry: dict) -> dict:
    """A seed's results without wall-clock figures."""
    out = {}
    for key, value in entry.items():
        out[key] = without_clock(value)
    return out


def test_a_killed_ray_worker_has_its_job_retried_and_nothing_is_lost_or_doubled(local_ray, tmp_path):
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


def test_a_ray_tasks_reports_reach_the_head_with_its_index(local_ray):
    """``report`` inside a Ray task arrives through a Ray queue as on_report(index, payload)."""
    from tests.test_executors import reporting

    seen: list[tuple[int, dict]] = []
    executor = RayExecutor(workers=2)
    try:
        results = sorted(executor.run(reporting, [10, 11], on_report=lambda i, p: seen.append((i, p))))
    finally:
        executor.close()
    assert results == [(0, 10), (1, 11)]
    assert {i for i, _ in seen} == {0, 1} and all(p["job"] == [10, 11][i] for i, p in seen)
    assert all(p["pid"] != os.getpid() for _, p in seen), "from the Ray workers"
    for i in (0, 1):  # each job's reports in the order it sent them (a live curve's points must be)
        assert [p["k"] for j, p in seen if j == i] == [0, 1, 2]


def test_a_local_rays_workers_train_at_the_heads_priority_not_nice_15(local_ray):
    """Ray's default nice 15 starved its workers 16-fold on a busy machine (README, cluster section)."""
    executor = RayExecutor(workers=2)
    try:
        niceness = [n for _, n in executor.run(os.nice, [0, 0])]
    finally:
        executor.close()
    assert niceness == [os.nice(0)] * 2


def test_unknown_executor_is_refused():
    from engine.running.executors import make_executor

    with pytest.raises(ValueError, match="executor"):
        make_executor(2, "slurm")


def ray_node(*args: str, temp_dir: str, env: dict) -> subprocess.Popen:
    """``ray start … --block`` in its own process group, so the test stops exactly the processes it started.
    Its output goes to ``start.out`` in ``temp_dir``, where ``wait_started`` reads it."""
    ray_cli = str(Path(sys.executable).parent / "ray")
    head = ["--include-dashboard=false"] if "--head" in args else []
    with open(Path(temp_dir) / "start.out", "wb") as out:
        return subprocess.Popen(
            [
                ray_cli,
                "start",
                *args,
                *head,
                "--node-ip-address=127.0.0.1",
                "--num-cpus=1",
                f"--temp-dir={temp_dir}",
                "--disable-usage-stats",
                "--block",
            ],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )


def stop(*procs: subprocess.Popen | None, grace: float = 2) -> None:
    """SIGTERM every node's process group at once, then SIGKILL what still runs after ``grace`` seconds.

    A ``ray start --block`` node took about 30 s to wind down after SIGTERM, one node after the other, and
    still ran after a 10 s grace, so SIGKILL was what stopped it every time. These nodes keep nothing, so the
    test waits for them together and briefly; no raylet or GCS server of theirs outlives the test."""
    live = [p for p in procs if p is not None]
    for proc in live:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for proc in live:
        try:
            proc.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


def tasks_ran(temp_dir: str) -> int:
    """How many engine tasks the workers of the node with ``temp_dir`` ran (from their own logs)."""
    logs = Path(temp_dir).glob("session_*/logs/worker-*.out")
    return sum(p.read_text(errors="replace").count(":task_name:_ray_call") for p in logs)


def test_a_two_node_cluster_with_a_token_runs_an_experiment_to_the_local_numbers(finished_store, tmp_path):
    port = free_port()
    token = secrets.token_hex(32)
    env = {**os.environ, "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN": token, "PYTHONPATH": str(ROOT)}
    env["RAY_worker_niceness"] = "0"  # as the README's cluster section starts its nodes
    head_dir, node_dir = tempfile.mkdtemp(prefix="rh", dir="/tmp"), tempfile.mkdtemp(prefix="rn", dir="/tmp")
    head = ray_node("--head", f"--port={port}", temp_dir=head_dir, env=env)
    node = None
    try:
        address = f"127.0.0.1:{port}"
        # The second node starts beside the head: it waits for the head's GCS to answer, as a worker node
        # started by a cluster script would.
        node = ray_node(f"--address={address}", temp_dir=node_dir, env=env)
        wait_started(head, head_dir)
        wait_started(node, node_dir)
        spec_file = write_spec(tmp_path, TINY_SPEC)

        def run(store: Path, with_env: dict) -> subprocess.Popen:
            args = ["run", str(spec_file), "--store", str(store), "--executor", "ray", "--address", address]
            return subprocess.Popen(
                [sys.executable, "-m", "engine", *args],
                env=with_env,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
            )

        # Without the token the cluster refuses the run, and the error says what to set. It waits out
        # Ray's connection retries meanwhile, so it runs beside the real run.
        no_token = {k: v for k, v in env.items() if not k.startswith("RAY_AUTH")}
        refused = run(tmp_path / "refused", {**no_token, "HOME": str(tmp_path)})  # no ~/.ray/auth_token either
        store = tmp_path / "cluster"
        ok = run(store, env)
        _, err = ok.communicate(timeout=300)
        assert ok.returncode == 0, err[-3000:]
        _, err = refused.communicate(timeout=300)
        assert refused.returncode == 1 and "could not join the Ray cluster" in err, err[-2000:]
        assert "run with RAY_AUTH_MODE=token and the head's token in RAY_AUTH_TOKEN" in err
        assert tasks_ran(head_dir) > 0 and tasks_ran(node_dir) > 0, "both nodes should have run tasks"
        on_cluster = json.loads(run_here("show", "1", "--store", str(store), "--json").stdout)
        local = json.loads(run_here("show", "1", "--store", str(finished_store), "--json").stdout)
        for a, b in zip(on_cluster["seeds"], local["seeds"], strict=True):
            a, b = strip(a), strip(b)
            for field in ("train_rewards", "evaluations", "path", "curriculum", "vanilla"):
                assert json.dumps(a[field], sort_keys=True) == json.dumps(b[field], sort_keys=True), field
    finally:
        stop(node, head)
        shutil.rmtree(head_dir, ignore_errors=True)
        shutil.rmtree(node_dir, ignore_errors=True)


def wait_started(node: subprocess.Popen, temp_dir: str, timeout: float = 90) -> None:
    """Until the node started by ``ray_node`` says "Ray runtime started.": ``ray start`` says so only once the
    node's raylet is in the GCS's node table, so the cluster then counts it. Polling ``ray status`` instead
    cost 1.7 CPU-s a call, a Python that imports Ray each time, for the 5-10 s the nodes take to start."""
    log = Path(temp_dir) / "start.out"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        said = log.read_text(errors="replace")
        if "Ray runtime started." in said:
            return
        if node.poll() is not None:
            raise AssertionError(f"ray start exited {node.returncode}: {said[-2000:]}")
        time.sleep(0.2)
    raise AssertionError(f"ray start said nothing of a start in {timeout} s: {log.read_text()[-2000:]}")
