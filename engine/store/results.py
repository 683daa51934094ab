"""The results part of the store: evaluations of grid trainings, and each experiment's plans and runs.

Also the paces measured on what is stored (``throughput``, ``run_throughput``) and on a few timed
seconds of training (``probe``), which the time estimates use.
"""

from __future__ import annotations

import json
import sqlite3
import time
from collections.abc import Callable, Iterable
from contextlib import AbstractContextManager
from typing import Any

from engine.errors import CorruptRow
from engine.store.rows import RUN_FIELDS, _chunks, decoded

__all__ = ["Results"]


class Results:
    """The ``Store``'s evaluations, plans and runs, and the throughputs measured on them."""

    _db: sqlite3.Connection
    _tx: Callable[[], AbstractContextManager[sqlite3.Connection]]
    holds: Callable[[sqlite3.Connection, str, int], bool]  # the store's leases (``Leases.holds``)
    put_run_model: Callable[[str, bytes], dict[str, str]]  # the store's model files (``Blobs.put_run_model``)

    def put_evaluations(
        self,
        rows: Iterable[tuple[str, str, int, int, float, list[float], int]],
        lease: str | None = None,
        owner: int | None = None,
    ) -> bool:
        """Store evaluations as (training key, evaluated-on combo key, episodes, seed, reward, returns, env steps).

        With ``lease`` and ``owner``, only while that process holds the lease, checked in the write's own
        transaction: a head paused past its lease, whose evaluations another head took over, writes nothing.
        Whether it wrote."""
        now = time.time()
        with self._tx() as db:
            if lease is not None and owner is not None and not self.holds(db, lease, owner):
                return False
            db.executemany(
                "INSERT OR REPLACE INTO evaluations VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                [(k, on, n, s, r, json.dumps(ret), steps, now) for k, on, n, s, r, ret, steps in rows],
            )
        return True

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

    def put_leased_run(
        self, experiment_id: int, seed: int, kind: str, result: dict, lease: str, owner: int, model: tuple | None = None
    ) -> bool:
        """``put_run`` (and, with ``model`` = (name, bytes), its model file first) only while ``owner`` holds
        ``lease``, checked in the write's own transaction: a head paused past its lease, whose run another head
        took over, writes nothing. Whether it wrote."""
        with self._tx() as db:
            if not self.holds(db, lease, owner):
                return False
            if model is not None:
                result = {**result, **self.put_run_model(*model)}
            db.execute(
                "INSERT OR REPLACE INTO runs VALUES (?, ?, ?, ?, ?)",
                (experiment_id, seed, kind, json.dumps(result), time.time()),
            )
        return True

    def runs(self, experiment_id: int) -> dict[tuple[int, str], dict]:
        """The stored runs by (seed, kind)."""
        rows = self._db.execute("SELECT seed, kind, result FROM runs WHERE experiment_id = ?", (experiment_id,))
        return {
            (r[0], r[1]): decoded(r[2], f"runs ({experiment_id}, {r[0]}, {r[1]!r}) result", need=RUN_FIELDS)
            for r in rows
        }

    def first_run_time(self, experiment_id: int) -> float | None:
        """When the experiment's first stored run was written (seconds since the epoch); None where it holds none.

        A run copied from another experiment (a shared vanilla run) counts from its copy's writing."""
        row = self._db.execute("SELECT MIN(created) FROM runs WHERE experiment_id = ?", (experiment_id,)).fetchone()
        return row[0]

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

    def put_probe(self, environment: str, algorithm: str, trainer: str, steps: int, seconds: float) -> None:
        """Keep what a timed probe measured (``engine.training.probe``): the latest per environment, algorithm
        and trainer."""
        if not (steps > 0 and seconds > 0 and seconds < float("inf")):
            raise ValueError(f"a probe needs steps > 0 and 0 < seconds < inf, not {steps!r} and {seconds!r}")
        with self._tx() as db:
            db.execute(
                "INSERT OR REPLACE INTO probes (environment, algorithm, trainer, steps, seconds, created) "
                "VALUES (?, ?, ?, ?, ?, ?)",
                (environment, algorithm, trainer, int(steps), float(seconds), time.time()),
            )

    def probe(self, environment: str, algorithm: str, trainer: str) -> tuple[float, float] | None:
        """(Env steps per second of one training process, seconds timed) of the latest probe; None if none."""
        row = self._db.execute(
            "SELECT steps, seconds FROM probes WHERE environment = ? AND algorithm = ? AND trainer = ?",
            (environment, algorithm, trainer),
        ).fetchone()
        return None if row is None else (row[0] / row[1], row[1])
