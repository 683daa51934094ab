"""Where the test suite's time goes, test by test, in CPU-seconds: ``python -m benchmarks.suite_cpu``.

A benchmark (a script, not a timed test), for issue 31's goal of ``make test`` inside 10 minutes
on 2 cores. It runs the suite as ``make test`` does (``pytest -q -n 2 --dist loadgroup``) with this
module loaded as a pytest plugin in every xdist worker. Each worker moves itself into a cgroup of its
own at start, so the CPU of everything a test starts (an ``engine run`` head, a pool's fork server and
its workers, a Streamlit server, chromium, Ray nodes) is counted to the test that started it; the
worker's CPU before its first test is its collection (imports, assertion rewriting, doctests).

On 2 cores the suite is CPU-bound: its CPU-seconds over 2 is most of its wall time, so a test's
CPU-seconds, not its wall seconds in ``--durations``, say what a cut saves. Printed, side by side from
one run: the wall time, each worker's collection, CPU and summed test wall time (a worker that ends
early shows as a smaller sum), the costliest tests and the costliest files.

Needs write access to the cgroup file system (root): cgroup v1's ``cpuacct`` controller or cgroup v2.
Arguments after ``--`` go to pytest (for example ``-- tests/test_cli.py``).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OUT_ENV = "CURRIGRAPH_SUITE_CPU_DIR"
V1 = Path("/sys/fs/cgroup/cpuacct")
V2 = Path("/sys/fs/cgroup")
GROUP_PREFIX = "currigraph_suite_"

_group: Path | None = None  # this xdist worker's cgroup, when loaded as a plugin


def _usage(group: Path) -> float:
    """CPU-seconds used by every process that was ever in ``group``."""
    if (group / "cpuacct.usage").exists():
        return int((group / "cpuacct.usage").read_text()) / 1e9
    stat = dict(line.split() for line in (group / "cpu.stat").read_text().splitlines())
    return int(stat["usage_usec"]) / 1e6


def _base() -> Path:
    """Where this machine's cgroups are made: cgroup v1's ``cpuacct`` hierarchy, else cgroup v2's root."""
    return V1 if V1.is_dir() else V2


def _join_own_group(name: str) -> Path:
    group = _base() / f"{GROUP_PREFIX}{os.getpid()}_{name}"
    group.mkdir(exist_ok=True)
    (group / "cgroup.procs").write_text(str(os.getpid()))
    return group


def _record(line: str) -> None:
    worker = os.environ["PYTEST_XDIST_WORKER"]
    with open(Path(os.environ[OUT_ENV]) / f"{worker}.tsv", "a") as f:
        f.write(line + "\n")


# --- the plugin (``-p benchmarks.suite_cpu``), active in xdist workers only ------------------------


def pytest_configure(config) -> None:
    global _group
    if os.environ.get("PYTEST_XDIST_WORKER") and os.environ.get(OUT_ENV):
        _group = _join_own_group(os.environ["PYTEST_XDIST_WORKER"])


def pytest_collection_finish(session) -> None:
    if _group is not None:
        _record(f"{_usage(_group):.2f}\t0\t(collection)")


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Around a test's setup, call and teardown."""
    if _group is None:
        return (yield)
    cpu, wall = _usage(_group), time.monotonic()
    result = yield
    _record(f"{_usage(_group) - cpu:.2f}\t{time.monotonic() - wall:.2f}\t{item.nodeid}")
    return result


# --- the script ----------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--top", type=int, default=30, help="how many of the costliest tests to list")
    parser.add_argument("pytest_args", nargs="*", help="after --: passed to pytest")
    args = parser.parse_args(argv)
    if not (V1.is_dir() or (V2 / "cgroup.procs").exists()) or not os.access(_base(), os.W_OK):
        print("error: this needs write access to the cgroup file system (run as root)", file=sys.stderr)
        return 2
    out = Path(tempfile.mkdtemp(prefix="suite_cpu_"))
    command = [sys.executable, "-m", "pytest", "-q", "-n", "2", "--dist", "loadgroup", "-p", "benchmarks.suite_cpu"]
    began = time.monotonic()
    proc = subprocess.run([*command, *args.pytest_args], cwd=ROOT, env={**os.environ, OUT_ENV: str(out)})
    wall = time.monotonic() - began
    for group in _base().glob(f"{GROUP_PREFIX}*"):
        with contextlib.suppress(OSError):  # still holds a process that outlived its test
            group.rmdir()
    rows = []  # (cpu, wall, nodeid, worker)
    for path in sorted(out.glob("*.tsv")):
        for line in path.read_text().splitlines():
            cpu, seconds, nodeid = line.split("\t")
            rows.append((float(cpu), float(seconds), nodeid, path.stem))
    tests = [r for r in rows if r[2] != "(collection)"]
    print(f"\npytest exited {proc.returncode}; {len(tests)} tests in {wall:.0f} s of wall time")
    print(f"{'worker':8} {'collection CPU-s':>17} {'tests CPU-s':>12} {'tests wall s':>13} {'tests':>6}")
    for worker in sorted({r[3] for r in rows}):
        mine = [r for r in tests if r[3] == worker]
        collected = sum(r[0] for r in rows if r[3] == worker and r[2] == "(collection)")
        cpu, seconds = sum(r[0] for r in mine), sum(r[1] for r in mine)
        print(f"{worker:8} {collected:17.1f} {cpu:12.1f} {seconds:13.1f} {len(mine):6}")
    total = sum(r[0] for r in rows)
    print(f"all workers: {total:.1f} CPU-s, {total / wall:.2f} cores busy on average (the head's own CPU not counted)")
    print(f"\nthe {args.top} costliest tests (CPU-s, wall s):")
    for cpu, seconds, nodeid, _ in sorted(tests, reverse=True)[: args.top]:
        print(f"{cpu:8.1f} {seconds:7.1f}  {nodeid}")
    by_file: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for cpu, seconds, nodeid, _ in tests:
        by_file[nodeid.split("::")[0]][0] += cpu
        by_file[nodeid.split("::")[0]][1] += seconds
    print("\nby file (CPU-s, wall s):")
    for name, (cpu, seconds) in sorted(by_file.items(), key=lambda kv: -kv[1][0])[:20]:
        print(f"{cpu:8.1f} {seconds:7.1f}  {name}")
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
