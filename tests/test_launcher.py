"""The worker launcher: liveness of pids, the store's worker lock, and starting real workers.

The workers started here serve empty stores, so they only start, hold the lock and idle;
the ``workers`` fixture ends every one of them, whatever the test did.
"""

from __future__ import annotations

import copy
import fcntl
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from engine.running.launcher import (
    LOCK_FD_ENV,
    LOCK_NAME,
    LOG_NAME,
    PROJECT_ROOT,
    acquire_worker_lock,
    ensure_worker,
    process_alive,
    worker_pid,
)
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import TINY_SPEC, run_cli


def wait_for(condition: Callable[[], object], timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if result := condition():
            return result
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def workers_of(root: Path) -> list[int]:
    """The pids of the workers this process started for ``root`` that still run."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            parent = int((proc / "stat").read_text().rsplit(")", 1)[-1].split()[1])
            command = (proc / "cmdline").read_bytes().split(b"\0")
        except (OSError, IndexError, ValueError):
            continue
        ours = parent == os.getpid() and b"worker" in command and str(root.resolve()).encode() in command
        if ours and process_alive(int(proc.name)):
            found.append(int(proc.name))
    return found


def serving_pid(root: Path, timeout: float = 60) -> int:
    """The pid of the worker this process started for ``root``, once the worker has written it."""

    def ours() -> int | None:
        pid = worker_pid(root)
        return pid if pid and pid > 0 and pid in workers_of(root) else None

    return wait_for(ours, timeout, "the worker's pid in the lock file")


def end_worker(root: Path, pid: int, sig: int = signal.SIGTERM) -> None:
    """Signal a worker's session (it leads one), wait until it has ended, and reap it."""
    assert pid != os.getpid() and os.getpgid(pid) == pid, "only a worker this test started is signalled"
    os.killpg(pid, sig)
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and process_alive(pid):
        time.sleep(0.05)
    if process_alive(pid):
        os.killpg(pid, signal.SIGKILL)
    _reap(pid)


def _reap(pid: int) -> None:
    """Collect the exit of a worker this process started, so it leaves no zombie."""
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            done, _ = os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            return  # already reaped
        if done:
            return
        time.sleep(0.05)


@pytest.fixture
def workers(monkeypatch):
    """Stores whose workers are ended after the test; call it with a store folder to register one."""
    monkeypatch.delenv(LOCK_FD_ENV, raising=False)
    roots: list[Path] = []

    def register(root: Path) -> Path:
        roots.append(root)
        return root

    yield register
    for root in roots:
        for pid in workers_of(root):
            end_worker(root, pid)


# --- process_alive --------------------------------------------------------------------


def test_this_process_is_alive():
    assert process_alive(os.getpid()) is True
    assert process_alive(os.getppid()) is True


@pytest.mark.parametrize("pid", [None, 0, -1, -12345])
def test_no_pid_is_not_alive(pid):
    assert process_alive(pid) is False


def test_a_finished_and_reaped_child_is_not_alive():
    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    assert process_alive(child.pid) is False


def test_a_running_child_is_alive_and_a_zombie_is_not():
    child = subprocess.Popen([sys.executable, "-c", "import sys; sys.stdin.read()"], stdin=subprocess.PIPE)
    try:
        assert process_alive(child.pid) is True
        child.stdin.close()  # the child exits; until it is reaped it is a zombie
        state = Path(f"/proc/{child.pid}/stat")
        wait_for(lambda: state.read_text().rsplit(")", 1)[-1].split()[0] == "Z", 30, "the child to become a zombie")
        os.kill(child.pid, 0)  # the kernel still knows the pid ...
        assert process_alive(child.pid) is False  # ... but a zombie runs nothing
    finally:
        child.kill()
        child.wait()
    assert process_alive(child.pid) is False


# --- the lock -------------------------------------------------------------------------


def test_worker_pid_is_none_without_a_lock_file_or_a_holder(tmp_path):
    assert worker_pid(tmp_path / "nowhere") is None
    assert worker_pid(tmp_path) is None
    (tmp_path / LOCK_NAME).write_text("12345\n")  # left by a worker that has ended
    assert worker_pid(tmp_path) is None


def test_worker_pid_is_minus_one_while_the_holder_has_not_written_its_pid(tmp_path):
    fd = os.open(tmp_path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        assert worker_pid(tmp_path) == -1
    finally:
        os.close(fd)
    assert worker_pid(tmp_path) is None


def test_the_lock_is_held_by_one_holder_at_a_time(tmp_path, monkeypatch):
    monkeypatch.delenv(LOCK_FD_ENV, raising=False)
    first = acquire_worker_lock(tmp_path)
    assert first is not None
    try:
        assert (tmp_path / LOCK_NAME).read_text() == f"{os.getpid()}\n"
        assert worker_pid(tmp_path) == os.getpid()
        assert acquire_worker_lock(tmp_path) is None, "a second holder is refused"
        assert worker_pid(tmp_path) == os.getpid(), "a refused taker does not overwrite the pid"
    finally:
        os.close(first)  # as when the holder ends
    assert worker_pid(tmp_path) is None
    second = acquire_worker_lock(tmp_path)
    assert second is not None
    os.close(second)


def test_a_lock_held_by_another_process_names_that_process(tmp_path, monkeypatch):
    monkeypatch.delenv(LOCK_FD_ENV, raising=False)
    code = (
        "import sys, time\n"
        "from engine.running.launcher import acquire_worker_lock\n"
        "assert acquire_worker_lock(sys.argv[1]) is not None\n"
        "print('locked', flush=True)\n"
        "sys.stdin.read()\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", code, str(tmp_path)],
        cwd=PROJECT_ROOT,
        env={**os.environ, "PYTHONPATH": str(PROJECT_ROOT)},
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        assert worker_pid(tmp_path) == holder.pid
        assert acquire_worker_lock(tmp_path) is None
    finally:
        holder.kill()  # killed, not closed: the kernel releases the lock however the holder ends
        holder.wait()
    assert worker_pid(tmp_path) is None
    fd = acquire_worker_lock(tmp_path)
    assert fd is not None
    os.close(fd)


def test_an_inherited_lock_is_used_and_the_variable_consumed(tmp_path, monkeypatch):
    fd = os.open(tmp_path / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as ensure_worker does before starting the worker
        monkeypatch.setenv(LOCK_FD_ENV, str(fd))
        assert acquire_worker_lock(tmp_path) == fd
        assert LOCK_FD_ENV not in os.environ
        assert worker_pid(tmp_path) == os.getpid()
    finally:
        os.close(fd)


def test_an_inherited_fd_of_another_file_is_ignored(tmp_path, monkeypatch):
    other = os.open(tmp_path / "other", os.O_RDWR | os.O_CREAT, 0o644)
    store = tmp_path / "store"
    store.mkdir()
    try:
        monkeypatch.setenv(LOCK_FD_ENV, str(other))
        fd = acquire_worker_lock(store)
        assert fd is not None and fd != other
        assert worker_pid(store) == os.getpid()
        os.close(fd)
    finally:
        os.close(other)


# --- ensure_worker --------------------------------------------------------------------


def test_ensure_worker_starts_one_detached_worker_that_holds_the_lock(tmp_path, workers):
    root = workers(tmp_path / "new" / "store")  # a folder that does not exist yet
    assert ensure_worker(root, idle_exit=600) is True
    assert ensure_worker(root, idle_exit=600) is False, "the starting worker already holds the lock"
    pid = serving_pid(root)
    assert process_alive(pid)
    assert os.getsid(pid) == pid, "the worker leads its own session, detached from the caller"
    assert ensure_worker(root, idle_exit=600) is False
    environ = dict(item.split("=", 1) for item in Path(f"/proc/{pid}/environ").read_text().split("\0") if "=" in item)
    lock_fd = environ[LOCK_FD_ENV]
    assert Path(f"/proc/{pid}/fd/{lock_fd}").resolve() == (root / LOCK_NAME).resolve(), "it inherited the lock"
    assert environ["PYTHONPATH"].split(os.pathsep)[0] == str(PROJECT_ROOT)
    assert Path(f"/proc/{pid}/cwd").resolve() == PROJECT_ROOT
    wait_for(lambda: f"worker {pid} serves" in (root / LOG_NAME).read_text(), 60, "the worker's greeting in its log")
    log = (root / LOG_NAME).read_text()
    assert log.count("starting worker") == 1
    assert f"--store {root.resolve()} --idle-exit 600" in log
    assert (root / "store.db").is_file(), "the worker opened the store"


def test_simultaneous_calls_start_one_worker(tmp_path, workers):
    root = workers(tmp_path / "store")
    callers = 6
    barrier = threading.Barrier(callers)
    started: list[bool] = []

    def call() -> None:
        barrier.wait()
        started.append(ensure_worker(root, idle_exit=600))

    threads = [threading.Thread(target=call) for _ in range(callers)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(started) == [False] * (callers - 1) + [True]
    serving_pid(root)
    assert (root / LOG_NAME).read_text().count("starting worker") == 1


def test_a_killed_worker_frees_the_store_for_a_new_one(tmp_path, workers):
    root = workers(tmp_path / "store")
    assert ensure_worker(root, idle_exit=600) is True
    first = serving_pid(root)
    end_worker(root, first, signal.SIGKILL)  # no chance to clean up: the kernel drops the lock
    assert worker_pid(root) is None and not process_alive(first) and workers_of(root) == []
    assert ensure_worker(root, idle_exit=600) is True
    second = serving_pid(root)
    assert second != first and process_alive(second)
    assert (root / LOG_NAME).read_text().count("starting worker") == 2, "the log is appended to"


def test_a_worker_started_by_hand_counts(tmp_path, workers, monkeypatch):
    root = workers(tmp_path / "store")
    root.mkdir()
    fd = acquire_worker_lock(root)  # this process serves the store, as `python -m engine worker` would
    assert fd is not None
    try:
        assert ensure_worker(root) is False
        assert not (root / LOG_NAME).exists(), "nothing was started"
    finally:
        os.close(fd)
    assert ensure_worker(root, idle_exit=600) is True


def test_an_idle_worker_exits_by_itself_and_releases_the_store(tmp_path, workers):
    root = workers(tmp_path / "store")
    assert ensure_worker(root, idle_exit=0.5) is True
    pid = serving_pid(root)
    wait_for(lambda: worker_pid(root) is None, 60, "the idle worker to exit")
    # the launcher reaps it: no <defunct> child is left under the process that started it (the dashboard)
    import psutil

    def reaped() -> bool:
        try:
            process = psutil.Process(pid)
            return process.status() != psutil.STATUS_ZOMBIE and process.ppid() != os.getpid()  # its pid reused
        except psutil.NoSuchProcess:
            return True

    wait_for(reaped, 10, "the exited worker to be reaped")
    assert not process_alive(pid)


def test_ensure_worker_starts_one_worker_that_trains_to_the_end(tmp_path):
    root = tmp_path / "store"
    spec = copy.deepcopy(TINY_SPEC)
    spec.update(parameters={"g": [10.0, 14.0]}, seeds=[0], grid={"timesteps": 256, "last_episodes": 1})
    spec["curriculum"] = {"phase_timesteps": 128}
    parsed = ExperimentSpec.parse(spec)
    store = Store(root)
    experiment_id = store.create_experiment(parsed.to_dict(), parsed.spec_hash, status="queued")

    assert ensure_worker(root, idle_exit=1) is True
    pid = None
    try:
        assert ensure_worker(root, idle_exit=1) is False, "a second call must not start another worker"
        pid = _wait(lambda: worker_pid(root) if (worker_pid(root) or 0) > 0 else None, 60, "the worker's pid")
        assert os.getsid(pid) == pid, "the worker runs in its own session, detached from the caller"
        second = run_cli("worker", "--store", str(root), "--once")
        assert "another worker already serves" in second.stderr
        _wait(lambda: store.experiment(experiment_id)["status"] in ("done", "failed"), 240, "the experiment to end")
        exp = store.experiment(experiment_id)
        assert exp["status"] == "done", exp["error"]
        assert exp["summary"]["per_seed"][0]["seed"] == 0
        _wait(lambda: worker_pid(root) is None, 60, "the idle worker to exit")
        assert "experiment 1: done" in (root / LOG_NAME).read_text()
    finally:
        if pid is not None and worker_pid(root) == pid:
            os.killpg(pid, signal.SIGTERM)


def _wait(condition, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if result := condition():
            return result
        time.sleep(0.25)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def test_a_new_worker_is_never_mistaken_for_the_last_holder(tmp_path, workers):
    """Until the new worker writes its pid, ``worker_pid`` says -1 (starting), not the previous holder's pid."""
    root = workers(tmp_path / "store")
    root.mkdir()
    fd = acquire_worker_lock(root)
    os.close(fd)  # an earlier holder ends; its pid (this process's) stays in the file
    assert (root / LOCK_NAME).read_text().strip() == str(os.getpid())
    assert ensure_worker(root, idle_exit=600)
    first = worker_pid(root)
    assert first != os.getpid(), "the earlier holder's pid passed for the new worker's"
    assert first == -1 or first in workers_of(root)
