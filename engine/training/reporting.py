"""A job's side of the progress channel: how a training says how far it has come while it runs.

``report(payload)``, called inside a job, reaches the head as the executor's
``on_report(index, payload)`` (``engine.running.executors``). The executor connects the channel in each
worker process (``connect``) and runs each job under its tag (``tagged``); the trainings only
call ``report`` and ``report_steps``, and stepping loops ``heartbeat``. A report is a hint for progress, never a
result; the head also takes each one as a sign that its job is alive (a job silent too long is stopped).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable
from typing import Any

__all__ = ["HEARTBEAT", "STARTED", "connect", "heartbeat", "report", "report_steps", "tagged"]

_report_to: Callable[[Any], None] | None = None  # in a job's process: where ``report`` sends (None: nowhere)
_job_tag: Any = None  # in a job's process: the tag of the job running now
_last_steps_report = 0.0
_last_heartbeat = 0.0
HEARTBEAT = {"alive": True}
"""The payload of ``heartbeat``: no steps, so progress counters pass it by."""
STARTED = {"alive": True, "started": True}
"""The report a job sends as it starts (``tagged``): the head's watch hears it, and hands it to nobody."""


def connect(send: Callable[[Any], None] | None) -> None:
    """Send this process's reports, each a ``(tag, payload)`` pair, to ``send`` (None: nowhere)."""
    global _report_to
    _report_to = send


def report(payload: Any) -> None:
    """From inside a job: tell the head how far it has come (a small, picklable payload); never raises."""
    if _report_to is not None and _job_tag is not None:
        with contextlib.suppress(Exception):  # a full or closed queue loses a hint, never the job
            _report_to((_job_tag, payload))


def report_steps(
    steps: int,
    every: float = 1.0,
    curve: Callable[[], Any] | None = None,
    agents: Callable[[], list[int]] | None = None,
) -> None:
    """From inside a training: its env steps so far, at most once per ``every`` seconds (``report``).

    ``curve()``, called only when a report goes out, gives the episodes since the last one
    (a list of [step, return], or for a batch a dict of such lists by agent); ``agents()``, for a
    batch, each agent's steps (they add up to ``steps``), so a batch shared by several experiments
    tells each its own.
    """
    global _last_steps_report
    now = time.monotonic()
    if _report_to is not None and now - _last_steps_report >= every:
        _last_steps_report = now
        extra = ({"curve": curve()} if curve is not None else {}) | (
            {"agents": [int(a) for a in agents()]} if agents is not None else {}
        )
        report({"steps": int(steps), **extra})


def heartbeat(every: float = 5.0) -> None:
    """From a job's stepping loop (an evaluation, an environment's step): it is alive, at most once per ``every`` s.

    A job with no report for the head's stall limit is stopped; an environment whose ``step`` hangs
    sends none.
    """
    global _last_heartbeat
    if _report_to is not None:
        now = time.monotonic()
        if now - _last_heartbeat >= every:
            _last_heartbeat = now
            report(HEARTBEAT)


def tagged(fn: Callable[[Any], Any], job: Any, tag: Any) -> Any:
    """Run one job with its tag set, so that its ``report`` calls name it; its first report says it started."""
    global _job_tag, _last_steps_report, _last_heartbeat
    _job_tag, _last_steps_report = tag, 0.0
    _last_heartbeat = time.monotonic()
    report(STARTED)  # the head counts a job's silence from here, not from a pool process's start-up
    try:
        return fn(job)
    finally:
        _job_tag = None
