"""An experiment's life as every reader must see it: a run whose process died is interrupted, not running.

The store records ``running`` (or ``cancelling``) with the pid of the process that runs
the experiment. If that process dies by ``kill -9``, a crash or a reboot, nothing updates
the row, so each reader (``engine list`` and ``show``, the Experiments and Runs pages)
asks this module instead of the raw column: the status it shows, whether it is still
active (worth polling, not deletable) and how to resume it.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from engine.launcher import process_alive
from engine.store import Store

__all__ = ["ACTIVE", "INTERRUPTED", "is_active", "owner_gone", "resume", "shown_status"]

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
