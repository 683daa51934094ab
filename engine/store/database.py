"""The store: one SQLite database (WAL mode) and a folder of model files.

Everything the dashboard shows is read from here, while a worker writes. Grid trainings
and evaluations are keyed by what produced them (environment, combination, algorithm,
hyperparameters, steps, seed, code version), so re-running a spec, or a new spec that
shares trainings with an old one, never trains them again.

Layout of a store folder::

    store.db            the database (plus store.db-wal and store.db-shm while open)
    models/<key>.zip    one stable-baselines3 model per grid training
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import sqlite3
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from engine.errors import CorruptModel, CorruptRow, DiskFull, StoreError
from engine.store.schema import MIGRATIONS, SCHEMA, SCHEMA_VERSION

__all__ = [
    "POOLED_SEED",
    "RUN_FIELDS",
    "SCHEMA_VERSION",
    "STATUSES",
    "Store",
    "combo_key",
    "decoded",
    "default_store_dir",
    "disk_full",
    "is_disk_full",
    "worked_seconds",
]

STATUSES = ("queued", "running", "cancelling", "cancelled", "done", "failed")
"""What the store records of an experiment's life; readers show ``engine.running.lifecycle.shown_status``."""

RUN_FIELDS = ("eval_reward",)
"""What every stored run holds, its score on the target; a row without it is damaged."""
POOLED_SEED = -1
_MODEL_NAME = re.compile(r"[A-Za-z0-9_.-]{1,120}")
"""The seed under which a pooled experiment stores its one plan."""


def default_store_dir() -> Path:
    """``$CURRIGRAPH_STORE``, or ``./runs``."""
    return Path(os.environ.get("CURRIGRAPH_STORE") or "runs")


def combo_key(combination: dict[str, float]) -> str:
    """The canonical text of a combination: JSON with sorted names and float values."""
    return json.dumps({k: float(v) for k, v in sorted(combination.items())}, separators=(",", ":"))


class Store:
    """A handle on one store folder; cheap to open, one SQLite connection per handle.

    Parameters
    ----------
    root : path
        The store folder; created with its database when missing, unless ``create`` is False.
    create : bool
        False for readers (``engine list``, ``show``): a missing store is an error, not a new one.

    Raises
    ------
    StoreError
        If ``root`` is a file, the database is not one, or (``create=False``) there is no store.
    """

    def __init__(self, root: str | Path | None = None, *, create: bool = True):
        self.root = Path(root) if root is not None else default_store_dir()
        self.path = self.root / "store.db"
        if self.root.exists() and not self.root.is_dir():
            raise StoreError(f"store {str(self.root)!r} is a file, not a store folder; point --store at a folder")
        if not create and not self.path.is_file():
            raise StoreError(f"no store at {str(self.root)!r} (no store.db there); check --store or CURRIGRAPH_STORE")
        try:
            empty = not create and self.path.stat().st_size == 0
        except OSError:
            empty = False  # gone meanwhile: sqlite reports it below
        if empty:  # a reader never makes a store of an empty file
            raise StoreError(
                f"{str(self.path)!r} is empty (0 bytes): not a Currigraph store (or one still being created); "
                "a reader leaves it as it is"
            )
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise StoreError(f"cannot make the store folder {str(self.root)!r}: {err.strerror or err}") from err
        self.models_dir = self.root / "models"
        try:
            self._db = sqlite3.connect(self.path, timeout=60, isolation_level=None, check_same_thread=False)
            self._db.row_factory = sqlite3.Row
            _until_unlocked(lambda: self._db.execute("PRAGMA journal_mode=WAL"))
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("PRAGMA foreign_keys=ON")
            _until_unlocked(self._migrate)
        except sqlite3.DatabaseError as err:
            if is_disk_full(err):
                raise disk_full(self.root) from err
            raise StoreError(f"{str(self.path)!r} is not a Currigraph store ({err}); point --store elsewhere") from err
        if create:  # a reader never writes; ``engine check`` reports a models folder gone wrong
            if self.models_dir.exists() and not self.models_dir.is_dir():
                raise StoreError(
                    f"{str(self.models_dir)!r} is not a folder (a file is in its place), so no model can be stored; "
                    "move it away and run again (engine check lists what else is wrong)"
                )
            self.models_dir.mkdir(exist_ok=True)
            self._keep_reserve()

    RESERVE_BYTES = 256 * 1024
    """Room kept aside in ``.reserve``: given back when the disk fills, so the failure can still be recorded."""

    def _keep_reserve(self) -> None:
        reserve = self.root / ".reserve"
        try:
            if not reserve.is_file() or reserve.stat().st_size < self.RESERVE_BYTES:
                _write_atomic(reserve, bytes(self.RESERVE_BYTES))
        except OSError:
            pass  # no room for it now: the next writer that finds room keeps it again

    def release_reserve(self) -> None:
        """Give the reserved room back to the disk (it is full): what must be written next gets it."""
        (self.root / ".reserve").unlink(missing_ok=True)

    def close(self) -> None:
        """Close the connection."""
        self._db.close()

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield self._db
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def _migrate(self) -> None:
        version = self._db.execute("PRAGMA user_version").fetchone()[0]
        if version > SCHEMA_VERSION:
            raise StoreError(
                f"store {self.path} has schema version {version}; this Currigraph reads up to {SCHEMA_VERSION}. "
                "Upgrade Currigraph or point --store / CURRIGRAPH_STORE at another folder."
            )
        if version == 0:
            with self._tx() as db:
                if db.execute("PRAGMA user_version").fetchone()[0] == 0:
                    for statement in SCHEMA.split(";"):
                        if statement.strip():
                            db.execute(statement)
                    db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
        elif version < SCHEMA_VERSION:
            with self._tx() as db:
                for step in range(db.execute("PRAGMA user_version").fetchone()[0], SCHEMA_VERSION):
                    MIGRATIONS[step](db)
                db.execute(f"PRAGMA user_version={SCHEMA_VERSION}")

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

    # --- leases: one process per training or evaluation --------------------------------

    LEASE_SECONDS = 120.0
    """A lease whose heartbeat is older than this is taken over, even if its pid looks alive (pid reuse)."""

    def claim(self, keys: Iterable[str], owner: int, alive: Callable[[int], bool]) -> set[str]:
        """Take the lease of every key that no live process holds, in one transaction; the keys taken.

        ``alive`` tells whether a lease holder's pid still runs; a lease of a dead holder,
        or with a stale heartbeat, is taken over. The caller's own leases count as taken.
        """
        keys = list(keys)
        now = time.time()
        taken: set[str] = set()
        with self._tx() as db:
            held = {}
            for chunk in _chunks(keys, 500):
                marks = ",".join("?" * len(chunk))
                held.update(
                    {r[0]: (r[1], r[2]) for r in db.execute(f"SELECT * FROM leases WHERE key IN ({marks})", chunk)}
                )
            for key in keys:
                holder = held.get(key)
                if holder is None or holder[0] == owner or now - holder[1] > self.LEASE_SECONDS or not alive(holder[0]):
                    taken.add(key)
            db.executemany("INSERT OR REPLACE INTO leases VALUES (?, ?, ?)", [(k, owner, now) for k in taken])
        return taken

    def heartbeat(self, owner: int) -> None:
        """Renew every lease ``owner`` holds."""
        self._db.execute("UPDATE leases SET heartbeat = ? WHERE owner = ?", (time.time(), owner))

    def release(self, keys: Iterable[str], owner: int) -> None:
        """Give back ``owner``'s leases of ``keys`` (its work on them is stored, or abandoned)."""
        for chunk in _chunks(list(keys), 500):
            marks = ",".join("?" * len(chunk))
            self._db.execute(f"DELETE FROM leases WHERE owner = ? AND key IN ({marks})", [owner, *chunk])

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

    # --- grid trainings and evaluations -----------------------------------------------

    def model_path(self, key: str) -> Path:
        """Where the model of a grid training lives."""
        return self.models_dir / f"{key}.zip"

    def put_training(
        self,
        key: str,
        *,
        environment: str,
        combination: dict[str, float],
        algorithm: str,
        seed: int,
        timesteps: int,
        curve: list,
        seconds: float,
        model: bytes,
        metrics: list | None = None,
    ) -> None:
        """Store a finished grid training; the model file is written first, atomically, and its SHA-256 kept.

        ``metrics`` are its training metrics, one row per update (``training.TrainingMetrics``).
        """
        _write_atomic(self.model_path(key), model)
        self._db.execute(
            "INSERT OR REPLACE INTO trainings VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            (
                key,
                environment,
                combo_key(combination),
                algorithm,
                seed,
                timesteps,
                json.dumps(curve),
                seconds,
                time.time(),
                hashlib.sha256(model).hexdigest(),
                json.dumps(metrics or []),
            ),
        )

    def trainings(self, keys: Iterable[str]) -> dict[str, dict[str, Any]]:
        """The stored trainings among ``keys``, by key (curve and metrics decoded; no metrics stored: ``[]``)."""
        out = {}
        for chunk in _chunks(list(keys), 500):
            marks = ",".join("?" * len(chunk))
            for r in self._db.execute(f"SELECT * FROM trainings WHERE key IN ({marks})", chunk):
                row = dict(r)
                row["combination"] = decoded(row["combination"], f"trainings {row['key']} combination")
                row["curve"] = decoded(row["curve"], f"trainings {row['key']} curve", list)
                raw = row.get("metrics")
                row["metrics"] = [] if raw is None else decoded(raw, f"trainings {row['key']} metrics", list)
                out[row["key"]] = row
        return out

    def training_costs(self, keys: Iterable[str]) -> dict[str, tuple[int, float]]:
        """The steps and seconds of the stored trainings among ``keys``, by key, without reading their curves."""
        out: dict[str, tuple[int, float]] = {}
        for chunk in _chunks(list(keys), 500):
            marks = ",".join("?" * len(chunk))
            query = f"SELECT key, timesteps, seconds FROM trainings WHERE key IN ({marks})"
            out.update((r[0], (r[1], r[2])) for r in self._db.execute(query, chunk))
        return out

    def training_keys(self, keys: Iterable[str]) -> set[str]:
        """Which of ``keys`` are stored, without reading their curves."""
        found: set[str] = set()
        for chunk in _chunks(list(keys), 500):
            marks = ",".join("?" * len(chunk))
            found.update(r[0] for r in self._db.execute(f"SELECT key FROM trainings WHERE key IN ({marks})", chunk))
        return found

    def read_model(self, key: str) -> bytes:
        """The model file of a stored training, checked against the SHA-256 its row keeps.

        A model file is an SB3 zip with pickled parts: loading one runs code, so a file that
        is not the one this store wrote is refused, never loaded.

        Raises
        ------
        CorruptModel
            If the file is missing or its bytes are not the ones stored (truncated, replaced).
        """
        try:
            data = self.model_path(key).read_bytes()
        except OSError as err:
            raise CorruptModel(key, f"its model file cannot be read ({err.strerror or err})") from err
        row = self._db.execute("SELECT model_sha256 FROM trainings WHERE key = ?", (key,)).fetchone()
        if row is None:
            raise StoreError(f"no stored training has the key {key}")
        if row[0] is not None and hashlib.sha256(data).hexdigest() != row[0]:
            raise CorruptModel(key, "its model file is not the one stored (its SHA-256 differs)")
        return data

    def put_run_model(self, name: str, model: bytes) -> dict[str, str]:
        """Write a curriculum or vanilla run's model as ``models/<name>.zip``; what its run JSON keeps of it."""
        if not _MODEL_NAME.fullmatch(name):
            raise StoreError(f"{name!r} is not a model name (letters, digits, '-', '_' and '.')")
        _write_atomic(self.models_dir / f"{name}.zip", model)
        return {"model": name, "model_sha256": hashlib.sha256(model).hexdigest()}

    def read_run_model(self, run: Mapping[str, Any]) -> bytes:
        """The model of a stored run, checked against the SHA-256 its run JSON keeps (as ``read_model`` does).

        Raises
        ------
        StoreError
            If the run has no model, or its file is missing or not the one this store wrote.
        """
        name = run.get("model")
        if not isinstance(name, str) or not _MODEL_NAME.fullmatch(name):
            raise StoreError("this run kept no model (it ran before runs stored theirs)")
        try:
            data = (self.models_dir / f"{name}.zip").read_bytes()
        except OSError as err:
            raise StoreError(f"model {name}: its file cannot be read ({err.strerror or err})") from err
        if hashlib.sha256(data).hexdigest() != run.get("model_sha256"):
            raise StoreError(f"model {name}: its file is not the one this store wrote, so it is not offered")
        return data

    def put_video(self, name: str, data: bytes) -> None:
        """Store a rollout clip as ``videos/<name>.gif`` (written atomically)."""
        if not _MODEL_NAME.fullmatch(name):
            raise StoreError(f"{name!r} is not a clip name (letters, digits, '-', '_' and '.')")
        (self.root / "videos").mkdir(exist_ok=True)
        _write_atomic(self.root / "videos" / f"{name}.gif", data)

    def video(self, name: str) -> bytes | None:
        """A stored rollout clip, or None."""
        if not _MODEL_NAME.fullmatch(name):
            return None
        try:
            return (self.root / "videos" / f"{name}.gif").read_bytes()
        except OSError:
            return None

    def model_ok(self, key: str) -> bool:
        """Whether the stored training's model file is there and is the one stored."""
        try:
            self.read_model(key)
        except CorruptModel:
            return False
        return True

    def forget_training(self, key: str) -> None:
        """Delete a training, its evaluations and its model file, so that the next run trains it again."""
        with self._tx() as db:
            db.execute("DELETE FROM evaluations WHERE training_key = ?", (key,))
            db.execute("DELETE FROM trainings WHERE key = ?", (key,))
        self.model_path(key).unlink(missing_ok=True)

    def put_evaluations(self, rows: Iterable[tuple[str, str, int, int, float, list[float], int]]) -> None:
        """Store evaluations as (training key, evaluated-on combo key, episodes, seed, reward, returns, env steps)."""
        now = time.time()
        with self._tx() as db:
            db.executemany(
                "INSERT OR REPLACE INTO evaluations VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [(k, on, n, s, r, json.dumps(ret), steps, now) for k, on, n, s, r, ret, steps in rows],
            )

    def evaluation_steps(self, keys: Iterable[str], episodes: int, seed: int) -> dict[tuple[str, str], int]:
        """The env steps each stored evaluation took, as {(training key, evaluated-on combo key): steps}."""
        return self._evaluation_column("steps", keys, episodes, seed)

    def _evaluation_column(self, column: str, keys: Iterable[str], episodes: int, seed: int) -> dict:
        out = {}
        for chunk in _chunks(list(keys), 500):
            marks = ",".join("?" * len(chunk))
            rows = self._db.execute(
                f"SELECT training_key, evaluated_on, {column} FROM evaluations "
                f"WHERE training_key IN ({marks}) AND episodes = ? AND seed = ?",
                [*chunk, episodes, seed],
            )
            for r in rows:
                value = r[2]
                if column != "returns" and (isinstance(value, bool) or not isinstance(value, int | float)):
                    raise CorruptRow(
                        f"the store row evaluations ({r[0]}, {r[1]}) is damaged: its {column} is "
                        f"{type(value).__name__} {str(value)[:40]!r}, not a number"
                    )
                out[(r[0], r[1])] = value
        return out

    def evaluations(self, keys: Iterable[str], episodes: int, seed: int) -> dict[tuple[str, str], float]:
        """Stored mean rewards as {(training key, evaluated-on combo key): reward}."""
        return self._evaluation_column("reward", keys, episodes, seed)

    # --- plans and runs ---------------------------------------------------------------

    def put_plan(self, experiment_id: int, seed: int, plan: dict) -> None:
        """Store the plan of one seed (``POOLED_SEED`` for a pooled experiment)."""
        self._db.execute("INSERT OR REPLACE INTO plans VALUES (?, ?, ?)", (experiment_id, seed, json.dumps(plan)))

    def plans(self, experiment_id: int) -> dict[int, dict]:
        """The stored plans by seed."""
        rows = self._db.execute("SELECT seed, plan FROM plans WHERE experiment_id = ?", (experiment_id,))
        return {r[0]: decoded(r[1], f"plans ({experiment_id}, {r[0]}) plan") for r in rows}

    def put_run(self, experiment_id: int, seed: int, kind: str, result: dict) -> None:
        """Store a curriculum or vanilla run of one seed."""
        self._db.execute(
            "INSERT OR REPLACE INTO runs VALUES (?, ?, ?, ?, ?)",
            (experiment_id, seed, kind, json.dumps(result), time.time()),
        )

    def runs(self, experiment_id: int) -> dict[tuple[int, str], dict]:
        """The stored runs by (seed, kind)."""
        rows = self._db.execute("SELECT seed, kind, result FROM runs WHERE experiment_id = ?", (experiment_id,))
        return {
            (r[0], r[1]): decoded(r[2], f"runs ({experiment_id}, {r[0]}, {r[1]!r}) result", need=RUN_FIELDS)
            for r in rows
        }

    def vanilla_runs(self, keys: Iterable[str]) -> dict[str, dict]:
        """Stored vanilla and domain-randomization runs of any experiment by their key (``keys.vanilla_key``,
        ``keys.randomized_key``; runs stored with one)."""
        out: dict[str, dict] = {}
        for chunk in _chunks(list(set(keys)), 500):
            rows = self._db.execute(
                "SELECT result FROM runs WHERE kind IN ('vanilla', 'vanilla_design_cost', 'domain_randomization') "
                f"AND json_extract(result, '$.key') IN ({','.join('?' * len(chunk))})",
                chunk,
            )
            for (result,) in rows:
                try:
                    run = decoded(result, "runs (a vanilla run) result", need=(*RUN_FIELDS, "key"))
                except CorruptRow:
                    continue  # a damaged copy is not copied again: another one, or a training, stands in
                out.setdefault(run["key"], run)
        return out

    def clear_results(self, experiment_id: int) -> None:
        """Forget an experiment's plans and runs (not its cached trainings), to recompute them."""
        with self._tx() as db:
            db.execute("DELETE FROM plans WHERE experiment_id = ?", (experiment_id,))
            db.execute("DELETE FROM runs WHERE experiment_id = ?", (experiment_id,))

    # --- for the dashboard ------------------------------------------------------------

    def throughput(self, environment: str, algorithm: str | None = None) -> tuple[float, int] | None:
        """Env steps per second of one training process, measured on the stored grid trainings.

        Summed over every stored training of ``environment`` (of ``algorithm`` too, when
        given) on the machine that trained them; the dashboard's time estimates use it.

        Returns
        -------
        (steps per second, number of trainings), or None when no such training is stored.
        """
        query = "SELECT SUM(timesteps), SUM(seconds), COUNT(*) FROM trainings WHERE environment = ? AND seconds > 0"
        args: list[Any] = [environment]
        if algorithm is not None:
            query, args = query + " AND algorithm = ?", [*args, algorithm]
        steps, seconds, count = self._db.execute(query, args).fetchone()
        if not count or not seconds:
            return None
        return float(steps) / float(seconds), int(count)

    def run_throughput(self, environment: str, algorithm: str | None = None) -> tuple[float, int] | None:
        """Env steps per second of one process, measured on the stored curriculum and vanilla runs.

        Runs may train with another trainer than the grid (SB3 agents beside a batched grid), so
        their pace is measured apart from ``throughput``'s. Returns (steps per second, number
        of runs), or None when no run of ``environment`` (and ``algorithm``) is stored.
        """
        query = (
            "SELECT SUM(json_extract(r.result, '$.timesteps')), SUM(json_extract(r.result, '$.seconds')), COUNT(*) "
            "FROM runs r JOIN experiments e ON e.id = r.experiment_id "
            "WHERE json_valid(r.result) AND json_valid(e.spec) AND json_extract(e.spec, '$.environment') = ? "
            "AND json_extract(r.result, '$.seconds') > 0 AND json_extract(r.result, '$.timesteps') > 0"
        )
        args: list[Any] = [environment]
        if algorithm is not None:
            query, args = query + " AND COALESCE(json_extract(e.spec, '$.algorithm'), 'PPO') = ?", [*args, algorithm]
        steps, seconds, count = self._db.execute(query, args).fetchone()
        if not count or not seconds or not isinstance(steps, int | float) or not isinstance(seconds, int | float):
            return None
        return float(steps) / float(seconds), int(count)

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


def decoded(text: object, where: str, kind: type | tuple[type, ...] = dict, need: tuple[str, ...] = ()) -> Any:
    """A JSON column's value, or ``CorruptRow`` naming the table, the key and the problem.

    >>> decoded('{"a": 1}', "runs (1, 0, 'vanilla') result", need=("a",))
    {'a': 1}
    >>> decoded("{oops", "plans (1, 0) plan")
    Traceback (most recent call last):
    ...
    engine.errors.CorruptRow: the store row plans (1, 0) plan is damaged: not valid JSON (Expecting property name ...
    """
    try:
        value = json.loads(text)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise CorruptRow(f"the store row {where} is damaged: not valid JSON ({str(err)[:80]})") from err
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise CorruptRow(f"the store row {where} is damaged: a {type(value).__name__}, not a {names}")
    missing = [k for k in need if k not in value]
    if missing:
        raise CorruptRow(f"the store row {where} is damaged: it lacks {', '.join(missing)}")
    return value


def _newest(db: sqlite3.Connection, spec_hash: str) -> sqlite3.Row | None:
    """The newest experiment row of a spec hash (the one a run, a launch and a lookup of that spec mean)."""
    return db.execute("SELECT * FROM experiments WHERE spec_hash = ? ORDER BY id DESC LIMIT 1", (spec_hash,)).fetchone()


def _experiment_row(row: sqlite3.Row, tolerant: bool = False) -> dict[str, Any]:
    """An experiments row decoded; ``tolerant`` keeps a damaged one, its spec empty and ``damaged`` saying why."""
    out = dict(row)
    try:
        out["spec"] = decoded(out["spec"], f"experiments {out['id']} spec")
        out["summary"] = decoded(out["summary"], f"experiments {out['id']} summary") if out["summary"] else None
    except CorruptRow as err:
        if not tolerant:
            raise
        out.update(spec={}, summary=None, damaged=str(err))
    return out


def worked_seconds(row: Mapping[str, Any]) -> float:
    """The seconds a progress row's stage was worked on, over every session (older rows: updated − started)."""
    worked = row.get("worked")
    return float(worked) if worked is not None else max(float(row["updated"]) - float(row["started"]), 0.0)


def is_disk_full(err: BaseException) -> bool:
    """Whether ``err``, or an error it was raised from, says the disk has no room (SQLITE_FULL, ENOSPC, EDQUOT)."""
    import errno

    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in (errno.ENOSPC, errno.EDQUOT):
            return True
        if isinstance(seen, sqlite3.DatabaseError) and "disk is full" in str(seen):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def disk_full(root: str | Path) -> DiskFull:
    """The error for a full disk under the store ``root``, naming it and the bytes free now."""
    try:
        stat = os.statvfs(root)
        free = f"{stat.f_bavail * stat.f_frsize:,} bytes free"
    except OSError:
        free = "free space unknown"
    return DiskFull(f"the disk holding {str(root)!r} is full ({free}); free space and run again to resume")


def _until_unlocked(step: Callable[[], object], seconds: float = 60.0) -> None:
    """Run ``step``, again while another process holds the lock it needs (up to ``seconds``).

    Two processes opening a new store together both switch it to WAL and create its
    tables; SQLite answers such a switch with "database is locked" at once, without waiting
    out the busy timeout, so the second one retries here.
    """
    deadline = time.monotonic() + seconds
    while True:
        try:
            step()
            return
        except sqlite3.OperationalError as err:
            if "locked" not in str(err) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)


def _chunks(items: list, size: int) -> Iterator[list]:
    for i in range(0, len(items), size):
        yield items[i : i + size]


def _write_atomic(path: Path, data: bytes) -> None:
    if path.is_dir():
        raise StoreError(f"{str(path)!r} is a folder where a model file belongs; move it away and run again")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())  # the bytes reach the disk before the name points at them
        os.replace(tmp, path)
        folder = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(folder)  # and the rename itself survives a power cut
        finally:
            os.close(folder)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
