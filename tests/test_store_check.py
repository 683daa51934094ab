"""``engine check`` over every table and column kind, and the damage a run recomputes by itself.

Each case damages a copy of the finished tiny store (one row, or one file), then runs the
real CLI: ``check`` names what is wrong and exits 1, ``list`` still lists, ``check --repair``
drops exactly the damaged row (and what depends on it) and nothing else, and afterwards the
store checks clean. Damage that cannot be recomputed (a folder where a model file belongs,
a file where the models folder belongs, a damaged spec) is reported and left alone.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sqlite3
import sys

import pytest

from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import ROOT, TINY_SPEC, run_here, write_spec
from tests.fixtures.fuzz import run_corpus
from tests.test_bad_input import DAMAGE

ROW_DAMAGE = {
    **DAMAGE,
    "runs.result eval_reward as text": (
        "UPDATE runs SET result = json_set(result, '$.eval_reward', 'high') WHERE experiment_id = 1 AND seed = 1 "
        "AND kind = 'curriculum'"
    ),
    "trainings.combination bad JSON": "UPDATE trainings SET combination = '{\"g\": ' WHERE rowid = 2",
    "evaluations.returns bad JSON": "UPDATE evaluations SET returns = '[1,' WHERE rowid = 2",
}


def first_model(root, kind: str):
    """The model file of the first grid training, or of the first run's model."""
    db = sqlite3.connect(root / "store.db")
    try:
        if kind == "grid":
            (key,) = db.execute("SELECT key FROM trainings ORDER BY rowid LIMIT 1").fetchone()
            return root / "models" / f"{key}.zip"
        (name,) = db.execute("SELECT json_extract(result, '$.model') FROM runs ORDER BY rowid LIMIT 1").fetchone()
        return root / "models" / f"{name}.zip"
    finally:
        db.close()


def models_folder_a_file(root) -> None:
    shutil.rmtree(root / "models")
    (root / "models").write_text("not a folder")


def models_folder_a_link_out_of_the_store(root) -> None:
    """models/ moved next to the store and linked back: its files would be written and read outside the store."""
    shutil.move(root / "models", root.parent / "elsewhere")
    (root / "models").symlink_to(root.parent / "elsewhere", target_is_directory=True)


def grid_model_a_folder(root) -> None:
    path = first_model(root, "grid")
    path.unlink()
    path.mkdir()


def grid_model_changed(root) -> None:
    path = first_model(root, "grid")
    path.write_bytes(path.read_bytes()[:-10] + b"0123456789")


def run_model_gone(root) -> None:
    first_model(root, "run").unlink()


def grid_model_a_link_out_of_the_store(root) -> None:
    """The same bytes, so the checksum matches, but in a file outside the store that models/ links to."""
    path = first_model(root, "grid")
    shutil.move(path, root.parent / "outside.zip")
    path.symlink_to(root.parent / "outside.zip")


def grid_model_a_fifo(root) -> None:
    path = first_model(root, "grid")
    path.unlink()
    os.mkfifo(path)  # reading it would block for ever


def grid_model_a_zip_bomb_with_its_checksum(root) -> None:
    """A zip whose directory says it unpacks to 3 GB, its row's checksum rewritten to match, as someone with
    write access to the store could: the checksum alone would let it be loaded."""
    path = first_model(root, "grid")
    data = bytearray(path.read_bytes())
    entry = data.rfind(b"PK\x01\x02")  # the last member's central directory header
    data[entry + 24 : entry + 28] = (3 * 2**30).to_bytes(4, "little")  # its uncompressed size
    path.write_bytes(bytes(data))
    db = sqlite3.connect(root / "store.db")
    db.execute("UPDATE trainings SET model_sha256 = ? WHERE key = ?", (hashlib.sha256(data).hexdigest(), path.stem))
    db.commit()
    db.close()


FILE_DAMAGE = {  # name: (damage, what check names, whether --repair recomputes it)
    "models/ replaced by a file": (models_folder_a_file, "models: is not a folder", False),
    "models/ a link out of the store": (models_folder_a_link_out_of_the_store, "models: is a symbolic link to", False),
    "a grid model replaced by a folder": (grid_model_a_folder, "is not a regular file", False),
    "a grid model's bytes changed": (grid_model_changed, "SHA-256 differs", True),
    "a run's model file deleted": (run_model_gone, "cannot be read", True),
    "a grid model a link out of the store": (grid_model_a_link_out_of_the_store, "is a symbolic link", True),
    "a grid model a FIFO": (grid_model_a_fifo, "is not a regular file (a folder, a FIFO", True),
    "a grid model a zip bomb": (grid_model_a_zip_bomb_with_its_checksum, "says it unpacks to 3.0 GB", True),
}


def counts(root) -> dict[str, int]:
    db = sqlite3.connect(root / "store.db")
    try:
        return {
            t: db.execute(f"SELECT COUNT(*) FROM {t}").fetchone()[0]
            for t in ("trainings", "evaluations", "runs", "plans")
        }
    finally:
        db.close()


def damaged_copy(finished_store, tmp_path, damage: str) -> tuple:
    """A damaged copy of the store beside a healthy second experiment; (its root, the rows the damage changed)."""
    root = tmp_path / "store"
    shutil.copytree(finished_store, root)
    with Store(root) as store:  # a healthy second experiment, which a repair must not touch
        spec = ExperimentSpec.parse({**TINY_SPEC, "name": "healthy", "seeds": [5]})
        store.create_experiment(spec.to_dict(), spec.spec_hash, status="done")
    changed = 0
    if damage in ROW_DAMAGE:
        db = sqlite3.connect(root / "store.db")
        changed = db.execute(ROW_DAMAGE[damage]).rowcount
        db.commit()
        db.close()
    else:
        FILE_DAMAGE[damage][0](root)
    return root, changed


def evaluations_of(root, damage: str) -> int:
    """How many evaluations the training that the damage hit has (they go with it)."""
    db = sqlite3.connect(root / "store.db")
    try:
        rowid = 2 if damage == "trainings.combination bad JSON" else 1
        (key,) = db.execute("SELECT key FROM trainings WHERE rowid = ?", (rowid,)).fetchone()
        return db.execute("SELECT COUNT(*) FROM evaluations WHERE training_key = ?", (key,)).fetchone()[0]
    finally:
        db.close()


@pytest.mark.parametrize("damage", [*ROW_DAMAGE, *FILE_DAMAGE])
def test_check_names_the_damage_and_repair_drops_only_what_a_run_recomputes(finished_store, tmp_path, damage):
    root, changed = damaged_copy(finished_store, tmp_path, damage)
    before = counts(root)
    its_evaluations = evaluations_of(root, damage)  # a dropped training takes its own evaluations with it
    found, listed, repaired, after = run_corpus(
        [
            ["check", "--store", str(root)],
            ["list", "--store", str(root)],
            ["check", "--store", str(root), "--repair"],
            ["check", "--store", str(root)],
        ]
    )
    for result in (found, listed, repaired, after):
        assert isinstance(result["rc"], int) and "Traceback" not in result["stderr"], result
    assert found["rc"] == 1, found
    if damage in ROW_DAMAGE:
        table = damage.split(".")[0]
        assert found["stdout"].startswith(table), found["stdout"]
        repairable = damage != "experiments.spec bad JSON"  # the one row no run can recompute
    else:
        _, named, repairable = FILE_DAMAGE[damage]
        assert named in found["stdout"], found["stdout"]
    assert listed["rc"] == 0, listed
    assert repaired["rc"] == (0 if repairable else 1), repaired
    assert after["rc"] == (0 if repairable else 1), after
    lost = {t: before[t] - n for t, n in counts(root).items()}
    expected = dict.fromkeys(before, 0)
    if not repairable:
        assert lost == expected, "nothing is dropped for what cannot be recomputed"
        return
    table = damage.split(".")[0] if damage in ROW_DAMAGE else ("runs" if "run's" in damage else "trainings")
    if table in expected:
        expected[table] = changed or 1  # a file damage hits one model
    if table == "trainings":
        expected["evaluations"] = its_evaluations
    assert lost == expected, lost
    with Store(root) as s:
        assert s.experiment(2)["status"] == "done", "the healthy experiment is not touched"
        assert s.experiment(1)["status"] == "failed" and "engine check --repair" in s.experiment(1)["error"]


def test_engine_run_recomputes_damaged_rows_to_the_same_numbers(finished_store, tmp_path):
    """A damaged summary, run, plan, training curve and evaluation, all at once: the spec's run heals them."""
    root = tmp_path / "store"
    shutil.copytree(finished_store, root)
    with Store(root) as s:
        reference = s.experiment(1)["summary"]
        runs = {k: r["eval_reward"] for k, r in s.runs(1).items()}
    db = sqlite3.connect(root / "store.db")
    for name in (
        "experiments.summary bad JSON",
        "runs.result a list",
        "plans.plan bad JSON",
        "trainings.curve bad JSON",
        "evaluations.reward as text",
        "experiments.spec bad JSON",
    ):
        db.execute(ROW_DAMAGE[name])
    db.commit()
    db.close()
    spec = write_spec(tmp_path, TINY_SPEC)
    proc = run_here("run", str(spec), "--store", str(root), "--workers", "1", check=False)
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr and "recomputing it" in proc.stderr, proc.stderr
    with Store(root) as s:
        healed = s.experiment(1)
        assert healed["status"] == "done"
        assert {k: r["eval_reward"] for k, r in s.runs(1).items()} == runs, "the same seeds give the same numbers"
        for part in ("per_seed", "vs_vanilla", "vs_vanilla_design_cost", "design_cost", "target"):
            assert healed["summary"][part] == reference[part], part
    assert run_here("check", "--store", str(root)).returncode == 0


def test_a_folder_in_a_model_files_place_stops_a_run_before_it_drops_anything(finished_store, tmp_path):
    root, _ = damaged_copy(finished_store, tmp_path, "a grid model replaced by a folder")
    before = counts(root)
    proc = run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(root), check=False)
    assert proc.returncode == 2, proc.stderr
    assert "is not a regular file" in proc.stderr and "move it away" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr
    assert counts(root) == before, "no training or evaluation was deleted"
    (tmp_path / "b").mkdir()
    models, _ = damaged_copy(finished_store, tmp_path / "b", "models/ replaced by a file")
    proc = run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(models), check=False)
    assert proc.returncode == 2 and "is not a folder" in proc.stderr and "Traceback" not in proc.stderr, proc.stderr


def test_a_models_folder_linked_out_of_the_store_stops_a_run_before_it_writes_anything(finished_store, tmp_path):
    root, _ = damaged_copy(finished_store, tmp_path, "models/ a link out of the store")
    elsewhere = sorted(p.name for p in (tmp_path / "elsewhere").iterdir())
    before = counts(root)
    proc = run_here("run", str(write_spec(tmp_path, {**TINY_SPEC, "seeds": [7]})), "--store", str(root), check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    assert f"is a symbolic link to '{tmp_path / 'elsewhere'}', outside the store" in proc.stderr, proc.stderr
    assert sorted(p.name for p in (tmp_path / "elsewhere").iterdir()) == elsewhere, "nothing was written there"
    assert counts(root) == before
    inside = tmp_path / "inside"
    shutil.copytree(finished_store, inside)
    shutil.move(inside / "models", inside / "kept")
    (inside / "models").symlink_to(inside / "kept", target_is_directory=True)
    assert run_here("check", "--store", str(inside)).returncode == 0, "a link within the store is the store's own"


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))


def test_a_huge_model_file_is_refused_by_its_size_without_reading_it(finished_store, tmp_path):
    """A 4 GB (sparse) file where a grid model belongs: check names it by its size and stays small in memory
    (it read such a file whole, to 4.2 GB of RSS), and run trains that model again instead of loading it."""
    import subprocess
    import sys

    from engine.store.blobs import MODEL_BYTES_LIMIT

    root = tmp_path / "store"
    shutil.copytree(finished_store, root)
    model = first_model(root, "grid")
    with open(model, "r+b") as f:
        f.truncate(4 * 2**30)  # sparse: no disk is used
    assert model.stat().st_size > MODEL_BYTES_LIMIT
    probe = (
        "import resource, sys\n"
        "from engine.cli import main\n"
        "code = main(['check', '--store', sys.argv[1]])\n"
        "print('peak', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024, 'exit', code)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", probe, str(root)], capture_output=True, text=True, cwd=ROOT, timeout=300
    )
    assert f"its model file {model.name} is 4.0 GB, over the 1 GB a model may be" in proc.stdout + proc.stderr
    peak, code = proc.stdout.split("peak ")[1].split(" exit ")
    assert int(code) == 1 and int(peak) < 2**30, f"peak RSS {int(peak) / 2**20:.0f} MB"
    with Store(root) as s:
        s.clear_results(1)  # so that the rerun evaluates and plans again, which needs every model
    ran = run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(root), check=False)
    assert ran.returncode == 0 and "Traceback" not in ran.stderr, ran.stderr
    assert "over the 1 GB a model may be" in ran.stderr and model.stat().st_size < MODEL_BYTES_LIMIT, "retrained"
