"""An experiment's life under real signals: kill -9, SIGTERM and Ctrl-C of ``engine run`` with a pool of 2.

Nothing may outlive the head: its pool processes die with it (``PR_SET_PDEATHSIG``) and
the resource tracker follows. SIGTERM and Ctrl-C mark the experiment cancelled and exit
130 without a traceback; after a kill -9 the experiment shows as interrupted everywhere
and can be deleted.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import psutil
import pytest
from streamlit.testing.v1 import AppTest

from engine import executors, lifecycle
from engine.store import Store
from tests.conftest import ROOT, TINY_SPEC, run_cli, write_spec
from tests.fixtures.server import streamlit_server

ENGINE = [sys.executable, "-m", "engine"]
SLOW = {**TINY_SPEC, "parameters": {"g": [10.0, 12.0, 14.0], "m": [1.0, 1.4]}, "grid": {"timesteps": 4096}}


def start(tmp_path, own_group: bool = False) -> tuple[subprocess.Popen, object]:
    path, store = write_spec(tmp_path, SLOW), tmp_path / "store"
    proc = subprocess.Popen(
        [sys.executable, "-m", "engine", "run", str(path), "--store", str(store), "--workers", "2"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=own_group,  # its own process group, as a terminal's foreground job has
    )
    return proc, store


def training_started(proc: subprocess.Popen, store, timeout: float = 120) -> list[psutil.Process]:
    """Wait until a grid training runs in the pool; the head's descendants then."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        time.sleep(0.2)
        if (store / "store.db").exists():
            with Store(store) as s:
                if s.experiments() and any(t["state"] == "running" for t in s.tasks(1, "grid")):
                    children = psutil.Process(proc.pid).children(recursive=True)
                    if len(children) >= 2:
                        return children
    raise AssertionError("no grid training started")


def gone(processes: list[psutil.Process], timeout: float = 20) -> list[psutil.Process]:
    """The processes still alive after ``timeout`` seconds (zombies count as gone)."""
    deadline = time.monotonic() + timeout
    alive = processes
    while alive and time.monotonic() < deadline:
        time.sleep(0.2)
        alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    return alive


def test_kill_9_leaves_no_process_behind_and_shows_the_run_as_interrupted(tmp_path, monkeypatch):
    proc, store = start(tmp_path)
    children = training_started(proc, store)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert gone(children) == [], "pool workers or the resource tracker outlived a kill -9 of the head"
    with Store(store) as s:
        exp = s.experiment(1)
        assert exp["status"] == "running", "nothing could update the row: the reader must see through it"
        assert lifecycle.shown_status(exp) == "interrupted" and not lifecycle.is_active(exp)
    listing = json.loads(run_cli("list", "--store", str(store), "--json").stdout)
    assert listing[0]["status"] == "interrupted"
    assert json.loads(run_cli("show", "1", "--store", str(store), "--json").stdout)["status"] == "interrupted"
    # the Experiments page shows it as interrupted, stops polling, and lets it be deleted
    monkeypatch.setenv("CURRIGRAPH_STORE", str(store))
    monkeypatch.setenv("CURRIGRAPH_NO_WORKER", "1")
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=60)
    at.run()
    table = at.dataframe[0].value
    assert list(table["status"]) == ["interrupted"]
    assert "Nothing is running." in [c.value for c in at.caption]
    delete = next(b for b in at.button if b.label == "Delete…")
    assert not delete.disabled
    delete.click().run()
    at.button(key="experiments.delete_yes").click().run()
    with Store(store) as s:
        assert s.experiments() == []


@pytest.mark.parametrize(
    ("sig", "repeat"),
    [(signal.SIGTERM, False), (signal.SIGINT, False), (signal.SIGTERM, True)],
    ids=["SIGTERM", "Ctrl-C", "two SIGTERMs 0.2 s apart"],
)
def test_sigterm_and_ctrl_c_cancel_stop_the_pool_and_exit_130(tmp_path, sig, repeat):
    proc, store = start(tmp_path)
    children = training_started(proc, store)
    proc.send_signal(sig)
    if repeat:  # a service manager's second try, while the first one's cleanup runs
        time.sleep(0.2)
        proc.send_signal(sig)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "cancelled" in stderr
    assert gone(children) == []
    with Store(store) as s:
        assert s.experiment(1)["status"] == "cancelled"
    run = subprocess.run(
        [sys.executable, "-m", "engine", "list", "--store", str(store)], capture_output=True, text=True, cwd=ROOT
    )
    assert "cancelled" in run.stdout


def test_a_sigterm_before_any_experiment_is_stored_says_there_is_nothing_to_resume(tmp_path):
    """The signal lands in preflight (building every environment and an agent takes a fresh process seconds)."""
    path, store = write_spec(tmp_path, SLOW), tmp_path / "store"
    runner = (
        "import os, signal, sys\n"
        "from engine.cli import main\n"
        "signal.signal(signal.SIGALRM, lambda *_: os.kill(os.getpid(), signal.SIGTERM))\n"
        "signal.setitimer(signal.ITIMER_REAL, 0.2)\n"
        f"sys.exit(main(['run', {str(path)!r}, '--store', {str(store)!r}]))\n"
    )
    proc = subprocess.run([sys.executable, "-c", runner], capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert "interrupted before any experiment was stored: nothing to resume" in proc.stderr
    assert "marked cancelled" not in proc.stderr and "Traceback" not in proc.stderr
    assert not store.exists() or not Store(store).experiments()


def test_the_dashboard_listens_on_loopback_only_by_default(tmp_path):
    """``make run`` and the repository's config bind 127.0.0.1; a real server, checked from the socket table."""
    import shutil

    with streamlit_server(ROOT / "app.py", tmp_path / "store", address=None, env={"CURRIGRAPH_NO_WORKER": "1"}) as url:
        port = int(url.rsplit(":", 1)[1])
        if shutil.which("ss"):
            table = subprocess.run(["ss", "-ltnH", f"sport = :{port}"], capture_output=True, text=True).stdout
            local = {line.split()[3] for line in table.splitlines() if line.strip()}
        else:  # the same table, read by psutil
            local = {
                f"{c.laddr.ip}:{c.laddr.port}"
                for c in psutil.net_connections(kind="tcp")
                if c.status == psutil.CONN_LISTEN and c.laddr.port == port
            }
    assert local == {f"127.0.0.1:{port}"}, f"listening on {local}"


def test_two_heads_on_one_spec_run_it_once(tmp_path):
    path, store = write_spec(tmp_path, TINY_SPEC), tmp_path / "store"
    command = [sys.executable, "-m", "engine", "run", str(path), "--store", str(store), "--workers", "1"]
    procs = [subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
    procs.append(subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True))
    results = [p.communicate(timeout=300) for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes == [0, 2], results
    refused = next(err for p, (_, err) in zip(procs, results, strict=True) if p.returncode == 2)
    assert "is being run by process" in refused
    with Store(store) as s:
        assert len(s.experiments()) == 1
        assert all(t["state"] == "done" for t in s.tasks(1, "grid"))


def test_two_heads_on_overlapping_specs_train_each_training_exactly_once(tmp_path):
    wider = {**TINY_SPEC, "name": "wider", "parameters": {"g": [10.0, 14.0, 18.0], "m": [1.0, 1.4]}}
    store = tmp_path / "store"
    procs = [
        subprocess.Popen(
            [*ENGINE, "run", str(write_spec(tmp_path, spec, f"{i}.yaml")), "--store", str(store), "--workers", "1"],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i, spec in enumerate((TINY_SPEC, wider))
    ]
    errors = [p.communicate(timeout=600)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errors
    with Store(store) as s:
        states = {
            e["id"]: {(t["seed"], t["combination"]): t["state"] for t in s.tasks(e["id"], "grid")}
            for e in s.experiments()
        }
        trainings = s._db.execute("SELECT COUNT(*) FROM trainings").fetchone()[0]
    assert trainings == 12, "2 seeds × (4 shared + 2 more) distinct trainings"
    trained = [{k for k, state in by_task.items() if state == "done"} for by_task in states.values()]
    assert not trained[0] & trained[1], "a training was trained by both heads"
    assert len(trained[0] | trained[1]) == 12, "every training was trained by one of them"
    assert all(state in ("done", "reused") for by_task in states.values() for state in by_task.values())


def test_ctrl_c_in_a_terminal_reaches_every_process_and_only_the_head_answers(tmp_path):
    """A terminal's Ctrl-C sends SIGINT to the whole foreground group: the pool workers too."""
    proc, store = start(tmp_path, own_group=True)
    children = training_started(proc, store)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert stderr.count("interrupted") == 1, stderr
    assert gone(children) == []
    with Store(store) as s:
        assert s.experiment(1)["status"] == "cancelled"


def test_an_interrupt_while_a_pool_process_starts_waits_for_it_then_stops_the_run():
    """A signal inside ``_uninterrupted`` (a pool process half started) is held, then raised at its end."""
    previous = signal.signal(signal.SIGTERM, executors.interrupt)
    executors.arm_interrupts()  # as main() does before each command
    try:
        reached_the_end = False
        with pytest.raises(KeyboardInterrupt), executors._uninterrupted():
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(0.05)  # Python runs the handler between bytecodes: it has run by now
            reached_the_end = True
        assert reached_the_end
        executors.arm_interrupts()  # a second command in this process
        with pytest.raises(KeyboardInterrupt):  # outside a section it interrupts at once
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1)
    finally:
        signal.signal(signal.SIGTERM, previous)
        executors.arm_interrupts()
