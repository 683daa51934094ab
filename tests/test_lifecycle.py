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

from engine.running import executors, lifecycle
from engine.store import Store
from tests.conftest import ONE_SEED_SPEC, ROOT, TINY_SPEC, run_cli, run_here, write_spec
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
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # until a training in flight has reported its first episodes
        time.sleep(0.2)
        with Store(store, create=False) as s:
            if any(r["curve"] for r in s.live(1)):
                break
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert gone(children) == [], "pool workers or the resource tracker outlived a kill -9 of the head"
    with Store(store) as s:
        exp = s.experiment(1)
        assert exp["status"] == "running", "nothing could update the row: the reader must see through it"
        assert lifecycle.shown_status(exp) == "interrupted" and not lifecycle.is_active(exp)
    listing = json.loads(run_here("list", "--store", str(store), "--json").stdout)
    assert listing[0]["status"] == "interrupted"
    assert json.loads(run_here("show", "1", "--store", str(store), "--json").stdout)["status"] == "interrupted"
    # the Experiments page shows it as interrupted, stops polling, and lets it be deleted
    monkeypatch.setenv("CURRIGRAPH_STORE", str(store))
    monkeypatch.setenv("CURRIGRAPH_NO_WORKER", "1")
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=60)
    at.run()
    table = at.dataframe[0].value
    assert list(table["status"]) == ["interrupted"]
    assert "Nothing is running." in [c.value for c in at.caption]
    # the unfinished trainings' curves stay, marked partial, until a resume trains them again
    runs = AppTest.from_file(str(ROOT / "app.py"), default_timeout=60)
    runs.switch_page("pages/runs.py")
    runs.query_params = {"experiment": "1"}
    runs.run()
    assert any(c.value.startswith("Partial: ") and "unfinished when the run stopped" in c.value for c in runs.caption)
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
    """The signal lands in preflight, as it enters: sent from there, not after a delay, because on a
    loaded machine a 0.2 s timer could fire before the CLI's handler was installed (where the parent
    ignores SIGTERM, the run then went on to the end: CI, 2026-12-22)."""
    path, store = write_spec(tmp_path, SLOW), tmp_path / "store"
    runner = (
        "import os, signal, sys\n"
        "import engine.running.pipeline as pipeline\n"
        "from engine.cli import main\n"
        "real = pipeline.preflight\n"
        "def preflight(spec, *args):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)  # its handler runs at the next bytecode, in here\n"
        "    return real(spec, *args)\n"
        "pipeline.preflight = preflight\n"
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
    path, store = write_spec(tmp_path, ONE_SEED_SPEC), tmp_path / "store"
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
    wider = {**ONE_SEED_SPEC, "name": "wider", "parameters": {"g": [10.0, 14.0, 18.0], "m": [1.0, 1.4]}}
    store = tmp_path / "store"
    results = race(tmp_path, [ONE_SEED_SPEC, wider], store)
    assert [code for code, _ in results] == [0, 0], results
    with Store(store) as s:
        states = {
            e["id"]: {(t["seed"], t["combination"]): t["state"] for t in s.tasks(e["id"], "grid")}
            for e in s.experiments()
        }
        trainings = s._db.execute("SELECT COUNT(*) FROM trainings").fetchone()[0]
    assert trainings == 6, "4 shared + 2 more distinct trainings (one seed)"
    trained = [{k for k, state in by_task.items() if state == "done"} for by_task in states.values()]
    assert not trained[0] & trained[1], "a training was trained by both heads"
    assert len(trained[0] | trained[1]) == 6, "every training was trained by one of them"
    assert all(state in ("done", "reused") for by_task in states.values() for state in by_task.values())


def count_writes(store_dir) -> None:
    """Make the store log every row written to runs and trainings (SQLite triggers, so every process's writes)."""
    with Store(store_dir) as s:
        s._db.executescript(
            """CREATE TABLE IF NOT EXISTS write_log (tbl TEXT, key TEXT, detail TEXT);
               CREATE TRIGGER runs_written AFTER INSERT ON runs BEGIN
                 INSERT INTO write_log VALUES ('runs', NEW.experiment_id || '/' || NEW.seed || '/' || NEW.kind,
                   json_extract(NEW.result, '$.key') || '@' || json_extract(NEW.result, '$.seconds'));
               END;
               CREATE TRIGGER trainings_written AFTER INSERT ON trainings BEGIN
                 INSERT INTO write_log VALUES ('trainings', NEW.key, NULL);
               END;"""
        )


def writes(store_dir) -> tuple[list[str], dict[str, set[str]]]:
    """Every (table/key) row write, and each vanilla key's distinct trainings (a copy repeats its source's time)."""
    with Store(store_dir) as s:
        rows = s._db.execute("SELECT tbl, key, detail FROM write_log").fetchall()
    trained: dict[str, set[str]] = {}
    for tbl, _, detail in rows:
        if tbl == "runs" and detail and not detail.startswith("None@"):
            key, _, seconds = detail.rpartition("@")
            trained.setdefault(key, set()).add(seconds)
    return [f"{tbl}/{key}" for tbl, key, _ in rows], trained


def race(tmp_path, specs: list[dict], store) -> list[tuple[int, str]]:
    """Start one ``engine run`` per spec at once on one store; each head's (exit code, stderr)."""
    procs = [
        subprocess.Popen(
            [*ENGINE, "run", str(write_spec(tmp_path, spec, f"race{i}.yaml")), "--store", str(store), "--workers", "1"],
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i, spec in enumerate(specs)
    ]
    errors = [p.communicate(timeout=600)[1] for p in procs]  # read as they run: a full pipe never blocks a head
    return [(p.returncode, err) for p, err in zip(procs, errors, strict=True)]


def test_two_heads_resuming_one_interrupted_experiment_write_each_row_once(tmp_path):
    """The claim is one conditional update: the second head is refused, and no run row is written twice."""
    from engine.spec import ExperimentSpec

    store = tmp_path / "store"
    spec = ExperimentSpec.from_file(write_spec(tmp_path, ONE_SEED_SPEC, "race0.yaml"))
    dead = subprocess.Popen(["true"])
    dead.wait()  # a pid that ran and is gone: the experiment's head was killed
    with Store(store) as s:
        s.create_experiment(spec.to_dict(), spec.spec_hash, status="running")
        s.set_worker(1, dead.pid)
    count_writes(store)
    results = race(tmp_path, [ONE_SEED_SPEC, ONE_SEED_SPEC], store)
    assert sorted(code for code, _ in results) == [0, 2], results
    refused = next(err for code, err in results if code == 2)
    assert "experiment 1 is being run by process" in refused and "Traceback" not in refused
    written, _ = writes(store)
    assert sorted(w for w in written if w.startswith("runs/")) == sorted(
        f"runs/1/{seed}/{kind}"
        for seed in ONE_SEED_SPEC["seeds"]
        for kind in ("curriculum", "vanilla", "vanilla_design_cost", "domain_randomization")
    ), "each run row exactly once"
    assert len(written) == len(set(written)), "a row was written twice"
    with Store(store) as s:
        assert len(s.experiments()) == 1 and s.experiment(1)["status"] == "done"


def test_two_specs_that_share_their_vanilla_runs_train_each_once(tmp_path):
    """Specs that differ only in name need the same vanilla keys: a lease by key, then a copy."""
    store = tmp_path / "store"
    Store(store).close()
    count_writes(store)
    results = race(tmp_path, [ONE_SEED_SPEC, {**ONE_SEED_SPEC, "name": "the same, renamed"}], store)
    assert [code for code, _ in results] == [0, 0], results
    written, trained = writes(store)
    assert len(trained) == 3, "vanilla at t, at t + design cost, randomized: both experiments need them"
    assert all(len(times) == 1 for times in trained.values()), f"a vanilla key was trained twice: {trained}"
    runs = [w for w in written if w.startswith("runs/")]
    assert len(runs) == len(set(runs)) == 8, "each experiment's 4 run rows, once each"
    trainings = [w for w in written if w.startswith("trainings/")]
    assert len(trainings) == len(set(trainings)) == 4, "4 grid trainings, each trained once"


def test_a_dashboard_launch_of_a_spec_a_cli_head_runs_attaches_to_it(tmp_path, monkeypatch):
    """No second experiment, and a worker started afterwards finds nothing queued to train again."""
    from dashboard import launching
    from engine.spec import ExperimentSpec

    monkeypatch.setenv("CURRIGRAPH_NO_WORKER", "1")
    store = tmp_path / "store"
    Store(store).close()
    count_writes(store)
    path = write_spec(tmp_path, ONE_SEED_SPEC, "race0.yaml")
    head = subprocess.Popen(
        [*ENGINE, "run", str(path), "--store", str(store), "--workers", "1"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 120
    with Store(store) as s:
        while not s.experiments() and time.monotonic() < deadline:
            time.sleep(0.1)
        answer = launching.launch(s, ExperimentSpec.from_file(path))
        assert answer == (1, "attached")
        assert head.wait(timeout=300) == 0, head.stderr.read()
        assert launching.launch(s, ExperimentSpec.from_file(path)) == (1, "done")
        assert len(s.experiments()) == 1
    worker = run_cli("worker", "--once", "--store", str(store))
    assert "started" not in worker.stderr, worker.stderr
    written, _ = writes(store)
    assert len(written) == len(set(written)) == 4 + 4, "grid trainings and run rows, each once"


def test_a_launch_requeues_a_stopped_experiment_of_its_spec_and_a_claim_skips_a_live_head(tmp_path):
    """Cancelled, failed and interrupted share one path: queued again, never a second experiment."""
    from engine.spec import ExperimentSpec

    spec = ExperimentSpec.parse(TINY_SPEC)
    dead = subprocess.Popen(["true"])
    dead.wait()
    with Store(tmp_path / "store") as s:
        assert lifecycle.launch(s, spec.to_dict(), spec.spec_hash) == (1, "queued")
        assert lifecycle.launch(s, spec.to_dict(), spec.spec_hash) == (1, "attached")
        for status, pid in (("cancelled", None), ("failed", None), ("running", dead.pid)):
            s.set_status(1, status)
            s.set_worker(1, pid)
            assert lifecycle.launch(s, spec.to_dict(), spec.spec_hash) == (1, "requeued"), status
            assert s.experiment(1)["status"] == "queued"
        # two heads resume it one after the other (the parent process stands for the first, live head):
        # the first one's start claims it, so the second is refused and the row keeps the first's pid
        s._db.execute("UPDATE experiments SET status = 'running', worker_pid = ? WHERE id = 1", (dead.pid,))
        assert lifecycle.start_run(s, spec.to_dict(), spec.spec_hash, os.getppid()) == (1, False, "interrupted")
        with pytest.raises(Exception, match=f"being run by process {os.getppid()}"):
            lifecycle.start_run(s, spec.to_dict(), spec.spec_hash, os.getpid())
        assert s.experiment(1)["worker_pid"] == os.getppid()
        assert lifecycle.launch(s, spec.to_dict(), spec.spec_hash) == (1, "attached")
        assert len(s.experiments()) == 1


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


EXEC_INTERRUPTED = """
import os, signal, time
from engine.running import executors


def main():  # as engine.cli.main: arms the handler with its own code, and catches the interrupt
    signal.signal(signal.SIGTERM, executors.interrupt)
    executors.arm_interrupts(main.__code__)
    try:
        # the signal arrives while exec'd code runs, as when a dataclass is made mid-import
        exec("import os, signal\\nos.kill(os.getpid(), signal.SIGTERM)\\nfor i in range(200_000): pass")
        print("exec ended", flush=True)
        time.sleep(10)
    except KeyboardInterrupt:
        print("interrupted", flush=True)
    return 130


raise SystemExit(main())
"""


def test_an_interrupt_inside_execd_code_still_ends_python_m_with_130(tmp_path):
    """CPython ends a ``python -m`` process by SIGINT (-2) when a ``KeyboardInterrupt`` left code that
    ``exec`` ran from a string, even one caught later: ``engine run`` exited -2 after printing that it was
    cancelled, about 1 time in 20 under load (a SIGTERM during the lazy import of its progress display)."""
    (tmp_path / "interrupted_in_exec.py").write_text(EXEC_INTERRUPTED)
    env = {**os.environ, "PYTHONPATH": f"{ROOT}{os.pathsep}{tmp_path}"}
    proc = subprocess.run(
        [sys.executable, "-m", "interrupted_in_exec"], env=env, capture_output=True, text=True, timeout=60
    )
    assert proc.stdout.split() == ["exec", "ended", "interrupted"], proc
    assert proc.returncode == 130, proc


def test_steps_move_while_a_job_trains_and_a_pause_is_not_working_time(tmp_path):
    """Live step reports: the vanilla stage's steps grow while its job count stands still; a resumed stage's
    working seconds leave out the pause before the resume."""
    from dashboard.progress import stage_rows
    from engine.store import worked_seconds

    # sb3 runs, one job a run, each reporting its steps at most once a second as it trains, and long enough
    # (t = 4,096: some 3 s a run here) for a report to land between results; pendulum's default batched runs
    # are one batch of under a second at TINY_SPEC's budget, done before a report shows
    spec = {**ONE_SEED_SPEC, "trainer": "sb3", "curriculum": {"phase_timesteps": 256, "total_timesteps": 4096}}
    path, store = write_spec(tmp_path, spec), tmp_path / "store"
    proc = subprocess.Popen(
        [*ENGINE, "run", str(path), "--store", str(store), "--workers", "1"],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    from engine.errors import StoreError

    seen: list[tuple[int, int]] = []
    marks: set[tuple] = set()
    while proc.poll() is None:
        time.sleep(0.2)
        try:  # a store.db being made is empty at first: read it once it is a store
            with Store(store, create=False) as s:
                if s.experiments():
                    rows = [r for r in s.progress(1) if r["stage"] == "vanilla"]
                    seen += [(r["done"], r["steps_done"]) for r in rows]
                    marks |= {(r["paced_worked"], r["paced_steps"], r["steps_done"]) for r in rows}
        except StoreError:
            continue
    assert proc.returncode == 0, proc.stderr.read()
    moved = {done for done, steps in seen if any(d == done and st != steps for d, st in seen)}
    assert moved, f"the vanilla steps only moved when a job ended: {sorted(set(seen))}"
    # the pace is measured from the stage's first report of steps: unknown before it, then fixed for the session
    with Store(store) as s:
        vanilla = next(r for r in s.progress(1) if r["stage"] == "vanilla")
        evaluate = next(r for r in s.progress(1) if r["stage"] == "evaluate")
    assert 0 < vanilla["paced_steps"] < vanilla["steps_done"] and 0 < vanilla["paced_worked"] < vanilla["worked"]
    assert evaluate["paced_steps"] is None, "the evaluations report only results: no live report to measure from"
    assert {(w, p) for w, p, _ in marks if p is not None} == {(vanilla["paced_worked"], vanilla["paced_steps"])}
    assert all(p is None for _, p, steps in marks if steps < vanilla["paced_steps"]), marks
    with Store(store) as s:  # as if the grid had been cancelled and resumed 1,000 s later
        grid = next(r for r in s.progress(1) if r["stage"] == "grid")
        s._db.execute("UPDATE progress SET started = started - 1000 WHERE experiment_id = 1 AND stage = 'grid'")
    run_here("run", str(path), "--store", str(store), "--workers", "1")
    with Store(store) as s:
        again = next(r for r in s.progress(1) if r["stage"] == "grid")
    assert again["updated"] - again["started"] > 1000
    assert worked_seconds(grid) <= worked_seconds(again) < worked_seconds(grid) + 5, (grid, again)
    shown = stage_rows([again], now=again["updated"]).set_index("stage").loc["grid", "time"]
    assert shown.endswith(" s") and float(shown[:-2]) < 90, shown


def test_a_head_paused_past_its_lease_writes_nothing_that_another_head_took_over(tmp_path):
    """SIGSTOP a head mid-grid past its lease time; a second head, on a spec that shares those trainings,
    takes the leases over, trains them and stores them. After SIGCONT, the first head's results arrive
    from its pool: it finds its lease gone, in the write's own transaction, drops each with one line and
    goes on. Every training is written once (a trigger counts the writes of every process)."""
    store = tmp_path / "store"
    env = {**os.environ, "CURRIGRAPH_LEASE_SECONDS": "10"}
    first = {**SLOW, "grid": {"timesteps": 4096, "last_episodes": 2}, "seeds": [0]}
    second = {**first, "name": "wider", "parameters": {"g": [10.0, 12.0, 14.0], "m": [1.0, 1.4, 1.8]}}
    with Store(store):
        pass
    count_writes(store)

    def head(spec: dict, name: str) -> subprocess.Popen:
        path = write_spec(tmp_path, spec, name)
        return subprocess.Popen(
            [*ENGINE, "run", str(path), "--store", str(store), "--workers", "2"],
            cwd=ROOT,
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )

    def until(condition, timeout: float = 240) -> None:
        deadline = time.monotonic() + timeout
        while not condition():
            assert time.monotonic() < deadline, "timed out"
            time.sleep(0.2)

    def grid_states(experiment: int) -> list[str]:
        with Store(store) as s:
            return [t["state"] for t in s.tasks(experiment, "grid")] if len(s.experiments()) >= experiment else []

    paused = head(first, "first.yaml")
    other = None
    try:
        until(lambda: "running" in grid_states(1))
        paused.send_signal(signal.SIGSTOP)  # the head only: its pool trains on, and its results wait for it
        other = head(second, "second.yaml")
        until(lambda: len(writes(store)[0]) >= 9)  # the second head trained and stored all 9 trainings
        with Store(store) as s:
            s.request_cancel(2)
        other.communicate(timeout=120)
        paused.send_signal(signal.SIGCONT)
        until(lambda: grid_states(1) and all(state in ("done", "reused") for state in grid_states(1)))
        with Store(store) as s:
            s.request_cancel(1)
        _, err = paused.communicate(timeout=120)
    finally:
        for proc in (paused, other):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.kill()
    rows, _ = writes(store)
    trainings = [r for r in rows if r.startswith("trainings/")]
    assert len(trainings) == 9 and len(set(trainings)) == 9, "each training written once, by one head"
    assert "another process took its lease over while this one was paused; this result is dropped" in err, err
    assert set(grid_states(1)) == {"reused"}, "the first head stored none of its grid: the second head's is used"
