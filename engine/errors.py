"""Exceptions raised by the engine.

Every error that comes from user input names the field, the bad value and what is
allowed, so the CLI and the dashboard can show it as it is.
"""

from __future__ import annotations

__all__ = [
    "CorruptModel",
    "CorruptRow",
    "CurrigraphError",
    "DiskFull",
    "EnvironmentFailed",
    "JobFailed",
    "JobStalled",
    "MissingEvaluation",
    "NoPath",
    "ParameterError",
    "PlanningError",
    "SpecError",
    "StoreError",
    "printable",
]


def printable(text: str) -> str:
    r"""``text`` with its control, format (bidi) and lone-surrogate characters written as escapes, safe to print.

    >>> printable("a\x1b]0;pwned\x07b")
    'a\\x1b]0;pwned\\x07b'
    """
    import unicodedata

    return "".join(
        ch.encode("unicode_escape").decode("ascii") if unicodedata.category(ch) in ("Cc", "Cf", "Cs") else ch
        for ch in text
    )


class CurrigraphError(Exception):
    """Base class of every error the engine raises on purpose."""


class SpecError(CurrigraphError, ValueError):
    """A spec (or a plan input) has one or more problems.

    Parameters
    ----------
    issues : list of (path, reason)
        Every problem found, each with the dotted path of the field it concerns.
    subject : str or None
        What was read: ``the spec`` (default), ``the plan input``, ``the command line``. None for a
        refusal that is about no input (an experiment another process runs): the reason alone.
    """

    def __init__(self, issues: list[tuple[str, str]], subject: str | None = "the spec"):
        self.issues = list(issues)
        self.subject = subject
        if subject is None:
            super().__init__(printable("; ".join(reason for _, reason in self.issues)))
            return
        # a path or reason can quote the input: a terminal must not act on what it holds
        lines = [f"  - {printable(path) or '<input>'}: {printable(reason)}" for path, reason in self.issues]
        noun = "problem" if len(self.issues) == 1 else "problems"
        super().__init__(f"{subject} has {len(self.issues)} {noun}:\n" + "\n".join(lines))

    def __reduce__(self):  # raised in a pool or Ray worker, it crosses to the head whole
        return type(self), (self.issues, self.subject)


class ParameterError(CurrigraphError, ValueError):
    """An environment parameter is unknown or its value is out of range."""

    def __init__(self, parameter: str, value: object, allowed: str):
        self.parameter = parameter
        self.value = value
        self.allowed = allowed
        super().__init__(f"parameter {parameter!r}: value {value!r} is not allowed; {allowed}")

    def __reduce__(self):
        return type(self), (self.parameter, self.value, self.allowed)


class PlanningError(CurrigraphError, ValueError):
    """The planning inputs cannot give an ordering, a graph or a path."""


class MissingEvaluation(PlanningError):
    """An edge needs Eval(M_a, b) and it was not supplied."""

    def __init__(self, trained_on: dict, evaluated_on: dict):
        self.trained_on = trained_on
        self.evaluated_on = evaluated_on
        if trained_on == evaluated_on:
            super().__init__(
                f"missing evaluation: the model trained on {trained_on} has no evaluation on {trained_on} itself, "
                f"which every edge from it needs (W(a→b) = Eval(M_a, a) − Eval(M_a, b))"
            )
            return
        super().__init__(
            f"missing evaluation: the edge {trained_on} -> {evaluated_on} needs the reward of the "
            f"model trained on {trained_on} evaluated on {evaluated_on} (and on {trained_on} itself)"
        )

    def __reduce__(self):
        return type(self), (self.trained_on, self.evaluated_on)


class NoPath(PlanningError):
    """No path joins the start and the target in the curriculum graph."""


class JobFailed(CurrigraphError):
    """A job in a worker failed in a way one line says whole (its environment misbehaved, or it stalled).

    The experiment is failed with that line; the full traceback goes to the worker log only.
    """


class EnvironmentFailed(JobFailed):
    """An environment raised, or returned a non-finite or wrongly shaped observation or reward, during a job."""


class JobStalled(JobFailed):
    """A job reported no progress (no step, episode or result) for longer than the stall limit."""


class StoreError(CurrigraphError):
    """The store is missing, of an unknown schema version, or an id does not exist."""


class CorruptRow(StoreError):
    """A store row that cannot be read back: bad JSON, the wrong shape, or a field missing."""


class DiskFull(StoreError):
    """The disk holding the store has no room for a write (SQLite's ``SQLITE_FULL``, or ``ENOSPC``)."""


class CorruptModel(StoreError):
    """A stored training's model file is missing or is not the file the store wrote."""

    def __init__(self, key: str, why: str):
        self.key, self.why = key, why
        super().__init__(f"training {key}: {why}; it will be trained again")

    def __reduce__(self):
        return type(self), (self.key, self.why)
