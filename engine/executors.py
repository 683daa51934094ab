"""Where jobs run: in this process, or in a pool of local worker processes.

An executor runs one function over a list of jobs and yields ``(index, result)`` as
jobs finish, keeping at most ``workers`` in flight, so that a stop request or a crash
loses at most the jobs that were running.
"""

from __future__ import annotations

import multiprocessing
import os
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from typing import Any, Protocol

from engine.errors import CurrigraphError

__all__ = ["Cancelled", "Executor", "LocalExecutor", "SerialExecutor", "make_executor"]


class Cancelled(CurrigraphError):
    """The experiment was asked to stop."""


class Executor(Protocol):
    """Runs jobs; see the module docstring."""

    workers: int

    def run(
        self,
        fn: Callable[[Any], Any],
        jobs: Iterable[Any],
        on_start: Callable[[int], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> Iterator[tuple[int, Any]]: ...

    def close(self) -> None: ...


def _init_worker() -> None:
    os.environ["OMP_NUM_THREADS"] = "1"
    from engine.training import set_single_thread

    set_single_thread()


class SerialExecutor:
    """Runs every job in this process, one after the other (``--workers 1``)."""

    workers = 1

    def __init__(self) -> None:
        _init_worker()

    def run(self, fn, jobs, on_start=None, should_stop=None):
        for i, job in enumerate(jobs):
            if should_stop is not None and should_stop():
                raise Cancelled("stopped on request")
            if on_start is not None:
                on_start(i)
            yield i, fn(job)

    def close(self) -> None:
        pass


class LocalExecutor:
    """A pool of ``workers`` spawned processes, one torch thread each."""

    def __init__(self, workers: int) -> None:
        self.workers = workers
        self._pool = ProcessPoolExecutor(
            max_workers=workers, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker
        )

    def run(self, fn, jobs, on_start=None, should_stop=None):
        pending = iter(enumerate(jobs))  # consumed lazily: a job's payload is made when it is submitted
        inflight: dict[Future, int] = {}

        def submit() -> bool:
            item = next(pending, None)
            if item is None:
                return False
            i, job = item
            if on_start is not None:
                on_start(i)
            inflight[self._pool.submit(fn, job)] = i
            return True

        while len(inflight) < self.workers and submit():
            pass
        while inflight:
            finished, _ = wait(inflight, timeout=0.5, return_when=FIRST_COMPLETED)
            if should_stop is not None and should_stop():
                self._terminate()
                raise Cancelled("stopped on request")
            for future in finished:
                i = inflight.pop(future)
                result = future.result()  # a job's exception propagates, with its traceback
                submit()
                yield i, result

    def _terminate(self) -> None:
        processes = list(getattr(self._pool, "_processes", {}).values())
        self._pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            p.terminate()

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def make_executor(workers: int | None = None) -> Executor:
    """The local backend: ``workers`` processes (default one per core), in-process for 1."""
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ValueError(f"--workers: {n} is not allowed; it must be at least 1")
    return SerialExecutor() if n == 1 else LocalExecutor(n)
