"""An experiment's life, in one place: start or resume a run, queue, claim, cancel, serve, and orphans.

The store records ``running`` (or ``cancelling``) with the pid of the process that runs
the experiment. If that process dies by ``kill -9``, a crash or a reboot, nothing updates
the row, so each reader (``engine list`` and ``show``, the Experiments and Runs pages)
asks this module instead of the raw column: the status it shows, whether it is still
active (worth polling, not deletable) and how to resume it. The CLI's ``run`` and
``worker`` and the dashboard's buttons go through the same functions, so they cannot
drift apart. (The work itself is leased per training in ``engine.running.pipeline``.)
"""

from __future__ import annotations

import contextlib
import os
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from typing import Any

from engine.errors import SpecError, StoreError
from engine.running.launcher import process_alive
from engine.store.database import Store

__all__ = [
    "ACTIVE",
    "INTERRUPTED",
    "cancel",
    "is_active",
    "launch",
    "mark_failed",
    "owner_gone",
    "resume",
    "serve",
    "shown_status",
    "start_run",
]

ACTIVE = ("queued", "running", "cancelling")
"""The statuses of an experiment that is not finished and has a live owner (or waits for one)."""
INTERRUPTED = "interrupted"
"""What a ``running`` or ``cancelling`` experiment whose process is gone is shown as; never stored."""


def owner_gone(experiment: Mapping[str, Any]) -> bool:
    """Whether the experiment says it runs but the process that ran it has died (a zombie counts as dead)."""
    if experiment["status"] not in ("running", "cancelling"):
        return False
    pid = experiment.get("worker_pid")
    return pid != os.getpid() and not process_alive(pid)


def shown_status(experiment: Mapping[str, Any]) -> str:
    """The status to show: the stored one, except ``interrupted`` for a run whose process has died."""
    return INTERRUPTED if owner_gone(experiment) else experiment["status"]


def is_active(experiment: Mapping[str, Any]) -> bool:
    """Whether the experiment is queued or run by a live process: pages poll it, and Delete waits for it."""
    return shown_status(experiment) in ACTIVE


def resume(store: Store, experiment_id: int) -> bool:
    """Queue a cancelled, failed or interrupted experiment again; it resumes from what is stored.

    Returns whether it was requeued (False when it is done, queued, or run by a live process).
    """
    exp = store.experiment(experiment_id)
    if owner_gone(exp):
        return store.requeue(experiment_id, ("running", "cancelling"))
    return store.requeue(experiment_id, ("cancelled", "failed"))


def start_run(store: Store, spec: Mapping[str, Any], spec_hash: str, pid: int) -> tuple[int, bool, str]:
    """Claim for ``pid`` this spec's newest experiment, or a new one; (id, created, its status before).

    Find, claim and create are one transaction (``Store.find_or_create_experiment``), so
    two heads started together on one spec, or resuming one experiment together, run it once.

    Raises
    ------
    SpecError
        If a live process other than ``pid`` runs that experiment right now.
    """
    experiment_id, created, exp = store.find_or_create_experiment(dict(spec), spec_hash, pid, process_alive)
    if not created and exp["status"] in ("running", "cancelling") and exp["worker_pid"] != pid and not owner_gone(exp):
        raise SpecError(
            [("spec", f"experiment {experiment_id} is being run by process {exp['worker_pid']} right now")],
            subject=None,
        )
    return experiment_id, created, "new" if created else shown_status(exp)


def launch(store: Store, spec: Mapping[str, Any], spec_hash: str) -> tuple[int, str]:
    """Queue a spec for a worker, or find it queued, running or done already; (id, what happened).

    What happened is one of ``Store.queue_spec``'s answers: ``queued``, ``requeued``,
    ``attached`` or ``done``. A spec that an ``engine run`` runs now is attached to, not
    queued twice.
    """
    return store.queue_spec(dict(spec), spec_hash, process_alive)


def cancel(store: Store, experiment_id: int) -> bool:
    """Ask a queued or running experiment to stop; whether it was asked (its runner stops at the next job)."""
    return store.request_cancel(experiment_id)


def mark_failed(store: Store, experiment_id: int, err: BaseException) -> None:
    """Record why a run died, unless it already says (or the experiment was deleted meanwhile)."""
    with contextlib.suppress(StoreError):
        if store.experiment(experiment_id)["status"] in ("running", "cancelling"):
            store.set_status(experiment_id, "failed", error="".join(traceback.format_exception(err))[-8000:])


def serve(
    store: Store,
    run_one: Callable[[int], None],
    *,
    once: bool = False,
    idle_exit: float = 0.0,
    poll: float = 1.0,
    cancelled: type[BaseException] = Exception,
) -> int:
    """Claim queued experiments one at a time and run each with ``run_one`` until idle; the exit status.

    A run that raises is marked failed with its error and the queue goes on; ``cancelled``
    (the executors' ``Cancelled``) is a run stopped on request. Returns after one pass with
    ``once``, or after ``idle_exit`` seconds with nothing queued (0: never).
    """
    idle_since = time.monotonic()
    while True:
        experiment_id = store.claim_queued(os.getpid())
        if experiment_id is None:
            if once or (idle_exit and time.monotonic() - idle_since >= idle_exit):
                return 0
            time.sleep(poll)
            continue
        print(f"experiment {experiment_id}: started", file=sys.stderr, flush=True)
        try:
            run_one(experiment_id)
            print(f"experiment {experiment_id}: done", file=sys.stderr, flush=True)
        except cancelled:
            print(f"experiment {experiment_id}: cancelled", file=sys.stderr, flush=True)
        except SpecError as err:
            store.set_status(experiment_id, "failed", error=str(err))
            print(f"experiment {experiment_id} failed: {err}", file=sys.stderr, flush=True)
        except Exception as err:  # the run is marked failed with its traceback; keep serving the queue
            print(f"experiment {experiment_id} failed: {err}", file=sys.stderr, flush=True)
            mark_failed(store, experiment_id, err)
        idle_since = time.monotonic()
