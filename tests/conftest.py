"""Fixtures that build tiny real experiments: real SB3 training, a real SQLite store."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent

# One torch thread per process, as the engine's workers run: the suite runs two test processes on two
# cores, and torch's default (a thread per core, each spinning while it waits) makes them fight for the
# cores. Set before anything imports torch; the processes a test starts inherit it.
os.environ.setdefault("OMP_NUM_THREADS", "1")

# The tests' third-party package is installed only where a test puts it on a path; collecting it
# (doctests) would put it on this process's path and publish its family to every test.
collect_ignore = ["fixtures/testpkg"]


def _scan_installed_components_once() -> None:
    """Streamlit's AppTest scans every installed package's metadata for components each time one is made:
    about 0.95 s of CPU per AppTest here (312 packages), most of an AppTest's run, hundreds of times a suite.
    A served dashboard scans once, at start; so do the tests, one scan per test process. The packages
    installed do not change while the tests run, so the scan's answer is the same each time."""
    import functools

    from streamlit.components.v2 import manifest_scanner

    if not hasattr(manifest_scanner.scan_component_manifests, "cache_info"):
        manifest_scanner.scan_component_manifests = functools.cache(manifest_scanner.scan_component_manifests)


_scan_installed_components_once()


PINNED_TINY_SPEC = {
    "name": "tiny pendulum",
    "environment": "pendulum",
    "parameters": {"g": [10.0, 14.0], "m": [1.0, 1.4]},
    "n_envs": 1,
    "hyperparameters": {
        "n_steps": 128,
        "batch_size": 64,
        "n_epochs": 2,
        "use_sde": False,
        "policy_kwargs": {"net_arch": [8]},
    },
    "grid": {"timesteps": 512, "last_episodes": 2},
    "evaluation": {"episodes": 1, "seed": 100},
    "curriculum": {"phase_timesteps": 256},
    "seeds": [0, 1],
}
"""``TINY_SPEC`` as it was when the keys and hashes that stored trainings resume by were pinned: the pinned-key
tests read this one, so their pins stay those values."""

TINY_SPEC = {
    **PINNED_TINY_SPEC,
    "grid": {"timesteps": 256, "last_episodes": 2},
    "evaluation": {**PINNED_TINY_SPEC["evaluation"], "scope": "edges"},
}
"""A 2×2 Pendulum grid, 2 seeds, every stage at a tiny budget: the suite's end-to-end experiment. Most of its
cost is its vanilla run at t + design cost, and the design cost is its grid and its evaluations. So its grid
trains 256 steps (two rollouts) a combination, not 512: 19 against 27 CPU-s an experiment. And its design
evaluates on the DAG's edges only (scope ``edges``: each model on its own combination and on the 5 pairs where
the second is at least as hard in both parameters, 9 evaluations a seed, not 16): 12.1 against 14.5 CPU-s, run
after run in one process. The default scope, ``all``, still runs end to end in the Breakout and most
custom-environment tests, and its full transfer matrix is drawn from synthetic experiments."""


ONE_SEED_SPEC = {**TINY_SPEC, "name": "tiny pendulum, one seed", "seeds": [0]}
"""``TINY_SPEC`` on seed 0 alone, for the tests of how heads, leases and resumes share work, which need
every kind of job but not a second seed: about half the training (a seed's design cost counts every
seed's grid, so its vanilla run at t + design cost shrinks too)."""

PINNED_SPEC = {**PINNED_TINY_SPEC, "evaluation": {"episodes": 2, "seed": 100}}
"""``TINY_SPEC`` as it was when the hashes that stored experiments resume by were pinned (its design then
evaluated 2 episodes, and its grid trained 512 steps): the pinned-hash tests read this one, so their pins
stay those values."""

EPISODES = TINY_SPEC["evaluation"]["episodes"]
"""The design's evaluation episodes per (model, combination) in ``TINY_SPEC``: one Pendulum episode is 200 steps."""


def run_cli(
    *args: str, store: Path | None = None, check: bool = True, timeout: float = 300, python: tuple[str, ...] = ()
):
    """Run ``python [PYTHON] -m engine ARGS`` in a fresh process, as a user would."""
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    if store is not None:
        env["CURRIGRAPH_STORE"] = str(store)
    proc = subprocess.run(
        [sys.executable, *python, "-m", "engine", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
        timeout=timeout,
    )
    if check and proc.returncode != 0:
        raise AssertionError(f"engine {' '.join(args)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}")
    return proc


def run_here(*args: str, store: Path | None = None, check: bool = True) -> subprocess.CompletedProcess:
    """``engine ARGS`` in this process, through ``engine.cli.main`` (what ``python -m engine`` calls): the same
    commands, options, exit status and output, as ``run_cli`` returns them.

    A fresh ``python -m engine`` costs about 5 CPU-s before its first step: importing torch in the head, or
    starting its pool's fork server, which loads torch, stable-baselines3 and the environments. Here the test
    process's own are used. For tests about commands and what they store; tests about processes (signals,
    kills, two heads, what a process imports) use ``run_cli``."""
    import contextlib
    import io
    from unittest import mock

    from engine.cli import main

    out, err = io.StringIO(), io.StringIO()
    store_env = {} if store is None else {"CURRIGRAPH_STORE": str(store)}
    with mock.patch.dict(os.environ, store_env), contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main(list(args))
        except SystemExit as exit_:  # argparse refusing an option
            code = exit_.code if isinstance(exit_.code, int) else 2
    proc = subprocess.CompletedProcess(["engine", *args], code, out.getvalue(), err.getvalue())
    if check and code != 0:
        raise AssertionError(f"engine {' '.join(args)} exited {code}:\n{proc.stdout}\n{proc.stderr}")
    return proc


IMPORT_TIME = ("-X", "importtime")
"""``run_cli(..., python=IMPORT_TIME)``: the process and every Python process it starts (the flag is passed on,
and their stderr is its) list each module they import on stderr; read them with ``imported_modules``."""


def full_history() -> bool:
    """Whether this checkout holds its git history: a shallow clone holds one grafted commit, so ``git log`` would
    name that one commit for every file and no order between commits can be read."""
    if not shutil.which("git") or not (ROOT / ".git").exists():
        return False
    shallow = ["git", "-C", str(ROOT), "rev-parse", "--is-shallow-repository"]
    return subprocess.run(shallow, capture_output=True, text=True).stdout.strip() == "false"


def imported_modules(stderr: str) -> set[str]:
    """The modules that ``-X importtime`` lines in ``stderr`` name."""
    return {line.rsplit("|", 1)[-1].strip() for line in stderr.splitlines() if line.startswith("import time:")}


def without_clock(value):
    """A run without what the wall clock sets: its seconds, its model file's hash (a zip keeps its write time),
    and the fps and seconds of its training metrics (``CLOCK_TAGS``)."""
    from engine.training.metrics import CLOCK_TAGS

    if not isinstance(value, dict):
        return value
    out = {k: v for k, v in value.items() if k not in ("seconds", "model_sha256")}
    if "metrics" in out:
        out["metrics"] = [{k: v for k, v in row.items() if k not in CLOCK_TAGS} for row in out["metrics"]]
    return out


def write_spec(folder: Path, spec: dict, name: str = "spec.yaml") -> Path:
    path = folder / name
    path.write_text(yaml.safe_dump(spec))
    return path


@pytest.fixture(scope="session")
def finished_store(tmp_path_factory) -> Path:
    """A store holding one finished tiny experiment (id 1): a 2×2 Pendulum grid, 2 seeds.

    Built once for the whole run: under ``pytest -n`` the first worker to ask builds it in the
    run's shared temporary folder while the others wait on a file lock. Tests read it or copy it."""
    import fcntl

    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # the folder every worker's own temporary folder is in
    folder = shared / "finished"
    folder.mkdir(exist_ok=True)
    store = folder / "store"
    with open(shared / "finished.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (folder / "built").exists():
            run_here("run", str(write_spec(folder, TINY_SPEC)), "--store", str(store), "--workers", "2")
            (folder / "built").touch()
    return store


@pytest.fixture(scope="module")
def page():
    """A chromium page, 1400 × 1100, shared by a module's browser tests (Debian's chromium: see fixtures/browser)."""
    from playwright.sync_api import sync_playwright

    from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS, SHOTS

    assert Path(CHROMIUM).exists(), "the browser test needs Debian's chromium: apt-get install -y chromium"
    SHOTS.mkdir(parents=True, exist_ok=True)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield browser.new_page(viewport={"width": 1400, "height": 1100})
        browser.close()
