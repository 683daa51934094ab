"""The editor password of a team dashboard: set once on the server, kept as an scrypt hash in the store.

``python -m engine password`` writes ``editor.scrypt`` into the store folder; the dashboard,
served beyond loopback, lets only a session that signed in with it edit. No plain text is
ever stored, and checks compare in constant time.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import os
from pathlib import Path

__all__ = ["PASSWORD_FILE", "check_password", "has_password", "set_password"]

PASSWORD_FILE = "editor.scrypt"
"""The file in the store folder that holds the editor password's salt and scrypt hash."""
_N, _R, _P = 2**14, 8, 1  # scrypt's cost: about 50 ms and 16 MB per check
MIN_LENGTH = 8


def _hash(password: str, salt: bytes, n: int, r: int, p: int) -> bytes:
    return hashlib.scrypt(password.encode(), salt=salt, n=n, r=r, p=p, maxmem=64 * 2**20, dklen=32)


def set_password(store_root: str | Path, password: str) -> Path:
    """Set (or replace) the editor password of a store; the file written, readable by its owner only.

    Raises
    ------
    ValueError
        If the password is shorter than 8 characters.
    """
    if len(password) < MIN_LENGTH:
        raise ValueError(f"password: {len(password)} characters are too few; use at least {MIN_LENGTH}")
    salt = os.urandom(16)
    record = {
        "kdf": "scrypt",
        "n": _N,
        "r": _R,
        "p": _P,
        "salt": salt.hex(),
        "hash": _hash(password, salt, _N, _R, _P).hex(),
    }
    path = Path(store_root) / PASSWORD_FILE
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        json.dump(record, f)
    return path


def has_password(store_root: str | Path) -> bool:
    """Whether an editor password is set for this store."""
    return (Path(store_root) / PASSWORD_FILE).is_file()


def check_password(store_root: str | Path, password: str) -> bool:
    """Whether ``password`` is the store's editor password; False when none is set or the file is unreadable.

    >>> import tempfile
    >>> with tempfile.TemporaryDirectory() as root:
    ...     _ = set_password(root, "correct horse")
    ...     check_password(root, "correct horse"), check_password(root, "wrong horse")
    (True, False)
    """
    try:
        record = json.loads((Path(store_root) / PASSWORD_FILE).read_text())
        salt, expected = bytes.fromhex(record["salt"]), bytes.fromhex(record["hash"])
        n, r, p = int(record["n"]), int(record["r"]), int(record["p"])
    except (OSError, ValueError, KeyError, TypeError):
        return False
    if record.get("kdf") != "scrypt" or not (2 <= n <= 2**20 and 1 <= r <= 32 and 1 <= p <= 16):
        return False  # a tampered record cannot make a check cost the server its memory
    return hmac.compare_digest(_hash(password, salt, n, r, p), expected)
