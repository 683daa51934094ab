"""Bad and hostile input is refused before any work starts: exit 2, a reason, no traceback, nothing stored.

Every case of ``tests/fixtures/bad_inputs.py`` (malformed specs for ``engine run``,
malformed inputs for ``engine plan``) runs through the real CLI entry point in one child
process that has at most 4 GB of address space and 20 s per case, against a store that
already holds an experiment; the store's files must be byte-identical afterwards. A seeded
random mutation fuzzer (hypothesis) then derives 300 specs from a valid one.
"""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from dashboard.setup_form import spec_from_text
from engine.errors import SpecError
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import ROOT
from tests.fixtures.bad_inputs import BAD_PLANS, BAD_SPECS, VALID_SPEC

RUNNER = r"""
import contextlib, io, json, resource, signal, sys, time
resource.setrlimit(resource.RLIMIT_AS, (4 * 2**30, 4 * 2**30))
from engine.cli import main

def too_slow(*_):
    raise TimeoutError("over 20 s")

signal.signal(signal.SIGALRM, too_slow)
out = []
for args in json.loads(sys.stdin.read()):
    err, std = io.StringIO(), io.StringIO()
    start = time.perf_counter()
    signal.alarm(20)
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(std):
            rc = main(args)
    except BaseException as e:  # what escapes main() is a failure of the test, reported with its type
        rc = f"raised {type(e).__name__}: {str(e)[:200]}"
    finally:
        signal.alarm(0)
    seconds = time.perf_counter() - start
    out.append({"args": args, "rc": rc, "stderr": err.getvalue()[-2000:], "stdout": std.getvalue()[-4000:],
                "seconds": seconds})
print(json.dumps(out))
"""


def files_of(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest() for p in root.rglob("*") if p.is_file()
    }


def run_corpus(cases: list[list[str]]) -> list[dict]:
    proc = subprocess.run(
        [sys.executable, "-c", RUNNER],
        input=json.dumps(cases),
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=600,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.splitlines()[-1])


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


# --- a seeded mutation fuzzer -------------------------------------------------------------

NASTY = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([10**400, -(10**400), 2**63, 2**32, -1, 0]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=30),
    st.lists(st.integers(min_value=-5, max_value=5), max_size=5),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
    st.recursive(st.integers(), lambda inner: st.lists(inner, max_size=3), max_leaves=40),
)


def paths_of(data: object, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(data, dict):
        for k, v in data.items():
            out += paths_of(v, (*prefix, k))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += paths_of(v, (*prefix, i))
    return out


def mutate(data: dict, path: tuple, value: object) -> object:
    if not path:
        return value
    copy = dict(data) if isinstance(data, dict) else list(data)
    copy[path[0]] = mutate(copy[path[0]], path[1:], value)
    return copy


ALL_PATHS = paths_of(VALID_SPEC)[1:]


@seed(20261213)
@settings(max_examples=300, deadline=20_000, derandomize=False, suppress_health_check=list(HealthCheck))
@given(
    picks=st.lists(st.tuples(st.sampled_from(ALL_PATHS), NASTY), min_size=1, max_size=3),
    extra=st.one_of(st.none(), st.tuples(st.text(min_size=1, max_size=8), NASTY)),
)
def test_mutated_specs_are_accepted_or_refused_with_a_spec_error(picks, extra):
    data: object = VALID_SPEC
    for path, value in picks:
        try:
            data = mutate(data, path, value)
        except (TypeError, KeyError, IndexError):
            continue  # an earlier mutation replaced a container on this path
    if extra is not None and isinstance(data, dict):
        data = {**data, extra[0]: extra[1]}
    try:
        spec = ExperimentSpec.parse(data)
    except SpecError as err:
        assert err.issues and all(isinstance(p, str) and reason for p, reason in err.issues)
        assert len(str(err)) < 20_000, "a reason never prints a whole huge value"
        return
    assert spec.n_combinations * len(spec.seeds) <= 100_000
    assert all(0 <= s < 2**32 for s in spec.seeds)
    assert all(math.isfinite(v) for vs in spec.parameters.values() for v in vs)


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
