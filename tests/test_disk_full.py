"""A full disk under the store: one clear line, exit 2, the experiment failed with that reason, and a resume.

A real 8 MB tmpfs, filled to leave a little room, holds the store: at 40 KB free the store
cannot even be made, at 500 KB the grid fills it mid-run. The room the store keeps aside
(``.reserve``) is what records the failure. After space is freed, the same command resumes
to the numbers of an undisturbed run, and ``engine check`` finds the store sound.
"""

from __future__ import annotations

import os

import pytest

from engine.store import Store
from tests.conftest import TINY_SPEC, run_here, write_spec
from tests.fixtures.mounts import tmpfs


@pytest.fixture
def small_disk(tmp_path):
    with tmpfs(tmp_path / "disk", "8m") as mount:
        yield mount


def fill(mount, leave_kb: int):
    stat = os.statvfs(mount)
    free = stat.f_bavail * stat.f_frsize
    with open(mount / "filler", "wb") as f:
        f.write(bytes(free - leave_kb * 1024))
    return mount / "filler"


@pytest.mark.parametrize("leave_kb", [40, 500], ids=["no room for the store", "full mid-run"])
def test_a_full_disk_fails_the_experiment_with_one_line_then_resumes(small_disk, tmp_path, finished_store, leave_kb):
    spec = write_spec(tmp_path, TINY_SPEC)
    store = small_disk / "store"
    filler = fill(small_disk, leave_kb)
    proc = run_here("run", str(spec), "--store", str(store), "--workers", "1", check=False)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if "is full" in line]
    assert len(lines) == 1 and f"the disk holding {str(store)!r} is full (" in lines[0], proc.stderr
    assert "bytes free); free space and run again to resume" in lines[0]
    if leave_kb == 40:
        return  # no experiment could be stored: nothing to mark
    with Store(store, create=False) as s:
        (exp,) = s.experiments()
        assert exp["status"] == "failed" and "is full" in exp["error"], exp
    filler.unlink()
    again = run_here("run", str(spec), "--store", str(store), "--workers", "1", check=False)
    assert again.returncode == 0, again.stderr
    assert "resuming" in again.stdout
    assert run_here("check", "--store", str(store)).returncode == 0
    with Store(store, create=False) as s, Store(finished_store, create=False) as reference:
        assert s.experiment(1)["summary"]["per_seed"] == reference.experiment(1)["summary"]["per_seed"]
