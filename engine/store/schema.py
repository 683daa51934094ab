"""The store's SQLite schema, its version, and the migrations from each older version.

A store made by an older Currigraph is brought up to date when it is opened, each step in
the transaction that sets the new version, without losing a number;
``tests/test_store.py`` migrates stores of every older version.
"""

from __future__ import annotations

import json
import sqlite3

__all__ = ["MIGRATIONS", "SCHEMA", "SCHEMA_VERSION"]

SCHEMA_VERSION = 9
"""Version 2 renamed the run charged with the design cost ``vanilla_full_cost`` -> ``vanilla_design_cost``;
version 3 keeps each model file's SHA-256 in its training row; version 4 adds leases; version 5 keeps each
stage's working seconds (``progress.worked``), which a pause between a cancel and a resume does not add to,
and the steps its longest unfinished job has left (``progress.critical``); and the ``live`` table, the curves
of the jobs in flight; version 6 keeps each grid training's training metrics (``trainings.metrics``), one row
per update, as SB3's logger records them; version 7 keeps where a stage's measured pace starts in this session
(``progress.paced_worked``, ``progress.paced_steps``: its working seconds and steps at its first report of steps),
so a process's start is not read as the pace of its training; version 8 keeps each experiment's tags and note
(``experiments.tags``, a JSON list, and ``experiments.note``), set by editors on the Experiments page; version 9
keeps the paces a few timed seconds of training measured (``probes``), which a first estimate goes at before
the store holds a training of that environment."""

SCHEMA = """
CREATE TABLE experiments (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    name TEXT NOT NULL,
    spec TEXT NOT NULL,
    spec_hash TEXT NOT NULL,
    status TEXT NOT NULL,
    error TEXT,
    summary TEXT,
    worker_pid INTEGER,
    created REAL NOT NULL,
    updated REAL NOT NULL,
    tags TEXT,
    note TEXT
);
CREATE INDEX experiments_hash ON experiments(spec_hash);
CREATE TABLE progress (
    experiment_id INTEGER NOT NULL REFERENCES experiments(id) ON DELETE CASCADE,
    stage TEXT NOT NULL,
    done INTEGER NOT NULL,
    total INTEGER NOT NULL,
    steps_done INTEGER NOT NULL,
    steps_total INTEGER NOT NULL,
    started REAL NOT NULL,
    updated REAL NOT NULL,
    worked REAL,
    critical INTEGER,
    paced_worked REAL,
    paced_steps INTEGER,
    PRIMARY KEY (experiment_id, stage)
);
CREATE TABLE tasks (
    experiment_id INTEGER NOT NULL REFERENCES experiments(id) ON DELETE CASCADE,
    stage TEXT NOT NULL,
    seed INTEGER NOT NULL,
    combination TEXT NOT NULL,
    state TEXT NOT NULL,
    updated REAL NOT NULL,
    PRIMARY KEY (experiment_id, stage, seed, combination)
);
CREATE TABLE trainings (
    key TEXT PRIMARY KEY,
    environment TEXT NOT NULL,
    combination TEXT NOT NULL,
    algorithm TEXT NOT NULL,
    seed INTEGER NOT NULL,
    timesteps INTEGER NOT NULL,
    curve TEXT NOT NULL,
    seconds REAL NOT NULL,
    created REAL NOT NULL,
    model_sha256 TEXT,
    metrics TEXT
);
CREATE TABLE evaluations (
    training_key TEXT NOT NULL REFERENCES trainings(key),
    evaluated_on TEXT NOT NULL,
    episodes INTEGER NOT NULL,
    seed INTEGER NOT NULL,
    reward REAL NOT NULL,
    returns TEXT NOT NULL,
    steps INTEGER NOT NULL,
    created REAL NOT NULL,
    PRIMARY KEY (training_key, evaluated_on, episodes, seed)
);
CREATE TABLE plans (
    experiment_id INTEGER NOT NULL REFERENCES experiments(id) ON DELETE CASCADE,
    seed INTEGER NOT NULL,
    plan TEXT NOT NULL,
    PRIMARY KEY (experiment_id, seed)
);
CREATE TABLE leases (
    key TEXT PRIMARY KEY,
    owner INTEGER NOT NULL,
    heartbeat REAL NOT NULL
);
CREATE TABLE live (
    experiment_id INTEGER NOT NULL REFERENCES experiments(id) ON DELETE CASCADE,
    stage TEXT NOT NULL,
    label TEXT NOT NULL,
    steps INTEGER NOT NULL,
    curve TEXT NOT NULL,
    updated REAL NOT NULL,
    PRIMARY KEY (experiment_id, stage, label)
);
CREATE TABLE runs (
    experiment_id INTEGER NOT NULL REFERENCES experiments(id) ON DELETE CASCADE,
    seed INTEGER NOT NULL,
    kind TEXT NOT NULL,
    result TEXT NOT NULL,
    created REAL NOT NULL,
    PRIMARY KEY (experiment_id, seed, kind)
);
CREATE TABLE probes (
    environment TEXT NOT NULL,
    algorithm TEXT NOT NULL,
    trainer TEXT NOT NULL,
    steps INTEGER NOT NULL,
    seconds REAL NOT NULL,
    created REAL NOT NULL,
    PRIMARY KEY (environment, algorithm, trainer)
);
"""


_RENAMED_IN_2 = {
    "vanilla_full_cost": "vanilla_design_cost",
    "improvement_full_cost": "improvement_design_cost",
    "design_timesteps": "design_cost",
}


def _to_version_2(db: sqlite3.Connection) -> None:
    """One name per concept: the run, the improvement and the summary figure of the design cost."""
    db.execute("UPDATE runs SET kind = 'vanilla_design_cost' WHERE kind = 'vanilla_full_cost'")
    rename = lambda d: {_RENAMED_IN_2.get(k, k): v for k, v in d.items()}  # noqa: E731
    for experiment_id, text in db.execute("SELECT id, summary FROM experiments WHERE summary IS NOT NULL").fetchall():
        summary = rename(json.loads(text))
        summary["per_seed"] = [rename(row) for row in summary.get("per_seed", [])]
        db.execute("UPDATE experiments SET summary = ? WHERE id = ?", (json.dumps(summary), experiment_id))


def _to_version_3(db: sqlite3.Connection) -> None:
    """Model checksums: older rows get NULL, and their files are then trusted as before."""
    columns = {row[1] for row in db.execute("PRAGMA table_info(trainings)")}
    if "model_sha256" not in columns:
        db.execute("ALTER TABLE trainings ADD COLUMN model_sha256 TEXT")


def _to_version_4(db: sqlite3.Connection) -> None:
    """Leases: which process works on which training or evaluation right now."""
    db.execute(
        "CREATE TABLE IF NOT EXISTS leases (key TEXT PRIMARY KEY, owner INTEGER NOT NULL, heartbeat REAL NOT NULL)"
    )


def _to_version_5(db: sqlite3.Connection) -> None:
    """Per stage, working seconds and the steps its longest unfinished job has left; NULL (unknown) in older rows.

    Readers take updated − started for an unknown ``worked``, and no critical path for an unknown ``critical``.
    """
    columns = {row[1] for row in db.execute("PRAGMA table_info(progress)")}
    if "worked" not in columns:
        db.execute("ALTER TABLE progress ADD COLUMN worked REAL")
    if "critical" not in columns:
        db.execute("ALTER TABLE progress ADD COLUMN critical INTEGER")
    db.execute(
        "CREATE TABLE IF NOT EXISTS live (experiment_id INTEGER NOT NULL REFERENCES experiments(id) "
        "ON DELETE CASCADE, stage TEXT NOT NULL, label TEXT NOT NULL, steps INTEGER NOT NULL, curve TEXT NOT NULL, "
        "updated REAL NOT NULL, PRIMARY KEY (experiment_id, stage, label))"
    )


def _to_version_6(db: sqlite3.Connection) -> None:
    """Training metrics per grid training; NULL in older rows, which readers give as no metrics (``[]``)."""
    columns = {row[1] for row in db.execute("PRAGMA table_info(trainings)")}
    if "metrics" not in columns:
        db.execute("ALTER TABLE trainings ADD COLUMN metrics TEXT")


def _to_version_7(db: sqlite3.Connection) -> None:
    """Where each stage's measured pace starts in this session; NULL in older rows, whose readers measure the
    pace over all the stage's working seconds, as before."""
    columns = {row[1] for row in db.execute("PRAGMA table_info(progress)")}
    if "paced_worked" not in columns:
        db.execute("ALTER TABLE progress ADD COLUMN paced_worked REAL")
    if "paced_steps" not in columns:
        db.execute("ALTER TABLE progress ADD COLUMN paced_steps INTEGER")


def _to_version_8(db: sqlite3.Connection) -> None:
    """Each experiment's tags and note; NULL in older rows, which readers give as no tags and no note."""
    columns = {row[1] for row in db.execute("PRAGMA table_info(experiments)")}
    if "tags" not in columns:
        db.execute("ALTER TABLE experiments ADD COLUMN tags TEXT")
    if "note" not in columns:
        db.execute("ALTER TABLE experiments ADD COLUMN note TEXT")


def _to_version_9(db: sqlite3.Connection) -> None:
    """The timed probes; an older store has none, and its estimates go as before."""
    db.execute(
        "CREATE TABLE IF NOT EXISTS probes (environment TEXT NOT NULL, algorithm TEXT NOT NULL, trainer TEXT NOT NULL, "
        "steps INTEGER NOT NULL, seconds REAL NOT NULL, created REAL NOT NULL, "
        "PRIMARY KEY (environment, algorithm, trainer))"
    )


MIGRATIONS = {
    1: _to_version_2,
    2: _to_version_3,
    3: _to_version_4,
    4: _to_version_5,
    5: _to_version_6,
    6: _to_version_7,
    7: _to_version_8,
    8: _to_version_9,
}
"""From schema version N to N + 1, each run inside the one transaction that sets the new version."""
