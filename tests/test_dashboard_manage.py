"""The Experiments, Setup and Runs pages (AppTest, real stores) and the background worker launcher.

The page tests set ``CURRIGRAPH_NO_WORKER=1`` so that a launch only queues; the launcher
test starts a real worker that trains a tiny experiment to the end.
"""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
from pathlib import Path

import pytest
import yaml
from streamlit.testing.v1 import AppTest
from streamlit.testing.v1.element_tree import Block

from dashboard.launching import EXAMPLES, NO_WORKER_ENV
from dashboard.progress import overall_progress, time_left
from dashboard.setup_form import form_from_spec, spec_from_form, spec_from_text
from engine.envs import get_family
from engine.errors import SpecError
from engine.running.estimates import Estimate
from engine.running.launcher import LOG_NAME
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import ROOT, TINY_SPEC

APP = str(ROOT / "app.py")


@pytest.fixture
def store_dir(tmp_path, monkeypatch) -> Path:
    """An empty store for one test; no worker is started by the pages."""
    root = tmp_path / "store"
    monkeypatch.setenv("CURRIGRAPH_STORE", str(root))
    monkeypatch.setenv(NO_WORKER_ENV, "1")
    return root


@pytest.fixture
def finished_copy(finished_store, store_dir) -> Path:
    """A private copy of the store with the finished tiny experiment (id 1), safe to change."""
    shutil.copytree(finished_store, store_dir)
    return store_dir


def open_page(page: str, **query: str) -> AppTest:
    at = AppTest.from_file(APP, default_timeout=60)
    at.query_params.update(query)
    at.run()
    if page != "pages/experiments.py":
        at.switch_page(page).run()
    assert not at.exception, [e.value for e in at.exception]
    return at


def errors_after(at: AppTest, key: str) -> list[str]:
    """The error messages drawn right after the widget with this key: the field's own problems."""

    def walk(block: Block) -> list[str] | None:
        kids = list(block.children.values())
        for i, node in enumerate(kids):
            if getattr(node, "key", None) == key:
                found = []
                for following in kids[i + 1 :]:
                    if following.type != "error":
                        break
                    found.append(re.sub(r"\\(.)", r"\1", following.value))  # undo the markdown escaping
                return found
            if isinstance(node, Block) and (inside := walk(node)) is not None:
                return inside
        return None

    found = walk(at.main)
    assert found is not None, f"no widget with key {key!r} on the page"
    return found


def metric(at: AppTest, label: str) -> str:
    return next(m.value for m in at.metric if m.label == label)


# --- Experiments --------------------------------------------------------------------------


def test_experiment_list_shows_the_finished_experiment(finished_store, monkeypatch):
    monkeypatch.setenv("CURRIGRAPH_STORE", str(finished_store))
    rows = Store(finished_store).experiment(1)["summary"]["per_seed"]
    c, v = (sum(r[k] for r in rows) / len(rows) for k in ("curriculum", "vanilla"))
    improvement = (max(0.0, -200.0 - v) - max(0.0, -200.0 - c)) / max(0.0, -200.0 - v)  # I of the means, by hand
    at = open_page("pages/experiments.py")
    table = at.dataframe[0].value
    row = table[table["id"] == 1].iloc[0]
    assert row["name"] == "tiny pendulum"
    assert row["environment"] == "pendulum"
    assert row["parameters"] == "g: 10, 14 · m: 1, 1.4"
    assert row["status"] == "done"
    assert row["progress"] == 100.0  # shown in whole percents
    assert row["I"] == pytest.approx(100 * improvement)
    won = sum(r["curriculum"] > r["vanilla"] for r in rows)
    gain = c - v
    # two seeds give I no interval, so the reward gain leads, without one either (it needs 3 seeds)
    lead = f"C − V = {gain:+.1f} (no CI below 3 seeds)".replace("-", "−")
    assert row["same t"].startswith(lead) and row["same t"].endswith(f"seeds won {won} of 2")
    assert row["t + design cost"].endswith(" of 2") and " · p = " in row["t + design cost"]
    columns = list(table.columns)
    assert columns.index("same t") < 5 and columns.index("t + design cost") < 6, (
        "both headlines before the wide columns"
    )
    links = {link.value: link.proto.query_string for link in at.page_link}
    assert links["Curves"] == "experiment=1"
    assert links["Runs"] == "experiment=1"
    assert [d.label for d in at.download_button] == ["Download the spec (YAML)"]


def test_url_selects_the_experiment(finished_copy):
    Store(finished_copy).create_experiment({**TINY_SPEC, "name": "newer"}, "h2", status="queued")
    at = open_page("pages/experiments.py", experiment="1")
    assert next(b for b in at.selectbox if b.label == "Experiment").value == 1
    at = open_page("pages/runs.py", experiment="1")
    assert any("#1 tiny pendulum" in m.value for m in at.markdown)
    at = open_page("pages/runs.py")
    assert any("#2 newer" in m.value for m in at.markdown)


def test_empty_store_offers_one_click_examples(store_dir):
    at = open_page("pages/experiments.py")
    assert [b.label for b in at.button].count("Run this example") == 2
    at.button(key="example.run.acrobot_torque_mass.yaml").click().run()
    (exp,) = Store(store_dir).experiments()
    assert exp["status"] == "queued"
    assert exp["spec"]["environment"] == "acrobot"
    assert set(exp["spec"]["parameters"]) == {"torque_multiplier", "link_mass"}
    assert any(f"#{exp['id']} Acrobot" in m.value for m in at.markdown)  # now on the Runs page


def test_duplicate_fills_the_setup_form(finished_copy):
    at = open_page("pages/experiments.py", experiment="1")
    next(b for b in at.button if b.label == "Duplicate into a new setup").click().run()
    assert at.text_input(key="setup.name").value == "tiny pendulum (copy)"
    assert at.text_input(key="setup.values.g").value == "10, 14"
    assert at.text_input(key="setup.seeds").value == "0, 1"
    assert at.query_params["from"] in ("1", ["1"]), "the URL says where the form came from"
    # the link alone restores the same form in a fresh session
    fresh = open_page("pages/setup.py", **{"from": "1"})
    assert fresh.text_input(key="setup.values.m").value == "1, 1.4"
    assert fresh.number_input(key="setup.grid.timesteps").value == TINY_SPEC["grid"]["timesteps"]


def test_delete_asks_then_removes(finished_copy):
    at = open_page("pages/experiments.py", experiment="1")
    next(b for b in at.button if b.label == "Delete…").click().run()
    assert Store(finished_copy).experiments(), "nothing is deleted before the confirmation"
    assert any("Delete experiment #1" in w.value for w in at.warning)
    at.button(key="experiments.delete_yes").click().run()
    assert Store(finished_copy).experiments() == []
    assert [b.label for b in at.button].count("Run this example") == 2


# --- Setup ------------------------------------------------------------------------------


def test_setup_shows_parameters_and_live_counts(store_dir):
    at = open_page("pages/setup.py", environment="acrobot")
    assert at.selectbox(key="setup.environment").value == "acrobot"
    table = at.table[0].value  # a static table: names and meanings in full, never cut to a cell's width
    assert list(table.index) == ["torque_multiplier", "link_mass"]
    family = get_family("acrobot")
    for p in family.parameters:
        assert table.loc[p.name, "meaning (unit)"] == p.description
    assert table.loc["link_mass", "range"] == f"{family.parameter('link_mass').low:g} … 5"
    at.text_input(key="setup.values.torque_multiplier").set_value("1, 0.8, 0.6").run()
    at.text_input(key="setup.seeds").set_value("0, 1").run()
    assert metric(at, "Combinations") == "6"
    assert metric(at, "Trainings to run") == "12"
    assert metric(at, "Evaluations to run") == "72"  # 6 × 6 pairs, 2 seeds; the store holds none
    assert any("rough default" in c.value for c in at.caption), "no stored acrobot trainings: say so"
    assert at.selectbox(key="setup.algorithm").options == ["PPO", "A2C"]


def test_a_first_estimate_times_a_few_seconds_of_training_here_and_drops_its_rough_label(store_dir, monkeypatch):
    """Issue 34 #3: with nothing stored, Setup starts ``engine probe`` in the background, says so, and labels the
    estimate rough; once the probe is in, the estimate goes at the timed paces, and the label goes."""
    monkeypatch.delenv(NO_WORKER_ENV)  # a real background process, as a user's first visit starts it
    at = open_page("pages/setup.py", environment="cartpole")
    assert [m.label for m in at.metric if m.label.startswith("Estimated time")] == ["Estimated time (rough)"]
    assert any("Timing a few seconds of cartpole training" in c.value for c in at.caption)
    (proc,) = at.session_state["setup.probes"].values()
    assert proc.wait(timeout=240) == 0, (store_dir / LOG_NAME).read_text()[-2000:]
    at.run()
    assert [m.label for m in at.metric if m.label.startswith("Estimated time")] == ["Estimated time"]
    (caption,) = [c.value for c in at.caption if "steps/s per process" in c.value]
    with Store(store_dir) as store:
        timed = {t: store.probe("cartpole", "PPO", t) for t in ("batched", "sb3")}
    spec = ExperimentSpec.parse({"name": "x", "environment": "cartpole", "parameters": {"gravity": [9.8]}})
    trainers = {spec.resolved_trainer(), spec.resolved_run_trainer()}
    assert all(timed[t] is not None for t in trainers) and "rough" not in caption
    grid_rate, seconds = timed[spec.resolved_trainer()]
    assert f"{grid_rate:,.0f} env steps/s" in caption
    assert f"timed on this machine over {seconds:.1f} s of {spec.resolved_trainer()} cartpole training" in caption
    assert seconds >= 3.0, "at least the probe's few seconds were timed"
    assert not any("Timing a few seconds" in c.value for c in at.caption)


def test_estimate_uses_throughput_measured_in_the_store(finished_store, monkeypatch):
    monkeypatch.setenv("CURRIGRAPH_STORE", str(finished_store))
    rate, n = Store(finished_store).throughput("pendulum", "PPO")
    at = open_page("pages/setup.py", environment="pendulum")
    (caption,) = [c.value for c in at.caption if "steps/s per process" in c.value]
    assert f"{rate:,.0f} env steps/s" in caption
    assert f"over {n} stored pendulum PPO trainings" in caption
    # the runs at their own pace: every stored run's steps over its seconds, summed by hand
    with Store(finished_store) as store:
        runs = [r for e in store.experiments() for r in store.runs(e["id"]).values()]
    run_rate = sum(r["timesteps"] for r in runs) / sum(r["seconds"] for r in runs)
    assert f"curriculum and vanilla runs at {run_rate:,.0f} env steps/s per process" in caption
    assert f"over {len(runs)} stored pendulum PPO runs" in caption


@pytest.mark.parametrize(
    ("values", "expected"),
    [
        ("10, 99", "value 99.0 is out of range"),
        ("10, 10", "duplicate values [10.0]"),
        ("", "the list of values is empty"),
        ("10, abc", "'abc' is not a finite number"),
    ],
)
def test_setup_shows_validation_errors_next_to_the_field(store_dir, values, expected):
    at = open_page("pages/setup.py", environment="pendulum")
    assert errors_after(at, "setup.values.g") == []
    at.text_input(key="setup.values.g").set_value(values).run()
    assert any(expected in e for e in errors_after(at, "setup.values.g")), errors_after(at, "setup.values.g")
    assert errors_after(at, "setup.values.m") == [], "the other parameter is fine"
    assert next(b for b in at.button if b.label == "Launch").disabled


def test_setup_records_clips_when_asked_and_reads_the_switch_back(store_dir):
    at = open_page("pages/setup.py", environment="pendulum")
    assert at.toggle(key="setup.videos").value is False
    at.toggle(key="setup.videos").set_value(True).run()
    next(b for b in at.button if b.label == "Launch").click().run()
    (exp,) = Store(store_dir).experiments()
    assert exp["spec"]["videos"] is True
    from dashboard.setup_form import form_from_spec

    state, warnings = form_from_spec(exp["spec"])
    assert state["setup.videos"] is True and warnings == []


def test_an_empty_seeds_field_is_told_in_words_once(store_dir):
    at = open_page("pages/setup.py", environment="pendulum")
    at.text_input(key="setup.seeds").set_value("  ").run()
    said = errors_after(at, "setup.seeds")
    assert said == ["give at least one seed, e.g. 0, 1, 2 (each seed trains the whole design once)"], said
    assert next(b for b in at.button if b.label == "Launch").disabled


def test_setup_shows_errors_of_budgets_and_hyperparameters(store_dir):
    at = open_page("pages/setup.py", environment="pendulum")
    at.number_input(key="setup.grid.timesteps").set_value(0).run()
    at.text_area(key="setup.hyperparameters").set_value("n_epochs: 3\nwarp_speed: 9").run()
    assert any("greater than 0" in e for e in errors_after(at, "setup.grid.timesteps"))
    assert any("no hyperparameter 'warp_speed'" in e for e in errors_after(at, "setup.hyperparameters"))


def test_setup_chooses_the_trainer_and_names_what_batched_cannot_do(store_dir):
    at = open_page("pages/setup.py", environment="pendulum")
    assert at.selectbox(key="setup.trainer").options[1:] == ["sb3", "batched"]
    at.selectbox(key="setup.trainer").set_value("batched").run()  # pendulum's defaults use gSDE
    assert any("gSDE is only in the sb3 trainer" in e for e in errors_after(at, "setup.hyperparameters"))
    assert next(b for b in at.button if b.label == "Launch").disabled
    at.text_area(key="setup.hyperparameters").set_value("use_sde: false").run()
    assert errors_after(at, "setup.hyperparameters") == []
    next(b for b in at.button if b.label == "Launch").click().run()
    (exp,) = Store(store_dir).experiments()
    assert exp["spec"]["trainer"] == "batched" and exp["spec"]["hyperparameters"] == {"use_sde": False}


def test_setup_sets_the_phase_policy_the_warm_start_and_the_target_share(store_dir):
    at = open_page("pages/setup.py", environment="acrobot")
    at.radio(key="setup.curriculum.policy").set_value("grid-matched").run()
    at.number_input(key="setup.curriculum.reward_threshold").set_value(-100.0).run()
    assert any("only policy threshold uses it" in e for e in errors_after(at, "setup.curriculum.reward_threshold"))
    at.number_input(key="setup.curriculum.reward_threshold").set_value(None).run()
    at.selectbox(key="setup.curriculum.warm_start").set_value("grid").run()
    at.number_input(key="setup.curriculum.target_share").set_value(0.01).run()
    assert any("rounds to no environment" in e for e in errors_after(at, "setup.curriculum.target_share"))
    at.number_input(key="setup.curriculum.target_share").set_value(0.5).run()
    assert errors_after(at, "setup.curriculum.target_share") == []
    next(b for b in at.button if b.label == "Launch").click().run()
    (exp,) = Store(store_dir).experiments()
    assert exp["spec"]["curriculum"]["policy"] == "grid-matched"
    assert exp["spec"]["curriculum"]["warm_start"] == "grid"
    assert exp["spec"]["curriculum"]["target_share"] == 0.5


def test_launch_queues_the_experiment(store_dir):
    at = open_page("pages/setup.py", environment="pendulum")
    at.text_input(key="setup.name").set_value("from the browser").run()
    at.text_input(key="setup.values.g").set_value("10, 12, 14").run()
    next(b for b in at.button if b.label == "Launch").click().run()
    (exp,) = Store(store_dir).experiments()
    assert exp["status"] == "queued"
    assert exp["name"] == "from the browser"
    assert exp["spec"]["parameters"]["g"] == [10.0, 12.0, 14.0]
    assert exp["spec_hash"] == ExperimentSpec.parse(exp["spec"]).spec_hash
    assert any(f"Experiment #{exp['id']} is queued" in s.value for s in at.success)
    assert any(link.proto.query_string == f"experiment={exp['id']}" for link in at.page_link)
    assert not (store_dir / LOG_NAME).exists(), "CURRIGRAPH_NO_WORKER=1 starts no worker"
    # a second click (or another tab) attaches to the queued experiment rather than queueing it twice
    next(b for b in at.button if b.label == "Launch").click().run()
    assert [e["id"] for e in Store(store_dir).experiments()] == [exp["id"]]
    assert any(f"Experiment #{exp['id']} has this exact spec and is queued or running" in s.value for s in at.success)


def test_target_can_be_any_combination(store_dir):
    at = open_page("pages/setup.py", environment="pendulum")
    at.radio(key="setup.target_mode").set_value("choose").run()
    assert at.selectbox(key="setup.target.g").value == 20.0, "the last value is picked first"
    at.selectbox(key="setup.target.g").set_value(10.0).run()
    next(b for b in at.button if b.label == "Launch").click().run()
    (exp,) = Store(store_dir).experiments()
    assert exp["spec"]["target"] == {"g": 10.0, "m": 3.0}


def shown(markdown: str) -> str:
    """What a reader sees of markdown that ``plain`` made inert: its backslash escapes undone."""
    return re.sub(r"\\(.)", r"\1", markdown)


def test_upload_fills_the_form_as_data_only(store_dir, tmp_path):
    at = open_page("pages/setup.py", environment="pendulum")
    text = (ROOT / "examples" / "acrobot_torque_mass.yaml").read_bytes()
    at.file_uploader(key="setup.upload").set_value(("acrobot.yaml", text, "application/x-yaml")).run()
    assert at.selectbox(key="setup.environment").value == "acrobot"
    assert at.text_input(key="setup.values.torque_multiplier").value == "1, 0.8, 0.6"
    assert metric(at, "Combinations") == "6"
    assert [shown(s.value) for s in at.success] == ["Loaded acrobot.yaml into the form."]
    marker = tmp_path / "pwned"
    evil = f"!!python/object/apply:os.system ['touch {marker}']\n".encode()
    # a browser replacing the file removes the old one first (a rerun with no upload), then sends the new one
    at.file_uploader(key="setup.upload").set_value(None).run()
    name = "[evil](https://example.com).yaml"  # a file name is the uploader's text: shown, never a link
    at.file_uploader(key="setup.upload").set_value((name, evil, "application/x-yaml")).run()
    assert not marker.exists()
    assert any("not valid YAML" in w.value for w in at.warning)
    assert [shown(s.value) for s in at.success] == [], "the earlier upload's 'Loaded' note is not left to stand alone"
    (note,) = [i.value for i in at.info if "evil" in i.value]
    assert shown(note) == f"{name} was not loaded (its problems are above); the form still holds acrobot.yaml."
    assert note.startswith(r"\[evil\]\(https\:"), "the name's markdown is escaped"
    assert at.selectbox(key="setup.environment").value == "acrobot", "the failed upload left the form as it was"
    with pytest.raises(SpecError):
        spec_from_text(evil)


# --- Runs -------------------------------------------------------------------------------


def test_runs_page_shows_progress_and_status_grid(finished_store, monkeypatch):
    monkeypatch.setenv("CURRIGRAPH_STORE", str(finished_store))
    at = open_page("pages/runs.py", experiment="1")
    assert metric(at, "Status") == "done"
    assert metric(at, "Stage") == "compare"
    assert metric(at, "Trained") == "8 / 8"  # 2 × 2 combinations, 2 seeds
    stages, grid = at.dataframe[0].value, at.dataframe[1].value
    stage_names = ["grid", "evaluate", "plan", "curriculum", "vanilla + domain randomization", "compare"]
    assert list(stages["stage"]) == stage_names, "the tiny spec trains domain randomization in the vanilla stage"
    assert (stages["share"] == 100.0).all()  # shown in whole percents
    assert list(grid.columns) == ["seed 0", "seed 1"]
    assert list(grid.index) == ["g=10, m=1", "g=10, m=1.4", "g=14, m=1", "g=14, m=1.4"]
    assert (grid == "done").all().all()
    assert [b.label for b in at.button if b.label in ("Cancel", "Resume")] == []


def test_runs_page_shows_the_error_of_a_failed_run(finished_copy):
    store = Store(finished_copy)
    failed = store.create_experiment({**TINY_SPEC, "name": "broken [x](javascript:alert(1))"}, "h3", status="failed")
    store.set_status(failed, "failed", error="Traceback ...\nRuntimeError: <b>the env exploded</b>")
    at = open_page("pages/runs.py", experiment=str(failed))
    assert metric(at, "Status") == "failed"
    heading = next(m.value for m in at.markdown if m.value.startswith("###"))
    assert heading.endswith(r"broken \[x\]\(javascript\:alert\(1\)\)"), "a name is drawn as inert text"
    assert any("RuntimeError: <b>the env exploded</b>" in c.value for c in at.code)
    assert any(b.label == "Resume" for b in at.button)


def test_cancel_then_resume(finished_copy):
    store = Store(finished_copy)
    queued = store.create_experiment({**TINY_SPEC, "name": "waiting"}, "h4", status="queued")
    at = open_page("pages/runs.py", experiment=str(queued))
    assert any("no worker serves this store" in w.value for w in at.warning)
    next(b for b in at.button if b.label == "Cancel").click().run()
    assert store.experiment(queued)["status"] == "cancelled"
    next(b for b in at.button if b.label == "Resume").click().run()
    assert store.experiment(queued)["status"] == "queued"


def test_a_queued_runs_time_left_says_rough_until_the_store_has_measured_its_kind_of_work(store_dir, finished_copy):
    """The finished tiny experiment's store has measured pendulum trainings and runs; an empty store has not."""
    from engine.running.estimates import ROUGH_STEPS_PER_SECOND

    fresh = store_dir.parent / "fresh"
    with Store(fresh) as store:
        waiting = store.create_experiment({**TINY_SPEC, "name": "first"}, "h6", status="queued")
    os.environ["CURRIGRAPH_STORE"] = str(fresh)  # monkeypatched by store_dir: restored after the test
    at = open_page("pages/runs.py", experiment=str(waiting))
    (left,) = [m for m in at.metric if m.label.startswith("Time left")]
    assert left.label == "Time left (rough)", left.label
    assert "priced at a default pace" in left.help and f"{ROUGH_STEPS_PER_SECOND:,.0f} steps/s" in left.help
    os.environ["CURRIGRAPH_STORE"] = str(finished_copy)
    queued = Store(finished_copy).create_experiment(
        {**TINY_SPEC, "name": "second", "seeds": [5]}, "h7", status="queued"
    )
    at = open_page("pages/runs.py", experiment=str(queued))
    (left,) = [m for m in at.metric if m.label.startswith("Time left")]
    assert left.label == "Time left" and "Rough" not in left.help


def test_orphaned_run_can_be_resumed(finished_copy):
    store = Store(finished_copy)
    orphan = store.create_experiment({**TINY_SPEC, "name": "orphan"}, "h5", status="running")
    store.set_worker(orphan, 2**22 + 12345)  # no such process
    at = open_page("pages/runs.py", experiment=str(orphan))
    assert any("is gone" in w.value for w in at.warning)
    next(b for b in at.button if b.label == "Resume").click().run()
    assert store.experiment(orphan)["status"] == "queued"


def test_a_running_experiment_whose_jobs_went_silent_says_for_how_long(finished_copy):
    """The probe's case: a hung step() left "evaluate 2/4" on Runs for 300 s with no word."""
    store = Store(finished_copy)
    running = store.create_experiment({**TINY_SPEC, "name": "hung"}, "h8", status="running")
    store.set_worker(running, os.getpid())  # its head is alive: only its jobs are silent
    store.set_progress(running, "evaluate", 2, 4, 100, 200)
    at = open_page("pages/runs.py", experiment=str(running))
    assert not any("No progress" in w.value for w in at.warning), "it reported just now"
    with store._tx() as db:  # its last report, 95 s ago
        db.execute("UPDATE progress SET updated = updated - 95 WHERE experiment_id = ?", (running,))
    at = open_page("pages/runs.py", experiment=str(running))
    (said,) = [w.value for w in at.warning if "No progress" in w.value]
    quiet = int(said.removeprefix("No progress for ").split(" s")[0])
    assert 95 <= quiet <= 95 + 60 and "A job silent for 300 s is stopped" in said, said  # the page took its time


@pytest.mark.parametrize("example", EXAMPLES, ids=lambda e: e.file)
def test_the_form_holds_every_spec_field(example):
    spec = example.spec()
    rich = ExperimentSpec.parse(
        {
            **spec.to_dict(),
            "target": {n: values[-1] for n, values in spec.parameters.items()},
            "max_phases": 3,
            "executor": "ray",
            "ray_address": "localhost:6379",
            "grid": {**spec.grid.model_dump(), "patience": 4, "min_delta": 0.5},
        }
    )
    for original in (spec, rich):
        state, notes = form_from_spec(original.to_dict())
        assert notes == []
        data, issues = spec_from_form(state)
        assert issues == []
        assert ExperimentSpec.parse(data) == original


# --- estimates --------------------------------------------------------------------------


def plan_82(**fields) -> Estimate:
    """The hand-numbered plan of the time-left tests: 82 s (grid 4,000 steps in 40 s, evaluation 2 s, curriculum
    1,000 steps in 10 s, vanilla 3,000 in 30 s), 2 workers; ``fields`` as ``Estimate``'s (``rough``)."""
    steps = {"grid": 4000, "evaluate": 2000, "curriculum": 1000, "vanilla": 3000}
    seconds = {"grid": 40.0, "evaluate": 2.0, "curriculum": 10.0, "vanilla": 30.0}
    return Estimate(2, 4, 8, 16, steps, seconds, 2, **fields)


def finished_rows(grid_worked: float = 40.0) -> list[dict]:
    """``plan_82``'s grid, evaluation and plan stages, finished: the grid in ``grid_worked`` seconds."""
    return [
        {"stage": "grid", "done": 4, "total": 4, "steps_done": 4000, "steps_total": 4000, "worked": grid_worked},
        {"stage": "evaluate", "done": 8, "total": 8, "steps_done": 2000, "steps_total": 2000, "worked": 2.0},
        {"stage": "plan", "done": 1, "total": 1, "steps_done": 0, "steps_total": 0, "worked": 0.0},
    ]


@pytest.fixture
def unsmoothed(monkeypatch):
    """The hand-numbered paces below read a stage's measured pace as it is, without ``PRIOR_WORK``'s smoothing."""
    monkeypatch.setattr("dashboard.progress.PRIOR_WORK", 0.0)


def test_a_stages_pace_is_measured_from_its_first_steps_and_smoothed_towards_the_plan():
    """Hand-numbered, the plan of 82 s below (curriculum 1,000 steps in 10 s, vanilla 30 s): the grid and evaluation
    went as planned, and the curriculum's processes took 10 s to start before its first report of 100 steps."""
    from dashboard.progress import PRIOR_WORK, stage_paces

    assert PRIOR_WORK == 3.0
    planned = plan_82()
    rows = finished_rows()
    rows = [{**r, "started": 100.0, "updated": 160.0, "paced_worked": 0.0, "paced_steps": 0} for r in rows]
    started = {"stage": "curriculum", "done": 0, "total": 2, "steps_total": 1000, "started": 100.0, "updated": 160.0}
    # 700 steps at 16 s worked; 600 of them (6 s of plan) in the 6 s since the first report: the plan's pace
    marked = [*rows, {**started, "steps_done": 700, "worked": 16.0, "paced_worked": 10.0, "paced_steps": 100}]
    assert stage_paces(marked, planned)["curriculum"] == pytest.approx(1.0)
    assert time_left(marked, planned, now=160.0) == pytest.approx(3.0 + 30.0)
    # a store of version 6 has no mark: the 10 s of start count, 16 s for 7 s of plan, smoothed (16 + 3) / (7 + 3)
    unmarked = [*rows, {**started, "steps_done": 700, "worked": 16.0, "paced_worked": None, "paced_steps": None}]
    assert time_left(unmarked, planned, now=160.0) == pytest.approx(1.9 * 33.0)
    # 300 steps (3 s of plan) in 6 s since the first report: twice the plan, smoothed (6 + 3) / (3 + 3) = 1.5,
    # so the 6 s of curriculum plan left (600 steps) and the vanilla's 30 s take 54 s
    slow = [*rows, {**started, "steps_done": 400, "worked": 16.0, "paced_worked": 10.0, "paced_steps": 100}]
    assert stage_paces(slow, planned)["vanilla"] == pytest.approx(1.5)
    assert time_left(slow, planned, now=160.0) == pytest.approx(1.5 * 36.0)


def test_a_time_left_priced_at_a_rough_default_says_so_until_that_work_is_measured():
    """Hand-numbered, the plan of 82 s above with the runs priced at a rough default (``Estimate.rough``):
    the figure is rough until the curriculum's pace is measured, and that pace is not smoothed towards the default."""
    from dashboard.progress import countdown, is_rough, stage_paces

    planned = plan_82(rough=("curriculum", "vanilla"))
    rows = finished_rows()
    rows = [{**r, "started": 100.0, "updated": 160.0} for r in rows]
    started = {"stage": "curriculum", "done": 0, "total": 2, "steps_total": 1000, "started": 100.0, "updated": 160.0}
    waiting = [*rows, {**started, "steps_done": 0, "worked": 1.0}]
    assert is_rough(waiting, planned) and countdown(waiting, planned, None, now=160.0).rough
    assert not is_rough(waiting, dataclasses.replace(planned, rough=())), "a measured plan is not rough"
    # 300 steps (3 s of plan) in 6 s since the first report: 2x, taken as it is, not (6 + 3) / (3 + 3)
    measured = [*rows, {**started, "steps_done": 400, "worked": 16.0, "paced_worked": 10.0, "paced_steps": 100}]
    assert stage_paces(measured, planned)["vanilla"] == pytest.approx(2.0)
    assert not is_rough(measured, planned), "the vanilla runs take the curriculum's measured pace"
    assert countdown(measured, planned, None, now=160.0) == (pytest.approx(2.0 * 36.0), 160.0, 160.0, False)
    # a rough stage with no work left makes nothing rough: the grid's default once the grid is done
    grid_rough = dataclasses.replace(planned, rough=("grid", "evaluate"))
    assert not is_rough(waiting, grid_rough)
    assert is_rough([], grid_rough), "before anything ran, the whole plan is the default"


def test_time_left_and_progress(unsmoothed):
    """Hand-numbered: a plan of 82 s (grid 4,000 steps in 40 s, evaluation 2 s, curriculum 10 s, vanilla 30 s)."""
    from dashboard.progress import stage_rows, work

    planned = plan_82()
    row = {"stage": "grid", "done": 2, "total": 4, "started": 100.0, "updated": 110.0, "worked": 10.0}
    progress = [{**row, "steps_done": 2000, "steps_total": 4000}]
    assert work(progress, planned) == pytest.approx((20.0, 82.0))  # 2,000 grid steps at 0.01 s of 82 s
    assert overall_progress(progress, "running", planned) == pytest.approx(20 / 82)
    # 10 s worked for 20 s of the grid's planned work: twice the plan's pace, so its 20 s of plan left take
    # 10 s; the stages not started yet go as planned (2 + 10 + 30 s)
    assert time_left(progress, planned, now=110.0) == pytest.approx(10.0 + 42.0)
    assert time_left(progress, planned, now=115.0) == pytest.approx(47.0), "it counts down between reports"
    assert time_left(progress, planned, now=500.0) == 0.0
    # before 2 % of the work is done the plan's own pace stands in
    early = [{**row, "worked": 1.0, "steps_done": 100, "steps_total": 4000}]
    assert time_left(early, planned, now=110.0) == pytest.approx(82.0 - 1.0)
    # a pause between a cancel and a resume is not working time
    paused = [{**progress[0], "updated": 500.0}]
    assert stage_rows(paused, now=500.0).set_index("stage").loc["grid", "time"] == "10 s"
    # two of four trainings reused from the store: counted in the grid's steps at once, but they cost nothing
    reused = dataclasses.replace(
        planned, steps={**planned.steps, "grid": 2000}, seconds={**planned.seconds, "grid": 20.0}, reused_trainings=2
    )
    assert work([{**row, "done": 2, "steps_done": 2000, "steps_total": 4000}], reused) == pytest.approx((0.0, 62.0))
    assert overall_progress(progress, "done", planned) == 1.0
    assert time_left([], planned) == pytest.approx(82.0)
    assert time_left(progress, None) is None


def test_time_left_prices_each_stage_at_its_own_pace(unsmoothed):
    """Hand-numbered, the plan of 82 s above: the grid and evaluation went as planned, the curriculum runs
    at three times the plan (SB3 agents after a batched grid), and the vanilla runs, not started, train alike."""
    from dashboard.progress import stage_paces

    planned = plan_82()
    rows = [
        *finished_rows(),
        {"stage": "curriculum", "done": 0, "total": 2, "steps_done": 500, "steps_total": 1000, "worked": 15.0},
    ]
    progress = [{**r, "started": 100.0, "updated": 160.0} for r in rows]
    paces = stage_paces(progress, planned)
    # the curriculum: 500 steps are 5 s of plan, done in 15 s worked
    assert (paces["grid"], paces["evaluate"], paces["curriculum"]) == pytest.approx((1.0, 1.0, 3.0))
    assert paces["vanilla"] == pytest.approx(3.0), "the vanilla runs take the curriculum runs' pace"
    # the curriculum's 5 s of plan left at 3x, then the vanilla's 30 s at 3x
    assert time_left(progress, planned, now=160.0) == pytest.approx(15.0 + 90.0)
    # one pace for the whole experiment (57 s worked for 47 s of plan) would have said 42 s
    assert time_left(progress, planned, now=160.0) > 2 * (57 / 47) * 35
    # a grid twice as slow as planned says nothing of the runs: they go as planned until one is measured
    slow_grid = [{**progress[0], "worked": 80.0}, *progress[1:3], {**progress[3], "steps_done": 0, "worked": 0.5}]
    assert time_left(slow_grid, planned, now=160.0) == pytest.approx(10.0 + 30.0)
    # the longest unfinished job alone: its steps take one worker, at 0.01 s of plan a step times the stage's
    # 2 workers, times the pace. 200 steps (4 s of plan) fit in the 5 s left; 450 (9 s of plan) do not
    critical = [*progress[:3], {**progress[3], "critical": 200}]
    assert time_left(critical, planned, now=160.0) == pytest.approx(15.0 + 90.0)
    critical = [*progress[:3], {**progress[3], "critical": 450}]
    assert time_left(critical, planned, now=160.0) == pytest.approx(0.01 * 2 * 450 * 3 + 90.0)


def test_the_time_left_a_viewer_watches_holds_small_rises_and_shows_revisions(unsmoothed):
    """The plan of 82 s above, watched after the grid and evaluation: the runs' 35 s of plan, 40 s shown.
    The curriculum's first measured pace at 1.2x the plan would raise it to 42 s: within 25 %, so it holds;
    at 3x it would be 105 s, a revision beyond 25 %, shown as it is. After a stall it is shown as it is."""
    from dashboard.progress import REVISION, STALL_SECONDS, Shown, countdown

    planned = plan_82()
    done = finished_rows(grid_worked=80.0)
    row = {"stage": "curriculum", "done": 0, "total": 2, "steps_total": 1000, "started": 100.0}

    def at(report: float, steps_done: int, worked: float) -> list[dict]:
        return [{**r, "started": 100.0, "updated": report} for r in done] + [
            {**row, "steps_done": steps_done, "worked": worked, "updated": report}
        ]

    assert REVISION == 0.25
    first = countdown(at(160.0, 0, 0.5), planned, None, now=160.0)
    assert first.seconds == pytest.approx(10.0 + 30.0), "the runs not measured yet go as planned"
    # 500 curriculum steps (5 s of plan) in 6 s worked: 1.2x, so 5 + 30 s of plan left take 42 s
    assert time_left(at(165.0, 500, 6.0), planned, now=165.0) == pytest.approx(42.0)
    held = countdown(at(165.0, 500, 6.0), planned, first, now=165.0)
    assert held.seconds == pytest.approx(40.0), "a rise within 25 % holds where it was"
    # 4 s later the estimate (42 - 4 = 38 s) is below the figure shown: it is shown
    assert countdown(at(165.0, 500, 6.0), planned, held, now=169.0).seconds == pytest.approx(38.0)
    # the same steps in 15 s worked: 3x, 105 s left, more than 25 % above 40 s: a revision, shown
    revised = countdown(at(165.0, 500, 15.0), planned, first, now=165.0)
    assert revised.seconds == pytest.approx(105.0)
    # a run that reported nothing for longer than STALL_SECONDS (a cancel, then a Resume) is shown as it is
    # (600 steps, 6 s of plan, in 7.2 s worked: 1.2x, so 4 + 30 s of plan left take 40.8 s, within 25 % of 36 s)
    seen = Shown(36.0, at=165.0, report=165.0)
    assert countdown(at(175.0, 600, 7.2), planned, seen, now=175.0).seconds == pytest.approx(36.0)
    resumed = 165.0 + STALL_SECONDS + 30.0
    assert countdown(at(resumed, 600, 7.2), planned, seen, now=resumed).seconds == pytest.approx(40.8)
    assert countdown(at(160.0, 0, 0.5), None, first, now=161.0) is None


def test_spec_from_text_reads_yaml_and_json():
    assert spec_from_text('{"name": "x", "environment": "pendulum"}')["environment"] == "pendulum"
    assert spec_from_text(yaml.safe_dump(TINY_SPEC))["parameters"] == TINY_SPEC["parameters"]
    with pytest.raises(SpecError, match="mapping"):
        spec_from_text("- 1\n- 2\n")


def test_setup_says_a_run_over_a_week_is_too_big_and_launches_it_only_when_asked_twice(store_dir):
    """As ``engine run`` refuses it without ``--yes``: the same reason, and Launch waits for a second yes."""
    at = open_page("pages/setup.py", environment="pendulum")
    assert not [e for e in at.error if "Too big" in e.value]
    at.number_input(key="setup.grid.timesteps").set_value(1_000_000_000).run()
    (said,) = [e.value for e in at.error if "Too big to launch" in e.value]
    assert "over the bound of 7 days" in said
    assert next(b for b in at.button if b.label == "Launch").disabled
    at.checkbox(key="setup.too_big_yes").check().run()
    launch = next(b for b in at.button if b.label == "Launch")
    assert not launch.disabled
    launch.click().run()
    (exp,) = Store(store_dir).experiments()
    assert exp["spec"]["grid"]["timesteps"] == 1_000_000_000


def test_after_launch_the_next_page_opens_the_new_experiment_not_the_one_before(finished_copy):
    """Runs, reached from the sidebar after Launch, shows the experiment just launched (it showed #1)."""
    at = open_page("pages/runs.py", experiment="1")
    assert at.selectbox(key=next(k for k in at.session_state if str(k).startswith("experiment_pick"))).value == 1
    at.query_params.clear()
    at.switch_page("pages/setup.py").run()
    at.text_input(key="setup.name").set_value("a new one").run()
    next(b for b in at.button if b.label == "Launch").click().run()
    new = max(e["id"] for e in Store(finished_copy).experiments())
    assert new == 2
    at.query_params.clear()  # a sidebar link carries the view, not the URL of the page before
    at.switch_page("pages/runs.py").run()
    assert not at.exception, [e.value for e in at.exception]
    picker = next(s for s in at.selectbox if str(s.key).startswith("experiment_pick"))
    assert picker.value == new


def test_runs_live_panel_agrees_with_itself():
    """The probe's cases: a curriculum at "20,480 / 18,432" shown as 0 %, and a live curve that zig-zagged
    up and down at one step where a job's environments ended episodes together."""
    from dashboard.live import live_chart, live_frame
    from dashboard.progress import stage_rows

    running = {"stage": "curriculum", "done": 0, "total": 2, "steps_done": 9_216, "steps_total": 18_432}
    running |= {"started": 100.0, "updated": 160.0, "worked": 60.0}
    rows = stage_rows([running], now=160.0)
    share = rows.set_index("stage").loc["curriculum", "share"]
    assert share == 0.5, "half the steps of a stage whose jobs all run: half done, not 0"
    ahead = {**running, "steps_done": 18_432}
    assert stage_rows([ahead], now=160.0).set_index("stage").loc["curriculum", "share"] == 0.99, "a job is left"
    done = {**running, "done": 2, "steps_done": 18_000}  # threshold phases ended before their bound
    assert stage_rows([done], now=160.0).set_index("stage").loc["curriculum", "share"] == 1.0
    live = [{"stage": "grid", "label": "seed 0", "curve": [[400, -900.0], [200, -1000.0], [400, -700.0]]}]
    (trace,) = live_chart(live_frame(live))["data"]
    assert list(trace["x"]) == [200, 400] and list(trace["y"]) == [-1000.0, -800.0], "one point per step, the mean"


def test_an_editor_tags_and_notes_an_experiment_and_the_search_finds_it(finished_copy):
    at = open_page("pages/experiments.py", experiment="1")
    form = next(e for e in at.expander if e.label == "Tags and note")
    form.text_input[0].input("baseline, pendulum g×m")
    form.text_area[0].input("First try: 2 seeds,\nthe tiny budgets of the tests.")
    form.button[0].click().run()
    assert not at.exception, [e.value for e in at.exception]
    with Store(finished_copy) as store:
        exp = store.experiment(1)
    assert exp["tags"] == ["baseline", "pendulum g×m"] and exp["note"].startswith("First try")
    table = at.dataframe[0].value
    assert table.loc[table["id"] == 1, "tags"].iloc[0] == "baseline, pendulum g×m"
    at.text_input(key="experiments.search").input("BASELINE first").run()
    assert list(at.dataframe[0].value["id"]) == [1] and at.query_params["q"] in (["BASELINE first"], "BASELINE first")
    at.text_input(key="experiments.search").input("no such words").run()
    assert at.dataframe[0].value.empty and any("No experiment matches" in c.value for c in at.caption)
    # bad input: named, and nothing stored changes
    form = next(e for e in at.expander if e.label == "Tags and note")
    form.text_input[0].input("a" * 41)
    form.button[0].click().run()
    assert any("tags" in e.value and "1 to 40 characters" in e.value for e in at.error), [e.value for e in at.error]
    with Store(finished_copy) as store:
        assert store.experiment(1)["tags"] == ["baseline", "pendulum g×m"]


def test_a_version_7_store_gains_tags_and_notes_and_keeps_its_experiments(tmp_path):
    import sqlite3

    root = tmp_path / "v7"
    with Store(root) as s:
        experiment = s.create_experiment({**TINY_SPEC}, "h1", status="done")
    db = sqlite3.connect(root / "store.db")
    db.execute("ALTER TABLE experiments DROP COLUMN tags")
    db.execute("ALTER TABLE experiments DROP COLUMN note")
    db.execute("PRAGMA user_version=7")
    db.commit()
    db.close()
    with Store(root) as s:
        exp = s.experiment(experiment)
        assert (exp["name"], exp["status"], exp["tags"], exp["note"]) == ("tiny pendulum", "done", [], "")
        s.set_annotation(experiment, ["a"], "b")
        assert (s.experiment(experiment)["tags"], s.experiment(experiment)["note"]) == (["a"], "b")
