"""Reading what users hand in (spec files, uploads, ``engine plan`` inputs) safely, before any validation.

Bytes become text only as UTF-8; YAML becomes data only through a safe loader without
anchors and aliases; and every value is checked for size, depth and integer range without
recursion and without ever building the text of a huge value. ``FrozenModel`` is the base
of the models that then validate it (specs, studies, declared environments).
"""

from __future__ import annotations

import json
import math
import os
import re
import stat
import unicodedata
from collections.abc import Hashable, Mapping
from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ConfigDict

from engine.errors import SpecError, printable

__all__ = [
    "CUSTOM_PREFIX",
    "MAX_DEPTH",
    "MAX_DIGITS",
    "MAX_INT",
    "MAX_NODES",
    "MAX_SPEC_BYTES",
    "FrozenModel",
    "decode_text",
    "is_finite_number",
    "name_issue",
    "parameter_name_issue",
    "printable",
    "read_bounded",
    "read_json_data",
    "read_spec_data",
    "shape_issues",
    "short_repr",
]

CUSTOM_PREFIX = "gym:"
"""The name prefix of a declared custom environment (``engine.envs.custom``): ``gym:`` and its declaration as JSON."""
MAX_SPEC_BYTES = 1_000_000
"""The largest spec file read; a real spec is a few kB."""
MAX_DEPTH = 32
"""The deepest nesting of lists and mappings a spec (or a plan input) may have."""
MAX_NODES = 200_000
"""The most values (numbers, strings, lists, mappings) a spec may hold in all."""
MAX_INT = 2**63 - 1
"""Integers beyond ±this are refused: none is meaningful, and past ±1e308 they do not even fit a float."""
MAX_DIGITS = 400
"""The longest run of digits a spec or plan input may hold: refused before parsing, since Python refuses to
turn more than 4,300 digits into an int (and a float of 400 digits is already past 1e308)."""
_LONG_DIGITS = re.compile(rf"(?<![0-9])[0-9]{{{MAX_DIGITS + 1}}}")


class _SpecLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` without anchors and aliases, and with a bounded depth.

    An alias repeats a value without writing it out, so 400 bytes of nested aliases expand
    to billions of values (a "billion laughs" bomb); no spec needs one.
    """

    depth = 0

    def construct_mapping(self, node, deep=False):  # type: ignore[no-untyped-def]
        """A mapping, refusing a key written twice (YAML's last-one-wins would drop the first silently)."""
        seen: set = set()
        for key_node, _ in node.value:
            if key_node.tag == "tag:yaml.org,2002:merge":
                continue  # a "<<" merge key: flatten_mapping handles it
            key = self.construct_object(key_node, deep=True)
            if not isinstance(key, Hashable):
                continue  # SafeLoader refuses it below, as "found unhashable key"
            if key in seen:
                raise SpecError([(str(key), f"the key {short_repr(key)} is given twice; give each field once")])
            seen.add(key)
        return super().construct_mapping(node, deep=deep)

    def compose_node(self, parent, index):  # type: ignore[no-untyped-def]
        event = self.peek_event()
        if isinstance(event, yaml.AliasEvent) or getattr(event, "anchor", None):
            raise SpecError([("", f"YAML anchors and aliases (&{event.anchor} / *{event.anchor}) are not allowed "
                                  "in a spec: write each value out")])  # fmt: skip
        self.depth += 1
        if self.depth > MAX_DEPTH:
            raise SpecError([("", f"the spec nests deeper than {MAX_DEPTH} levels")])
        try:
            return super().compose_node(parent, index)
        finally:
            self.depth -= 1


class FrozenModel(BaseModel):
    """An immutable, strict model: no unknown fields, no coercion, no NaN or infinity; attribute docstrings
    become the fields' descriptions."""

    model_config = ConfigDict(
        frozen=True, extra="forbid", strict=True, allow_inf_nan=False, use_attribute_docstrings=True
    )


def is_finite_number(value: object) -> bool:
    """An int or float (not a bool) that is finite: a number a user may write where one is asked for."""
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def read_bounded(path: str | Path, what: str = "file") -> bytes:
    """A file's bytes, refusing (``SpecError``) one that cannot be read, is not a regular file (a FIFO or a
    device would block or never end), or is larger than ``MAX_SPEC_BYTES``."""
    try:
        # opened without blocking, then checked: a FIFO or device would wait for a writer, or never end
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            os.close(fd)
            raise SpecError([("", f"{what} {str(path)!r} is not a regular file (a FIFO, device or folder); "
                                  "give a YAML or JSON file")])  # fmt: skip
        with os.fdopen(fd, "rb") as f:
            raw = f.read(MAX_SPEC_BYTES + 1)
    except OSError as err:
        raise SpecError([("", f"cannot read {what} {str(path)!r}: {err.strerror or err}")]) from err
    if len(raw) > MAX_SPEC_BYTES:
        raise SpecError([("", f"{what} {str(path)!r} is larger than {MAX_SPEC_BYTES:,} bytes, the most read")])
    return raw


def decode_text(raw: bytes, source: str = "the file") -> str:
    """Spec or input bytes as text: UTF-8 only (a UTF-8 byte-order mark is dropped), at most ``MAX_SPEC_BYTES``.

    Raises
    ------
    SpecError
        For a file that is too large, binary, or in another encoding (UTF-16, Latin-1, ...).
    """
    if len(raw) > MAX_SPEC_BYTES:
        raise SpecError([("", f"{source} has {len(raw):,} bytes; the most read is {MAX_SPEC_BYTES:,}")])
    if raw.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise SpecError([("", f"{source} is UTF-16 text; save it as UTF-8")])
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise SpecError([("", f"{source} is not UTF-8 text (byte {err.start} is {raw[err.start]:#04x}); "
                              "save it as UTF-8")]) from err  # fmt: skip
    if "\x00" in text:
        raise SpecError([("", f"{source} holds NUL bytes: it is a binary file, not YAML or JSON")])
    return text


def _refuse_long_numbers(text: str, source: str) -> None:
    if found := _LONG_DIGITS.search(text):
        end = found.end()
        while end < len(text) and "0" <= text[end] <= "9":
            end += 1
        raise SpecError(
            [("", f"{source} holds a run of {end - found.start():,} digits; a number may have at most {MAX_DIGITS}")]
        )


def read_json_data(text: str, source: str = "the input") -> object:
    """JSON text as data, refusing a key given twice in one object and a number of more than ``MAX_DIGITS`` digits.

    Raises
    ------
    SpecError
        Naming the repeated key, the number's length, or where the JSON is broken.
    """
    _refuse_long_numbers(text, source)

    def unique(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for key, value in pairs:
            if key in out:
                raise SpecError([(key, f"the key {short_repr(key)} is given twice in one object; give it once")])
            out[key] = value
        return out

    try:
        return json.loads(text, object_pairs_hook=unique)
    except json.JSONDecodeError as err:
        raise SpecError([("", f"{source} is not valid JSON: {err}")]) from err
    except RecursionError as err:
        raise SpecError([("", f"{source} nests too deep to be read")]) from err


def parameter_name_issue(name: object, dotted: bool = False) -> str | None:
    """Why ``name`` cannot name a parameter, or None: it must be an identifier (letters, digits, _), or with
    ``dotted`` identifiers joined by dots (a custom environment's ``kwarg.key``). So an empty name and one
    holding a lone surrogate or a control character are refused.

    >>> parameter_name_issue("g") is None, parameter_name_issue("")
    (True, "parameter name '' must be an identifier (letters, digits, _)")
    """
    parts = name.split(".") if isinstance(name, str) and dotted else [name]
    if all(isinstance(part, str) and part.isidentifier() for part in parts):
        return None
    return f"parameter name {name!r} must be an identifier (letters, digits, _)"


def name_issue(name: str) -> str | None:
    """Why a name (of an experiment, a study) cannot be shown, or None: control characters or lone surrogates.

    A control character (an ANSI escape, a carriage return) would act on the terminal that prints
    the name; a lone surrogate cannot be written as UTF-8.

    >>> name_issue("Pendulum g × m") is None, name_issue("a\x1b[2Jb")
    (True, 'holds the control character U+001B at 1; names are plain text')
    """
    for i, ch in enumerate(name):
        if unicodedata.category(ch) == "Cs":
            return f"holds a lone surrogate U+{ord(ch):04X} at {i}, which is not text; names are plain text"
        if unicodedata.category(ch) == "Cc":
            return f"holds the control character U+{ord(ch):04X} at {i}; names are plain text"
    return None


def read_spec_data(text: str | bytes) -> dict[str, Any]:
    """YAML or JSON text (or its bytes) as plain data: never objects, never code, never aliases.

    Raises
    ------
    SpecError
        When the text is not UTF-8, not YAML or JSON, too large or too deep, or not a
        mapping of fields.
    """
    if isinstance(text, bytes):
        text = decode_text(text)
    elif len(text) > MAX_SPEC_BYTES:
        raise SpecError([("", f"the spec has {len(text):,} characters; the most read is {MAX_SPEC_BYTES:,}")])
    _refuse_long_numbers(text, "the spec")  # before parsing: Python refuses to turn 4,300 digits into an int
    try:
        data = yaml.load(text, Loader=_SpecLoader)  # a SafeLoader, without aliases
    except yaml.YAMLError as err:
        raise SpecError([("", f"not valid YAML or JSON: {_one_line(str(err))}")]) from err
    except RecursionError as err:
        raise SpecError([("", f"the spec nests deeper than {MAX_DEPTH} levels")]) from err
    if not isinstance(data, Mapping):
        raise SpecError([("", f"the spec must be a mapping of fields, got {type(data).__name__}")])
    return dict(data)


def shape_issues(data: object, path: str = "") -> list[tuple[str, str]]:
    """What makes any input unsafe to look at further: too deep, too many values, integers too large.

    Runs before every other check, iteratively, so that nothing later builds the text of a
    huge value or recurses into a deep one.
    """
    issues: list[tuple[str, str]] = []
    stack: list[tuple[object, str, int]] = [(data, path, 0)]
    nodes = 0
    while stack:
        value, where, depth = stack.pop()
        nodes += 1
        if nodes > MAX_NODES:
            return [("", f"the input holds more than {MAX_NODES:,} values, the most read")]
        if depth > MAX_DEPTH:
            return [(where, f"nested deeper than {MAX_DEPTH} levels")]
        if isinstance(value, bool):
            continue
        if isinstance(value, int) and abs(value) > MAX_INT:
            issues.append((where, f"an integer of {value.bit_length()} bits is not allowed; the most is ±{MAX_INT}"))
        elif isinstance(value, Mapping):
            stack.extend((v, f"{where}.{k}" if where else str(k), depth + 1) for k, v in value.items())
        elif isinstance(value, list | tuple):
            stack.extend((v, f"{where}.{i}" if where else str(i), depth + 1) for i, v in enumerate(value))
    return issues


def _one_line(text: str, limit: int = 300) -> str:
    text = " ".join(text.split())
    return text if len(text) <= limit else text[: limit - 1] + "…"


def short_repr(value: object, limit: int = 60) -> str:
    """A bounded repr: never builds the text of a large value (a long list, a huge number) to cut it after."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) > 10**30:
        return f"an integer of {value.bit_length()} bits"
    if isinstance(value, str):
        return repr(value[:limit]) + ("…" if len(value) > limit else "")
    if isinstance(value, list | tuple | Mapping):
        items = list(value.items() if isinstance(value, Mapping) else value)
        parts, used = [], 2
        for item in items[:10]:
            part = (
                f"{short_repr(item[0], 20)}: {short_repr(item[1], 20)}"
                if isinstance(value, Mapping)
                else short_repr(item, 20)
            )
            if used + len(part) > limit:
                break
            parts.append(part)
            used += len(part) + 2
        more = f", … {len(items) - len(parts)} more" if len(parts) < len(items) else ""
        open_, close = ("{", "}") if isinstance(value, Mapping) else ("[", "]")
        return open_ + ", ".join(parts) + more + close
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."
