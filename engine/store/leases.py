"""The leases part of the store: one process per training or evaluation, across processes.

A lease is a row (key, owner pid, heartbeat); ``claim`` takes in one transaction every key
no live process holds, so two heads sharing a store never train the same thing twice.
"""

from __future__ import annotations

import os
import sqlite3
import time
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager

from engine.store.rows import _chunks

__all__ = ["Leases"]


class Leases:
    """The ``Store``'s leases: claim keys for a process, renew them by heartbeat, release them."""

    _db: sqlite3.Connection
    _tx: Callable[[], AbstractContextManager[sqlite3.Connection]]

    # --- leases: one process per training or evaluation --------------------------------

    LEASE_SECONDS = float(os.environ.get("CURRIGRAPH_LEASE_SECONDS") or 120.0)
    """A lease whose heartbeat is older than this is taken over, even if its pid looks alive (pid reuse, or a
    paused head). A head renews its leases every 5 s; ``CURRIGRAPH_LEASE_SECONDS`` sets another bound."""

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

    def holds(self, db: sqlite3.Connection, key: str, owner: int) -> bool:
        """Whether ``owner`` holds the lease of ``key`` now; read in the caller's transaction ``db``."""
        row = db.execute("SELECT owner FROM leases WHERE key = ?", (key,)).fetchone()
        return row is not None and row[0] == owner

    def release_dead(self, alive: Callable[[int], bool]) -> int:
        """Drop every lease whose holder no longer runs (a process killed mid-job); how many."""
        with self._tx() as db:
            dead = [(k, o) for k, o in db.execute("SELECT key, owner FROM leases") if not alive(o)]
            db.executemany("DELETE FROM leases WHERE key = ? AND owner = ?", dead)
        return len(dead)

    def heartbeat(self, owner: int) -> None:
        """Renew every lease ``owner`` holds."""
        self._db.execute("UPDATE leases SET heartbeat = ? WHERE owner = ?", (time.time(), owner))

    def release(self, keys: Iterable[str], owner: int) -> None:
        """Give back ``owner``'s leases of ``keys`` (its work on them is stored, or abandoned)."""
        for chunk in _chunks(list(keys), 500):
            marks = ",".join("?" * len(chunk))
            self._db.execute(f"DELETE FROM leases WHERE owner = ? AND key IN ({marks})", [owner, *chunk])
