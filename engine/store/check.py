"""Check a store, and repair what can be recomputed: ``engine check [--store DIR] [--repair]``.

Three passes, each over the whole store:

1. **Pages.** SQLite's ``integrity_check`` and ``foreign_key_check``. A damaged page is
   reported and never repaired here: restore a backup (or try ``sqlite3 store.db .recover``).
2. **Rows.** Every JSON column is decoded and its shape checked, as the readers do
   (experiments' spec and summary, runs' results, trainings' combinations and curves,
   plans, evaluations' numbers).
3. **Models.** The ``models/`` folder, and each grid training's and run's model file
   against the SHA-256 its row keeps.

``--repair`` drops what a run recomputes: a damaged training (with its evaluations and its
model file), evaluation, plan or run row, and a damaged summary. An experiment that lost a
row is marked ``failed`` with the reason, so Resume (or ``engine run``) recomputes it. An
experiment whose spec is damaged cannot be recomputed, nor can damaged pages or a folder
where a file belongs (or a file where the models folder belongs): those are reported only.

``engine run`` calls ``drop_damaged`` for its own experiment's rows before it starts, so a
damaged row is recomputed there as a bad model file always was.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from engine.errors import CorruptRow
from engine.store.blobs import file_problem, file_sha256, zip_problem
from engine.store.database import Store
from engine.store.rows import RUN_FIELDS, decoded

__all__ = ["Problem", "Report", "check_store", "drop_damaged"]


@dataclass(frozen=True)
class Problem:
    """One thing wrong: where (table and key, or a path), what, and whether ``--repair`` recomputes it."""

    where: str
    what: str
    repairable: bool
    experiment: int | None = None
    key: tuple = ()
    """The row's table and primary key, as ``_drop`` deletes it (empty for what is not a row)."""

    def __str__(self) -> str:
        return f"{self.where}: {self.what}" + ("" if self.repairable else " (not repairable here)")


@dataclass
class Report:
    """What a check found and, with ``repair``, what it dropped."""

    problems: list[Problem] = field(default_factory=list)
    repaired: list[Problem] = field(default_factory=list)

    @property
    def clean(self) -> bool:
        """Whether nothing is left wrong (every problem found was repaired)."""
        return len(self.repaired) == len(self.problems)


def _number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _row_problem(text: object, where: str, kind: type = dict, need: tuple[str, ...] = ()) -> str | None:
    try:
        decoded(text, where, kind, need)
    except CorruptRow as err:
        return str(err).split(" is damaged: ", 1)[-1]
    return None


def _model_problem(path: Path, sha256: str | None) -> tuple[str, bool] | None:
    """What is wrong with a model file, and whether dropping its row (and the file) repairs it; None if fine."""
    if path.is_dir() and not path.is_symlink():
        return f"{path.name} is not a regular file (a folder is in its place); move it away", False
    try:
        if (why := file_problem(path)) is not None:  # its kind and size first: a 4 GB file is never read
            return why, True
        digest = file_sha256(path)
        if sha256 is not None and digest != sha256:
            return f"its model file {path.name} is not the one stored (its SHA-256 differs)", True
        return (why, True) if (why := zip_problem(path, path.name)) is not None else None
    except OSError as err:
        return f"its model file {path.name} cannot be read ({err.strerror or err})", True


def _experiment_problems(store: Store, ids: Iterable[int] | None) -> list[Problem]:
    db = store._db
    query = "SELECT id, spec, summary FROM experiments"
    rows = (
        db.execute(query).fetchall()
        if ids is None
        else [db.execute(query + " WHERE id = ?", (i,)).fetchone() for i in ids]
    )
    out = []
    for row in rows:
        if row is None:
            continue
        if why := _row_problem(row["spec"], "spec"):
            out.append(Problem(f"experiments {row['id']} spec", why, False, row["id"]))
        if row["summary"] is not None and (why := _row_problem(row["summary"], "summary")):
            out.append(Problem(f"experiments {row['id']} summary", why, True, row["id"], ("experiments", row["id"])))
    return out


def _run_problems(store: Store, experiment: int | None) -> list[Problem]:
    where, args = ("", ()) if experiment is None else (" WHERE experiment_id = ?", (experiment,))
    out = []
    for e, seed, kind, result in store._db.execute(f"SELECT experiment_id, seed, kind, result FROM runs{where}", args):
        name = f"runs ({e}, {seed}, {kind!r}) result"
        why = _row_problem(result, name, need=RUN_FIELDS)
        run = None if why else decoded(result, name, need=RUN_FIELDS)
        if run is not None and not _number(run["eval_reward"]):
            why = f"its eval_reward is {type(run['eval_reward']).__name__}, not a number"
        if run is not None and not why and isinstance(run.get("model"), str):
            found = _model_problem(store.models_dir / f"{run['model']}.zip", run.get("model_sha256"))
            if found is not None:
                out.append(Problem(name, found[0], found[1], e, ("runs", e, seed, kind)))
                continue
        if why:
            out.append(Problem(name, why, True, e, ("runs", e, seed, kind)))
    return out


def _plan_problems(store: Store, experiment: int | None) -> list[Problem]:
    where, args = ("", ()) if experiment is None else (" WHERE experiment_id = ?", (experiment,))
    rows = store._db.execute(f"SELECT experiment_id, seed, plan FROM plans{where}", args)
    return [
        Problem(f"plans ({e}, {seed}) plan", why, True, e, ("plans", e, seed))
        for e, seed, plan in rows
        if (why := _row_problem(plan, "plan"))
    ]


def _training_problems(store: Store, keys: Iterable[str] | None) -> list[Problem]:
    db = store._db
    if keys is None:
        rows = db.execute("SELECT key, combination, curve, timesteps, model_sha256, metrics FROM trainings").fetchall()
    else:
        keys = list(keys)
        rows = []
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            rows += db.execute(
                "SELECT key, combination, curve, timesteps, model_sha256, metrics FROM trainings "
                f"WHERE key IN ({','.join('?' * len(chunk))})",
                chunk,
            ).fetchall()
    out = []
    for key, combination, curve, timesteps, sha, metrics in rows:
        why = _row_problem(combination, "combination") or _row_problem(curve, "curve", list)
        if why is None and metrics is not None:
            why = _row_problem(metrics, "metrics", list)
        if why is None and not (isinstance(timesteps, int) and timesteps >= 0):
            why = f"its timesteps are {timesteps!r}, not a count"
        if why is not None:
            out.append(Problem(f"trainings {key}", why, True, key=("trainings", key)))
        elif (found := _model_problem(store.model_path(key), sha)) is not None:
            out.append(Problem(f"trainings {key}", *found, key=("trainings", key)))
    return out


def _evaluation_problems(store: Store, keys: Iterable[str] | None) -> list[Problem]:
    db = store._db
    select = "SELECT training_key, evaluated_on, episodes, seed, reward, returns, steps FROM evaluations"
    if keys is None:
        rows = db.execute(select).fetchall()
    else:
        keys = list(keys)
        rows = []
        for i in range(0, len(keys), 500):
            chunk = keys[i : i + 500]
            rows += db.execute(select + f" WHERE training_key IN ({','.join('?' * len(chunk))})", chunk).fetchall()
    out = []
    for key, on, episodes, seed, reward, returns, steps in rows:
        name = f"evaluations ({key}, {on}, {episodes}, {seed})"
        if not _number(reward):
            why = f"its reward is {type(reward).__name__} {str(reward)[:40]!r}, not a number"
        elif not (isinstance(steps, int) and steps >= 0):
            why = f"its steps are {steps!r}, not a count"
        else:
            why = _row_problem(returns, "returns", list)
        if why:
            out.append(Problem(name, why, True, key=("evaluations", key, on, episodes, seed)))
    return out


def _users(store: Store, key: str) -> set[int]:
    """The done experiments whose grid held training ``key``: same environment, seed and combination.

    A training whose combination is itself damaged is matched on environment and seed.
    """
    row = store._db.execute("SELECT environment, combination, seed FROM trainings WHERE key = ?", (key,)).fetchone()
    if row is None:
        return set()
    query = (
        "SELECT DISTINCT e.id FROM experiments e JOIN tasks t ON t.experiment_id = e.id "
        "WHERE e.status = 'done' AND t.stage = 'grid' AND t.seed = ? "
        "AND json_valid(e.spec) AND json_extract(e.spec, '$.environment') = ?"
    )
    args: tuple = (row["seed"], row["environment"])
    if _row_problem(row["combination"], "combination") is None:
        query, args = query + " AND t.combination = ?", (*args, row["combination"])
    return {r[0] for r in store._db.execute(query, args)}


def _drop(store: Store, problems: list[Problem], mark_users: bool = True) -> list[Problem]:
    """Delete the rows (and model files) of the repairable ``problems``; those dropped.

    With ``mark_users``, a done experiment that lost a row (or whose grid held a dropped
    training) is marked failed with the reason, to be resumed.
    """
    db = store._db
    dropped, touched = [], set()
    for p in problems:
        if not p.repairable:
            continue
        table, *key = p.key
        if table in ("trainings", "evaluations") and mark_users:
            touched |= _users(store, key[0])
        if table == "trainings":
            with store._tx():
                db.execute("DELETE FROM evaluations WHERE training_key = ?", (key[0],))
                db.execute("DELETE FROM trainings WHERE key = ?", (key[0],))
            path = store.model_path(key[0])
            if path.is_file():
                path.unlink()
        elif table == "evaluations":
            db.execute(
                "DELETE FROM evaluations WHERE training_key = ? AND evaluated_on = ? AND episodes = ? AND seed = ?",
                key,
            )
        elif table == "plans":
            db.execute("DELETE FROM plans WHERE experiment_id = ? AND seed = ?", key)
        elif table == "runs":
            db.execute("DELETE FROM runs WHERE experiment_id = ? AND seed = ? AND kind = ?", key)
        elif table == "experiments":  # a summary: the next run recomputes it
            db.execute("UPDATE experiments SET summary = NULL WHERE id = ?", (p.experiment,))
        if p.experiment is not None:
            touched.add(p.experiment)
        dropped.append(p)
    for e in touched if mark_users else ():
        db.execute(
            "UPDATE experiments SET status = 'failed', error = ? WHERE id = ? AND status = 'done'",
            ("damaged store rows were dropped (engine check --repair); resume it to recompute them", e),
        )
    return dropped


def check_store(store: Store, repair: bool = False) -> Report:
    """Check pages, rows and model files of the whole store; with ``repair``, drop what can be recomputed."""
    report = Report()
    pages = [r[0] for r in store._db.execute("PRAGMA integrity_check(20)")]
    if pages != ["ok"]:
        report.problems.append(
            Problem(
                "store.db",
                "damaged database pages: " + "; ".join(pages[:5]) + ". Restore a backup, or try sqlite3's .recover",
                False,
            )
        )
    for table, rowid, parent, _ in store._db.execute("PRAGMA foreign_key_check"):
        report.problems.append(Problem(f"{table} row {rowid}", f"refers to a missing {parent} row", False))
    if problem := store.models_folder_problem():
        report.problems.append(Problem("models", problem, False))
        return report
    rows = [
        *_experiment_problems(store, None),
        *_run_problems(store, None),
        *_plan_problems(store, None),
        *_training_problems(store, None),
        *_evaluation_problems(store, None),
    ]
    report.problems += rows
    if repair:
        report.repaired = _drop(store, rows)
    return report


def drop_damaged(store: Store, experiment_id: int, training_keys: Iterable[str]) -> list[Problem]:
    """Before a run: drop this experiment's damaged rows, and its grid trainings' and evaluations', to recompute.

    Each dropped row is told on stderr. A damaged spec, a folder in a model file's place or
    a file in the models folder's place cannot be recomputed: those raise.

    Raises
    ------
    StoreError
        Naming what cannot be recomputed and what to do.
    """
    from engine.errors import StoreError

    if problem := store.models_folder_problem():
        raise StoreError(f"{str(store.models_dir)!r} {problem}")
    keys = list(training_keys)
    found = [
        *_experiment_problems(store, [experiment_id]),
        *_run_problems(store, experiment_id),
        *_plan_problems(store, experiment_id),
        *_training_problems(store, keys),
        *_evaluation_problems(store, keys),
    ]
    fatal = [p for p in found if not p.repairable]
    if fatal:
        raise StoreError(f"{fatal[0].where}: {fatal[0].what}; engine check --store {str(store.root)!r} lists it")
    for p in found:
        print(f"{p.where}: {p.what}; recomputing it", file=sys.stderr)
    _drop(store, found, mark_users=False)  # this run recomputes them
    return found
