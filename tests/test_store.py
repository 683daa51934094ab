"""The store: a real SQLite database and model folder in a temporary directory."""

from __future__ import annotations

import sqlite3
import threading

import pytest

from engine.errors import CorruptModel, StoreError
from engine.store import POOLED_SEED, SCHEMA_VERSION, STATUSES, Store, combo_key

SPEC = {"name": "tiny", "environment": "pendulum", "parameters": {"g": [10.0, 14.0]}}


@pytest.fixture
def store(tmp_path):
    with Store(tmp_path / "store") as s:
        yield s


def zipped(text: str | bytes) -> bytes:
    """A model file's bytes as the store expects them: a zip with an SB3 model's parts, holding ``text``."""
    import io
    import zipfile

    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:  # members dated 1980: the same text gives the same bytes
        archive.writestr(zipfile.ZipInfo("data"), "{}")
        archive.writestr(zipfile.ZipInfo("policy.pth"), text)
    return out.getvalue()


TRAINING = {  # a grid training's made-up numbers, without its model file
    "environment": "pendulum",
    "combination": {"g": 10.0, "m": 1.0},
    "algorithm": "PPO",
    "seed": 0,
    "timesteps": 512,
    "curve": [[128, -1200.5], [256, -1100.0]],
    "seconds": 2.0,
}


def put(store: Store, key: str, **fields) -> None:
    """A grid training with made-up numbers; ``fields`` override them."""
    store.put_training(key, **{**TRAINING, "model": zipped("model " + key), **fields})


# --- the database ---------------------------------------------------------------------


def test_a_new_store_makes_its_folder_in_wal_mode_at_the_current_schema(tmp_path):
    root = tmp_path / "a" / "b"
    Store(root).close()
    assert (root / "store.db").is_file() and (root / "models").is_dir()
    db = sqlite3.connect(root / "store.db")
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
    assert {"experiments", "progress", "tasks", "trainings", "evaluations", "plans", "runs"} <= tables


def test_the_default_folder_is_currigraph_store(tmp_path, monkeypatch):
    monkeypatch.setenv("CURRIGRAPH_STORE", str(tmp_path / "env-store"))
    with Store() as s:
        assert s.root == tmp_path / "env-store"
    assert (tmp_path / "env-store" / "store.db").is_file()


def test_a_store_from_a_newer_currigraph_is_refused(tmp_path):
    root = tmp_path / "store"
    Store(root).close()
    db = sqlite3.connect(root / "store.db")
    db.execute(f"PRAGMA user_version={SCHEMA_VERSION + 1}")
    db.close()
    with pytest.raises(StoreError, match=f"schema version {SCHEMA_VERSION + 1}"):
        Store(root)


def test_reopening_a_store_keeps_its_data(tmp_path):
    root = tmp_path / "store"
    with Store(root) as s:
        experiment_id = s.create_experiment(SPEC, "hash1")
        s.set_status(experiment_id, "done")
        put(s, "k1")
        s.put_evaluations([("k1", combo_key({"g": 10.0, "m": 1.0}), 2, 100, -150.0, [-140.0, -160.0], 400)])
        s.put_plan(experiment_id, 0, {"path": [1, 2]})
        s.put_run(experiment_id, 0, "curriculum", {"eval_reward": -170.0})
    with Store(root) as s:
        assert s.experiment(experiment_id)["status"] == "done"
        assert s.find_experiment("hash1") == experiment_id
        assert s.read_model("k1") == zipped("model k1")
        assert s.evaluations(["k1"], 2, 100) == {("k1", '{"g":10.0,"m":1.0}'): -150.0}
        assert s.plans(experiment_id) == {0: {"path": [1, 2]}}
        assert s.runs(experiment_id) == {(0, "curriculum"): {"eval_reward": -170.0}}


def test_combo_key_sorts_names_and_writes_floats():
    assert combo_key({"m": 1, "g": 10.0}) == '{"g":10.0,"m":1.0}'
    assert combo_key({"g": 10}) == combo_key({"g": 10.0})


# --- experiments ----------------------------------------------------------------------


def test_create_find_and_read_experiments(store):
    first = store.create_experiment(SPEC, "hash1")
    second = store.create_experiment({**SPEC, "name": "other"}, "hash2", status="done")
    third = store.create_experiment(SPEC, "hash1")
    assert (first, second, third) == (1, 2, 3)
    exp = store.experiment(first)
    assert exp["id"] == 1 and exp["name"] == "tiny" and exp["spec"] == SPEC and exp["spec_hash"] == "hash1"
    assert exp["status"] == "queued" and exp["error"] is None and exp["summary"] is None
    assert exp["worker_pid"] is None and exp["created"] == exp["updated"]
    assert store.experiment(second)["status"] == "done"
    assert store.find_experiment("hash1") == third, "the newest with the hash"
    assert store.find_experiment("hash2") == second
    assert store.find_experiment("nope") is None
    assert [e["id"] for e in store.experiments()] == [3, 2, 1]


def test_an_unknown_experiment_raises_store_error(store):
    with pytest.raises(StoreError, match="no experiment with id 7"):
        store.experiment(7)
    with pytest.raises(StoreError, match="no experiment with id 7"):
        store.delete_experiment(7)
    with pytest.raises(StoreError, match="no experiment with id 7"):
        store.requeue(7)


def test_summary_and_worker_are_stored(store):
    experiment_id = store.create_experiment(SPEC, "h")
    store.set_summary(experiment_id, {"improvement": {"mean": 0.25}})
    store.set_worker(experiment_id, 4321)
    exp = store.experiment(experiment_id)
    assert exp["summary"] == {"improvement": {"mean": 0.25}} and exp["worker_pid"] == 4321


def test_delete_removes_the_experiment_and_its_results_but_keeps_trainings(store):
    keep = store.create_experiment(SPEC, "keep")
    gone = store.create_experiment(SPEC, "gone")
    for experiment_id in (keep, gone):
        store.set_progress(experiment_id, "grid", 1, 4, 512, 2048)
        store.set_tasks(experiment_id, "grid", [(0, "a")], "done")
        store.put_plan(experiment_id, 0, {"p": experiment_id})
        store.put_run(experiment_id, 0, "vanilla", {"eval_reward": float(experiment_id)})
    put(store, "k1")
    store.delete_experiment(gone)
    assert [e["id"] for e in store.experiments()] == [keep]
    assert store.find_experiment("gone") is None
    assert (store.progress(gone), store.tasks(gone), store.plans(gone), store.runs(gone)) == ([], [], {}, {})
    assert store.plans(keep) == {0: {"p": keep}} and len(store.progress(keep)) == 1
    assert store.training_keys(["k1"]) == {"k1"} and store.model_path("k1").exists()


def test_set_status_stores_an_error_and_clears_it(store):
    experiment_id = store.create_experiment(SPEC, "h")
    for status in STATUSES:
        store.set_status(experiment_id, status)
        assert store.experiment(experiment_id)["status"] == status
    store.set_status(experiment_id, "failed", error="Traceback: boom")
    assert store.experiment(experiment_id)["error"] == "Traceback: boom"
    store.set_status(experiment_id, "running")
    assert store.experiment(experiment_id)["error"] is None


def test_set_status_refuses_an_unknown_status(store):
    experiment_id = store.create_experiment(SPEC, "h")
    with pytest.raises(ValueError, match="'finished' is not one of"):
        store.set_status(experiment_id, "finished")
    assert store.experiment(experiment_id)["status"] == "queued"


@pytest.mark.parametrize(
    ("before", "after", "asked"),
    [
        ("queued", "cancelled", True),
        ("running", "cancelling", True),
        ("cancelling", "cancelling", False),
        ("cancelled", "cancelled", False),
        ("done", "done", False),
        ("failed", "failed", False),
    ],
)
def test_request_cancel(store, before, after, asked):
    experiment_id = store.create_experiment(SPEC, "h", status=before)
    assert store.request_cancel(experiment_id) is asked
    assert store.experiment(experiment_id)["status"] == after


def test_claim_queued_takes_the_oldest_queued_experiment(store):
    done = store.create_experiment(SPEC, "a", status="done")
    first = store.create_experiment(SPEC, "b")
    second = store.create_experiment(SPEC, "c")
    store.set_status(first, "queued", error="left from before")
    assert store.claim_queued(111) == first
    exp = store.experiment(first)
    assert (exp["status"], exp["worker_pid"], exp["error"]) == ("running", 111, None)
    assert store.claim_queued(222) == second
    assert store.experiment(second)["worker_pid"] == 222
    assert store.claim_queued(333) is None
    assert store.experiment(done)["status"] == "done"


def test_claim_queued_gives_one_queued_experiment_to_one_claimant(tmp_path):
    root = tmp_path / "store"
    with Store(root) as s:
        experiment_id = s.create_experiment(SPEC, "h")
    claimants = 8
    handles = [Store(root) for _ in range(claimants)]  # one connection each, as separate workers have
    barrier = threading.Barrier(claimants)
    claimed: dict[int, int | None] = {}

    def claim(pid: int) -> None:
        barrier.wait()
        claimed[pid] = handles[pid].claim_queued(1000 + pid)

    threads = [threading.Thread(target=claim, args=(pid,)) for pid in range(claimants)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    winners = [pid for pid, got in claimed.items() if got is not None]
    assert len(claimed) == claimants and len(winners) == 1
    assert claimed[winners[0]] == experiment_id
    assert handles[0].experiment(experiment_id)["worker_pid"] == 1000 + winners[0]
    for h in handles:
        h.close()


def test_claim_queued_twice_on_one_queued_experiment(tmp_path):
    root = tmp_path / "store"
    with Store(root) as a, Store(root) as b:
        experiment_id = a.create_experiment(SPEC, "h")
        assert a.claim_queued(1) == experiment_id
        assert b.claim_queued(2) is None
        assert b.experiment(experiment_id)["worker_pid"] == 1


def test_requeue_resumes_cancelled_and_failed_experiments_only(store):
    ids = {status: store.create_experiment(SPEC, status, status=status) for status in STATUSES}
    store.set_status(ids["failed"], "failed", error="boom")
    store.set_worker(ids["failed"], 99)
    for status, experiment_id in ids.items():
        assert store.requeue(experiment_id) is (status in ("cancelled", "failed")), status
    failed = store.experiment(ids["failed"])
    assert (failed["status"], failed["error"], failed["worker_pid"]) == ("queued", None, None)
    assert store.experiment(ids["cancelled"])["status"] == "queued"
    for status in ("running", "cancelling", "done"):
        assert store.experiment(ids[status])["status"] == status


def test_requeue_from_chosen_statuses(store):
    experiment_id = store.create_experiment(SPEC, "h", status="running")
    assert store.requeue(experiment_id, from_statuses=("failed",)) is False
    assert store.requeue(experiment_id, from_statuses=("running",)) is True
    assert store.experiment(experiment_id)["status"] == "queued"
    with pytest.raises(ValueError, match="'stopped'"):
        store.requeue(experiment_id, from_statuses=("queued", "stopped"))


# --- progress and tasks ---------------------------------------------------------------


def test_progress_is_one_row_per_stage_in_the_order_stages_started(store):
    experiment_id = store.create_experiment(SPEC, "h")
    assert store.progress(experiment_id) == []
    store.set_progress(experiment_id, "grid", 0, 4, 0, 2048)
    store.set_progress(experiment_id, "evaluate", 0, 16, 0, 6400)
    store.set_progress(experiment_id, "grid", 3, 4, 1536, 2048)
    rows = store.progress(experiment_id)
    assert [r["stage"] for r in rows] == ["grid", "evaluate"]
    grid = rows[0]
    assert (grid["done"], grid["total"], grid["steps_done"], grid["steps_total"]) == (3, 4, 1536, 2048)
    assert grid["experiment_id"] == experiment_id and grid["started"] <= grid["updated"]
    assert store.progress(store.create_experiment(SPEC, "other")) == []


def test_tasks_are_set_in_batches_and_updated_in_place(store):
    experiment_id = store.create_experiment(SPEC, "h")
    a, b = combo_key({"g": 10.0}), combo_key({"g": 14.0})
    store.set_tasks(experiment_id, "grid", [(0, a), (0, b), (1, a)], "queued")
    store.set_tasks(experiment_id, "grid", [(0, b)], "running")
    store.set_tasks(experiment_id, "evaluate", [(0, a)], "done")
    grid = [(t["seed"], t["combination"], t["state"]) for t in store.tasks(experiment_id, "grid")]
    assert grid == [(0, a, "queued"), (0, b, "running"), (1, a, "queued")]
    assert [(t["stage"], t["state"]) for t in store.tasks(experiment_id, "evaluate")] == [("evaluate", "done")]
    assert len(store.tasks(experiment_id)) == 4
    assert store.tasks(experiment_id, "curriculum") == []


# --- trainings and evaluations --------------------------------------------------------


def test_a_training_round_trips_with_its_model_file(store):
    model = zipped(bytes(range(256)) * 40)  # binary, not text
    put(store, "abc", combination={"m": 1, "g": 10}, model=model, seconds=3.5)
    assert store.model_path("abc") == store.root / "models" / "abc.zip"
    assert (store.root / "models" / "abc.zip").read_bytes() == model
    assert store.read_model("abc") == model
    assert [p.name for p in store.models_dir.iterdir()] == ["abc.zip"], "no temporary file is left"
    row = store.trainings(["abc", "missing"])["abc"]
    assert row["combination"] == {"g": 10.0, "m": 1.0}
    assert row["curve"] == [[128, -1200.5], [256, -1100.0]]
    assert (row["environment"], row["algorithm"], row["seed"], row["timesteps"], row["seconds"]) == (
        "pendulum",
        "PPO",
        0,
        512,
        3.5,
    )
    assert set(store.trainings(["abc", "missing"])) == {"abc"}


def test_putting_a_training_again_replaces_it(store):
    put(store, "k", model=zipped("old"), seconds=1.0)
    put(store, "k", model=zipped("new"), seconds=2.0)
    assert store.read_model("k") == zipped("new")
    assert store.trainings(["k"])["k"]["seconds"] == 2.0


def test_training_keys_finds_stored_keys_past_the_chunk_size(store):
    stored = {f"k{i:04d}" for i in range(0, 1200, 2)}
    for key in stored:
        put(store, key, model=zipped("m"))
    asked = [f"k{i:04d}" for i in range(1200)]
    assert store.training_keys(asked) == stored
    assert set(store.trainings(asked)) == stored
    assert store.training_keys([]) == set() and store.trainings([]) == {}


def test_evaluations_and_their_steps(store):
    put(store, "k1")
    put(store, "k2")
    on_a, on_b = combo_key({"g": 10.0}), combo_key({"g": 14.0})
    store.put_evaluations(
        [
            ("k1", on_a, 2, 100, -150.0, [-140.0, -160.0], 400),
            ("k1", on_b, 2, 100, -300.0, [-290.0, -310.0], 400),
            ("k2", on_a, 2, 100, -180.0, [-170.0, -190.0], 380),
            ("k1", on_a, 5, 100, -155.0, [-150.0] * 5, 1000),  # other episodes
            ("k1", on_a, 2, 7, -149.0, [-149.0, -149.0], 400),  # other seed
        ]
    )
    assert store.evaluations(["k1", "k2"], 2, 100) == {
        ("k1", on_a): -150.0,
        ("k1", on_b): -300.0,
        ("k2", on_a): -180.0,
    }
    assert store.evaluation_steps(["k1", "k2"], 2, 100) == {("k1", on_a): 400, ("k1", on_b): 400, ("k2", on_a): 380}
    assert store.evaluations(["k1"], 5, 100) == {("k1", on_a): -155.0}
    assert store.evaluations(["k1"], 2, 7) == {("k1", on_a): -149.0}
    assert store.evaluations(["k2"], 5, 100) == {}
    store.put_evaluations([("k2", on_a, 2, 100, -120.0, [-120.0, -120.0], 390)])
    assert store.evaluations(["k2"], 2, 100) == {("k2", on_a): -120.0}


def test_an_evaluation_needs_its_training(store):
    with pytest.raises(sqlite3.IntegrityError):
        store.put_evaluations([("no such training", combo_key({"g": 10.0}), 2, 100, -1.0, [-1.0, -1.0], 400)])


# --- plans and runs -------------------------------------------------------------------


def test_plans_and_runs_by_seed(store):
    experiment_id = store.create_experiment(SPEC, "h")
    other = store.create_experiment(SPEC, "other")
    store.put_plan(experiment_id, 0, {"path": ["a", "b"]})
    store.put_plan(experiment_id, 1, {"path": ["a"]})
    store.put_plan(experiment_id, 1, {"path": ["a", "c"]})  # replaced
    store.put_plan(other, POOLED_SEED, {"path": ["z"]})
    store.put_run(experiment_id, 0, "curriculum", {"eval_reward": -170.0})
    store.put_run(experiment_id, 0, "vanilla", {"eval_reward": -400.0})
    store.put_run(experiment_id, 1, "vanilla", {"eval_reward": -380.0})
    assert store.plans(experiment_id) == {0: {"path": ["a", "b"]}, 1: {"path": ["a", "c"]}}
    assert store.plans(other) == {-1: {"path": ["z"]}}
    assert store.runs(experiment_id) == {
        (0, "curriculum"): {"eval_reward": -170.0},
        (0, "vanilla"): {"eval_reward": -400.0},
        (1, "vanilla"): {"eval_reward": -380.0},
    }
    assert store.runs(other) == {}


def test_clear_results_forgets_plans_and_runs_of_one_experiment_only(store):
    experiment_id = store.create_experiment(SPEC, "h")
    other = store.create_experiment(SPEC, "other")
    for e in (experiment_id, other):
        store.put_plan(e, 0, {"p": 1})
        store.put_run(e, 0, "vanilla", {"eval_reward": 1.0})
        store.set_progress(e, "grid", 4, 4, 2048, 2048)
    put(store, "k1")
    store.clear_results(experiment_id)
    assert store.plans(experiment_id) == {} and store.runs(experiment_id) == {}
    assert store.plans(other) == {0: {"p": 1}} and store.runs(other) == {(0, "vanilla"): {"eval_reward": 1.0}}
    assert len(store.progress(experiment_id)) == 1, "progress is not a result"
    assert store.training_keys(["k1"]) == {"k1"}
    assert store.experiment(experiment_id)["status"] == "queued"


# --- throughput -----------------------------------------------------------------------


def test_throughput_is_total_steps_over_total_seconds(store):
    assert store.throughput("pendulum") is None
    put(store, "a", timesteps=1000, seconds=2.0)
    put(store, "b", timesteps=3000, seconds=2.0)
    put(store, "c", timesteps=600, seconds=1.0, algorithm="SAC")
    put(store, "d", timesteps=9999, seconds=0.0)  # no time measured: left out
    put(store, "e", timesteps=5000, seconds=1.0, environment="cartpole")
    # PPO and SAC on pendulum: (1000 + 3000 + 600) steps in (2 + 2 + 1) s
    assert store.throughput("pendulum") == (pytest.approx(920.0), 3)
    assert store.throughput("pendulum", "PPO") == (pytest.approx(1000.0), 2)
    assert store.throughput("pendulum", "SAC") == (pytest.approx(600.0), 1)
    assert store.throughput("pendulum", "TD3") is None
    assert store.throughput("cartpole") == (pytest.approx(5000.0), 1)
    assert store.throughput("acrobot") is None


def test_run_throughput_is_the_stored_runs_total_steps_over_total_seconds(store):
    """Runs are priced apart from the grid: a batched grid trains faster per process than one SB3 agent."""
    assert store.run_throughput("pendulum") is None
    pendulum = store.create_experiment({**SPEC, "environment": "pendulum"}, "p")
    sac = store.create_experiment({**SPEC, "environment": "pendulum", "algorithm": "SAC"}, "s")
    cartpole = store.create_experiment({**SPEC, "environment": "cartpole"}, "c")
    store.put_run(pendulum, 0, "curriculum", {"timesteps": 3000, "seconds": 2.0})
    store.put_run(pendulum, 0, "vanilla", {"timesteps": 1000, "seconds": 2.0})
    store.put_run(pendulum, 1, "vanilla", {"timesteps": 5000, "seconds": 0.0})  # no time measured: left out
    store.put_run(sac, 0, "vanilla", {"timesteps": 600, "seconds": 1.0})
    store.put_run(cartpole, 0, "vanilla", {"timesteps": 5000, "seconds": 1.0})
    # PPO (the default, unnamed in the spec) and SAC on pendulum: (3000 + 1000 + 600) steps in (2 + 2 + 1) s
    assert store.run_throughput("pendulum") == (pytest.approx(920.0), 3)
    assert store.run_throughput("pendulum", "PPO") == (pytest.approx(1000.0), 2)
    assert store.run_throughput("pendulum", "SAC") == (pytest.approx(600.0), 1)
    assert store.run_throughput("cartpole") == (pytest.approx(5000.0), 1)
    assert store.run_throughput("acrobot") is None
    assert store.throughput("pendulum") is None, "the grid's throughput reads trainings only"


def test_throughput_is_none_when_no_training_has_a_time(store):
    put(store, "a", timesteps=1000, seconds=0.0)
    assert store.throughput("pendulum") is None


def test_a_version_1_store_is_migrated_without_losing_a_number(tmp_path):
    """Version 1 named the run charged with the design cost ``vanilla_full_cost``; version 2 renames it."""
    root = tmp_path / "old"
    with Store(root) as s:
        exp = s.create_experiment(SPEC, "h1", status="done")
        run = {"timesteps": 4096, "eval_reward": -150.0, "eval_returns": [-150.0], "curve": [], "seconds": 1.0}
        s.put_run(exp, 0, "vanilla_full_cost", run)
        s.put_run(exp, 0, "vanilla", {**run, "eval_reward": -300.0})
        row = {"seed": 0, "vanilla_full_cost": -150.0, "improvement_full_cost": 0.25, "curriculum": -200.0}
        s.set_summary(
            exp,
            {
                "per_seed": [row],
                "vanilla_full_cost": {"mean": -150.0, "std": 0.0},
                "improvement_full_cost": {"mean": 0.25, "std": 0.0},
                "design_timesteps": {"mean": 2048.0},
            },
        )
    db = sqlite3.connect(root / "store.db")
    db.execute("PRAGMA user_version=1")
    db.commit()
    db.close()
    with Store(root) as s:
        assert s._db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        runs = s.runs(exp)
        assert set(runs) == {(0, "vanilla"), (0, "vanilla_design_cost")}
        assert runs[(0, "vanilla_design_cost")]["eval_reward"] == -150.0
        assert runs[(0, "vanilla")]["eval_reward"] == -300.0
        summary = s.experiment(exp)["summary"]
        assert summary["vanilla_design_cost"] == {"mean": -150.0, "std": 0.0}
        assert summary["improvement_design_cost"]["mean"] == 0.25
        assert summary["design_cost"] == {"mean": 2048.0}
        assert summary["per_seed"] == [
            {"seed": 0, "vanilla_design_cost": -150.0, "improvement_design_cost": 0.25, "curriculum": -200.0}
        ]
        assert not any("full_cost" in k or k == "design_timesteps" for k in summary)
    with Store(root) as s:  # opening again migrates nothing twice
        assert s.experiment(exp)["summary"]["design_cost"] == {"mean": 2048.0}


def test_a_model_file_that_is_not_the_stored_one_is_refused(store):
    put(store, "k1")
    assert store.read_model("k1") == zipped("model k1") and store.model_ok("k1")
    store.model_path("k1").write_bytes(b"model k1, replaced by someone with write access to models/")
    with pytest.raises(CorruptModel, match="SHA-256 differs"):
        store.read_model("k1")
    store.model_path("k1").unlink()
    assert not store.model_ok("k1")
    store.forget_training("k1")
    assert store.training_keys(["k1"]) == set()


def test_evaluations_are_written_only_while_their_lease_is_held(store):
    """A head paused past its lease, whose evaluations another head took over, writes none of its own."""
    put(store, "k1")
    row = ("k1", '{"g": 10.0}', 1, 100, -900.0, [-900.0], 200)
    lease = "eval:k1:1:100"
    assert store.claim([lease], 111, lambda pid: True) == {lease}
    assert not store.put_evaluations([row], lease, owner=222), "222 holds no lease: nothing is written"
    assert store.evaluation_steps(["k1"], 1, 100) == {}
    assert store.put_evaluations([row], lease, owner=111)
    assert store.evaluation_steps(["k1"], 1, 100) == {("k1", '{"g": 10.0}'): 200}
    store.release([lease], 111)
    assert not store.put_evaluations([(*row[:4], -1.0, *row[5:])], lease, owner=111), "released: nothing"
    assert store.put_evaluations([row]), "without a lease, as before"


def test_a_model_file_that_is_no_plain_model_zip_is_refused_before_it_is_loaded(store, tmp_path):
    """Checksums alone let through what someone with write access to the store wrote with its checksum."""
    import hashlib

    put(store, "k1")
    path = store.model_path("k1")
    outside = tmp_path / "outside.zip"
    outside.write_bytes(path.read_bytes())  # the same bytes: the checksum matches
    path.unlink()
    path.symlink_to(outside)
    with pytest.raises(CorruptModel, match="is a symbolic link, not a file of the store's own"):
        store.read_model("k1")
    for text, said in [(b"not a zip at all", "is not a zip"), (zipped("x")[:-30], "is not a zip")]:
        path.unlink()
        path.write_bytes(text)
        store._db.execute("UPDATE trainings SET model_sha256 = ?", (hashlib.sha256(text).hexdigest(),))
        with pytest.raises(CorruptModel, match=said):
            store.read_model("k1")
    import io
    import zipfile

    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:
        archive.writestr("data", "{}")  # no policy.pth
    store.put_training("k2", **{**TRAINING, "model": out.getvalue()})
    with pytest.raises(CorruptModel, match=r"a zip without policy\.pth: not a stable-baselines3 model"):
        store.read_model("k2")


def test_a_version_2_store_gains_model_checksums_and_trusts_its_old_files(tmp_path):
    root = tmp_path / "v2"
    with Store(root) as s:
        put(s, "old")
    db = sqlite3.connect(root / "store.db")
    db.execute("UPDATE trainings SET model_sha256 = NULL")
    db.execute("PRAGMA user_version=2")
    db.commit()
    db.close()
    with Store(root) as s:
        assert s.read_model("old") == zipped("model old"), "a file from before checksums is read as before"


def test_a_version_4_store_gains_working_seconds_and_reads_its_old_progress_rows(tmp_path):
    """Version 5 adds ``progress.worked`` and ``critical``: an old row has neither, and reads as updated − started."""
    from engine.store import worked_seconds

    root = tmp_path / "v4"
    with Store(root) as s:
        exp = s.create_experiment({"name": "old"}, "h")
    db = sqlite3.connect(root / "store.db")
    db.execute("DROP TABLE progress")
    db.execute(
        "CREATE TABLE progress (experiment_id INTEGER NOT NULL REFERENCES experiments(id) ON DELETE CASCADE, "
        "stage TEXT NOT NULL, done INTEGER NOT NULL, total INTEGER NOT NULL, steps_done INTEGER NOT NULL, "
        "steps_total INTEGER NOT NULL, started REAL NOT NULL, updated REAL NOT NULL, "
        "PRIMARY KEY (experiment_id, stage))"
    )
    db.execute("INSERT INTO progress VALUES (?, 'grid', 2, 4, 200, 400, 100.0, 130.0)", (exp,))
    db.execute("PRAGMA user_version=4")
    db.commit()
    db.close()
    with Store(root) as s:
        (row,) = s.progress(exp)
        assert row["worked"] is None and row["critical"] is None and worked_seconds(row) == 30.0
        assert (row["paced_worked"], row["paced_steps"]) == (None, None), "version 7's columns, unknown"
        s.set_progress(exp, "grid", 3, 4, 300, 400, worked=12.5, critical=100, paced=(9.0, 250))
        (row,) = s.progress(exp)
        assert (row["done"], row["worked"], row["critical"], row["started"]) == (3, 12.5, 100, 100.0)
        assert (row["paced_worked"], row["paced_steps"]) == (9.0, 250)
        s.set_progress(exp, "grid", 4, 4, 400, 400)  # no working seconds given: the stored ones stay
        assert s.progress(exp)[0]["worked"] == 12.5


def test_a_version_8_store_gains_the_probes_table_and_keeps_its_experiments(tmp_path):
    """Version 9 adds ``probes``, the paces timed by ``engine probe``: an old store has none, and gains the table."""
    root = tmp_path / "v8"
    with Store(root) as s:
        exp = s.create_experiment({"name": "old"}, "h")
        put(s, "old")
    db = sqlite3.connect(root / "store.db")
    db.execute("DROP TABLE probes")
    db.execute("PRAGMA user_version=8")
    db.commit()
    db.close()
    with Store(root) as s:
        assert s._db.execute("PRAGMA user_version").fetchone()[0] == SCHEMA_VERSION
        assert s.probe("pendulum", "PPO", "sb3") is None
        s.put_probe("pendulum", "PPO", "sb3", 900, 1.5)
        assert s.probe("pendulum", "PPO", "sb3") == (600.0, 1.5)
        assert s.experiment(exp)["name"] == "old" and s.read_model("old") == zipped("model old")


@pytest.fixture
def read_only_store(tmp_path):
    """A store with a finished (synthetic) experiment on a tmpfs that is then remounted read-only."""
    import subprocess

    from tests.fixtures.mounts import tmpfs
    from tests.fixtures.synthetic import add_synthetic_experiment

    with tmpfs(tmp_path / "medium", "16m") as mount:
        with Store(mount / "store") as s:
            add_synthetic_experiment(s, 2, 2, seeds=(0, 1), name="read-only")
        subprocess.run(["mount", "-o", "remount,ro", str(mount)], check=True, capture_output=True)
        yield mount / "store"


def test_a_store_on_a_read_only_medium_is_read_as_it_is_and_refused_for_writing(read_only_store):
    from tests.conftest import run_here

    before = {p.name: p.read_bytes() for p in read_only_store.iterdir() if p.is_file()}
    with Store(read_only_store, create=False) as s:
        assert s.read_only and [e["name"] for e in s.experiments()] == ["[synthetic] read-only"]
        assert s.runs(s.experiments()[0]["id"]), "its runs are read"
    listed = run_here("list", "--store", str(read_only_store))
    assert "read-only" in listed.stdout
    shown = run_here("show", "1", "--store", str(read_only_store))
    assert "[synthetic] read-only" in shown.stdout
    with pytest.raises(StoreError, match="is on a read-only file system: this command writes to its store"):
        Store(read_only_store)
    after = {p.name: p.read_bytes() for p in read_only_store.iterdir() if p.is_file()}
    assert after == before, "reading it left every file as it was"


def test_a_write_lock_held_past_the_wait_is_busy_not_damaged(tmp_path, monkeypatch, capsys):
    """Another process holding the write lock longer than a write waits: the store is busy, and ``engine run``
    says so in one line (it had said the database was damaged), leaving the store as it was."""
    from engine.cli import main
    from engine.store import database
    from tests.conftest import TINY_SPEC, write_spec

    with Store(tmp_path / "s") as s:
        s.create_experiment({"name": "x"}, "h")
    holder = sqlite3.connect(tmp_path / "s" / "store.db", isolation_level=None)
    holder.execute("BEGIN IMMEDIATE")  # another process's write, not finished
    monkeypatch.setattr(database, "LOCK_SECONDS", 0.2)
    try:
        with Store(tmp_path / "s") as s, pytest.raises(sqlite3.OperationalError) as raised:
            s.set_status(1, "running")
        assert database.is_locked(raised.value)
        code = main(["run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(tmp_path / "s"), "--workers", "1"])
    finally:
        holder.execute("ROLLBACK")
        holder.close()
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"error: the store '{tmp_path / 's'}' is busy"), err
    assert "nothing is damaged" in err and "damaged (" not in err and "Traceback" not in err
    with Store(tmp_path / "s") as s:
        assert [e["status"] for e in s.experiments()] == ["queued"], "nothing was written while it was held"
