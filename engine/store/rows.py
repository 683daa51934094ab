"""What every part of the store shares: the words its rows use and how a JSON column is read back.

The constants name what the rows hold (an experiment's statuses, what a run must keep, the seed
of a pooled plan); ``decoded`` reads a JSON column or says which row is damaged; ``combo_key``
is the canonical text a combination is stored under; ``_chunks`` splits a long key list into
SQLite-sized ``IN (...)`` lists. They sit below the parts (``experiments``, ``live``, ``leases``,
``blobs``, ``results``) and ``database``, so each can import them without a circle.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

from engine.errors import CorruptRow

__all__ = [
    "POOLED_SEED",
    "RUN_FIELDS",
    "STATUSES",
    "_chunks",
    "combo_key",
    "decoded",
]

STATUSES = ("queued", "running", "cancelling", "cancelled", "done", "failed")
"""What the store records of an experiment's life; readers show ``engine.running.lifecycle.shown_status``."""

RUN_FIELDS = ("eval_reward",)
"""What every stored run holds, its score on the target; a row without it is damaged."""
POOLED_SEED = -1
"""The seed under which a pooled experiment stores its one plan."""


def combo_key(combination: dict[str, float]) -> str:
    """The canonical text of a combination: JSON with sorted names and float values."""
    return json.dumps({k: float(v) for k, v in sorted(combination.items())}, separators=(",", ":"))


def decoded(text: object, where: str, kind: type | tuple[type, ...] = dict, need: tuple[str, ...] = ()) -> Any:
    """A JSON column's value, or ``CorruptRow`` naming the table, the key and the problem.

    >>> decoded('{"a": 1}', "runs (1, 0, 'vanilla') result", need=("a",))
    {'a': 1}
    >>> decoded("{oops", "plans (1, 0) plan")
    Traceback (most recent call last):
    ...
    engine.errors.CorruptRow: the store row plans (1, 0) plan is damaged: not valid JSON (Expecting property name ...
    """
    try:
        value = json.loads(text)  # type: ignore[arg-type]
    except (TypeError, ValueError) as err:
        raise CorruptRow(f"the store row {where} is damaged: not valid JSON ({str(err)[:80]})") from err
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
        raise CorruptRow(f"the store row {where} is damaged: a {type(value).__name__}, not a {names}")
    missing = [k for k in need if k not in value]
    if missing:
        raise CorruptRow(f"the store row {where} is damaged: it lacks {', '.join(missing)}")
    return value


def _chunks(items: list, size: int) -> Iterator[list]:
    for i in range(0, len(items), size):
        yield items[i : i + size]
