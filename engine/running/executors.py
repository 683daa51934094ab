"""Where jobs run: in this process, or in a pool of local worker processes.

An executor runs one function over a list of jobs and yields ``(index, result)`` as
jobs finish, keeping at most ``workers`` in flight, so that a stop request or a crash
loses at most the jobs that were running.

A job may also say how far it has come while it runs: ``report(payload)``
(``engine.training.reporting``) in the job's own process reaches the head as
``on_report(index, payload)``, from a pool process through a queue (drained every half
second while the head waits) and from a Ray task through a Ray queue. Only the head writes
the store; a report is a hint for progress, never a result.

Each report is also a sign of life. A pool or Ray job that sends none, and no result, for
``CURRIGRAPH_STALL_SECONDS`` (300 by default; ``engine run --stall-seconds``) is stopped, with the
others in flight, and the run fails with a ``JobStalled`` line naming the job: an environment
whose ``step`` hangs no longer leaves a run at "evaluate 2/4" for ever. A job in the head itself
(``SerialExecutor``, ``--workers 1``) cannot be stopped from outside, so it is not watched.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import os
import queue as queues
import signal
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from types import CodeType
from typing import Any, Protocol

from engine.errors import CurrigraphError, JobStalled, SpecError, printable
from engine.running.launcher import PROJECT_ROOT, process_alive
from engine.training.reporting import STARTED, connect, tagged

__all__ = [
    "EXECUTORS",
    "STALL_ENV",
    "STALL_SECONDS",
    "Cancelled",
    "Executor",
    "LocalExecutor",
    "RayExecutor",
    "SerialExecutor",
    "arm_interrupts",
    "describe",
    "interrupt",
    "make_executor",
    "split_even",
    "stall_seconds",
]

STALL_ENV = "CURRIGRAPH_STALL_SECONDS"
STALL_SECONDS = 300.0
"""How long a job may go without a report or a result before it is stopped (``CURRIGRAPH_STALL_SECONDS``)."""
STARTUP_SECONDS = 120.0
"""Added to the limit before a job's first report (sent as it starts): a pool process may still be starting."""


def stall_seconds(value: str | float | None = None) -> float:
    """The stall limit: ``value``, else ``CURRIGRAPH_STALL_SECONDS``, else 300 s; 0 turns the watch off.

    Raises
    ------
    SpecError
        Naming the setting (``--stall-seconds`` for ``value``), where it is not a number of seconds from 0 to 30 days.
    """
    raw = os.environ.get(STALL_ENV) if value is None else value
    if raw is None or raw == "":
        return STALL_SECONDS
    try:
        seconds = float(raw)
    except (TypeError, ValueError):
        seconds = float("nan")
    if not 0 <= seconds <= 30 * 86_400:
        field, subject = (STALL_ENV, "the environment") if value is None else ("--stall-seconds", "the command line")
        reason = f"{printable(str(raw)[:40])!r} is not a number of seconds from 0 (no limit) to 2592000 (30 days)"
        raise SpecError([(field, reason)], subject)
    return seconds


def describe(job: Any) -> str:
    """A job as a person knows it: what it trains or evaluates, on which environment, combination and seed."""
    from engine.spec.keys import combination_label, environment_label

    if isinstance(job, (list, tuple)) and job and not isinstance(job[0], (int, float, str)):
        first = describe(job[0])
        return first if len(job) == 1 else f"{first} (and {len(job) - 1} more in its batch)"
    if isinstance(job, tuple) and job:  # a run with its steps and value set: (job, steps, randomize)
        return describe(job[0])
    environment = getattr(job, "environment", None)
    parts = [environment_label(environment)] if isinstance(environment, str) else []
    combination = getattr(job, "combination", None)
    if isinstance(combination, dict):
        parts.append(f"at {combination_label(combination) or 'its defaults'}")
    combinations = getattr(job, "combinations", None)
    if isinstance(combinations, list) and combinations and isinstance(combinations[0], dict):
        parts.append(
            f"on {len(combinations)} combination(s) from {combination_label(combinations[0]) or 'its defaults'}"
        )
    seed = getattr(job, "seed", None)
    if isinstance(seed, int):
        parts.append(f"seed {seed}")
    kind = type(job).__name__
    return f"{kind} " + " ".join(parts) if parts else kind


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
        on_report: Callable[[int, Any], None] | None = None,
    ) -> Iterator[tuple[int, Any]]: ...

    def close(self) -> None: ...

    def abort(self) -> None:
        """Stop now: end every job in flight (their results are lost; the store holds what finished)."""
        ...


_runs = itertools.count()  # each ``run`` call's number, so a late report of an earlier call is told apart


def _drain(source: Any, run: int, on_report: Callable[[int, Any], None] | None) -> set[int]:
    """Hand every report waiting in a multiprocessing ``source`` queue to ``on_report`` (this run's only);
    the indices of this run's jobs that were heard from."""
    heard: set[int] = set()
    while True:
        try:
            (number, index), payload = source.get_nowait()
        except (queues.Empty, OSError, ValueError, EOFError):
            return heard
        if number == run:
            heard.add(index)
            if on_report is not None and payload != STARTED:
                on_report(index, payload)


_held = 0  # how many ``_uninterrupted`` sections are open in the head
_pending = False  # an interrupt arrived inside one and waits for it to end
_raised = False  # an interrupt was raised: later ones are ignored while it stops (``arm_interrupts`` resets)
_deferred = 0  # how many times this interrupt was sent again because it arrived inside exec'd code
_entry: CodeType | None = None  # the code of the command's own function (``engine.cli.main``), if armed with it

EXEC_RETRY_SECONDS = 0.05
EXEC_RETRIES = 20
"""An interrupt that arrives inside code ``exec`` runs from a string is sent again this much later, at most
this many times (then it is raised there): see ``interrupt``."""


def arm_interrupts(entry: CodeType | None = None) -> None:
    """Let the next SIGINT or SIGTERM interrupt again (a new command in this process).

    ``entry`` is the code of the function that catches the interrupt (``engine.cli.main``'s): an interrupt
    inside exec'd code called from it is put off until that code has returned (``interrupt``)."""
    global _raised, _pending, _deferred, _entry
    _raised = _pending = False
    _deferred, _entry = 0, entry


def _in_exec_string(frame) -> bool:
    """Whether ``frame``, or a frame between it and the entry's, runs code that ``exec`` or ``eval``
    compiled from a string. Frames below the entry's are not looked at: a test worker, or ``python -c``,
    runs everything inside such code."""
    inside = False
    while frame is not None:
        if frame.f_code is _entry:
            return inside
        inside = inside or frame.f_code.co_filename == "<string>"
        frame = frame.f_back
    return False  # not called from the entry (or none was given): raise at once, as before


def interrupt(signum, frame) -> None:
    """The head's SIGINT and SIGTERM handler: raise ``KeyboardInterrupt``, but never while a pool
    process is being spawned (its start-up data half written, it would die printing a traceback).

    Nor inside code that ``exec`` runs from a string (a dataclass's ``__init__`` being made while the
    progress display is imported, say): CPython marks a ``KeyboardInterrupt`` that leaves such code as
    unhandled, even when the CLI catches it later, and then ends ``python -m engine`` by SIGINT (exit
    -2) instead of its 130. The signal is sent again to the main thread a moment later, out of it."""
    global _pending, _raised, _deferred
    if _raised:  # a second signal while the first one's cleanup runs: it is stopping already
        return
    if _held:
        _pending = True
        return
    if _deferred < EXEC_RETRIES and _in_exec_string(frame):
        _deferred += 1
        again = threading.Timer(EXEC_RETRY_SECONDS, signal.pthread_kill, (threading.main_thread().ident, signum))
        again.daemon = True
        again.start()
        return
    _raised = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def _uninterrupted() -> Iterator[None]:
    """Hold back ``interrupt`` until the block ends, then raise it."""
    global _held, _pending, _raised
    _held += 1
    try:
        yield
    finally:
        _held -= 1
        if not _held and _pending:
            _pending, _raised = False, True
            raise KeyboardInterrupt


def _init_worker(parent: int | None = None, reports: Any = None) -> None:
    """Each pool process: one torch thread, death with its parent (a killed head leaves no orphan), its reports."""
    os.environ["OMP_NUM_THREADS"] = "1"
    if reports is not None:
        connect(reports.put_nowait)
    if parent is not None:  # a pool process; the in-process executor runs in the head itself
        die_with_parent(parent)
        # Ctrl-C in a terminal reaches the whole process group; the head alone handles it, by
        # cancelling and ending its pool, so a worker prints no traceback of its own.
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    from engine.training.sb3 import set_single_thread

    set_single_thread()


def die_with_parent(head: int) -> None:
    """End this process as soon as the head dies; exit now if it died already.

    A ``kill -9`` of the head cannot run any cleanup of its own, so without this its pool
    processes would keep training, and holding hundreds of MB each, for nobody. A pool
    process's parent is the pool's fork server, which lives on while any of its processes
    does, so each one watches the head itself: a thread that waits, at no cost, on the head's
    pidfd. Linux also SIGKILLs it when its parent dies (``PR_SET_PDEATHSIG``).
    """
    import ctypes
    import signal as signals
    import threading

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signals.SIGKILL), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # not Linux: the watch below is all there is
        pass
    try:
        handle = os.pidfd_open(head)
    except ProcessLookupError:
        os._exit(1)  # the head died before the watch was in place
    except (AttributeError, OSError):  # no pidfds here: poll the head instead
        handle = None
    threading.Thread(target=_watch, args=(head, handle), name="head-watch", daemon=True).start()


def _watch(head: int, handle: int | None) -> None:
    """Exit this process when the head exits (its pidfd turns readable, or it is no longer there)."""
    import select
    import time

    if handle is not None:
        select.select([handle], [], [])
    else:
        while process_alive(head):
            time.sleep(0.5)
    os._exit(1)


def _bounded(
    jobs, workers, *, submit, wait_some, result, cancel, on_start, should_stop, drain=None, stall=0.0
) -> Iterator[tuple[int, Any]]:
    """Keep at most ``workers`` jobs in flight; yield (index, result) as they finish.

    ``jobs`` is consumed lazily, so a job's payload is made only when it is submitted;
    ``submit(job, index)`` starts one. A stop request cancels what is in flight and raises
    ``Cancelled``. ``drain()``, called after each wait, hands the jobs' reports on and returns the
    indices heard from. A job in flight heard from for ``stall`` seconds (0: never checked)
    cancels what is in flight and raises ``JobStalled``, naming it.
    """
    pending = iter(enumerate(jobs))
    inflight: dict[Any, int] = {}
    heard: dict[int, float] = {}  # each job in flight: when it was submitted or last reported
    started: set[int] = set()  # the jobs in flight that have reported (each does as it starts)
    described: dict[int, str] = {}

    def submit_next() -> bool:
        item = next(pending, None)
        if item is None:
            return False
        i, job = item
        if on_start is not None:
            on_start(i)
        if stall:
            described[i] = describe(job)
        inflight[submit(job, i)] = i
        heard[i] = time.monotonic()
        return True

    while len(inflight) < workers and submit_next():
        pass
    while inflight:
        finished = wait_some(list(inflight))
        now = time.monotonic()
        for i in drain() or () if drain is not None else ():
            heard[i] = now
            started.add(i)
        if should_stop is not None and should_stop():
            cancel(list(inflight))
            raise Cancelled("stopped on request")
        done = {inflight[h] for h in finished}
        # before its first report a job may wait for its pool process to start: that is not its silence
        silent = [(now - heard[i] - (0.0 if i in started else STARTUP_SECONDS), i) for i in inflight.values()]
        silent = [(quiet, i) for quiet, i in silent if i not in done]
        if stall and silent and max(silent)[0] > stall:
            quiet, i = max(silent)
            quiet += 0.0 if i in started else STARTUP_SECONDS
            cancel(list(inflight))
            raise JobStalled(
                f"{described.get(i, f'job {i + 1}')}: no progress for {quiet:.0f} s (no step, episode or result "
                f"reported), so it was stopped. An environment whose step() or reset() hangs does this; "
                f"where a job needs longer between reports, raise {STALL_ENV} (now {stall:.0f})"
            )
        for handle in finished:
            i = inflight.pop(handle)
            heard.pop(i, None)
            started.discard(i)
            value = result(handle)
            submit_next()
            yield i, value


class SerialExecutor:
    """Runs every job in this process, one after the other (``--workers 1``)."""

    workers = 1

    def __init__(self) -> None:
        _init_worker()

    def run(self, fn, jobs, on_start=None, should_stop=None, on_report=None):
        for i, job in enumerate(jobs):
            if should_stop is not None and should_stop():
                raise Cancelled("stopped on request")
            if on_start is not None:
                on_start(i)
            connect(None if on_report is None else (lambda item: item[1] == STARTED or on_report(item[0], item[1])))
            try:
                value = tagged(fn, job, i)  # its reports reach ``on_report`` at once: this is the head
            finally:
                connect(None)
            yield i, value

    def close(self) -> None:
        pass

    def abort(self) -> None:
        pass


def _pool_context() -> multiprocessing.context.BaseContext:
    """Pool processes fork from one fork server that has loaded torch, SB3 and the environments
    once (``engine.running.preload``), where each spawned one loaded them again; spawn where
    the platform has no fork server."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["__main__", "engine.running.preload"])
    return context


class LocalExecutor:
    """A pool of ``workers`` processes, forked from a loaded fork server, one torch thread each."""

    def __init__(self, workers: int, stall: float | None = None) -> None:
        self.workers = workers
        self.stall = stall_seconds() if stall is None else stall_seconds(stall)
        context = _pool_context()
        self._reports = context.Queue()  # the pool processes' ``report`` calls, drained by the head
        self._pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=context,
            initializer=_init_worker,
            initargs=(os.getpid(), self._reports),
        )

    def run(self, fn, jobs, on_start=None, should_stop=None, on_report=None):
        number = next(_runs)

        def wait_some(handles):
            return wait(handles, timeout=0.5, return_when=FIRST_COMPLETED)[0]

        return _bounded(
            jobs,
            self.workers,
            submit=lambda job, i: self._submit(tagged, fn, job, (number, i)),
            wait_some=wait_some,
            result=lambda future: future.result(),  # a job's exception propagates, with its traceback
            cancel=lambda _: self._terminate(),
            on_start=on_start,
            should_stop=should_stop,
            drain=lambda: _drain(self._reports, number, on_report),
            stall=self.stall,
        )

    def _submit(self, *call):
        # A submit may spawn a pool process. Hold the head's interrupts back until it has
        # started, and start it with SIGINT blocked (a mask survives exec), so that a
        # terminal's Ctrl-C, sent to the whole process group, reaches the head alone.
        with _uninterrupted():
            mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
            try:
                return self._pool.submit(*call)
            finally:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)

    def _terminate(self) -> None:
        processes = list((getattr(self._pool, "_processes", None) or {}).values())  # None once shut down
        manager = getattr(self._pool, "_executor_manager_thread", None)
        self._pool.shutdown(wait=False, cancel_futures=True)
        for p in processes:
            p.terminate()
        # Wait for the pool's manager thread to see its workers gone and close its wakeup pipe.
        # Left running, it races CPython 3.11's exit hook, which can write to that pipe just as it
        # closes ("OSError: Bad file descriptor" printed at exit after a cancel).
        if manager is not None:
            manager.join(timeout=30)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)

    def abort(self) -> None:
        self._terminate()


WORKER_NICENESS = "RAY_worker_niceness"
"""Ray starts its workers at nice 15, below everything else on the machine. On 2 cores busy with other
training, a tiny experiment with a killed worker then took 435-467 s, against 27 s at nice 0 (15 s idle).
A local Ray's workers start at 0 unless this is set; a cluster's nodes take it from ``ray start``'s
environment (the README's cluster section)."""


class RayExecutor:
    """Jobs as Ray tasks, on a local Ray (``address`` None) or an existing cluster.

    A task whose worker process dies is retried (``max_retries``); results come back to
    this (head) process, which alone writes the store, so a retried job is stored once.
    Model files travel back inside the results, so workers need no shared disk.
    """

    def __init__(
        self, workers: int | None = None, address: str | None = None, max_retries: int = 3, stall: float | None = None
    ) -> None:
        self.stall = stall_seconds() if stall is None else stall_seconds(stall)
        try:
            import ray
        except ImportError as err:
            raise CurrigraphError("the ray executor needs Ray: pip install 'ray==2.60.0'") from err
        self._ray = ray
        self._owns = not ray.is_initialized()
        if self._owns:
            if address is None:  # a local Ray: its workers at the head's priority, as a local pool's are
                os.environ.setdefault(WORKER_NICENESS, "0")
            try:
                ray.init(
                    address=address,
                    num_cpus=workers if address is None else None,
                    include_dashboard=False,
                    log_to_driver=False,
                    runtime_env={"env_vars": {"PYTHONPATH": str(PROJECT_ROOT), "OMP_NUM_THREADS": "1"}},
                )
            except (ray.exceptions.AuthenticationError, ConnectionError) as err:
                raise CurrigraphError(
                    f"could not join the Ray cluster at {address} ({str(err).splitlines()[0][:200]}). A cluster "
                    "started with `ray start` wants its token: run with RAY_AUTH_MODE=token and the head's token in "
                    "RAY_AUTH_TOKEN (or in ~/.ray/auth_token); see the README's cluster section"
                ) from err
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._task = ray.remote(num_cpus=1, max_retries=max_retries, retry_exceptions=False)(_ray_call)

    def run(self, fn, jobs, on_start=None, should_stop=None, on_report=None):
        ray = self._ray
        number = next(_runs)
        reports = self._report_queue() if on_report is not None or self.stall else None

        def cancel(refs):
            for ref in refs:
                ray.cancel(ref, force=True)

        def drain() -> set[int]:
            heard: set[int] = set()
            with contextlib.suppress(Exception):  # a hint: a box that cannot be read loses it
                for (run, index), payload in ray.get(reports.take.remote()):
                    if run == number:
                        heard.add(index)
                        if on_report is not None and payload != STARTED:
                            on_report(index, payload)
            return heard

        return _bounded(
            jobs,
            self.workers,
            submit=lambda job, i: self._task.remote(fn, job, (number, i), reports),
            wait_some=lambda refs: ray.wait(list(refs), num_returns=1, timeout=0.5)[0],
            result=ray.get,  # a job's exception propagates as a RayTaskError naming it
            cancel=cancel,
            on_start=on_start,
            should_stop=should_stop,
            drain=drain if reports is not None else None,
            stall=self.stall if reports is not None else 0.0,
        )

    def _report_queue(self):
        """The tasks' reports box (``_ReportBox`` as an actor that takes no CPU), made once."""
        if getattr(self, "_reports", None) is None:
            self._reports = self._ray.remote(num_cpus=0)(_ReportBox).remote()
        return self._reports

    def close(self) -> None:
        if self._owns:
            self._ray.shutdown()

    def abort(self) -> None:
        self.close()


class _ReportBox:
    """Where Ray tasks leave their reports for the head (made an actor by ``RayExecutor``).

    A task sends each report without waiting for a reply (Ray's ``Queue.put`` waits for one: a round
    trip per rollout). The box is a synchronous, single-threaded actor, so Ray runs one sender's calls in
    the order they were sent (Ray's "Actor task execution order"); the async actor behind ``Queue`` does
    not promise that, and a live curve's points must arrive in order.
    """

    def __init__(self) -> None:
        self._items: list[Any] = []

    def put(self, item: Any) -> None:
        self._items.append(item)

    def take(self) -> list[Any]:
        """Every report left since the last take, oldest first."""
        items, self._items = self._items, []
        return items


def _ray_call(fn: Callable[[Any], Any], job: Any, tag: Any = None, reports: Any = None) -> Any:
    """One job in a Ray worker; its reports go to the head's ``_ReportBox``, without waiting for it."""
    _init_worker()
    connect(None if reports is None else (lambda item: reports.put.remote(item)))
    return tagged(fn, job, tag)


def split_even(items: list, parts: int, most: int) -> list[list]:
    """``items`` in order, in contiguous groups of near-equal size: at least ``parts`` groups where there
    are enough items (one per worker), more where a group would hold over ``most``."""
    if not items:
        return []
    n = min(len(items), max(parts, -(-len(items) // most)))
    size, extra = divmod(len(items), n)
    out, at = [], 0
    for k in range(n):
        step = size + (k < extra)
        out.append(items[at : at + step])
        at += step
    return out


EXECUTORS = ("local", "ray")


def make_executor(
    workers: int | None = None, kind: str = "local", address: str | None = None, stall: float | None = None
) -> Executor:
    """An executor of ``kind``: ``local`` (``workers`` processes, default one per core; in-process
    for 1) or ``ray`` (a local Ray with ``workers`` CPUs, or the cluster at ``address``); ``stall``
    (default ``stall_seconds()``) is how long a job may be silent before it is stopped."""
    if workers is not None and workers < 1:
        raise ValueError(f"--workers: {workers} is not allowed; it must be at least 1")
    if stall is not None:
        stall_seconds(stall)  # refused before anything starts
    if kind == "ray":
        return RayExecutor(workers, address, stall=stall)
    if kind != "local":
        raise ValueError(f"--executor: {kind!r} is not allowed; allowed: {', '.join(EXECUTORS)}")
    n = workers if workers is not None else (os.cpu_count() or 1)
    return SerialExecutor() if n == 1 else LocalExecutor(n, stall)
