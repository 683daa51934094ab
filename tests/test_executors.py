"""The executors, on small pure jobs: what comes back, how many run at once, stopping, errors.

The job functions are top-level so that the spawned pool processes can import them.
"""

from __future__ import annotations

import itertools
import json
import os
import time
from pathlib import Path

import pytest

from engine.running.executors import Cancelled, LocalExecutor, SerialExecutor, make_executor
from engine.running.launcher import process_alive

# --- jobs -------------------------------------------------------------------------------


def square(x: int) -> int:
    return x * x


def fail_on_three(x: int) -> int:
    if x == 3:
        raise ValueError(f"job {x} is bad")
    return x


def record(job: tuple[str, int, float]) -> int:
    """Sleep ``seconds``, writing this run's pid and start and end times to ``folder``."""
    folder, i, seconds = job
    start = time.time()
    time.sleep(seconds)
    entry = {"i": i, "pid": os.getpid(), "start": start, "end": time.time()}
    (Path(folder) / f"run-{i}-{os.getpid()}-{time.monotonic_ns()}.json").write_text(json.dumps(entry))
    return i


def wait_for_marker(job: tuple[str, int, str]) -> int:
    """Touch ``done-<i>``, after waiting (up to 60 s) for the file ``after`` in ``folder`` if one is named."""
    folder, i, after = job
    if after:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (Path(folder) / after).exists():
            time.sleep(0.02)
        time.sleep(0.5)  # let the other job's result reach the parent first
    (Path(folder) / f"done-{i}").touch()
    return i


def meet(job: tuple[str, int]) -> int:
    """Wait (up to 60 s) until the other job of the pair has started too; how many had started."""
    folder, i = job
    (Path(folder) / f"start-{i}").touch()
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and len(list(Path(folder).glob("start-*"))) < 2:
        time.sleep(0.02)
    return len(list(Path(folder).glob("start-*")))


def pid_then_sleep(job: tuple[str, int, float]) -> int:
    """Write this process's pid, sleep, then mark the job finished."""
    folder, i, seconds = job
    (Path(folder) / f"pid-{i}").write_text(str(os.getpid()))
    time.sleep(seconds)
    (Path(folder) / f"finished-{i}").touch()
    return i


def reporting(x: int) -> int:
    """Reports three times while it runs (as a training reports its steps), then returns."""
    from engine.training.reporting import report

    for k in range(3):
        report({"job": x, "k": k, "pid": os.getpid()})
        time.sleep(0.3)
    return x


def runs(folder: Path) -> list[dict]:
    return [json.loads(p.read_text()) for p in folder.glob("run-*.json")]


def most_at_once(intervals: list[tuple[float, float]]) -> int:
    """The largest number of intervals that overlap at one instant (a sweep over the ends)."""
    events = sorted([(s, 1) for s, _ in intervals] + [(e, -1) for _, e in intervals], key=lambda t: (t[0], t[1]))
    best = now = 0
    for _, step in events:
        now += step
        best = max(best, now)
    return best


def test_most_at_once():
    assert most_at_once([]) == 0
    assert most_at_once([(0, 1), (1, 2), (2, 3)]) == 1  # touching ends do not overlap
    assert most_at_once([(0, 3), (1, 2), (1.5, 4), (3.5, 5)]) == 3


# --- executors --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def pool():
    """One two-process pool for the tests that leave it usable."""
    executor = LocalExecutor(2)
    yield executor
    executor.close()


@pytest.fixture(params=["serial", "pool"])
def executor(request, pool):
    return SerialExecutor() if request.param == "serial" else pool


def test_make_executor_picks_by_worker_count():
    assert isinstance(make_executor(1), SerialExecutor)
    two = make_executor(2)
    try:
        assert isinstance(two, LocalExecutor) and two.workers == 2
    finally:
        two.close()


@pytest.mark.parametrize(
    ("workers", "kind", "message"),
    [(0, "local", "--workers: 0 is not allowed"), (-2, "local", "at least 1"), (2, "slurm", "'slurm' is not allowed")],
)
def test_make_executor_refuses_bad_settings(workers, kind, message):
    with pytest.raises(ValueError, match=message):
        make_executor(workers, kind)


def test_results_come_back_with_the_index_of_their_job(executor):
    jobs = [7, 0, 3, 12, 5]
    results = list(executor.run(square, jobs))
    assert sorted(i for i, _ in results) == [0, 1, 2, 3, 4]
    assert dict(results) == {0: 49, 1: 0, 2: 9, 3: 144, 4: 25}


def test_no_jobs_give_no_results(executor):
    assert list(executor.run(square, [])) == []


def test_the_pool_yields_results_as_they_finish_not_in_job_order(pool, tmp_path):
    jobs = [(str(tmp_path), 0, "done-1"), (str(tmp_path), 1, "")]  # job 0 ends after job 1
    assert [i for i, _ in pool.run(wait_for_marker, jobs)] == [1, 0]


def test_every_job_runs_exactly_once_and_on_start_sees_each_index_once(executor, tmp_path):
    started: list[int] = []
    jobs = [(str(tmp_path), i, 0.05) for i in range(7)]
    results = list(executor.run(record, jobs, on_start=started.append))
    assert sorted(started) == list(range(7))
    assert sorted(r["i"] for r in runs(tmp_path)) == list(range(7))
    assert dict(results) == {i: i for i in range(7)}


def test_on_start_comes_before_the_job_result(executor):
    events: list[tuple[str, int]] = []
    for i, _ in executor.run(square, range(5), on_start=lambda i: events.append(("start", i))):
        events.append(("result", i))
    for i in range(5):
        assert events.index(("start", i)) < events.index(("result", i))


def test_jobs_are_made_lazily_at_most_workers_ahead_of_the_results(executor):
    made: list[int] = []

    def jobs():
        for i in range(8):
            made.append(i)
            yield i

    received = 0
    for _ in executor.run(square, jobs()):
        received += 1
        assert len(made) - received <= executor.workers, "more jobs in flight than workers"
    assert received == 8


def test_at_most_workers_jobs_run_at_once(executor, tmp_path):
    jobs = [(str(tmp_path), i, 0.2) for i in range(6)]
    list(executor.run(record, jobs))
    spans = [(r["start"], r["end"]) for r in runs(tmp_path)]
    assert len(spans) == 6
    assert most_at_once(spans) <= executor.workers


def test_the_serial_executor_runs_jobs_in_this_process_one_after_the_other(tmp_path):
    jobs = [(str(tmp_path), i, 0.05) for i in range(4)]
    assert [i for i, _ in SerialExecutor().run(record, jobs)] == [0, 1, 2, 3]
    entries = sorted(runs(tmp_path), key=lambda r: r["i"])
    assert {r["pid"] for r in entries} == {os.getpid()}
    assert all(a["end"] <= b["start"] for a, b in itertools.pairwise(entries))


def test_the_pool_runs_two_jobs_at_the_same_time_in_other_processes(pool, tmp_path):
    results = dict(pool.run(meet, [(str(tmp_path), 0), (str(tmp_path), 1)]))
    assert results == {0: 2, 1: 2}, "each job saw the other one started while it ran"


def test_an_exception_in_a_job_propagates(executor):
    with pytest.raises(ValueError, match="job 3 is bad"):
        list(executor.run(fail_on_three, range(6)))


def test_an_exception_in_a_pool_job_carries_the_job_traceback():
    executor = LocalExecutor(2)
    try:
        with pytest.raises(ValueError, match="job 3 is bad") as err:
            list(executor.run(fail_on_three, [3]))
        assert "fail_on_three" in str(err.value.__cause__), "the worker's traceback names the job's function"
    finally:
        executor.close()


def test_the_serial_executor_stops_between_jobs(tmp_path):
    started: list[int] = []
    results: list[tuple[int, int]] = []
    with pytest.raises(Cancelled, match="stopped on request"):
        for item in SerialExecutor().run(
            square, range(10), on_start=started.append, should_stop=lambda: len(results) >= 3
        ):
            results.append(item)
    assert results == [(0, 0), (1, 1), (2, 4)]
    assert started == [0, 1, 2], "no job starts after the stop request"


def test_a_stop_request_ends_the_pool_jobs_in_flight(tmp_path):
    folder = str(tmp_path)
    jobs = [(folder, 0, 0.0)] + [(folder, i, 60.0) for i in range(1, 6)]
    results: list[tuple[int, int]] = []
    started: list[int] = []
    executor = LocalExecutor(2)
    t0 = time.monotonic()
    try:
        with pytest.raises(Cancelled, match="stopped on request"):
            for item in executor.run(
                pid_then_sleep, jobs, on_start=started.append, should_stop=lambda: len(results) >= 1
            ):
                results.append(item)
    finally:
        executor.close()
    assert time.monotonic() - t0 < 45, "the sleeping jobs were not waited for"
    assert results == [(0, 0)]
    assert sorted(started) == [0, 1, 2], "job 0 finished and one job took its place; no more started"
    assert not list(tmp_path.glob("finished-[1-5]"))
    pids = {int(p.read_text()) for p in tmp_path.glob("pid-*")}
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and any(process_alive(pid) for pid in pids):
        time.sleep(0.1)
    assert not any(process_alive(pid) for pid in pids), "the pool's processes were ended"


def test_a_jobs_reports_reach_the_head_with_its_index_while_it_runs(executor):
    """``report`` in the job's own process arrives as on_report(index, payload), before that job's result."""
    seen: list[tuple[int, dict]] = []
    order: list[str] = []

    def on_report(i, payload):
        seen.append((i, payload))
        order.append(f"report {i}")

    results = []
    for i, value in executor.run(reporting, [10, 11, 12], on_report=on_report):
        results.append((i, value))
        order.append(f"result {i}")
    assert sorted(results) == [(0, 10), (1, 11), (2, 12)]
    assert all(payload["job"] == [10, 11, 12][i] for i, payload in seen), "each report names its own job"
    # every job was heard from while it ran: a report of it came before its result
    for i in range(3):
        assert f"report {i}" in order and order.index(f"report {i}") < order.index(f"result {i}")
    if isinstance(executor, LocalExecutor):
        assert all(payload["pid"] != os.getpid() for _, payload in seen), "from the pool processes"


def test_reports_without_a_listener_cost_nothing_and_a_later_run_hears_only_its_own(executor):
    assert sorted(executor.run(reporting, [1, 2])) == [(0, 1), (1, 2)]  # no on_report: the reports go nowhere
    heard = []
    list(executor.run(square, [3], on_report=lambda i, p: heard.append(p)))
    assert heard == [], "no report of the earlier run reached this one"


def test_a_pooled_run_loads_torch_in_its_pool_only_and_refuses_bad_settings_from_there(tmp_path):
    """The head of ``engine run --workers 2`` checks the spec (preflight) and runs every stage without
    importing torch or SB3: its pool processes, forked from a fork server that loaded them once, do
    the work. A preflight refusal raised in the pool still reaches the user as the head's one line."""
    import subprocess
    import sys

    import yaml

    from tests.conftest import ROOT, TINY_SPEC

    spec = {
        **TINY_SPEC,
        "parameters": {"g": [10.0, 14.0]},
        "seeds": [0],
        "domain_randomization": False,
        "evaluation": {"episodes": 1, "seed": 100},
    }
    bad = {**spec, "hyperparameters": {**spec["hyperparameters"], "n_steps": 1, "batch_size": 1}}  # SB3 refuses it
    for name, content in (("spec.yaml", spec), ("bad.yaml", bad)):
        (tmp_path / name).write_text(yaml.safe_dump(content))
    script = (
        "import sys\n"
        "from engine.cli import main\n"
        "rc = main([sys.argv[1], sys.argv[2], '--store', sys.argv[3], '--workers', '2'])\n"
        "print('exit', rc, 'torch' in sys.modules, 'stable_baselines3' in sys.modules)\n"
    )

    def head(spec_file: str) -> subprocess.CompletedProcess:
        return subprocess.run(
            [sys.executable, "-c", script, "run", str(tmp_path / spec_file), str(tmp_path / "store")],
            capture_output=True,
            text=True,
            cwd=ROOT,
            timeout=300,
        )

    done = head("spec.yaml")
    assert done.stdout.strip().splitlines()[-1] == "exit 0 False False", done.stdout + done.stderr
    refused = head("bad.yaml")
    assert "exit 2 False False" in refused.stdout, refused.stdout + refused.stderr
    assert "hyperparameters: PPO refused these settings: `batch_size` must be greater than 1" in refused.stderr
    assert "Traceback" not in refused.stderr


@pytest.mark.parametrize(
    "error",
    [
        "SpecError([('hyperparameters', 'PPO refused these settings: x')])",
        "SpecError([('--seed', 'not one of 0, 1')], subject='the command line')",
        "SpecError([('', 'experiment 3 is running elsewhere')], subject=None)",
        "ParameterError('g', 99.0, 'allowed: 0 < g <= 20')",
        "MissingEvaluation({'g': 10.0}, {'g': 14.0})",
        "CorruptModel('abc123', 'its zip is truncated')",
        "Unsupported('hyperparameters.use_sde', 'gSDE is not implemented')",
        "NoPath('no path from the start to the target')",
    ],
)
def test_an_error_raised_in_a_worker_reaches_the_head_whole(error):
    """A job's error crosses to the head pickled (a pool process, a Ray task): the same type, message and fields."""
    import pickle

    from engine.errors import CorruptModel, MissingEvaluation, NoPath, ParameterError, SpecError  # noqa: F401
    from engine.spec.ppo import Unsupported  # noqa: F401

    raised = eval(error)
    back = pickle.loads(pickle.dumps(raised))
    assert type(back) is type(raised) and str(back) == str(raised) and str(back)
    assert vars(back) == vars(raised)
