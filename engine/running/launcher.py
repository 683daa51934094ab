"""Starting the background worker that runs a store's queued experiments.

The dashboard queues an experiment in the store and calls ``ensure_worker``. The worker,
``python -m engine worker --store ROOT``, runs detached in its own session with its output
appended to ``ROOT/worker.log``, so closing the browser or restarting the dashboard does not
stop training.

At most one worker serves a store: it holds an exclusive ``flock`` on ``ROOT/worker.lock``
for its whole life, and the kernel releases the lock when the process ends, however it
ends. ``ensure_worker`` takes that lock before it starts a worker and hands the locked file
to the child, so two dashboards calling it at once cannot both start one.
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

__all__ = [
    "LOCK_FD_ENV",
    "LOCK_NAME",
    "LOG_NAME",
    "PROJECT_ROOT",
    "acquire_worker_lock",
    "ensure_worker",
    "process_alive",
    "start_probe",
    "worker_pid",
]

PROJECT_ROOT = Path(__file__).resolve().parents[2]
LOCK_NAME = "worker.lock"
"""The lock file in the store folder; it also holds the serving worker's pid."""
LOG_NAME = "worker.log"
"""Where the worker's output goes, appended."""
LOCK_FD_ENV = "CURRIGRAPH_WORKER_LOCK_FD"
"""Set by ``ensure_worker`` for the child: the number of the already locked file it inherits."""


def ensure_worker(store_root: str | Path, *, idle_exit: float = 120.0) -> bool:
    """Start a worker for the store unless a live one already serves it.

    Parameters
    ----------
    store_root : path
        The store folder.
    idle_exit : float
        The worker exits after this many seconds with nothing queued (0: never).

    Returns
    -------
    bool
        True if a worker was started, False if one was already running.
    """
    root = Path(store_root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    fd = os.open(root / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        if not _try_lock(fd, attempts=3):
            return False
        os.ftruncate(fd, 0)  # a previous holder's pid must not pass for the new worker's while it starts
        command = ["worker", "--store", str(root), "--idle-exit", str(idle_exit)]
        proc = _start_detached(root, "worker", command, {LOCK_FD_ENV: str(fd)}, pass_fds=(fd,))
        # reap it when it exits (idle, or done), so no <defunct> child is left under a long-lived dashboard
        threading.Thread(target=proc.wait, name=f"reap worker {proc.pid}", daemon=True).start()
        return True
    finally:
        os.close(fd)  # the child keeps the lock through its inherited copy


def start_probe(store_root: str | Path, spec_yaml: str, workers: int) -> subprocess.Popen:
    """Start ``python -m engine probe`` on the spec in the background: a few timed seconds of its training,
    kept in the store, so that its first estimate is measured. Its output goes to ``ROOT/worker.log``.

    The spec file is written to the store folder under its hash, so a second probe of it reuses the file.
    """
    import hashlib

    root = Path(store_root).resolve()
    root.mkdir(parents=True, exist_ok=True)
    path = root / f"probe-{hashlib.sha256(spec_yaml.encode()).hexdigest()[:16]}.yaml"
    path.write_text(spec_yaml)
    return _start_detached(root, "probe", ["probe", str(path), "--store", str(root), "--workers", str(workers)])


def _start_detached(
    root: Path, what: str, args: list[str], env: dict[str, str] | None = None, pass_fds: tuple[int, ...] = ()
) -> subprocess.Popen:
    """``python -m engine ARGS`` in its own session, from the project, its output appended to ``ROOT/worker.log``
    after a line saying what started."""
    command = [sys.executable, "-m", "engine", *args]
    with open(root / LOG_NAME, "ab") as log:
        log.write(f"--- {time.strftime('%Y-%m-%d %H:%M:%S')} starting {what}: {' '.join(command)}\n".encode())
        log.flush()
        return subprocess.Popen(
            command,
            cwd=PROJECT_ROOT,
            env={**os.environ, "PYTHONPATH": _pythonpath(), **(env or {})},
            stdin=subprocess.DEVNULL,
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            pass_fds=pass_fds,
        )


def acquire_worker_lock(store_root: str | Path) -> int | None:
    """Take the store's worker lock for this process's lifetime; the locked fd, or None if taken.

    A worker started by ``ensure_worker`` inherits the lock already held (``LOCK_FD_ENV``);
    one started by hand takes it here. The lock file then holds this process's pid.
    """
    path = Path(store_root).resolve() / LOCK_NAME
    fd = _inherited_lock(path)
    if fd is None:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        if not _try_lock(fd, attempts=3):
            os.close(fd)
            return None
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    return fd


def worker_pid(store_root: str | Path) -> int | None:
    """The pid of the live worker serving the store, or None when none does."""
    path = Path(store_root).resolve() / LOCK_NAME
    if not path.exists():
        return None
    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 32, 0).decode(errors="replace").strip()
            return int(text) if text.isdigit() else -1  # -1: locked, pid not written yet
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def process_alive(pid: int | None) -> bool:
    """Whether a process with this pid runs (a zombie, finished but not reaped, does not)."""
    if not pid or pid < 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc here: trust kill
    return stat.rsplit(")", 1)[-1].split()[0] != "Z"


def _try_lock(fd: int, attempts: int) -> bool:
    # A probe by worker_pid holds a shared lock for microseconds; retry so it is not taken for a worker.
    for attempt in range(attempts):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return True
        except BlockingIOError:
            if attempt + 1 < attempts:
                time.sleep(0.05)
    return False


def _inherited_lock(path: Path) -> int | None:
    raw = os.environ.pop(LOCK_FD_ENV, None)
    if raw is None or not raw.isdigit():
        return None
    fd = int(raw)
    try:
        same = os.fstat(fd).st_ino == os.stat(path).st_ino
    except OSError:
        return None
    # flock on the open file description that already holds the lock succeeds at once.
    return fd if same and _try_lock(fd, attempts=1) else None


def _pythonpath() -> str:
    existing = os.environ.get("PYTHONPATH")
    return f"{PROJECT_ROOT}{os.pathsep}{existing}" if existing else str(PROJECT_ROOT)
