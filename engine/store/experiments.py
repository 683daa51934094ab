"""The experiments part of the store: experiment rows, their statuses, the queue and who runs what.

Creating, finding and claiming an experiment (``find_or_create_experiment``, ``queue_spec``,
``claim_queued``) are each one transaction, so two heads or a head and a worker never both
run one; the ``Store`` of ``database`` composes this part with the others.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from engine.errors import CorruptRow, SpecError, StoreError
from engine.inputs import name_issue, printable
from engine.store.rows import STATUSES, decoded

__all__ = ["MAX_NOTE_LENGTH", "MAX_TAGS", "Experiments", "annotation_problems"]


class Experiments:
    """The ``Store``'s experiment rows: create, find, claim, queue, cancel, requeue and delete them."""

    root: Path
    _db: sqlite3.Connection
    _tx: Callable[[], AbstractContextManager[sqlite3.Connection]]

    # --- experiments ------------------------------------------------------------------

    def create_experiment(self, spec: dict, spec_hash: str, status: str = "queued") -> int:
        """Add an experiment and return its id."""
        now = time.time()
        with self._tx() as db:
            cur = db.execute(
                "INSERT INTO experiments (name, spec, spec_hash, status, created, updated) VALUES (?, ?, ?, ?, ?, ?)",
                (spec["name"], json.dumps(spec), spec_hash, status, now, now),
            )
            return int(cur.lastrowid)

    def find_or_create_experiment(
        self, spec: dict, spec_hash: str, pid: int, alive: Callable[[int], bool]
    ) -> tuple[int, bool, dict[str, Any]]:
        """Claim this spec's newest experiment for ``pid``, or create one run by it, in one transaction.

        The claim is one conditional update: the experiment becomes ``running`` by ``pid``
        unless a live process other than ``pid`` runs it (``alive`` tells), so two heads
        started together, or resuming one interrupted, cancelled or failed experiment
        together, never both run it. Returns (id, created, the row as it was found); a row
        still ``running`` or ``cancelling`` by another live pid was not claimed.
        """
        now = time.time()
        with self._tx() as db:
            row = _newest(db, spec_hash)
            if row is not None:
                try:
                    decoded(row["spec"], "")
                except CorruptRow:  # this spec's hash names the row, so its own text restores a damaged spec
                    db.execute("UPDATE experiments SET spec = ? WHERE id = ?", (json.dumps(spec), row["id"]))
                    row = db.execute("SELECT * FROM experiments WHERE id = ?", (row["id"],)).fetchone()
                found = _experiment_row(row, tolerant=True)  # a damaged summary is recomputed by the run
                owner = found["worker_pid"]
                if found["status"] in ("running", "cancelling") and owner != pid and alive(owner):
                    return found["id"], False, found
                db.execute(
                    "UPDATE experiments SET status = 'running', worker_pid = ?, error = NULL, updated = ? WHERE id = ?",
                    (pid, now, found["id"]),
                )
                return found["id"], False, found
            cur = db.execute(
                "INSERT INTO experiments (name, spec, spec_hash, status, worker_pid, created, updated) "
                "VALUES (?, ?, ?, 'running', ?, ?, ?)",
                (spec["name"], json.dumps(spec), spec_hash, pid, now, now),
            )
            experiment_id = int(cur.lastrowid)
        return experiment_id, True, self.experiment(experiment_id)

    def queue_spec(self, spec: dict, spec_hash: str, alive: Callable[[int], bool]) -> tuple[int, str]:
        """Queue this spec, unless its newest experiment is queued, running or done; (id, what happened).

        What happened is ``"queued"`` (a new experiment), ``"requeued"`` (a cancelled, failed
        or interrupted one, to resume), ``"attached"`` (queued, or run by a live process,
        right now) or ``"done"``. One transaction, so a launch racing an ``engine run`` of
        the same spec never makes a second experiment of it.
        """
        now = time.time()
        with self._tx() as db:
            row = _newest(db, spec_hash)
            if row is not None:
                found = _experiment_row(row)
                status, owner = found["status"], found["worker_pid"]
                if status == "done":
                    return found["id"], "done"
                if status == "queued" or (status in ("running", "cancelling") and alive(owner)):
                    return found["id"], "attached"
                db.execute(
                    "UPDATE experiments SET status = 'queued', worker_pid = NULL, error = NULL, updated = ? "
                    "WHERE id = ?",
                    (now, found["id"]),
                )
                return found["id"], "requeued"
            cur = db.execute(
                "INSERT INTO experiments (name, spec, spec_hash, status, created, updated) "
                "VALUES (?, ?, ?, 'queued', ?, ?)",
                (spec["name"], json.dumps(spec), spec_hash, now, now),
            )
            return int(cur.lastrowid), "queued"

    def find_experiment(self, spec_hash: str) -> int | None:
        """The newest experiment with this spec hash, if any."""
        row = _newest(self._db, spec_hash)
        return None if row is None else int(row["id"])

    def experiment(self, experiment_id: int) -> dict[str, Any]:
        """One experiment: id, name, spec, spec_hash, status, error, summary, created, updated.

        Raises
        ------
        StoreError
            If no experiment has that id.
        """
        row = self._db.execute("SELECT * FROM experiments WHERE id = ?", (experiment_id,)).fetchone()
        if row is None:
            raise StoreError(f"no experiment with id {experiment_id} in {self.root}")
        return _experiment_row(row)

    def experiments(self) -> list[dict[str, Any]]:
        """Every experiment, newest first."""
        rows = self._db.execute("SELECT * FROM experiments ORDER BY created DESC, id DESC").fetchall()
        return [_experiment_row(r, tolerant=True) for r in rows]  # one damaged row does not hide the others

    def set_status(self, experiment_id: int, status: str, error: str | None = None) -> None:
        """Set an experiment's status (and its error text, cleared unless given)."""
        if status not in STATUSES:
            raise ValueError(f"status {status!r} is not one of {STATUSES}")
        self._db.execute(
            "UPDATE experiments SET status = ?, error = ?, updated = ? WHERE id = ?",
            (status, error, time.time(), experiment_id),
        )

    def request_cancel(self, experiment_id: int) -> bool:
        """Ask the worker running the experiment to stop; queued ones are cancelled at once."""
        with self._tx() as db:
            status = self.experiment(experiment_id)["status"]
            new = {"queued": "cancelled", "running": "cancelling"}.get(status)
            if new:
                db.execute(
                    "UPDATE experiments SET status = ?, updated = ? WHERE id = ?", (new, time.time(), experiment_id)
                )
            return new is not None

    def claim_queued(self, pid: int) -> int | None:
        """Atomically mark the oldest queued experiment running for worker ``pid``; its id or None."""
        with self._tx() as db:
            row = db.execute("SELECT id FROM experiments WHERE status = 'queued' ORDER BY id LIMIT 1").fetchone()
            if row is None:
                return None
            db.execute(
                "UPDATE experiments SET status = 'running', worker_pid = ?, error = NULL, updated = ? WHERE id = ?",
                (pid, time.time(), row["id"]),
            )
            return int(row["id"])

    def set_worker(self, experiment_id: int, pid: int | None) -> None:
        """Record which process runs the experiment."""
        self._db.execute("UPDATE experiments SET worker_pid = ? WHERE id = ?", (pid, experiment_id))

    def set_annotation(self, experiment_id: int, tags: Iterable[str], note: str) -> None:
        """Set an experiment's tags and note (``annotation_problems`` first); its ``updated`` time stays, since
        nothing it computed changed.

        Raises
        ------
        SpecError
            Naming ``tags`` or ``note``, the value and what is allowed, before anything is written.
        StoreError
            If no experiment has that id.
        """
        tags = list(tags)
        if problems := annotation_problems(tags, note):
            raise SpecError(problems, subject="the annotation")
        self.experiment(experiment_id)
        self._db.execute(
            "UPDATE experiments SET tags = ?, note = ? WHERE id = ?",
            (json.dumps(tags) if tags else None, note or None, experiment_id),
        )

    def set_summary(self, experiment_id: int, summary: dict) -> None:
        """Store the experiment's summary (the comparison's aggregates)."""
        self._db.execute(
            "UPDATE experiments SET summary = ?, updated = ? WHERE id = ?",
            (json.dumps(summary), time.time(), experiment_id),
        )

    def delete_experiment(self, experiment_id: int) -> None:
        """Delete an experiment with its plans, runs and progress; grid trainings stay for reuse."""
        self.experiment(experiment_id)
        self._db.execute("DELETE FROM experiments WHERE id = ?", (experiment_id,))

    def requeue(self, experiment_id: int, from_statuses: Iterable[str] = ("cancelled", "failed")) -> bool:
        """Put an experiment back in the queue, to be resumed from what is stored.

        Only an experiment whose status is one of ``from_statuses`` is requeued (atomically);
        its error text and worker are cleared. Returns whether it was requeued.

        Raises
        ------
        StoreError
            If no experiment has that id.
        """
        allowed = list(from_statuses)
        if bad := [s for s in allowed if s not in STATUSES]:
            raise ValueError(f"statuses {bad} are not among {STATUSES}")
        self.experiment(experiment_id)
        marks = ",".join("?" * len(allowed))
        cur = self._db.execute(
            "UPDATE experiments SET status = 'queued', error = NULL, worker_pid = NULL, updated = ? "
            f"WHERE id = ? AND status IN ({marks})",
            (time.time(), experiment_id, *allowed),
        )
        return cur.rowcount > 0


def _newest(db: sqlite3.Connection, spec_hash: str) -> sqlite3.Row | None:
    """The newest experiment row of a spec hash (the one a run, a launch and a lookup of that spec mean)."""
    return db.execute("SELECT * FROM experiments WHERE spec_hash = ? ORDER BY id DESC LIMIT 1", (spec_hash,)).fetchone()


MAX_TAGS = 20
MAX_TAG_LENGTH = 40
MAX_NOTE_LENGTH = 5_000


def annotation_problems(tags: list, note: object) -> list[tuple[str, str]]:
    """What is wrong with an experiment's tags and note, as (field, reason); empty where nothing is.

    At most 20 tags of 1 to 40 characters each, without commas (they separate tags where people type
    them), control characters or lone surrogates, each once; a note of at most 5,000 characters whose
    only control characters are line breaks and tabs.

    >>> annotation_problems(["pendulum", "baseline"], "first try\\nwith 4 seeds")
    []
    >>> for field, reason in annotation_problems(["a,b", ""], 7):
    ...     print(f"{field}: {reason}")
    tags: 'a,b' holds a comma; give tags one by one
    tags: '' is empty; a tag has 1 to 40 characters
    note: must be text, not int
    """
    out = []
    if len(tags) > MAX_TAGS:
        out.append(("tags", f"{len(tags)} tags; at most {MAX_TAGS}"))
    for tag in tags[: MAX_TAGS + 1]:
        shown = printable(str(tag))[:60]
        if not isinstance(tag, str):
            out.append(("tags", f"{shown!r} is not text"))
        elif "," in tag:
            out.append(("tags", f"{shown!r} holds a comma; give tags one by one"))
        elif not 1 <= len(tag.strip()) <= MAX_TAG_LENGTH or tag != tag.strip():
            out.append(
                (
                    "tags",
                    f"{shown!r} is empty; a tag has 1 to {MAX_TAG_LENGTH} characters"
                    if not tag.strip()
                    else f"{shown!r} must have 1 to {MAX_TAG_LENGTH} characters, without spaces around it",
                )
            )
        elif (why := name_issue(tag)) is not None:
            out.append(("tags", f"{shown!r} {why}"))
    if len({t for t in tags if isinstance(t, str)}) < len(tags):
        out.append(("tags", "a tag is given twice"))
    if not isinstance(note, str):
        out.append(("note", f"must be text, not {type(note).__name__}"))
    elif len(note) > MAX_NOTE_LENGTH:
        out.append(("note", f"{len(note):,} characters; at most {MAX_NOTE_LENGTH:,}"))
    elif (why := name_issue(note.replace("\n", " ").replace("\t", " "))) is not None:
        out.append(("note", why.replace("names are plain text", "a note is plain text")))
    return out


def _experiment_row(row: sqlite3.Row, tolerant: bool = False) -> dict[str, Any]:
    """An experiments row decoded; ``tolerant`` keeps a damaged one, its spec empty and ``damaged`` saying why.

    Its ``tags`` are a list and its ``note`` text (empty where none is set, or where its tags are damaged)."""
    out = dict(row)
    try:
        tags = json.loads(out.get("tags") or "[]")
    except ValueError:
        tags = []  # a hint for people: a damaged list of tags is shown as none
    out["tags"] = [t for t in tags if isinstance(t, str)] if isinstance(tags, list) else []
    out["note"] = out.get("note") or ""
    try:
        out["spec"] = decoded(out["spec"], f"experiments {out['id']} spec")
        out["summary"] = decoded(out["summary"], f"experiments {out['id']} summary") if out["summary"] else None
    except CorruptRow as err:
        if not tolerant:
            raise
        out.update(spec={}, summary=None, damaged=str(err))
    return out
