"""Where results live: a SQLite database (WAL) and ``models/<training key>.zip`` in one folder.

- ``database``: the ``Store`` and its queries, model files with their SHA-256, leases;
- ``schema``: the SQLite schema, its version, and the migrations from older versions;
- ``check``: ``engine check``, a store's rows and model files read back and judged;
- ``access``: the editor password of a team dashboard, kept as an scrypt hash in the store folder.

Standard library only. The store's public names are re-exported here: ``from engine.store import Store``.
"""

from engine.store.database import (
    POOLED_SEED,
    RUN_FIELDS,
    SCHEMA_VERSION,
    STATUSES,
    Store,
    combo_key,
    decoded,
    default_store_dir,
    disk_full,
    is_disk_full,
    worked_seconds,
)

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
