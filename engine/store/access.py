"""The editor password of a team dashboard: set once on the server, kept as an scrypt hash in the store.

``python -m engine password`` writes ``editor.scrypt`` into the store folder; the dashboard,
served beyond loopback, lets only a session that signed in with it edit. No plain text is
ever stored, and checks compare in constant time.
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import json
import math
import os
import secrets
import threading
import time
from pathlib import Path

__all__ = [
    "PASSWORD_FILE",
    "SHARED_KEY",
    "TRUSTED_PROXIES_ENV",
    "Throttle",
    "check_password",
    "client_address",
    "has_password",
    "password_generation",
    "set_password",
    "trusted_proxies",
]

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
        "generation": secrets.token_hex(
            16
        ),  # a new one each time: rotating signs every editor out at their next action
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


def password_generation(store_root: str | Path) -> str | None:
    """The token of the store's current editor password (``""`` for one set before tokens were kept); None if none.

    A session signed in under one token may edit only while it is still the store's: a new password
    gets a new random token, so no old session matches it, even after the file was deleted.
    """
    try:
        record = json.loads((Path(store_root) / PASSWORD_FILE).read_text())
        return str(record.get("generation", "")) if isinstance(record, dict) else None
    except (OSError, ValueError):
        return None


class Throttle:
    """How long a sign-in must wait: a per-key back-off after failures, and a cap on checks per second.

    Each key (a session, a client address) may fail ``free`` times; from then on each failure
    doubles its wait, from ``base`` seconds up to ``most``. A key that starts with ``shared:``
    stands for many clients at once (every one whose address the server cannot tell apart), so
    it may fail ``shared_free`` times before the back-off holds them all. A success clears the key. Beside that,
    all keys together get at most ``per_second`` checks a second, since each check costs about
    50 ms of CPU and 16 MB. Thread-safe: Streamlit runs sessions in threads. ``clock`` is for tests.

    >>> t = Throttle(clock=lambda: 0.0)
    >>> [t.fail("a") for _ in range(5)]
    [0.0, 0.0, 1.0, 2.0, 4.0]
    >>> t.wait("a"), t.wait("b")
    (4.0, 0.0)
    """

    def __init__(
        self,
        free: int = 2,
        shared_free: int = 5,
        base: float = 1.0,
        most: float = 300.0,
        per_second: float = 2.0,
        clock=time.monotonic,
    ):
        self.free, self.shared_free, self.base, self.most = free, shared_free, base, most
        self.per_second, self.clock = per_second, clock
        self._failures: dict[str, int] = {}
        self._until: dict[str, float] = {}
        self._last: dict[str, float] = {}
        self._checks: list[float] = []
        self._lock = threading.Lock()

    def wait(self, *keys: str) -> float:
        """Seconds until these keys may try again (0: now); a try that may go ahead is counted against the cap."""
        wait, busy = self.waits(*keys)
        return max(wait, busy)

    def waits(self, *keys: str) -> tuple[float, float]:
        """(this key's back-off, the server-wide cap's wait), in whole seconds rounded up; a try that goes ahead
        (both 0) is counted against the cap."""
        with self._lock:
            now = self.clock()
            self._forget(now)
            wait = max([self._until.get(k, 0.0) - now for k in keys] + [0.0])
            self._checks = [t for t in self._checks if now - t < 1.0]
            busy = 0.0
            if wait <= 0 and len(self._checks) >= self.per_second:
                busy = 1.0 - (now - self._checks[0])
            if wait <= 0 and busy <= 0:
                self._checks.append(now)
            return float(math.ceil(max(wait, 0.0))), float(math.ceil(max(busy, 0.0)))

    def _forget(self, now: float) -> None:
        """Drop the keys whose last failure is ``most`` seconds old: back-off decays, and keys do not pile up."""
        for k in [k for k, t in self._last.items() if now - t > self.most]:
            self._failures.pop(k, None)
            self._until.pop(k, None)
            self._last.pop(k, None)

    def fail(self, *keys: str) -> float:
        """Record a failed check for each key; the longest wait it now has."""
        with self._lock:
            now, longest = self.clock(), 0.0
            for k in keys:
                n = self._failures[k] = self._failures.get(k, 0) + 1
                free = self.shared_free if k.startswith("shared:") else self.free
                delay = 0.0 if n <= free else min(self.most, self.base * 2 ** (n - free - 1))
                self._until[k] = now + delay
                self._last[k] = now
                longest = max(longest, delay)
            return longest

    def succeed(self, *keys: str) -> None:
        """Clear these keys' failures."""
        with self._lock:
            for k in keys:
                self._failures.pop(k, None)
                self._until.pop(k, None)
                self._last.pop(k, None)


SHARED_KEY = "shared:unknown-address"
"""The one back-off key of every client whose address is unknown (loopback, or a proxy nobody trusts)."""
TRUSTED_PROXIES_ENV = "CURRIGRAPH_TRUSTED_PROXIES"
"""Comma-separated addresses of the proxies whose ``X-Forwarded-For`` header is believed."""
_LOOPBACK = frozenset({"127.0.0.1", "::1"})


def trusted_proxies(value: str | None = None) -> frozenset[str]:
    """The addresses in ``CURRIGRAPH_TRUSTED_PROXIES`` (or ``value``), normalized; empty when unset.

    Raises
    ------
    ValueError
        Naming the setting and the entry that is not an IP address.

    >>> sorted(trusted_proxies("127.0.0.1, ::1"))
    ['127.0.0.1', '::1']
    >>> trusted_proxies("proxy.local")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    ValueError: CURRIGRAPH_TRUSTED_PROXIES: 'proxy.local' is not an IP address; ...
    """
    raw = os.environ.get(TRUSTED_PROXIES_ENV, "") if value is None else value
    out = set()
    for entry in (e.strip() for e in raw.split(",")):
        if not entry:
            continue
        try:
            out.add(str(ipaddress.ip_address(entry)))
        except ValueError:
            raise ValueError(
                f"{TRUSTED_PROXIES_ENV}: {entry[:60]!r} is not an IP address; give the proxies' addresses, "
                "comma-separated (for example 127.0.0.1)"
            ) from None
    return frozenset(out)


def client_address(peer: str | None, forwarded_for: str | None, trusted: frozenset[str]) -> str | None:
    """The address a sign-in comes from, or None where it cannot be told apart from others.

    ``peer`` is the connection's own address. Only a peer in ``trusted`` may name the client, by
    ``X-Forwarded-For``: the right-most entry that is not itself a trusted proxy, since a client can
    write any entries it likes to the left. Loopback is one peer, whichever of 127.0.0.1 and ::1 is
    named. A loopback peer that is no trusted proxy is None: every visitor of a same-host proxy
    shares it.

    >>> client_address("10.0.0.5", "6.6.6.6", frozenset())
    '10.0.0.5'
    >>> client_address("127.0.0.1", "1.2.3.4, 203.0.113.9", frozenset({"127.0.0.1"}))
    '203.0.113.9'
    >>> client_address("127.0.0.1", "203.0.113.9", frozenset()) is None
    True
    """
    if peer is None:
        return None
    if (peer in trusted or (peer in _LOOPBACK and trusted & _LOOPBACK)) and forwarded_for:
        for entry in reversed(forwarded_for.split(",")):
            try:
                hop = str(ipaddress.ip_address(entry.strip()))
            except ValueError:
                return None  # a forged or garbled hop: nothing right of it was a client
            if hop not in trusted:
                return None if hop in _LOOPBACK else hop
        return None
    return None if peer in _LOOPBACK else peer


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
