"""Bad and hostile input is refused before any work starts: exit 2, a reason, no traceback, nothing stored.

Every case of ``tests/fixtures/bad_inputs.py`` (malformed specs for ``engine run``,
malformed inputs for ``engine plan``) runs through the real CLI entry point in one child
process that has at most 4 GB of address space and 20 s per case, against a store that
already holds an experiment; the store's files must be byte-identical afterwards. A seeded
random mutation fuzzer (hypothesis) then derives 300 specs from a valid one.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, seed, settings

from dashboard.setup_form import spec_from_text
from engine.errors import SpecError
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import ROOT
from tests.fixtures import fuzz
from tests.fixtures.bad_inputs import BAD_PLANS, BAD_SPECS, VALID_PLAN, VALID_SPEC
from tests.fixtures.fuzz import files_of, run_corpus


def refused_cleanly(result: dict) -> str | None:
    """Why the result is not a clean refusal, or None."""
    if result["rc"] != 2:
        return f"exit {result['rc']!r}"
    if "Traceback" in result["stderr"]:
        return "a traceback"
    if not result["stderr"].startswith("error: "):
        return f"no reason: {result['stderr'][:200]!r}"
    if result["seconds"] > 20:
        return f"{result['seconds']:.1f} s"
    return None


@pytest.fixture
def store_with_an_experiment(tmp_path) -> Path:
    root = tmp_path / "store"
    with Store(root) as store:
        spec = ExperimentSpec.parse(VALID_SPEC)
        store.create_experiment(spec.to_dict(), spec.spec_hash, status="done")
    return root


def test_the_corpus_is_large_enough():
    assert len(BAD_SPECS) >= 60 and len(BAD_PLANS) >= 30


def test_every_bad_spec_and_plan_input_is_refused_cleanly(tmp_path, store_with_an_experiment):
    before = files_of(store_with_an_experiment)
    cases, names = [], []
    for i, (name, raw) in enumerate(BAD_SPECS.items()):
        path = tmp_path / f"spec{i}.yaml"
        path.write_bytes(raw)
        cases.append(["run", str(path), "--store", str(store_with_an_experiment)])
        names.append(f"spec: {name}")
    for i, (name, raw) in enumerate(BAD_PLANS.items()):
        path = tmp_path / f"plan{i}.json"
        path.write_bytes(raw)
        cases.append(["plan", str(path)])
        names.append(f"plan: {name}")
    results = run_corpus(cases)
    wrong = [f"{n}: {why}" for n, r in zip(names, results, strict=True) if (why := refused_cleanly(r))]
    assert not wrong, "\n".join(wrong)
    assert files_of(store_with_an_experiment) == before, "a refused spec changed the store"
    # the reasons name what is wrong
    by_name = dict(zip(names, results, strict=True))
    assert "aliases" in by_name["spec: alias bomb at the top"]["stderr"]
    assert "UTF-16" in by_name["spec: UTF-16 LE with a BOM"]["stderr"]
    assert "not UTF-8" in by_name["spec: Latin-1"]["stderr"]
    assert "seeds" in by_name["spec: seed 2**32"]["stderr"] and "4294967295" in by_name["spec: seed 2**32"]["stderr"]
    assert "net_arch" in by_name["spec: a 60,000 × 60,000 network"]["stderr"]
    assert "50,000 combinations" in by_name["spec: one parameter with 50,000 values"]["stderr"]
    assert "second reward" in by_name["plan: two rewards for one combination"]["stderr"]
    assert "combinations" in by_name["plan: 30 parameters of 2 values"]["stderr"]
    for case in ("spec: a YAML integer of 5,000 digits", "spec: a JSON integer of 5,000 digits"):
        assert "a run of 5,001 digits; a number may have at most 400" in by_name[case]["stderr"], case
    assert "a run of 1,001 digits" in by_name["spec: a float of 1,000 digits"]["stderr"]
    assert "a run of 5,001 digits" in by_name["plan: an integer of 5,000 digits"]["stderr"]
    assert "seeds: the key 'seeds' is given twice" in by_name["spec: seeds given twice"]["stderr"]
    assert "'name' is given twice" in by_name["spec: a JSON key given twice"]["stderr"]
    assert "'timesteps' is given twice" in by_name["spec: a nested key given twice"]["stderr"]
    assert "'parameters' is given twice" in by_name["plan: a key given twice"]["stderr"]
    for case in ("spec: ANSI escapes in the name", "spec: a carriage return in the name"):
        stderr = by_name[case]["stderr"]
        assert "name: " in stderr and "control character" in stderr and "\x1b" not in stderr and "\r" not in stderr
    assert "lone surrogate U+D800" in by_name["spec: a lone surrogate in the name"]["stderr"]
    assert "must be an identifier" in by_name["spec: an empty parameter name"]["stderr"]
    for case in ("plan: an empty parameter name", "plan: a lone-surrogate parameter name"):  # as the spec does
        assert "must be an identifier (letters, digits, _)" in by_name[case]["stderr"], by_name[case]["stderr"]
    assert "col\\x1b[31mour" in by_name["spec: an escape in a field name"]["stderr"]
    assert not any("\x1b" in r["stderr"] for r in results), "no refusal writes a terminal escape"
    big = by_name["plan: 4,096 combinations, one evaluation"]["stderr"]
    assert "missing evaluation: the edge (0.0, 0.0, 0.0, 0.0) -> (1.0, 0.0, 0.0, 0.0)" in big, big
    for case in ("plan: a reward of 1e308", "plan: an evaluation of -1e300"):
        assert "|reward| ≤ 1e+12" in by_name[case]["stderr"], case


def test_a_fifo_or_a_folder_is_refused_at_once_not_read(tmp_path):
    import os

    fifo = tmp_path / "spec.yaml"
    os.mkfifo(fifo)  # opening it for reading would wait for a writer forever
    results = run_corpus([["run", str(fifo), "--store", str(tmp_path / "s")], ["plan", str(tmp_path)]])
    assert [refused_cleanly(r) for r in results] == [None, None], results
    assert all("is not a regular file" in r["stderr"] for r in results)
    assert not (tmp_path / "s").exists()


def test_a_closed_pipe_and_a_hostile_stored_name_print_no_traceback_and_no_escape(tmp_path):
    root = tmp_path / "store"
    with Store(root) as store:
        spec = ExperimentSpec.parse(VALID_SPEC)
        for i in range(3000):  # enough listing to overflow a pipe's buffer
            store.create_experiment({**spec.to_dict(), "name": f"run {i}"}, f"h{i}", status="done")
        # a name stored before names with control characters were refused
        store.create_experiment({**spec.to_dict(), "name": "evil\x1b]0;pwned\x07"}, "evil", status="done")
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    command = [sys.executable, "-m", "engine", "list", "--store", str(root)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT, env=env)
    assert proc.stdout is not None and proc.stdout.readline()  # like `| head -1`: read a line, then hang up
    proc.stdout.close()
    _, err = proc.communicate(timeout=60)
    assert b"Traceback" not in err and proc.returncode == 141, err[-2000:]
    listing = subprocess.run(command, capture_output=True, cwd=ROOT, env=env, timeout=60).stdout
    assert b"\x1b" not in listing and b"\x07" not in listing
    assert b"evil\\x1b]0;pwned\\x07" in listing, "the name is shown with its escapes written out"


def test_read_only_commands_create_no_store_and_refuse_what_is_not_one(tmp_path):
    typo, a_file, not_a_db = tmp_path / "typo", tmp_path / "a_file", tmp_path / "not_a_db"
    a_file.write_text("hello")
    not_a_db.mkdir()
    (not_a_db / "store.db").write_bytes(b"this is not a database" * 10)
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "store.db").write_bytes(b"")  # a reader must not turn it into a new store
    before = files_of(tmp_path)
    cases = [["list", "--store", str(typo)], ["show", "1", "--store", str(typo)], ["list", "--store", str(a_file)]]
    cases += [["list", "--store", str(not_a_db)], ["run", str(a_file), "--store", str(not_a_db)]]
    cases += [["list", "--store", str(empty)], ["show", "1", "--store", str(empty)]]
    results = run_corpus(cases)
    assert [refused_cleanly(r) for r in results] == [None] * len(cases), results
    assert not typo.exists(), "a read-only command must not create a store"
    assert files_of(tmp_path) == before
    assert "no store" in results[0]["stderr"] and "is a file" in results[2]["stderr"]
    assert "not a Currigraph store" in results[3]["stderr"]
    assert all("is empty (0 bytes)" in r["stderr"] for r in results[5:])
    assert not (empty / "models").exists()


def test_the_upload_path_refuses_the_same_corpus_without_a_traceback():
    """Setup's upload goes through ``spec_from_text`` then ``ExperimentSpec.parse``: a SpecError for each case."""
    for name, raw in BAD_SPECS.items():
        with pytest.raises(SpecError):
            ExperimentSpec.parse(spec_from_text(raw))
            raise AssertionError(f"{name}: accepted")


# --- seeded fuzzers (their strategies and properties are shared with benchmarks/fuzz_bench.py) --------

FUZZ = settings(max_examples=300, deadline=20_000, derandomize=False, suppress_health_check=list(HealthCheck))
"""CI's small budget; ``make fuzz-bench`` runs the same properties at a large one."""


@seed(20261213)
@FUZZ
@given(mutation=fuzz.spec_mutations)
def test_mutated_specs_are_accepted_or_refused_with_a_spec_error(mutation):
    fuzz.check_spec(fuzz.mutated(VALID_SPEC, mutation))


@seed(20261217)
@FUZZ
@given(mutation=fuzz.plan_mutations)
def test_mutated_plan_inputs_are_planned_or_refused_with_a_reason(mutation):
    fuzz.check_plan(fuzz.mutated(VALID_PLAN, mutation))


@seed(20261218)
@FUZZ
@given(raw=fuzz.text_mutations(fuzz.SPEC_TEXT))
def test_spec_files_with_bytes_edited_are_read_or_refused_with_a_reason(raw):
    fuzz.check_spec_text(raw)


@seed(20261219)
@FUZZ
@given(raw=fuzz.text_mutations(fuzz.PLAN_TEXT))
def test_plan_files_with_bytes_edited_are_read_or_refused_with_a_reason(raw):
    fuzz.check_plan_text(raw)


DAMAGE = {
    "experiments.spec bad JSON": "UPDATE experiments SET spec = '{oops' WHERE id = 1",
    "experiments.summary bad JSON": "UPDATE experiments SET summary = '[1, 2' WHERE id = 1",
    "runs.result bad JSON": "UPDATE runs SET result = 'not json' WHERE experiment_id = 1 AND kind = 'vanilla'",
    "runs.result a list": "UPDATE runs SET result = '[1, 2, 3]' WHERE experiment_id = 1 AND kind = 'curriculum'",
    "runs.result without eval_reward": (
        "UPDATE runs SET result = json_remove(result, '$.eval_reward') WHERE experiment_id = 1 AND seed = 0"
    ),
    "trainings.curve bad JSON": "UPDATE trainings SET curve = '[[1, 2' WHERE rowid = 1",
    "plans.plan bad JSON": "UPDATE plans SET plan = '{' WHERE experiment_id = 1",
    "evaluations.reward as text": "UPDATE evaluations SET reward = 'lots' WHERE rowid = 1",
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_row_gives_a_clear_error_naming_it_and_the_rest_of_the_store_still_lists(
    finished_store, tmp_path, damage
):
    import shutil
    import sqlite3

    root = tmp_path / "store"
    shutil.copytree(finished_store, root)
    with Store(root) as store:  # a second, healthy experiment beside the damaged one
        spec = ExperimentSpec.parse(VALID_SPEC)
        store.create_experiment(spec.to_dict(), spec.spec_hash, status="done")
    db = sqlite3.connect(root / "store.db")
    db.execute(DAMAGE[damage])
    db.commit()
    db.close()
    table = damage.split(".")[0]
    listed, shown = run_corpus([["list", "--store", str(root)], ["show", "1", "--store", str(root)]])
    assert listed["rc"] == 0 and "Traceback" not in listed["stderr"], listed
    assert shown["rc"] == 2 and "Traceback" not in shown["stderr"], shown
    assert f"the store row {table}" in shown["stderr"] and "is damaged" in shown["stderr"], shown["stderr"]
    assert run_corpus([["show", "2", "--store", str(root)]])[0]["rc"] == 0, "the healthy experiment still shows"


def test_a_damaged_experiment_is_one_line_on_the_dashboard_and_garbled_pages_are_refused(
    finished_store, tmp_path, monkeypatch
):
    import shutil
    import sqlite3

    from streamlit.testing.v1 import AppTest

    root = tmp_path / "store"
    shutil.copytree(finished_store, root)
    db = sqlite3.connect(root / "store.db")
    db.execute(DAMAGE["runs.result a list"])
    db.commit()
    db.close()
    monkeypatch.setenv("CURRIGRAPH_STORE", str(root))
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=60)
    at.run()
    at.query_params = {"experiment": "1"}
    at.switch_page("pages/curves.py")
    at.run()
    assert not at.exception, [e.value for e in at.exception]
    assert any("Experiment 1 cannot be shown: the store row runs" in e.value for e in at.error)
    # pages in the middle of the file overwritten: a clear refusal, not a traceback
    raw = bytearray((root / "store.db").read_bytes())
    for offset in range(4096 * 2, len(raw) - 4096, 4096 * 3):
        raw[offset : offset + 2048] = b"\xab" * 2048
    (root / "store.db").write_bytes(bytes(raw))
    (root / "store.db-wal").unlink(missing_ok=True)
    results = run_corpus([["list", "--store", str(root)], ["show", "1", "--store", str(root)]])
    assert all(refused_cleanly(r) is None or r["rc"] == 0 for r in results), results
    assert any("damaged" in r["stderr"] or "not a Currigraph store" in r["stderr"] for r in results), results
