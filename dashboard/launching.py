"""Launching experiments from the dashboard: the one-click examples, queueing, resuming, the worker.

The dashboard never trains: it writes a queued experiment to the store and makes sure a
detached ``python -m engine worker`` serves the store.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from dashboard.access import can_edit, require_editor
from engine.running import lifecycle
from engine.running.launcher import PROJECT_ROOT, ensure_worker
from engine.running.launcher import start_probe as _start_probe
from engine.spec import ExperimentSpec
from engine.store import Store

__all__ = [
    "EXAMPLES",
    "LAUNCHED",
    "NO_WORKER_ENV",
    "Example",
    "annotate",
    "cancel",
    "delete",
    "launch",
    "resume",
    "serve_queue",
    "start_probe",
    "start_worker",
]

NO_WORKER_ENV = "CURRIGRAPH_NO_WORKER"
"""Set to 1 to queue experiments without starting a worker, or a probe (the tests do; so can a team that runs
its own)."""


@dataclass(frozen=True)
class Example:
    """A ready-made experiment a first-time user can run with one click."""

    file: str
    title: str
    blurb: str

    @property
    def path(self) -> Path:
        return PROJECT_ROOT / "examples" / self.file

    def spec(self) -> ExperimentSpec:
        return ExperimentSpec.from_file(self.path)


EXAMPLES = (
    Example(
        "pendulum_g_m.yaml",
        "Pendulum: gravity × mass",
        "Swing a pendulum up under stronger gravity and a heavier bob. PPO, 3 × 2 combinations, 3 seeds.",
    ),
    Example(
        "acrobot_torque_mass.yaml",
        "Acrobot: torque × link mass",
        "Swing a two-link chain above the bar with less torque and heavier links. PPO, 3 × 2 combinations, 3 seeds.",
    ),
)


def start_worker(store: Store) -> bool:
    """Make sure a background worker serves the store (unless ``CURRIGRAPH_NO_WORKER=1``); True if one was started."""
    if os.environ.get(NO_WORKER_ENV) == "1":
        return False
    return ensure_worker(store.root)


def start_probe(store: Store, spec: ExperimentSpec, workers: int):
    """Time a few seconds of ``spec``'s training in the background (``engine probe``): the process, or None
    where ``CURRIGRAPH_NO_WORKER=1`` or this session may not edit."""
    if os.environ.get(NO_WORKER_ENV) == "1" or not can_edit():
        return None
    return _start_probe(store.root, spec.to_yaml(), workers)


LAUNCHED = {
    "queued": "Experiment #{id} is queued; a background worker trains it.",
    "requeued": "Experiment #{id} has this exact spec and had stopped; it is queued again and resumes from what "
    "it stored.",
    "attached": "Experiment #{id} has this exact spec and is queued or running right now: this launch follows it "
    "rather than starting it twice.",
    "done": "Experiment #{id} has this exact spec and is done: the same spec and seeds give the same numbers. "
    "Change the name or the seeds for a new experiment.",
}
"""What a launch tells the user, by ``lifecycle.launch``'s answer."""


def launch(store: Store, spec: ExperimentSpec) -> tuple[int, str]:
    """Queue the experiment (or find this spec queued, running or done) and start a worker; (id, what happened).

    What happened is a key of ``LAUNCHED``. A spec that a CLI run or another tab runs now
    is attached to, never queued a second time.

    Raises
    ------
    ReadOnly
        For a viewer of a team dashboard (so for each editing action below).
    """
    require_editor("Launch")
    experiment_id, how = lifecycle.launch(store, spec.to_dict(), spec.spec_hash)
    if how != "done":
        start_worker(store)
    return experiment_id, how


def resume(store: Store, experiment_id: int) -> bool:
    """Queue a cancelled, failed or interrupted experiment again and start a worker; it resumes from the store."""
    require_editor("Resume")
    requeued = lifecycle.resume(store, experiment_id)
    if requeued or store.experiment(experiment_id)["status"] == "queued":
        start_worker(store)
    return requeued


def serve_queue(store: Store) -> bool:
    """Start a worker for experiments that wait in the queue with none to serve them."""
    require_editor("Resume")
    return start_worker(store)


def cancel(store: Store, experiment_id: int) -> bool:
    """Ask a queued or running experiment to stop; whether it was asked."""
    require_editor("Cancel")
    return lifecycle.cancel(store, experiment_id)


def annotate(store: Store, experiment_id: int, tags: str, note: str) -> None:
    """Set an experiment's tags (``tags``: comma-separated, as typed) and note; an editor's action.

    Raises
    ------
    ReadOnly
        For a viewer of a team dashboard.
    SpecError
        Naming ``tags`` or ``note`` where one is not allowed (``store.set_annotation``); nothing is written.
    """
    require_editor("Annotate")
    store.set_annotation(experiment_id, [t.strip() for t in tags.split(",") if t.strip()], note)


def delete(store: Store, experiment_id: int) -> None:
    """Delete an experiment's record, plans, runs and progress; its grid trainings stay for reuse."""
    require_editor("Delete")
    store.delete_experiment(experiment_id)
