"""The live part of the store: how far each stage has come, the curves of jobs in flight, and tasks.

These rows are what the dashboard polls while a worker runs: written often, small, and a
hint only (a damaged live curve is drawn empty); ``worked_seconds`` reads a progress row.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable, Iterable, Mapping
from contextlib import AbstractContextManager
from typing import Any

from engine.errors import CorruptRow
from engine.store.rows import _chunks, decoded

__all__ = ["LiveRows", "worked_seconds"]


class LiveRows:
    """The ``Store``'s progress, live-curve and task rows of running experiments."""

    _db: sqlite3.Connection
    _tx: Callable[[], AbstractContextManager[sqlite3.Connection]]

    # --- progress and tasks -------------------------------------------------------------

    def set_progress(
        self,
        experiment_id: int,
        stage: str,
        done: int,
        total: int,
        steps_done: int,
        steps_total: int,
        worked: float | None = None,
        critical: int | None = None,
        paced: tuple[float, int] | None = None,
    ) -> None:
        """Record how far a stage has come: jobs and env steps, the seconds spent working on it over every
        session (``worked``), the most steps any one of its unfinished jobs has left (``critical``), and where
        its pace is measured from in this session (``paced``: its worked seconds and steps done at its first
        report of steps; None before it, so a process still starting is not taken for a slow training)."""
        now = time.time()
        self._db.execute(
            """INSERT INTO progress (experiment_id, stage, done, total, steps_done, steps_total, started, updated,
                                     worked, critical, paced_worked, paced_steps)
               VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)
               ON CONFLICT (experiment_id, stage) DO UPDATE SET
               done = excluded.done, total = excluded.total, steps_done = excluded.steps_done,
               steps_total = excluded.steps_total, updated = excluded.updated,
               worked = coalesce(excluded.worked, progress.worked), critical = excluded.critical,
               paced_worked = excluded.paced_worked, paced_steps = excluded.paced_steps""",
            (experiment_id, stage, done, total, steps_done, steps_total, now, now, worked, critical)
            + (paced or (None, None)),
        )

    def progress(self, experiment_id: int) -> list[dict[str, Any]]:
        """Each stage's progress, in the order the stages started."""
        rows = self._db.execute(
            "SELECT * FROM progress WHERE experiment_id = ? ORDER BY started, rowid", (experiment_id,)
        ).fetchall()
        return [dict(r) for r in rows]

    def put_live(self, experiment_id: int, stage: str, rows: Iterable[tuple[str, int, list]]) -> None:
        """Record the curves of a stage's jobs in flight, as (label, steps so far, curve so far)."""
        now = time.time()
        with self._tx() as db:
            db.executemany(
                "INSERT OR REPLACE INTO live VALUES (?, ?, ?, ?, ?, ?)",
                [(experiment_id, stage, label, steps, json.dumps(curve), now) for label, steps, curve in rows],
            )

    def clear_live(self, experiment_id: int, labels: Iterable[str] | None = None) -> None:
        """Forget live curves of an experiment (those of ``labels`` only): their jobs' results are stored."""
        if labels is None:
            self._db.execute("DELETE FROM live WHERE experiment_id = ?", (experiment_id,))
            return
        for chunk in _chunks(list(labels), 500):
            self._db.execute(
                f"DELETE FROM live WHERE experiment_id = ? AND label IN ({','.join('?' * len(chunk))})",
                [experiment_id, *chunk],
            )

    def live(self, experiment_id: int) -> list[dict[str, Any]]:
        """The curves of the experiment's unfinished jobs: stage, label, steps, curve, updated (damaged: empty)."""
        rows = self._db.execute(
            "SELECT stage, label, steps, curve, updated FROM live WHERE experiment_id = ? ORDER BY stage, label",
            (experiment_id,),
        ).fetchall()
        out = []
        for r in rows:
            try:
                curve = decoded(r["curve"], f"live ({experiment_id}, {r['label']!r}) curve", list)
            except CorruptRow:
                curve = []  # a hint only: a damaged live curve is drawn empty, the run goes on
            out.append({**dict(r), "curve": curve})
        return out

    def set_tasks(self, experiment_id: int, stage: str, tasks: Iterable[tuple[int, str]], state: str) -> None:
        """Set the state (queued, running, done, failed) of (seed, combination key) tasks of a stage."""
        now = time.time()
        with self._tx() as db:
            db.executemany(
                """INSERT INTO tasks VALUES (?, ?, ?, ?, ?, ?)
                   ON CONFLICT (experiment_id, stage, seed, combination) DO UPDATE SET
                   state = excluded.state, updated = excluded.updated""",
                [(experiment_id, stage, seed, combo, state, now) for seed, combo in tasks],
            )

    def tasks(self, experiment_id: int, stage: str | None = None) -> list[dict[str, Any]]:
        """The tasks of an experiment (optionally of one stage)."""
        query, args = "SELECT * FROM tasks WHERE experiment_id = ?", [experiment_id]
        if stage is not None:
            query, args = query + " AND stage = ?", [*args, stage]
        return [dict(r) for r in self._db.execute(query + " ORDER BY seed, combination", args).fetchall()]


def worked_seconds(row: Mapping[str, Any]) -> float:
    """The seconds a progress row's stage was worked on, over every session (older rows: updated − started)."""
    worked = row.get("worked")
    return float(worked) if worked is not None else max(float(row["updated"]) - float(row["started"]), 0.0)
