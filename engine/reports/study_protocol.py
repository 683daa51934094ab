"""A study report's protocol: the commit that last changed the study's protocol file, and whether it precedes each
environment's results (issue 33: "the report names the protocol's commit and shows that it precedes its results").

``protocol_record`` asks git for the commit; ``date_results`` compares it with each row's first result: the first
stored run or grid training of a row run from the store, and for a carried row the times its report recorded, else
that report's date, which bounds its results from above. ``protocol_line`` says it in ``docs/study.md``'s header.
"""

from __future__ import annotations

import re
import subprocess
import time
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

__all__ = ["date_results", "first_result", "git", "protocol_line", "protocol_record", "words"]

GIT_TIMEOUT = 30
"""Seconds a git command may take before the report says git did not answer."""


def words(items: list[str]) -> str:
    """``a``, ``a and b``, ``a, b and c``."""
    if len(items) < 2:
        return "".join(items) or "nothing"
    return ", ".join(items[:-1]) + " and " + items[-1]


def protocol_record(path: str | None, root: Path) -> dict[str, Any] | None:
    """The protocol file ``path`` (relative to the repository ``root``) and the commit that last changed it.

    ``commit`` and ``committed`` (git's committer date, ISO 8601) come from ``git log -1 -- PATH``;
    ``changed_since_commit`` says whether the working tree's copy differs from that commit. Where git cannot say
    (not installed, no repository, the file never committed), ``commit`` is None and ``problem`` says why.
    None where the study names no protocol file.
    """
    if path is None:
        return None
    out: dict[str, Any] = {"path": path, "commit": None, "committed": None, "changed_since_commit": None}
    log = git(root, "log", "-1", "--format=%H%x09%cI", "--", path)
    if isinstance(log, str):
        return {**out, "problem": log}
    if not log.stdout.strip():
        return {**out, "problem": "it is not committed: no commit in the repository changed it"}
    commit, _, committed = log.stdout.strip().partition("\t")
    diff = git(root, "diff", "--quiet", commit, "--", path)
    changed = None if isinstance(diff, str) or diff.returncode not in (0, 1) else diff.returncode == 1
    return {**out, "commit": commit, "committed": committed, "changed_since_commit": changed, "problem": None}


def git(root: Path, *args: str) -> subprocess.CompletedProcess | str:
    """``git ARGS`` run in ``root``, or why it gave no answer (in words)."""
    try:
        done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=GIT_TIMEOUT)
    except subprocess.TimeoutExpired:
        return f"git did not answer within {GIT_TIMEOUT} s"
    except OSError as err:  # no git, or no such folder
        return f"git could not be run here ({type(err).__name__})"
    if done.returncode not in (0, 1) or (done.returncode == 1 and args[0] != "diff"):
        said = (done.stderr.strip().splitlines() or [f"exit status {done.returncode}"])[0]
        if "not a git repository" in said:
            return f"{root} is not in a git repository"
        return f"git could not read its history ({said[:200]!r})"
    return done


def first_result(seconds: Iterable[float | None]) -> str | None:
    """The earliest of some store times (seconds since the epoch) as a report writes it, to the second; None if none."""
    known = [s for s in seconds if s is not None]
    return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(min(known))) if known else None


def _moment(text: str | None) -> tuple[datetime, datetime] | None:
    """The first instant a time as a report or git writes it may be, and the end of the span it names (a report's
    ``written`` gives the minute only: its end is the next minute's start), or None where it is not a time."""
    if not isinstance(text, str):
        return None
    try:
        when = datetime.fromisoformat(text.removesuffix(" UTC").strip())
    except ValueError:
        return None
    when = when if when.tzinfo else when.replace(tzinfo=UTC)
    return when, when + (timedelta(0) if re.search(r"\d:\d\d:\d", text) else timedelta(minutes=1))


def date_results(rep: dict) -> None:
    """Set ``rep["protocol_file"]["results"]``: for each environment with results, whether the protocol's commit
    precedes them (``precedes``: True, False, or None where the report cannot tell)."""
    protocol = rep.get("protocol_file")
    if protocol:
        protocol["results"] = _results(protocol, rep["environments"])


def _results(protocol: Mapping[str, Any], envs: list[Mapping[str, Any]]) -> list[dict[str, Any]]:
    committed = _moment(protocol.get("committed")) if protocol.get("commit") else None
    out = []
    for env in envs:
        if not any(q.get("status") == "done" for q in env.get("policies", [])):
            continue
        carried = env.get("carried") or {}
        first = _moment(env.get("first_result"))
        entry = {"name": env["name"], "first_result": env.get("first_result")}
        entry["carried_from_report_written"] = carried.get("written") if carried else None
        if first is None and carried:  # a report that recorded no run times: it was written after its results
            written = _moment(carried.get("written"))
            late = committed is not None and written is not None and committed[0] >= written[1]
            entry["precedes"] = False if late else None
        else:
            entry["precedes"] = None if committed is None or first is None else committed[0] < first[0]
        out.append(entry)
    return out


def protocol_line(rep: Mapping[str, Any]) -> str | None:
    """The header line of a report whose study names its protocol file: the file, its commit, and whether that
    precedes every result below, naming the rows whose results came before it. None where none is named."""
    protocol = rep.get("protocol_file")
    if not protocol:
        return None
    head = f"Protocol: `{protocol['path']}`"
    if not protocol.get("commit"):
        return f"{head}: {protocol.get('problem')}, so this report cannot show that it precedes its results."
    when = _moment(protocol.get("committed"))
    shown = when[0].astimezone(UTC).strftime("%Y-%m-%d %H:%M:%S UTC") if when else str(protocol.get("committed"))
    head += f" at commit {protocol['commit'][:12]} (committed {shown})"
    if protocol.get("changed_since_commit"):
        head += ", with changes in the working tree since, not committed"
    elif protocol.get("changed_since_commit") is None:
        head += " (whether the working tree's copy differs from it is not known)"
    results = _results(protocol, rep["environments"])
    if not results:
        return f"{head}; no results below to compare it with."
    by = {v: [r for r in results if r["precedes"] is v] for v in (True, False, None)}
    parts = []
    if len(by[True]) == len(results):
        parts.append(f"before every result below ({_named(by[True], names=False)})")
    elif by[True]:
        parts.append(f"before the results of {_named(by[True])}")
    if by[False]:
        lead = "after every result below: " if len(by[False]) == len(results) else "after the results of "
        parts.append(f"{lead}{_named(by[False])} were run before it was committed, so it does not precede them")
    if by[None]:
        parts.append(
            f"for {_named(by[None])} it cannot be shown: their reports, written after it was committed, record when"
            " they were written, not when their runs were"
        )
    return f"{head}, " + "; ".join(parts) + "."


def _named(results: list[Mapping[str, Any]], *, names: bool = True) -> str:
    """Rows grouped by where their time comes from: ``a and b (carried from a report written …)``."""
    groups: dict[str, list[str]] = {}
    for r in results:
        carried = r["carried_from_report_written"]
        how = f"first stored run or grid training {r['first_result']}" if r["first_result"] else ""
        how += (", " if how and carried else "") + (f"carried from a report written {carried}" if carried else "")
        how = how or "no run times recorded"
        groups.setdefault(how, []).append(r["name"])
    if not names:
        return "; ".join(f"{words(n)}: {how}" for how, n in groups.items())
    return words([f"{words(n)} ({how})" for how, n in groups.items()])
