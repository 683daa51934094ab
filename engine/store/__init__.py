"""Where results live: a SQLite database (WAL) and ``models/<training key>.zip`` in one folder.

- ``database``: the ``Store``, one face composed of the parts below, with its connection, migration and disk reserve;
- ``experiments``: experiment rows, their statuses, the queue, cancelling and requeueing;
- ``live``: each stage's progress, the live curves of jobs in flight, and tasks;
- ``leases``: one process per training or evaluation (claim, heartbeat, release);
- ``blobs``: grid trainings and the files beside the rows, model files with their SHA-256 and rollout clips;
- ``results``: evaluations, plans and runs, and the throughputs measured on them;
- ``rows``: what the parts share: the row constants, ``decoded`` JSON columns, ``combo_key``;
- ``schema``: the SQLite schema, its version, and the migrations from older versions;
- ``check``: ``engine check``, a store's rows and model files read back and judged;
- ``access``: the editor password of a team dashboard, kept as an scrypt hash in the store folder.

Standard library only. The store's public names are re-exported here: ``from engine.store import Store``.
"""

from engine.store.database import Store, default_store_dir, disk_full, is_disk_full
from engine.store.live import worked_seconds
from engine.store.rows import POOLED_SEED, RUN_FIELDS, STATUSES, combo_key, decoded
from engine.store.schema import SCHEMA_VERSION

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
