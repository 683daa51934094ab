"""The files part of the store: grid trainings with their model files, run models and rollout clips.

A model file is written atomically (``_write_atomic``: fsynced, then renamed) before its row,
and read back only when its SHA-256 matches the one stored, since loading one runs code.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import sqlite3
import stat
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterable, Mapping
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from engine.errors import CorruptModel, StoreError
from engine.store.rows import _chunks, combo_key, decoded

__all__ = [
    "MODEL_BYTES_LIMIT",
    "MODEL_PARTS",
    "UNPACKED_BYTES_LIMIT",
    "Blobs",
    "_write_atomic",
    "file_problem",
    "file_sha256",
    "zip_problem",
]

_MODEL_NAME = re.compile(r"[A-Za-z0-9_.-]{1,120}")

MODEL_BYTES_LIMIT = 2**30
"""The largest model file a store reads (1 GB): a model this product trains is kilobytes (an MLP) to tens of
megabytes (a CNN). A larger file is refused by its size before a byte of it is read."""


MODEL_PARTS = ("data", "policy.pth")
"""The members every stable-baselines3 model zip holds: its settings (JSON) and its policy's weights."""
UNPACKED_BYTES_LIMIT = 2 * MODEL_BYTES_LIMIT
"""The most a model zip may say it unpacks to (2 GB): more is a zip bomb, whatever its size on disk."""


def file_problem(path: Path) -> str | None:
    """Why a model file cannot be one the store wrote, from what the file system says of it (nothing is
    read); None where it may be.

    It must be a regular file (not a symbolic link, which could lead out of the store, nor a FIFO or a
    device) of at most ``MODEL_BYTES_LIMIT``. Its bytes are then checked against the SHA-256 its row
    keeps, and its zip directory by ``zip_problem``. Raises ``OSError`` where it cannot be looked at.
    """
    info = os.lstat(path)
    if stat.S_ISLNK(info.st_mode):
        return f"its model file {path.name} is a symbolic link, not a file of the store's own"
    if not stat.S_ISREG(info.st_mode):
        return f"its model file {path.name} is not a regular file (a folder, a FIFO, a socket or a device)"
    if info.st_size > MODEL_BYTES_LIMIT:
        limit = MODEL_BYTES_LIMIT / 2**30
        return f"its model file {path.name} is {info.st_size / 2**30:.1f} GB, over the {limit:.0f} GB a model may be"
    return None


def zip_problem(source: Path | bytes, name: str) -> str | None:
    """Why a model file (``source``: its path, or its bytes) is no stable-baselines3 zip that is safe to unpack;
    None where it is.

    Only its directory is read (from the end of the file, a few kilobytes): it must list an SB3 model's
    parts (``MODEL_PARTS``) and unpack to at most ``UNPACKED_BYTES_LIMIT`` in at most 1,000 parts, so
    that loading it cannot fill the memory, whatever its size on disk.
    """
    try:
        with zipfile.ZipFile(io.BytesIO(source) if isinstance(source, bytes) else source) as archive:
            members = archive.infolist()
    except (zipfile.BadZipFile, ValueError, EOFError) as err:
        return f"its model file {name} is not a zip ({str(err)[:80] or type(err).__name__})"
    missing = [part for part in MODEL_PARTS if part not in {m.filename for m in members}]
    if missing:
        return f"its model file {name} is a zip without {', '.join(missing)}: not a stable-baselines3 model"
    unpacked = sum(m.file_size for m in members)
    if unpacked > UNPACKED_BYTES_LIMIT or len(members) > 1_000:
        return (
            f"its model file {name} says it unpacks to {unpacked / 2**30:.1f} GB in {len(members):,} parts, "
            f"over the {UNPACKED_BYTES_LIMIT / 2**30:.0f} GB (and 1,000 parts) a model may be"
        )
    return None


def file_sha256(path: Path) -> str:
    """A file's SHA-256, read 1 MB at a time."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(2**20):
            digest.update(chunk)
    return digest.hexdigest()


class Blobs:
    """The ``Store``'s grid trainings and the files beside its rows: models (with their SHA-256) and clips."""

    root: Path
    models_dir: Path
    _db: sqlite3.Connection
    _tx: Callable[[], AbstractContextManager[sqlite3.Connection]]
    holds: Callable[[sqlite3.Connection, str, int], bool]  # the store's leases (``Leases.holds``)

    def models_folder_problem(self) -> str | None:
        """Why the models folder cannot hold this store's model files (None: it can): a file in its place, or a
        symbolic link that leads out of the store, so that its model files would be written and read elsewhere."""
        folder = self.models_dir
        if folder.is_symlink() and not folder.resolve().is_relative_to(self.root.resolve()):
            return (
                f"is a symbolic link to {str(folder.resolve())!r}, outside the store, where its model files would be "
                "written; replace it with a folder of the store's own"
            )
        if folder.exists() and not folder.is_dir():
            return "is not a folder (a file is in its place); move it away"
        return None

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
        owner: int | None = None,
    ) -> bool:
        """Store a finished grid training; the model file is written first, atomically, and its SHA-256 kept.

        ``metrics`` are its training metrics, one row per update (``training.TrainingMetrics``). With
        ``owner``, only while that process holds the key's lease, checked in the write's own transaction:
        a head paused past its lease, whose work another head took over, writes nothing. Whether it wrote.
        """
        with self._tx() as db:
            if owner is not None and not self.holds(db, key, owner):
                return False
            self._put_training(
                db, key, environment, combination, algorithm, seed, timesteps, curve, seconds, model, metrics
            )
        return True

    def _put_training(
        self, db, key, environment, combination, algorithm, seed, timesteps, curve, seconds, model, metrics
    ):
        _write_atomic(self.model_path(key), model)
        db.execute(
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
            if (why := file_problem(self.model_path(key))) is not None:
                raise CorruptModel(key, why)
            data = self.model_path(key).read_bytes()
        except OSError as err:
            raise CorruptModel(key, f"its model file cannot be read ({err.strerror or err})") from err
        row = self._db.execute("SELECT model_sha256 FROM trainings WHERE key = ?", (key,)).fetchone()
        if row is None:
            raise StoreError(f"no stored training has the key {key}")
        if row[0] is not None and hashlib.sha256(data).hexdigest() != row[0]:
            raise CorruptModel(key, "its model file is not the one stored (its SHA-256 differs)")
        if (why := zip_problem(data, self.model_path(key).name)) is not None:
            raise CorruptModel(key, why)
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
            if (why := file_problem(self.models_dir / f"{name}.zip")) is not None:
                raise StoreError(f"model {name}: {why.removeprefix('its ')}")
            data = (self.models_dir / f"{name}.zip").read_bytes()
        except OSError as err:
            raise StoreError(f"model {name}: its file cannot be read ({err.strerror or err})") from err
        if hashlib.sha256(data).hexdigest() != run.get("model_sha256"):
            raise StoreError(f"model {name}: its file is not the one this store wrote, so it is not offered")
        if (why := zip_problem(data, f"{name}.zip")) is not None:
            raise StoreError(f"model {name}: {why.removeprefix('its ')}")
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
