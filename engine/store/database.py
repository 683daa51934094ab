"""The store: one SQLite database (WAL mode) and a folder of model files.

Everything the dashboard shows is read from here, while a worker writes. Grid trainings
and evaluations are keyed by what produced them (environment, combination, algorithm,
hyperparameters, steps, seed, code version), so re-running a spec, or a new spec that
shares trainings with an old one, never trains them again.

Layout of a store folder::

    store.db            the database (plus store.db-wal and store.db-shm while open)
    models/<key>.zip    one stable-baselines3 model per grid training

``Store`` is composed of one part per concern, each its own module: ``experiments`` (rows,
statuses, the queue), ``live`` (progress, live curves, tasks), ``leases``, ``blobs`` (grid
trainings, model files, clips) and ``results`` (evaluations, plans, runs); what they share
is in ``rows``. Here are the connection, the schema migration and the disk reserve.
"""

from __future__ import annotations

import os
import sqlite3
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from engine.errors import DiskFull, StoreError
from engine.store.blobs import Blobs, _write_atomic
from engine.store.experiments import Experiments
from engine.store.leases import Leases
from engine.store.live import LiveRows
from engine.store.results import Results
from engine.store.schema import MIGRATIONS, SCHEMA, SCHEMA_VERSION

__all__ = [
    "LOCK_SECONDS",
    "Store",
    "default_store_dir",
    "disk_full",
    "is_disk_full",
    "is_locked",
    "locked",
    "read_only_medium",
]


def default_store_dir() -> Path:
    """``$CURRIGRAPH_STORE``, or ``./runs``."""
    return Path(os.environ.get("CURRIGRAPH_STORE") or "runs")


class Store(Experiments, Leases, LiveRows, Blobs, Results):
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
        self.read_only = read_only_medium(self.root)
        """The store is on a read-only medium: it is read as it is (``create=False``), and nothing can write it."""
        if create and self.read_only:
            raise StoreError(
                f"store {str(self.root)!r} is on a read-only file system: this command writes to its store, so give "
                "one it can write (engine list, show and check read a read-only store as it is)"
            )
        try:
            self.root.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise StoreError(f"cannot make the store folder {str(self.root)!r}: {err.strerror or err}") from err
        self.models_dir = self.root / "models"
        try:
            if self.read_only:  # nobody can be writing it: no lock to take and no WAL to switch on (both write)
                self._db = sqlite3.connect(
                    f"{self.path.resolve().as_uri()}?immutable=1",
                    uri=True,
                    isolation_level=None,
                    check_same_thread=False,
                )
                self._db.row_factory = sqlite3.Row
                self._read_only_version()
            else:
                self._db = sqlite3.connect(
                    self.path, timeout=LOCK_SECONDS, isolation_level=None, check_same_thread=False
                )
                self._db.row_factory = sqlite3.Row
                _until_unlocked(lambda: self._db.execute("PRAGMA journal_mode=WAL"))
                self._db.execute("PRAGMA synchronous=NORMAL")
                self._db.execute("PRAGMA foreign_keys=ON")
                _until_unlocked(self._migrate)
        except sqlite3.DatabaseError as err:
            if is_disk_full(err):
                raise disk_full(self.root) from err
            if is_locked(err):
                raise locked(self.root) from err
            raise StoreError(f"{str(self.path)!r} is not a Currigraph store ({err}); point --store elsewhere") from err
        if create:  # a reader never writes; ``engine check`` reports a models folder gone wrong
            if problem := self.models_folder_problem():
                raise StoreError(
                    f"{str(self.models_dir)!r} {problem}; no model is stored until then "
                    "(engine check lists what else is wrong)"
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

    def _read_only_version(self) -> None:
        """A read-only store is read only at this version: one that needs a migration cannot have it."""
        version = self._db.execute("PRAGMA user_version").fetchone()[0]
        if version != SCHEMA_VERSION:
            raise StoreError(
                f"store {self.path} has schema version {version} and is on a read-only file system; this Currigraph "
                f"reads version {SCHEMA_VERSION}, and cannot upgrade a store it cannot write: copy it to a writable "
                "folder and point --store there"
            )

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


LOCK_SECONDS = 60.0
"""How long a write waits for another process's write lock before it gives up (``locked``)."""


def read_only_medium(root: Path) -> bool:
    """Whether ``root`` (or, before it exists, its nearest existing parent) is on a read-only file system."""
    for folder in (root, *root.parents):
        try:
            return bool(os.statvfs(folder).f_flag & os.ST_RDONLY)
        except OSError:
            continue
    return False


def is_locked(err: BaseException) -> bool:
    """Whether ``err`` is SQLite's "database is locked": another process held the write lock past ``LOCK_SECONDS``."""
    return isinstance(err, sqlite3.OperationalError) and "locked" in str(err)


def locked(root: str | Path) -> StoreError:
    """The error for a store whose write lock another process held past ``LOCK_SECONDS``: busy, not damaged."""
    return StoreError(
        f"the store {str(root)!r} is busy: another process has held its write lock for over {LOCK_SECONDS:g} s "
        "(a long write, or a process stopped while writing); nothing is damaged: run again once it is done"
    )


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


def _until_unlocked(step: Callable[[], object], seconds: float | None = None) -> None:
    """Run ``step``, again while another process holds the lock it needs (up to ``seconds``).

    Two processes opening a new store together both switch it to WAL and create its
    tables; SQLite answers such a switch with "database is locked" at once, without waiting
    out the busy timeout, so the second one retries here.
    """
    deadline = time.monotonic() + (LOCK_SECONDS if seconds is None else seconds)
    while True:
        try:
            step()
            return
        except sqlite3.OperationalError as err:
            if "locked" not in str(err) or time.monotonic() > deadline:
                raise
            time.sleep(0.05)
