"""``python -m engine study``: tiny real experiments, resume after a kill, the report, and input checks."""

from __future__ import annotations

import html
import itertools
import json
import math
import os
import re
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from engine.cli import main
from engine.errors import SpecError
from engine.reports import study as study_report
from engine.reports import study_carry, study_markdown, study_protocol
from engine.running import pipeline
from engine.running import study as studies
from engine.spec.keys import grid_keys
from engine.store import Store
from engine.training.metrics import CLOCK_TAGS
from tests.conftest import IMPORT_TIME, ROOT, full_history, imported_modules, run_cli, run_here
from tests.test_dashboard_views import figure, traces

TINY_HP = {"n_steps": 128, "batch_size": 64, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}}
TINY_STUDY = {
    "name": "Tiny study",
    "seeds": [0, 1, 2],
    "evaluation": {"episodes": 2, "scope": "edges", "final_episodes": 3},
    "protocol": {
        "grid_fraction": 0.5,
        "phase_fraction": 0.25,
        "max_phases": 3,
        "window": 3,
        "min_episodes": 1,
        "last_episodes": 3,
    },
    "policies": {"fixed": {"policy": "fixed"}, "warm": {"policy": "grid-matched", "warm_start": "grid"}},
    "environments": {
        "pend": {
            "environment": "pendulum",
            "parameters": {"g": [8.0, 12.0], "m": [1.0]},
            "t": 1024,
            "thesis": {"vanilla": -1000.0, "curriculum": -900.0, "improvement": 0.125},
            "spec": {"n_envs": 2, "hyperparameters": {**TINY_HP, "use_sde": False}},
        },
        "acro": {
            "environment": "acrobot",
            "parameters": {"torque_multiplier": [1.0, 0.6]},
            "t": 2048,  # grids of 1,024 steps: 512 for each of its 2 environments, one episode (500 steps) each
            # each seed orders from its own grid, as the thesis study does: its design cost counts its own grid
            # and evaluations, not all three seeds' grids, so its vanilla at t + design cost trains less
            "spec": {
                "n_envs": 2,
                "hyperparameters": TINY_HP,
                "ordering": "per-seed",
                "target": {"torque_multiplier": 0.6},
            },
        },
    },
}


def write_study(folder: Path, data: dict = TINY_STUDY) -> Path:
    path = folder / "study.yaml"
    path.write_text(json.dumps(data))  # JSON is YAML; yaml.safe_dump would write aliases for shared dicts
    return path


# The tests that read the finished tiny study run on one xdist worker, so it is trained once, not once per worker.
ON_FINISHED_STUDY = pytest.mark.xdist_group("finished_study")


@pytest.fixture(scope="module")
def finished_study(tmp_path_factory) -> tuple[Path, Path]:
    """The tiny study run to the end: (its folder, its store)."""
    folder = tmp_path_factory.mktemp("study")
    store = folder / "store"
    proc = run_here("study", str(write_study(folder)), "--store", str(store), "--out", str(folder / "report.md"))
    assert "report:" in proc.stdout and "2 of 2 environments done" in proc.stdout
    return folder, store


@ON_FINISHED_STUDY
def test_a_study_runs_every_environment_and_policy_and_reports_each(finished_study):
    folder, store = finished_study
    rep = json.loads((folder / "report.json").read_text())
    with Store(store) as s:
        experiments = {e["name"]: e for e in s.experiments()}
        assert sorted(experiments) == sorted(
            f"Tiny study · {e} · {p}" for e in ("pend", "acro") for p in ("fixed", "warm")
        )
        assert all(e["status"] == "done" for e in experiments.values())
        for env in rep["environments"]:
            assert env["status"] == "done" and len(env["policies"]) == 2
            for pol in env["policies"]:
                runs = s.runs(pol["experiment_id"])
                # The gain, recomputed here from the stored runs' rewards, seed by seed.
                gains = [
                    runs[(seed, "curriculum")]["eval_reward"] - runs[(seed, "vanilla")]["eval_reward"]
                    for seed in (0, 1, 2)
                ]
                assert pol["vs_vanilla"]["gain"]["value"] == pytest.approx(np.mean(gains))
                against_dr = [
                    runs[(seed, "curriculum")]["eval_reward"] - runs[(seed, "domain_randomization")]["eval_reward"]
                    for seed in (0, 1, 2)
                ]
                assert pol["vs_domain_randomization"]["gain"]["value"] == pytest.approx(np.mean(against_dr))
                assert pol["vs_vanilla"]["gain"]["low"] <= np.mean(gains) <= pol["vs_vanilla"]["gain"]["high"]
                assert all(runs[(seed, "curriculum")]["timesteps"] == env["t"] for seed in (0, 1, 2))
    # the cost line, from the store's own rows: every grid training and every evaluation, each once
    with Store(store) as s:
        for env in rep["environments"]:
            spec = studies.expand(studies.StudySpec.from_file(folder / "study.yaml"), {})
            first = next(p.spec for p in spec if p.environment == env["name"])
            keys = grid_keys(first).values()
            trainings = s.trainings(keys)
            assert env["cost"]["grid_steps"] == sum(t["timesteps"] for t in trainings.values())
            evaluations = s.evaluation_steps(keys, first.evaluation.episodes, first.evaluation.seed)
            assert env["cost"]["evaluation_steps"] == sum(evaluations.values()) > 0
    md = (folder / "report.md").read_text()
    assert "## Table 6.7 side by side" in md and "| pend | 1 | -200 | 1,024 | 3 | -1000.0 | -900.0 | +12.50 % |" in md
    assert md.count("| acro |") == 1 + 2 * 3  # the side-by-side row, and one per policy in each comparison's table
    assert "| 0 |" in md and "| 2 |" in md  # every seed listed
    # each policy's own baselines: vanilla at t and D shared, each policy's own vanilla at t + design cost
    header = (
        "| seed | vanilla V (t) | vanilla (t + design cost): fixed | vanilla (t + design cost): warm"
        " | domain randomization D (t) | C: fixed | C: warm |"
    )
    assert md.count(header) == 2
    with Store(store) as s:
        for env in rep["environments"]:
            runs = {p["policy"]: s.runs(p["experiment_id"]) for p in env["policies"]}
            # every baseline run of both policies, each once: a run two policies share has one key
            baselines = {r["key"]: r for rs in runs.values() for (_, k), r in rs.items() if k != "curriculum"}
            assert len(baselines) == 3 * 4, "3 seeds: vanilla at t, D, and each policy's own t + design cost"
            assert env["cost"]["baseline_runs"] == 12
            assert env["cost"]["vanilla_steps"] == sum(r["timesteps"] for r in baselines.values())
            assert env["cost"]["vanilla_seconds"] == pytest.approx(
                sum(r["seconds"] for r in baselines.values()), abs=0.06
            )
            # every run scored on the held-out episodes the tiny study names: 3 from final_seed's default
            scored = {(r["eval_episodes"], r["eval_seed"]) for rs in runs.values() for r in rs.values()}
            assert scored == {(3, 1_000_000)}
            assert env["held_out"] is True and env["scoring"] == {"episodes": 3, "seed": 1_000_000}
            assert all(p["held_out"] and p["scoring"] == env["scoring"] for p in env["policies"])
            section = md.split(f"### {env['name']} ")[1].split("###")[0]
            assert "scored on held-out episodes: 3 per run from reset seed 1,000,000" in section
            assert f"{env['cost']['vanilla_steps']:,.0f} (12 runs: every policy's own" in section
            for line in section.splitlines():
                if line.startswith("| 1 |"):  # seed 1: each column is the store's run of that policy and kind
                    cells = [float(c) for c in line.strip("|").split("|")]
                    wanted = [
                        runs["fixed"][(1, "vanilla")],
                        runs["fixed"][(1, "vanilla_design_cost")],
                        runs["warm"][(1, "vanilla_design_cost")],
                        runs["fixed"][(1, "domain_randomization")],
                        runs["fixed"][(1, "curriculum")],
                        runs["warm"][(1, "curriculum")],
                    ]
                    assert cells[1:] == pytest.approx([round(r["eval_reward"], 1) for r in wanted], abs=0.051)
    # the commit the report was written at: one of this checkout's (HEAD, or before it if one came since)
    assert re.fullmatch("[0-9a-f]{40}", rep["commit"]) and isinstance(rep["uncommitted_changes"], bool)
    ancestor = ["git", "-C", str(ROOT), "merge-base", "--is-ancestor", rep["commit"], "HEAD"]
    assert subprocess.run(ancestor, check=False).returncode == 0
    assert f"Written {rep['written']}, at commit {rep['commit'][:12]}" in md
    with Store(store) as s:  # the trainer each stored run names: pendulum's runs batched by default, acrobot's sb3
        trainers = {
            e["name"].split(" · ")[1]: {r["trainer"] for r in s.runs(e["id"]).values()} for e in s.experiments()
        }
    assert trainers == {"pend": {"batched"}, "acro": {"sb3"}}
    assert md.count("- Curriculum and baseline runs trained by the sb3 trainer.") == 1
    assert md.count("- Curriculum and baseline runs trained by the batched trainer. Batched runs are shown") == 1


@ON_FINISHED_STUDY
def test_policies_at_one_budget_share_their_vanilla_runs(finished_study):
    _, store = finished_study
    with Store(store) as s:
        by_name = {e["name"]: e["id"] for e in s.experiments()}
        fixed, warm = (s.runs(by_name[f"Tiny study · pend · {p}"]) for p in ("fixed", "warm"))
    for seed in (0, 1, 2):
        # Copied, not retrained: a second training would differ at least in its wall time.
        assert warm[(seed, "vanilla")] == fixed[(seed, "vanilla")]
        assert warm[(seed, "vanilla")]["seconds"] > 0
        # At t + design cost they differ: the warm start's grid steps are in the design cost and in t, and
        # vanilla gets them once, so the warm policy's whole cost is its grid model's steps smaller.
        assert warm[(seed, "vanilla_design_cost")]["key"] != fixed[(seed, "vanilla_design_cost")]["key"]
        assert warm[(seed, "vanilla_design_cost")]["timesteps"] < fixed[(seed, "vanilla_design_cost")]["timesteps"]
    # The curriculum runs differ: the warm one began from the grid model, whose steps count in t.
    assert warm[(0, "curriculum")]["curve"] != fixed[(0, "curriculum")]["curve"]


@ON_FINISHED_STUDY
def test_a_finished_study_run_again_trains_and_checks_nothing_and_loads_no_torch(finished_study, tmp_path):
    """Every part is done: the start-up checks are skipped with the training, so neither the head nor any
    process it starts loads torch."""
    folder, store = finished_study
    before = sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall()
    args = ("study", str(folder / "study.yaml"), "--store", str(store), "--out", str(tmp_path / "again.md"))
    out = run_cli(*args, python=IMPORT_TIME)
    assert "2 of 2 environments done" in out.stdout
    assert sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall() == before
    loaded = imported_modules(out.stderr)
    assert "engine.cli" in loaded and "torch" not in loaded


@ON_FINISHED_STUDY
def test_the_report_is_rebuilt_from_the_store_alone(finished_study, tmp_path):
    folder, store = finished_study
    before = (store / "store.db").read_bytes()
    run_here(
        "study", str(folder / "study.yaml"), "--store", str(store), "--report-only", "--out", str(tmp_path / "r.md")
    )
    again, first = json.loads((tmp_path / "r.json").read_text()), json.loads((folder / "report.json").read_text())
    again.pop("written"), first.pop("written")
    assert again == first
    assert (store / "store.db").read_bytes() == before


@ON_FINISHED_STUDY
def test_a_part_whose_store_is_gone_is_carried_from_its_report_where_its_plan_is_the_same(finished_study, tmp_path):
    folder, store = finished_study
    study, earlier = str(folder / "study.yaml"), folder / "report.json"
    first = json.loads(earlier.read_text())
    Store(tmp_path / "empty", create=True).close()  # a new part's store, which holds neither environment

    def report(*args: str, on: Path = tmp_path / "empty") -> tuple[str, dict, str]:
        out = tmp_path / "r.md"
        proc = run_here("study", study, "--store", str(on), "--report-only", "--out", str(out), *args)
        return proc.stdout, json.loads(out.with_suffix(".json").read_text()), out.read_text()

    said, rep, md = report("--carry", str(earlier))
    at = f"at commit {first['commit'][:12]}" + (" with uncommitted changes" if first["uncommitted_changes"] else "")
    assert f"pend: carried from {earlier} (written {first['written']}, {at})" in said and "acro: carried" in said
    for row, old in zip(rep["environments"], json.loads(json.dumps(first["environments"])), strict=True):
        assert row.pop("carried") == {
            "from": str(earlier),
            "commit": first["commit"],  # the commit that report was written at, not the file, since overwritten
            "uncommitted_changes": first["uncommitted_changes"],
            "written": first["written"],
            "matched": "plan fields, spec hashes, trainer, resolved hyperparameters and evaluation settings",
            "unchecked": [],
            "experiment_ids": [q["experiment_id"] for q in old["policies"]],
        }
        assert all(q.pop("experiment_id") is None for q in row["policies"]), "another store's ids link nowhere"
        for q in old["policies"]:
            del q["experiment_id"]
        assert row == old  # every seed's figures, as the store gave them
    tables = (folder / "report.md").read_text().split("## Table 6.7 side by side")[1]
    assert (
        md.split("## Table 6.7 side by side")[1].replace(
            f"*Carried from {earlier} (written {first['written']}, {at}): the store this report was written from"
            " does not hold these runs.*\n\n",
            "",
        )
        == tables
    ), "the same tables, bar and seeds, rebuilt from the carried rows"
    assert "Carried from an earlier report, whose store is not on this machine" in md

    # A plan that differs is not carried: acro at half the scale is another experiment, and so is acro with
    # other hyperparameters (the spec hashes tell, and the row's resolved hyperparameters).
    said, rep, md = report("--carry", str(earlier), "--scale", "acro=0.5")
    assert "acro: not carried from" in said and "its plan differs (scale, t, k, grid_timesteps" in said
    assert [e["status"] for e in rep["environments"]] == ["done", "not run"] and "Not run yet." in md
    other = json.loads(json.dumps(TINY_STUDY))
    other["environments"]["acro"]["spec"]["hyperparameters"]["n_epochs"] = 2
    (tmp_path / "other").mkdir()
    out = tmp_path / "other.md"
    said = run_here(
        "study",
        str(write_study(tmp_path / "other", other)),
        "--store",
        str(tmp_path / "empty"),
        "--report-only",
        "--out",
        str(out),
        "--carry",
        str(earlier),
    ).stdout
    assert "acro: not carried" in said and "its plan differs (the policies' spec hashes, hyperparameters)" in said
    assert "pend: carried" in said

    # A row whose trainer, resolved hyperparameters or evaluation settings differ is not carried, though its spec
    # hashes are the same (a default changed in the code, say)
    changed = json.loads(earlier.read_text())
    pend, acro = changed["environments"]
    assert pend["training"]["run_trainer"] == "batched"  # pendulum's runs' default since its TOST pass held
    pend["training"]["run_trainer"] = "sb3"  # as a report written under the old default records it
    pend["evaluation"]["final_seed"] = 7
    acro["training"]["hyperparameters"]["n_epochs"] = 2
    (tmp_path / "changed.json").write_text(json.dumps(changed))
    said, rep, _ = report("--carry", str(tmp_path / "changed.json"))
    assert "pend: not carried from" in said and "its plan differs (trainer, evaluation settings)" in said
    assert "acro: not carried from" in said and "its plan differs (hyperparameters)" in said
    assert [e["status"] for e in rep["environments"]] == ["not run", "not run"]

    # A report written before reports held spec hashes is matched on the rest, and says what it could not match.
    hashless = json.loads(earlier.read_text())
    for env in hashless["environments"]:
        for pol in env["policies"]:
            del pol["spec_hash"]
    (tmp_path / "hashless.json").write_text(json.dumps(hashless))
    said, rep, md = report("--carry", str(tmp_path / "hashless.json"))
    assert "not recorded there, so not matched: spec hashes)" in said
    assert rep["environments"][0]["carried"]["unchecked"] == ["spec hashes"]
    assert (
        "matched on plan fields, trainer, resolved hyperparameters and evaluation settings; not recorded there," in md
    )

    # A report as an older version wrote it: no commit, no settings, and a cost that counted the first policy's
    # baseline runs alone. Its rows are carried, say so, and have every policy's own runs added, rebuilt from
    # their seeds: the steps this store's rows hold, each run once.
    older = json.loads(earlier.read_text())
    del older["commit"], older["uncommitted_changes"]
    want, warm_own = {}, {}
    with Store(store) as s:
        for env in older["environments"]:
            fixed, warm = (s.runs(p["experiment_id"]) for p in env["policies"])
            for key in ("training", "evaluation", "held_out", "scoring"):
                del env[key]
            for pol in env["policies"]:
                del pol["baseline_runs"], pol["held_out"], pol["scoring"], pol["exploratory"]
            del env["cost"]["baseline_runs"]
            env["cost"]["vanilla_steps"] = sum(r["timesteps"] for (_, k), r in fixed.items() if k != "curriculum")
            every = {r["key"]: r for rs in (fixed, warm) for (_, k), r in rs.items() if k != "curriculum"}
            want[env["name"]] = sum(r["timesteps"] for r in every.values())
            warm_own[env["name"]] = sum(warm[(seed, "vanilla_design_cost")]["timesteps"] for seed in (0, 1, 2))
    (tmp_path / "older.json").write_text(json.dumps(older))
    said, rep, md = report("--carry", str(tmp_path / "older.json"))
    assert said.count("which records no commit; not recorded there, so not matched: the grid's trainer,") == 2
    for row, old in zip(rep["environments"], older["environments"], strict=True):
        assert row["carried"]["commit"] is None and row["carried"]["matched"] == (
            "plan fields, spec hashes and the runs' trainer"
        )
        assert row["cost"]["vanilla_steps"] == want[row["name"]] > old["cost"]["vanilla_steps"]
        assert row["cost"]["untimed_baseline_runs"] == 3
        assert row["cost"]["untimed_baseline_steps"] == warm_own[row["name"]]
        assert row["cost"]["baseline_runs"] == 12
    assert md.count("written " + first["written"] + ", which records no commit): the store this report") == 2
    assert md.count("are rebuilt here from their seeds' design cost") == 2
    assert md.count("Held-out scoring and the scoring episodes: not recorded") == 2

    # A report whose rows cannot be read is refused before anything runs, naming --carry.
    broken = json.loads(earlier.read_text())
    del broken["environments"][0]["policies"][0]["per_seed"]
    (tmp_path / "broken.json").write_text(json.dumps(broken))
    proc = run_here(
        "study", study, "--store", str(tmp_path / "never"), "--carry", str(tmp_path / "broken.json"), check=False
    )
    assert proc.returncode == 2 and "--carry: " in proc.stderr and "cannot read" in proc.stderr
    assert not (tmp_path / "never").exists()

    # Where the store holds the runs, they win over a report's (here a doctored one).
    doctored = json.loads(earlier.read_text())
    for pol in doctored["environments"][0]["policies"]:
        for r in pol["per_seed"]:
            r["curriculum"] += 1000.0
    (tmp_path / "doctored.json").write_text(json.dumps(doctored))
    said, rep, _ = report("--carry", str(tmp_path / "doctored.json"), on=store)
    assert "pend: not carried from" in said and "this store holds its runs" in said
    rep.pop("written"), first.pop("written")
    assert rep == first


def test_a_killed_study_resumes_and_redoes_nothing_it_finished(tmp_path):
    # two seeds: what is done and what is redone does not depend on how many
    one = {**TINY_STUDY, "seeds": [0, 1], "environments": {"pend": TINY_STUDY["environments"]["pend"]}}
    path, store = write_study(tmp_path, one), tmp_path / "store"
    proc = subprocess.Popen(
        [sys.executable, "-m", "engine", "study", str(path), "--store", str(store), "--out", str(tmp_path / "r.md")],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline, finished = time.monotonic() + 180, []
    while time.monotonic() < deadline and not finished:  # kill it once the first experiment is done
        time.sleep(0.2)
        try:
            db = sqlite3.connect(store / "store.db")
            finished = db.execute("SELECT id FROM experiments WHERE status = 'done'").fetchall()
        except sqlite3.OperationalError:
            finished = []
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert finished, "the first experiment did not finish in time"
    db = sqlite3.connect(store / "store.db")
    trained = dict(db.execute("SELECT key, created FROM trainings").fetchall())
    runs = dict(db.execute("SELECT experiment_id || kind || seed, created FROM runs").fetchall())
    assert db.execute("SELECT count(*) FROM experiments WHERE status = 'done'").fetchone()[0] < 2
    out = run_here("study", str(path), "--store", str(store), "--out", str(tmp_path / "r.md")).stdout
    assert "pend · fixed (scale 1): experiment 1 done already" in out
    db = sqlite3.connect(store / "store.db")
    assert db.execute("SELECT count(*) FROM experiments WHERE status = 'done'").fetchone()[0] == 2
    assert db.execute("SELECT count(*) FROM experiments").fetchone()[0] == 2, "a resumed study made a new experiment"
    assert all(
        db.execute("SELECT created FROM trainings WHERE key = ?", (k,)).fetchone()[0] == t for k, t in trained.items()
    )
    now = dict(db.execute("SELECT experiment_id || kind || seed, created FROM runs").fetchall())
    assert all(now[k] == t for k, t in runs.items()), "a finished run was run again"
    assert "1 of 1 environments done" in out


def test_an_environments_policies_with_batched_runs_share_batches_and_store_what_each_makes_alone(tmp_path):
    """Two policies' curriculum runs (fixed, and grid-matched from the grid model) train in one batch per worker:
    each stored run is, to the bit, the run its experiment makes alone (``engine run`` of its spec, another store)."""
    pend = TINY_STUDY["environments"]["pend"]
    pend = {**pend, "spec": {**pend["spec"], "trainer": "batched"}}
    one = {**TINY_STUDY, "seeds": [0, 1], "environments": {"pend": pend}}  # 2 policies x 2 seeds: 2 batches of 2
    path, store = write_study(tmp_path, one), tmp_path / "store"
    run_here("study", str(path), "--store", str(store), "--workers", "2", "--out", str(tmp_path / "r.md"))
    planned = studies.expand(studies.StudySpec.from_file(path), {})
    assert pipeline.shares_batches([p.spec for p in planned])
    with Store(store) as s:
        together = {p.policy: s.runs(s.find_experiment(p.spec.spec_hash)) for p in planned}
        assert all(e["status"] == "done" for e in s.experiments())
    for p in planned:
        alone = tmp_path / f"alone-{p.policy}"
        (tmp_path / f"{p.policy}.json").write_text(json.dumps(p.spec.to_dict()))
        run_here("run", str(tmp_path / f"{p.policy}.json"), "--store", str(alone), "--workers", "2")
        with Store(alone) as s:
            own = s.runs(s.experiments()[0]["id"])
        for seed in (0, 1):
            a, b = together[p.policy][(seed, "curriculum")], own[(seed, "curriculum")]
            assert a["trainer"] == "batched"
            for field in ("timesteps", "curve", "phase_starts", "eval_returns", "metrics"):
                if field == "metrics":  # a rollout's fps is wall time: the rest of each row is the run's own
                    a[field] = [{k: v for k, v in r.items() if k not in CLOCK_TAGS} for r in a[field]]
                    b[field] = [{k: v for k, v in r.items() if k not in CLOCK_TAGS} for r in b[field]]
                assert a[field] == b[field], (p.policy, seed, field)
    fixed, warm = together["fixed"][(0, "curriculum")], together["warm"][(0, "curriculum")]
    assert fixed["curve"] != warm["curve"], "two policies, two runs: not one run stored twice"
    # together, not one after the other: the second policy's curriculum runs were stored before the first's vanilla
    db = sqlite3.connect(store / "store.db")
    (second_curricula,) = db.execute("SELECT max(created) FROM runs WHERE experiment_id = 2 AND kind = 'curriculum'")
    (first_vanilla,) = db.execute("SELECT min(created) FROM runs WHERE experiment_id = 1 AND kind = 'vanilla'")
    assert second_curricula[0] < first_vanilla[0]
    # each counts its share of the batches' working time, not all of it: the two add up to the stage's wall time
    # (from the first one's start to the last report), so each one's pace is the batch's, not half of it
    ((began, ended, worked),) = db.execute(
        "SELECT min(started), max(updated), sum(worked) FROM progress WHERE stage = 'curriculum'"
    ).fetchall()
    assert abs(worked - (ended - began)) <= 0.1 * (ended - began) + 0.5, (worked, ended - began)


def test_scales_and_seed_counts_set_each_environments_budget_and_seeds():
    study = studies.StudySpec.parse(TINY_STUDY)
    planned = studies.expand(study, studies.parse_scales(0.5, {"acro": 2.0}, study), {"acro": 2})
    by = {(p.environment, p.policy): p for p in planned}
    pend, acro = by[("pend", "fixed")].spec, by[("acro", "warm")].spec
    assert (pend.curriculum.total_timesteps, pend.curriculum.phase_timesteps, pend.grid.timesteps) == (512, 128, 256)
    assert (acro.curriculum.total_timesteps, acro.curriculum.phase_timesteps, acro.grid.timesteps) == (4096, 1024, 2048)
    assert pend.seeds == [0, 1, 2] and acro.seeds == [0, 1]
    assert acro.curriculum.policy == "grid-matched" and acro.curriculum.warm_start == "grid"
    assert pend.max_phases == 3 and pend.evaluation.scope == "edges"


def test_a_policys_target_share_reaches_every_environments_curriculum():
    data = {**TINY_STUDY, "policies": {"mix": {"policy": "fixed", "target_share": 0.5}}}
    specs = {p.environment: p.spec for p in studies.expand(studies.StudySpec.parse(data), {})}
    assert {name: s.curriculum.target_share for name, s in specs.items()} == {"pend": 0.5, "acro": 0.5}
    bad = {**TINY_STUDY, "policies": {"mix": {"policy": "fixed", "target_share": 0.1}}}
    with pytest.raises(SpecError) as err:  # pend has one environment: a share of it is none
        studies.StudySpec.parse({**bad, "environments": {"pend": TINY_STUDY["environments"]["pend"]}})
    assert err.value.issues[0][0] == "environments.pend.curriculum.target_share"


def test_a_threshold_at_the_target_is_the_environments_target_reward():
    data = {**TINY_STUDY, "policies": {"t": {"policy": "threshold", "reward_threshold": "target"}}}
    specs = {p.environment: p.spec for p in studies.expand(studies.StudySpec.parse(data), {})}
    assert specs["pend"].curriculum.reward_threshold == -200.0  # gymnasium's Pendulum: the family's T
    assert specs["acro"].curriculum.reward_threshold == -50.0


BAD_STUDIES = {
    "unknown field": ({"colour": "red"}, "colour"),
    "no policies": ({"policies": {}}, "policies"),
    "unknown policy": ({"policies": {"x": {"policy": "magic"}}}, "policies.x.policy"),
    "seed out of range": ({"seeds": [2**32]}, "seeds: 4294967296 is not allowed"),
    "bad environment value": (
        {"environments": {"pend": {**TINY_STUDY["environments"]["pend"], "parameters": {"g": [99.0]}}}},
        "environments.pend.parameters.g.0",
    ),
    "unknown environment": (
        {"environments": {"x": {"environment": "nope", "parameters": {"a": [1.0]}, "t": 10}}},
        "environments.x.environment",
    ),
    "negative t": ({"environments": {"pend": {**TINY_STUDY["environments"]["pend"], "t": -5}}}, "environments.pend.t"),
    "exploratory not a bool": (
        {"policies": {"x": {"policy": "fixed", "exploratory": "yes"}}},
        "policies.x.exploratory: Input should be a valid boolean",
    ),
    "every policy exploratory": (
        {"policies": {"x": {"policy": "fixed", "exploratory": True}}},
        "policies.x.exploratory: every policy is exploratory",
    ),
}


@pytest.mark.parametrize("case", list(BAD_STUDIES))
def test_a_bad_study_is_refused_by_field_before_a_store_exists(case, tmp_path, capsys):
    change, words = BAD_STUDIES[case]
    path = write_study(tmp_path, {**TINY_STUDY, **change})
    assert main(["study", str(path), "--store", str(tmp_path / "never")]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


@pytest.mark.parametrize(
    "args, words",
    [
        (["--scale", "0"], "--scale: 0.0 is not allowed"),
        (["--scale", "lots"], "--scale: 'lots' is not allowed"),
        (["--scale", "nope=0.5"], "--scale nope: is not an environment"),
        (["--scale", "inf"], "--scale: inf is not allowed"),
        (["--seeds", "pend=0"], "--seeds pend: 0 is not allowed"),
        (["--seeds", "pend=x"], "--seeds pend: 'x' is not allowed; give ENV=N (its first N of the study's 3 seeds)"),
        (["--seeds", "pend=2-1"], "--seeds pend: 2-1 is not allowed; A must be at most B"),
        (["--seeds", "pend=1-5"], "--seeds pend: 1-5 is not allowed: not every seed from 1 to 5 is one of the study's"),
        (["--seeds", "pend=0-" + "9" * 40], "is not allowed; give ENV=N"),  # a huge number: refused, not counted to
        (["--seeds", "pend=1", "--seeds", "pend=2"], "--seeds pend: is given twice"),
        (["--seeds", "nope=1"], "--seeds 'nope': is not an environment of this study: pend, acro"),
        (["--seeds", "=1"], "--seeds: is not an environment"),
        (["--only", "nope"], "--only: 'nope' is not an environment"),
        (["--workers", "0"], "--workers: 0 is not allowed"),
        (["--carry", "/no/such/report.json"], "--carry: '/no/such/report.json' is not a study report"),
        (["--carry", str(ROOT / "README.md")], "is not a study report (the JSON that `engine study` writes)"),
        (["--carry", sys.executable], f"--carry: {sys.executable!r} is not a study report"),  # a binary file
    ],
)
def test_bad_study_options_are_refused_before_a_store_exists(args, words, tmp_path, capsys):
    assert main(["study", str(write_study(tmp_path)), "--store", str(tmp_path / "never"), *args]) == 2
    assert words in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_the_thesis_study_ships_the_thesis_table_and_expands_to_valid_specs():
    study = studies.StudySpec.from_file(ROOT / "studies" / "thesis.yaml")
    # Table 6.7 of the thesis, as the issue quotes it: T and t per environment.
    table = {
        "pendulum": (-200, 793_949),
        "lunar_lander": (150, 353_894),
        "lunar_lander_continuous": (150, 309_658),
        "bipedal_walker": (0, 346_214),
        "acrobot_continuous": (-50, 17_203),
        "breakout": (200, 645_120),
    }
    planned = studies.expand(study, {})
    assert len(planned) == 6 * len(study.policies) and len(study.seeds) == 10
    for p in planned:
        target, t = table[p.environment]
        assert p.spec.resolved_target_reward() == target and p.spec.curriculum.total_timesteps == t
        assert all(len(values) == 3 for values in p.spec.parameters.values())


def test_a_report_with_an_environment_not_run_says_so(tmp_path):
    study = studies.StudySpec.parse(TINY_STUDY)
    with Store(tmp_path / "s") as s:
        rep = study_report.report(study, s, studies.expand(study, {}))
    assert [e["status"] for e in rep["environments"]] == ["not run", "not run"]
    md = study_markdown.to_markdown(rep)
    assert md.count("Not run yet.") == 2 and "**0 of 2** environments" in md


def test_study_input_errors_name_the_study_field():
    with pytest.raises(SpecError, match=r"environments\.acro\.hyperparameters"):
        studies.StudySpec.parse(
            {
                **TINY_STUDY,
                "environments": {
                    "acro": {**TINY_STUDY["environments"]["acro"], "spec": {"hyperparameters": {"n_stepz": 3}}}
                },
            }
        )


def open_study_page(monkeypatch, store: Path, reports: Path, **query):
    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("CURRIGRAPH_STORE", str(store))
    monkeypatch.setenv("CURRIGRAPH_STUDY_REPORTS", str(reports))
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=120)
    at.run()
    at.query_params = {k: str(v) for k, v in query.items()}
    at.switch_page("pages/study.py")
    at.run()
    assert not at.exception, [e.value for e in at.exception]
    return at


@ON_FINISHED_STUDY
def test_the_study_page_shows_the_report_its_forest_and_links_to_compare(monkeypatch, finished_study, tmp_path):
    folder, store = finished_study
    reports = tmp_path / "reports"
    reports.mkdir()
    (reports / "study.json").write_text((folder / "report.json").read_text())
    (reports / "a-tuning.json").write_text((folder / "report.json").read_text())
    (reports / "other.json").write_text('{"not": "a report"}')  # skipped, as is a binary file
    (reports / "binary.json").write_bytes(b"\x00\xff" * 100)
    at = open_study_page(monkeypatch, store, reports)
    options = [str(reports / "study.json"), str(reports / "a-tuning.json")]
    assert at.selectbox(key="study_report").options == options, "study.json first, then by name"
    text = "\n".join(m.value for m in at.markdown)
    # the report's sections are tabs, the first open; each draws only when open, so one visit draws one
    sections = [t.label for t in at.tabs]
    assert sections[:2] == ["Table 6.7 side by side", "Every policy vs vanilla (same t)"] and "The bar" in sections
    first = "\n".join(h.proto.body for h in at.get("html"))
    assert ">best policy</th>" in first and ">seeds won</th>" not in first, "Table 6.7's table, not the policies'"
    at = open_study_page(monkeypatch, store, reports, study_section="Every policy vs vanilla (same t)")
    # the report itself comes as HTML: its tables' rows read back as Markdown rows, cell by cell
    body = "\n".join(h.proto.body for h in at.get("html"))
    assert ">seeds won</th>" in body and ">best policy</th>" not in body and "<script" not in body
    for row in re.findall(r"<tr>(.*?)</tr>", body, re.DOTALL):
        cells = [html.unescape(c) for c in re.findall(r"<t[dh][^>]*>(.*?)</t[dh]>", row, re.DOTALL)]
        text += "\n| " + " | ".join(cells) + " |"
    with Store(store) as s:
        ids = {e["name"]: e["id"] for e in s.experiments()}
        runs = s.runs(ids["Tiny study · pend · warm"])
    gain = np.mean([runs[(k, "curriculum")]["eval_reward"] - runs[(k, "vanilla")]["eval_reward"] for k in (0, 1, 2)])
    assert f"| pend | warm | {gain:+.1f} [" in text  # the figure, recomputed here from the stored runs
    link = "compare?experiments=" + ",".join(str(ids[f"Tiny study · pend · {p}"]) for p in ("fixed", "warm"))
    assert link in text
    forest = figure(at, "study_forest")
    panels = traces(forest, "scatter")
    assert [len(p["y"]) for p in panels] == [4, 4], "I and P(C > V), one row per environment and policy"
    rep = json.loads((folder / "report.json").read_text())
    done = [
        f"{env['name']} · {p['policy']}"
        for env in rep["environments"]
        for p in env["policies"]
        if p["status"] == "done"
    ]
    assert panels[0]["y"] == panels[1]["y"] == done
    assert at.radio(key="study_against").options == [
        "vs vanilla (same t)",
        "vs vanilla (t + design cost)",
        "vs domain randomization (same t)",
    ]
    at.radio(key="study_against").set_value("vs_domain_randomization").run()
    with Store(store) as s:
        runs = s.runs(ids["Tiny study · pend · fixed"])
    cur = [runs[(k, "curriculum")]["eval_reward"] for k in (0, 1, 2)]
    dr = [runs[(k, "domain_randomization")]["eval_reward"] for k in (0, 1, 2)]
    # P(C > D) by counting every pair of runs, ties half, from the stored rewards
    counted = np.mean([(c > d) + 0.5 * (c == d) for c in cur for d in dr])
    panels = traces(figure(at, "study_forest"), "scatter")
    assert [len(p["y"]) for p in panels] == [4, 4]
    assert panels[1]["x"][panels[1]["y"].index("pend · fixed")] == pytest.approx(counted)
    at.radio(key="study_against").set_value("vs_vanilla_design_cost").run()
    assert (
        at.query_params["against"] == ["vs_vanilla_design_cost"]
        or at.query_params["against"] == "vs_vanilla_design_cost"
    )


def test_the_study_text_is_html_with_its_tables_aligned_and_raw_html_escaped():
    from dashboard.study_view import report_html

    out = report_html("## Table\n\n| policy | gain |\n|---|---:|\n| <script>x()</script> | +1.5 |\n\n*not run*\n")
    assert "<h2>Table</h2>" in out and "<em>not run</em>" in out
    assert "<script>" not in out and "&lt;script&gt;x()&lt;/script&gt;" in out
    assert re.search(r'<td style="text-align:\s*right">\+1\.5</td>', out)


def test_the_study_page_without_a_report_says_how_to_make_one(monkeypatch, tmp_path):
    (tmp_path / "none").mkdir()
    at = open_study_page(monkeypatch, tmp_path / "store", tmp_path / "none")
    assert "No study report yet" in at.info[0].value


def brute_sign_flip(d: list[float]) -> float:
    """The two-sided sign-flip p-value over every one of the 2^n sign assignments, by loop."""
    hits = sum(
        abs(sum(sg * x for sg, x in zip(signs, d, strict=True))) >= abs(sum(d)) - 1e-9
        for signs in itertools.product((1, -1), repeat=len(d))
    )
    return hits / 2 ** len(d)


def step_down(ps: list[float]) -> list[float]:
    """Holm by its definition: the i-th smallest p times (m − i + 1), made monotone, capped at 1."""
    m, ranked = len(ps), sorted(range(len(ps)), key=ps.__getitem__)
    out, best = [0.0] * m, 0.0
    for i, j in enumerate(ranked):
        best = max(best, (m - i) * ps[j])
        out[j] = min(1.0, best)
    return out


def test_the_committed_study_report_is_rebuilt_from_its_seeds_with_todays_rules():
    # the run under docs/study-protocol.md and one of its parts, the first pass at the thesis's budgets, and the
    # first run at 5 % of them
    for name in ("study", "study-first-pass", "study-scale-0.05", "study-protocol-run"):
        rep = study_report.read_report(ROOT / "docs" / f"{name}.json")
        assert rep is not None and rep["study"] == "Thesis Table 6.7"
        assert study_markdown.to_markdown(rep) == (ROOT / "docs" / f"{name}.md").read_text(), f"docs/{name}.md"
    md = (ROOT / "docs" / "study-scale-0.05.md").read_text()
    rep = study_report.read_report(ROOT / "docs" / "study-scale-0.05.json")
    tuning = study_report.read_report(ROOT / "docs" / "study-tuning.json")
    assert study_markdown.to_markdown(tuning) == (ROOT / "docs" / "study-tuning.md").read_text()
    assert "the goal is" not in (ROOT / "docs" / "study-tuning.md").read_text(), "the thesis's goals, not its"
    acro = next(e for e in rep["environments"] if e["name"] == "acrobot_continuous")
    family, ps = [], []
    for p in acro["policies"]:
        rows = p["per_seed"]
        assert [r["seed"] for r in rows] == acro["seeds"], "every seed listed, none dropped"
        if any(
            q["per_seed"] and [r["curriculum"] for r in q["per_seed"]] == [r["curriculum"] for r in rows]
            for q in family
        ):
            continue  # threshold with R = T: the same runs as fixed
        family.append(p)
        ps.append(brute_sign_flip([r["curriculum"] - r["vanilla"] for r in rows]))
    assert [p["policy"] for p in family] == [
        "fixed",
        "grid-matched",
        "grid-matched+warm",
        "fixed+mix",
        "grid-matched+warm+mix",
    ]
    assert "| acrobot_continuous | threshold | *the same runs as fixed" in md
    warm = family.index(next(p for p in family if p["policy"] == "grid-matched+warm"))
    assert ps[warm] == pytest.approx(0.027, abs=0.001), "the audit's exact p for acrobot grid-matched+warm"
    adjusted = step_down(ps)
    gain = np.mean([r["curriculum"] - r["vanilla"] for r in family[warm]["per_seed"]])
    assert f"| acrobot_continuous | grid-matched+warm | {gain:+.1f} [" in md
    assert f"| {ps[warm]:.3f} | {adjusted[warm]:.3f} |" in md
    assert adjusted[warm] > 0.05, "five policies tried: the best one's p does not survive the correction"
    assert "**0 of 6** environments (none)" in md


def per_seed_rows(gains: list[float], gains_dc: list[float], gains_dr: list[float] | None = None) -> list[dict]:
    return [
        {
            "seed": i,
            "curriculum": 100.0 + g,
            "vanilla": 100.0,
            "vanilla_design_cost": 100.0 + g - h,
            "timesteps": 1000,
            "design_cost": 500,
            **({"domain_randomization": 100.0 + g - gains_dr[i]} if gains_dr else {}),
        }
        for i, (g, h) in enumerate(zip(gains, gains_dc, strict=True))
    ]


def synthetic_report(policies: dict[str, list[dict]]) -> dict:
    env = {
        "name": "synth",
        "environment": "pendulum",
        "parameters": {"g": [10.0, 12.0]},
        "note": "",
        "scale": 1.0,
        "thesis_t": 1000,
        "t": 1000,
        "k": 250,
        "grid_timesteps": 125,
        "seeds": list(range(10)),
        "target_reward": 1000.0,
        "thesis": None,
        "status": "done",
        "policies": [{"policy": n, "status": "done", "per_seed": rows} for n, rows in policies.items()],
    }
    machine = {"cpus": 2, "platform": "x", "processor": "x", "python": "3"}
    return {
        "study": "synthetic",
        "note": "",
        "machine": machine,
        "written": "now",
        "command": "c",
        "environments": [env],
    }


def test_the_bar_counts_a_win_only_after_holm_and_the_same_policy_at_t_plus_design_cost():
    up = [5.0 + i for i in range(10)]  # every seed gains: exact p = 2 / 1024
    mixed = [5.0, -4.0, 6.0, -3.0, 2.0, -6.0, 1.0, 4.0, -2.0, 3.0]  # no clear gain
    # A wins at equal t only; B wins at t + design cost only; neither wins both
    rep = synthetic_report({"A": per_seed_rows(up, [-x for x in up]), "B": per_seed_rows(mixed, [20.0] * 10)})
    md = study_markdown.to_markdown(rep)
    assert "**1 of 1** environments (synth)" in md
    assert "The same policy also beats vanilla at t + design cost: **0 of 1**" in md
    # A copy of A is not a second policy, so it does not double A's correction
    up_rows = per_seed_rows(up, up)
    rep = synthetic_report({"A": up_rows, "A2": per_seed_rows(up, up)})
    figures = study_report.policy_figures(rep["environments"][0])
    assert figures[1]["duplicate_of"] == "A" and figures[0]["p_adjusted"]["vs_vanilla"] == pytest.approx(2 / 1024)
    # Level with A on every seed's score and t is not the same runs where the design cost charged otherwise: a
    # warm start scoring what A scores (two policies at a floor, say) is a second policy, and A's p doubles
    warm = [{**row, "design_cost_parts": {"own_grid": 400, "evaluations": 100, "warm_start": 125}} for row in up_rows]
    plain = [{**row, "design_cost_parts": {"own_grid": 400, "evaluations": 100, "warm_start": 0}} for row in up_rows]
    figures = study_report.policy_figures(synthetic_report({"A": plain, "W": warm})["environments"][0])
    assert [q["duplicate_of"] for q in figures] == [None, None]
    assert figures[0]["p_adjusted"]["vs_vanilla"] == pytest.approx(2 * 2 / 1024)
    # Six policies that each win with p = 0.041 by themselves: Holm multiplies the smallest by 6, above 0.05
    eight = [5.0, 6.0, 7.0, 8.0, 9.0, 10.0, 11.0, -6.0, -7.0, 12.0]
    single = brute_sign_flip(eight)
    assert single < 0.05 < 6 * single
    rep = synthetic_report({f"P{i}": per_seed_rows([x + 1e-3 * i for x in eight], eight) for i in range(6)})
    assert "**0 of 1** environments (none)" in study_markdown.to_markdown(rep)
    # the best policy is the largest mean gain at equal t, shown with its adjusted p
    rep = synthetic_report({"small": per_seed_rows([x / 10 for x in up], up), "big": per_seed_rows(up, up)})
    row = next(line for line in study_markdown.to_markdown(rep).splitlines() if line.startswith("| synth | 1 |"))
    assert "| big |" in row and f"| {step_down([2 / 1024, 2 / 1024])[1]:.3f} |" in row


def test_domain_randomization_gets_its_own_table_its_own_holm_family_and_its_own_line_in_the_bar():
    up = [5.0 + i for i in range(10)]  # every seed gains: exact p = 2 / 1024
    mixed = [5.0, -4.0, 6.0, -3.0, 2.0, -6.0, 1.0, 4.0, -2.0, 3.0]
    # A beats vanilla and loses to D on no seed; B beats D on every seed and is level with vanilla
    rep = synthetic_report({"A": per_seed_rows(up, up, mixed), "B": per_seed_rows(mixed, mixed, up)})
    md = study_markdown.to_markdown(rep)
    assert "## Every policy vs domain randomization (same t)" in md
    assert "Some policy beats domain randomization at equal t (Holm-adjusted, gain above 0): **1 of 1** (synth)" in md
    figures = {q["policy"]: q for q in study_report.policy_figures(rep["environments"][0])}
    # two policies in D's family: Holm's step-down over its own two p-values, not over vanilla's
    p_a, p_b = brute_sign_flip(mixed), brute_sign_flip(up)
    assert figures["B"]["p_adjusted"]["vs_domain_randomization"] == pytest.approx(step_down([p_a, p_b])[1])
    assert figures["B"]["wins"]["vs_domain_randomization"] and not figures["A"]["wins"]["vs_domain_randomization"]
    table = md.split("## Every policy vs domain randomization (same t)")[1].split("##")[0]
    assert f"| synth | B | {np.mean(up):+.1f} [" in table and "10 of 10" in table
    # a study run before the baseline existed: no D table, no D line, and the page offers only vanilla
    old = synthetic_report({"A": per_seed_rows(up, up)})
    md = study_markdown.to_markdown(old)
    assert "domain randomization" not in md
    from dashboard.study_view import report_comparisons

    assert report_comparisons(old) == ["vs_vanilla", "vs_vanilla_design_cost"]
    assert report_comparisons(rep) == ["vs_vanilla", "vs_vanilla_design_cost", "vs_domain_randomization"]


def simulated_target_share(spec, rollout: int) -> float:
    """The share of a run the target phase gets when both earlier phases run their full k (phase_over)."""
    from engine.method.phases import phase_over

    c = spec.curriculum
    initial = math.ceil(spec.grid.timesteps / rollout) * rollout if c.warm_start else 0
    steps, start = 0, 0
    for phase in range(3):
        start, used = steps, 0
        while True:
            steps, used = steps + rollout, used + rollout
            last = phase == 2
            kwargs = {"phase_timesteps": c.phase_timesteps, "threshold": None, "window": 10, "min_episodes": 10}
            if phase_over(
                used=used, run_steps=initial + steps, last=last, returns=[], total_timesteps=c.total_timesteps, **kwargs
            ):
                break
    return (steps - start) / (initial + steps)


def test_the_thesis_study_file_says_what_its_budgets_give():
    study = studies.StudySpec.from_file(ROOT / "studies" / "thesis.yaml")
    text = (ROOT / "studies" / "thesis.yaml").read_text()
    claimed = {"fixed": 0.50, "grid-matched+warm": 0.37}
    claimed_acrobot = {"fixed": 0.33, "grid-matched+warm": 0.11}
    for p in studies.expand(study, {}):
        if p.policy not in claimed:
            continue
        spec = p.spec
        rollout = spec.resolved_hyperparameters().get("n_steps", 2048) * spec.resolved_n_envs()
        share = simulated_target_share(spec, rollout)
        want = (claimed_acrobot if p.environment == "acrobot_continuous" else claimed)[p.policy]
        assert share == pytest.approx(want, abs=0.005), (p.environment, p.policy)
        grid = 9 * math.ceil(spec.grid.timesteps / rollout) * rollout / spec.curriculum.total_timesteps
        if p.environment == "acrobot_continuous":
            assert grid == pytest.approx(2.14, abs=0.005)
        else:
            assert 1.13 <= round(grid, 2) <= 1.15
        assert spec.ordering == "per-seed" and spec.target == {n: vs[-1] for n, vs in spec.parameters.items()}
    for words in ("50 %", "37 %", "33 % (11 % with a warm start)", "1.13-1.15 t", "2.14 t", "ordering: per-seed"):
        assert words in text
    assert "at least half" not in text and "9/8 t" not in text and "as the thesis's did" not in text


def test_the_studys_pendulum_target_is_within_reach_of_a_swing_up_controller():
    """docs/study-protocol.md's reachable test, on the study file's pendulum target: the energy bound (hand-derived in
    benchmarks.pendulum_reach) is at least 0 there, and a textbook swing-up on the product's env reaches T from more
    than half of its starts; at the first candidate's target (g 18, m 1.8) it could not."""
    from benchmarks.pendulum_reach import bound, measure

    study = yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text())["environments"]["pendulum"]
    target = study["spec"]["target"]
    assert target == {n: vs[-1] for n, vs in study["parameters"].items()}, "the target is the hardest values"
    assert bound(10.0, 1.0) == pytest.approx(32 - 30 + 6 * math.pi) and bound(target["g"], target["m"]) >= 0
    assert bound(18.0, 1.8) < 0
    chosen, old = (measure({"g": [g], "m": [m]}, -200.0)[0] for g, m in ((target["g"], target["m"]), (18.0, 1.8)))
    assert chosen["above_target"] > 0.5, "the swing-up reaches T from most starts at the study's target"
    assert old["above_target"] <= 0.1, "only starts already near upright reach T at the first candidate's"


def test_every_environment_the_study_trains_batched_is_covered_by_the_trainer_equivalence_table():
    """docs/study-protocol.md: a family trains batched only where docs/trainer-equivalence-protocol.md's TOST pass,
    on the study's own values and settings, holds for every run kind and outcome; else SB3. The committed record
    of that pass (benchmarks/results/trainer_equivalence.json) is the independent source."""
    from benchmarks.trainer_equivalence import spec_of
    from tests.test_envs import tost_pass_holds

    envs = yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text())["environments"]
    batched = [name for name, e in envs.items() if e.get("spec", {}).get("trainer") == "batched"]
    assert "pendulum" in batched, "pendulum's pass holds 8 of 8, so the study trains it batched"
    for name in batched:
        entry = envs[name]
        assert tost_pass_holds(entry["environment"]), f"{name}: its TOST pass is incomplete, underpowered or fails"
        tested = spec_of(entry["environment"])
        assert {n: [float(v) for v in vs] for n, vs in entry["parameters"].items()} == tested.parameters
        assert tested.hyperparameters == entry["spec"].get("hyperparameters", {})
        assert tested.resolved_n_envs() == entry["spec"].get("n_envs", tested.family.n_envs)


def what_it_says(name: str) -> dict:
    """Recomputed by hand from a committed report's seeds, with the study file's exploratory marks: each
    environment's best primary policy (largest mean gain over vanilla at equal t), its gain with its Holm-adjusted p
    over the environment's primary policies, how far its mean reward stays below T, and the bar. The lines each
    of those gives are checked in the report's "What it says"; what it found is returned for the caller's counts."""
    rep = study_report.read_report(ROOT / "docs" / f"{name}.json")
    policies = yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text())["policies"]
    marked = {n for n, p in policies.items() if p.get("exploratory")}
    protocol = (ROOT / "docs" / "study-protocol.md").read_text()
    assert marked == {"fixed+mix", "grid-matched+warm+mix"}
    assert "**Exploratory:** `fixed+mix` and `grid-matched+warm+mix`" in protocol, "the marks are the protocol's"
    md = study_markdown.to_markdown(rep)
    section = md.split("## What it says")[1].split("## Per environment")[0]
    assert section.index("The primary family, fixed in `docs/study-protocol.md` before the runs, leads") < (
        section.index("- **")
    )
    with_results, reaching, bar, every = 0, [], [], []
    for env in rep["environments"]:
        done = [p for p in env["policies"] if p["status"] == "done"]
        if not done:
            assert f"**{env['name']}**" not in section
            continue
        with_results += 1
        primary = []  # the primary family, a policy whose runs are an earlier one's left out
        for p in done:
            same = any(
                [r["curriculum"] for r in q["per_seed"]] == [r["curriculum"] for r in p["per_seed"]] for q in primary
            )
            if p["policy"] not in marked and not same:
                primary.append(p)
        gains = {p["policy"]: [r["curriculum"] - r["vanilla"] for r in p["per_seed"]] for p in primary}
        ps = [brute_sign_flip(gains[p["policy"]]) for p in primary]
        adjusted = dict(zip(gains, step_down(ps), strict=True))
        every += [(env["name"], n, pv, np.mean(gains[n])) for n, pv in zip(gains, ps, strict=True)]
        best = max(gains, key=lambda n: np.mean(gains[n]))  # the first of equals
        rows = next(p for p in done if p["policy"] == best)["per_seed"]
        mean_c, target = sum(r["curriculum"] for r in rows) / len(rows), env["target_reward"]
        line = next(x for x in section.splitlines() if x.startswith(f"- **{env['name']}**"))
        assert f"The best primary policy, {best}, gains {np.mean(gains[best]):+.1f} [" in line, (env["name"], best)
        assert f"(p (Holm) {adjusted[best]:.3f}, p (study) " in line
        assert "Exploratory, outside the bar: fixed+mix gains" in line and "grid-matched+warm+mix gains" in line
        if mean_c >= target:
            assert f"its mean reward {mean_c:.1f} reaches T = {target:g}" in line
        else:
            assert f"its mean reward {mean_c:.1f} stays {target - mean_c:.1f} short of T = {target:g}" in line
        if any(np.mean([r["curriculum"] for r in p["per_seed"]]) >= target for p in primary):
            reaching.append(env["name"])
            assert f"{env['name']}, {best} (p (Holm) {adjusted[best]:.3f}, p (study) " in section
        if any(adjusted[n] < 0.05 and np.mean(gains[n]) > 0 for n in gains):
            bar.append(env["name"])
    study_wide = step_down([pv for *_, pv, _ in every])
    won = sorted({e for (e, _, _, g), a in zip(every, study_wide, strict=True) if a < 0.05 and g > 0})
    envs = len(rep["environments"])
    assert f"Study-wide (Holm over the {len(every)} tests of primary policies): {len(won)} of {envs}" in md
    assert f"**{len(bar)} of {envs}** environments ({', '.join(sorted(bar)) or 'none'})" in md
    assert "- Not counted: the exploratory policies (fixed+mix, grid-matched+warm+mix)" in md
    return {"md": md, "section": section, "with_results": with_results, "reaching": reaching, "bar": bar}


def test_what_it_says_leads_with_the_primary_family_and_gives_each_best_of_several_figure_its_correction():
    """The first pass (five environments, three of them at a quarter of t), by ``what_it_says``."""
    found = what_it_says("study-first-pass")
    md, section = found["md"], found["section"]
    assert found["with_results"] == 5 and found["reaching"] == ["bipedal_walker"]  # at a quarter of t, D reaches T
    assert "Some primary policy's mean reward reaches T in 1 of the 5 environments with results: bipedal_walker" in md
    assert "vanilla at t + design cost and domain randomization reach T there too" in section
    # the bar counts the primary family alone: 1 of 6 (pendulum), as the issue counted with the four planned
    assert found["bar"] == ["pendulum"] and "**1 of 6** environments (pendulum)" in md


def test_the_protocols_report_says_what_its_seeds_say_and_counts_only_the_primary_family_in_its_bar():
    """docs/study.md, the study under docs/study-protocol.md (pendulum and lunar_lander at scale 1, 10 seeds each;
    the other four excluded by its value rule), by ``what_it_says``: no primary policy's mean reward reaches T, and
    no environment passes the bar at equal t."""
    found = what_it_says("study")
    assert found["with_results"] == 2 and found["reaching"] == [] and found["bar"] == []
    assert "Some primary policy's mean reward reaches T in 0 of the 2 environments with results." in found["md"]


def test_exploratory_policies_are_marked_corrected_over_every_policy_tried_and_kept_out_of_the_bar():
    up = [5.0 + i for i in range(10)]  # every seed gains: exact p = 2 / 1024
    mixed = [5.0, -4.0, 6.0, -3.0, 2.0, -6.0, 1.0, 4.0, -2.0, 3.0]  # no clear gain
    rep = synthetic_report({"A": per_seed_rows(mixed, mixed), "X": per_seed_rows(up, up)})
    other = synthetic_report({"B": per_seed_rows(up, up)})["environments"][0]
    rep["environments"].append({**other, "name": "synth2"})
    unmarked = study_markdown.to_markdown(rep)
    assert "**2 of 2** environments (synth, synth2)" in unmarked, "X wins synth while it is a primary policy"
    rep["environments"][0]["policies"][1]["exploratory"] = True
    md = study_markdown.to_markdown(rep)
    assert "**1 of 2** environments (synth2)" in md and "- Not counted: the exploratory policies (X)" in md
    p_a, p_x, p_b = brute_sign_flip(mixed), brute_sign_flip(up), brute_sign_flip(up)
    figures = study_report.study_figures(rep["environments"])
    a, x = figures["synth"]
    (b,) = figures["synth2"]
    # A is the primary family of synth alone; X is corrected over both policies tried there, and wins there
    assert a["p_adjusted"]["vs_vanilla"] == pytest.approx(p_a)
    assert x["p_adjusted"]["vs_vanilla"] == pytest.approx(step_down([p_a, p_x])[1]) and x["wins"]["vs_vanilla"]
    # study-wide: the primary policies over both environments; X over every policy of the study
    assert [a["p_study"]["vs_vanilla"], b["p_study"]["vs_vanilla"]] == pytest.approx(step_down([p_a, p_b]))
    assert x["p_study"]["vs_vanilla"] == pytest.approx(step_down([p_a, p_x, p_b])[1])
    table = md.split("## Every policy vs vanilla (same t)")[1].split("##")[0]
    cells = f"| {p_x:.3f} | {step_down([p_a, p_x])[1]:.3f} | {step_down([p_a, p_x, p_b])[1]:.3f} |"
    assert f"| synth | X *(exploratory)* | {np.mean(up):+.1f} [" in table and table.count(cells) == 1
    row = next(line for line in md.splitlines() if line.startswith("| synth | 1 |"))
    assert "| A |" in row and "| X |" not in row, "the best primary policy, though X gains more"
    said = md.split("## What it says")[1]
    assert "the exploratory policies (X) were added after it had run on the same seeds" in said
    assert f"Exploratory, outside the bar: X gains {np.mean(up):+.1f} [" in said
    assert f"(p (Holm over the 2 policies tried) {step_down([p_a, p_x])[1]:.3f}, p (study) " in said


def test_a_row_whose_vanilla_seeds_sit_at_the_floor_prints_no_95_label_its_seeds_cannot_keep():
    """The study's acrobot_continuous fixed policy, 9 of 10 vanilla seeds at −500: its gain's t-interval is named by
    the coverage the benchmark measured at a floor, and the median gain, hand-sorted, gets its sign-test interval."""
    from engine.method.floors import FLOOR_COVERAGE

    vanilla = [-500.0] * 9 + [-374.3]
    cur = [-374.0, -296.6, -500.0, -303.3, -382.2, -493.6, -491.7, -456.2, -454.2, -500.0]
    rows = [
        {"seed": i, "curriculum": c, "vanilla": v, "vanilla_design_cost": v, "timesteps": 1000, "design_cost": 500}
        for i, (c, v) in enumerate(zip(cur, vanilla, strict=True))
    ]
    rep = synthetic_report({"fixed": rows})
    env = rep["environments"][0]
    env.update(name="acro", environment="acrobot_continuous", target_reward=-50.0)
    assert "At a floor:" not in study_markdown.to_markdown(rep), "a row written before rows held the floor"
    env["reward_floor"] = -500.0
    md = study_markdown.to_markdown(rep)
    assert study_markdown.FLOOR_KEY in md
    # C − V by seed: 126.0, 203.4, 0.0, 196.7, 117.8, 6.4, 8.3, 43.8, 45.8, −125.7 (mean 62.25, median 44.8;
    # the 2nd smallest and 2nd largest, 0.0 and 196.7, bound the median at 1 − 2 · 11 / 1024 = 97.9 %)
    covering = f"(CI covering {100 * FLOOR_COVERAGE['gain']:.0f} % at a floor)"
    cell = f"+62.2 [−9.7, +134.2] {covering}; median +44.8 [+0.0, +196.7] (sign test)".replace("−", "-")
    table = md.split("## Every policy vs vanilla (same t)")[1].split("##")[0]
    assert f"| acro | fixed | {cell} |" in table
    assert "at a floor)" in table.split("| acro | fixed |")[1].split("|")[1], "I's Fieller interval too"


# --- the protocol file: its commit, from git, and whether it precedes each row's results --------------------------

needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="needs git")


def commit_protocol(repo: Path, text: str, date: str, name: str = "docs/protocol.md") -> str:
    """Commit ``text`` as ``repo``'s protocol file (a real git repository, made on first use), its committer date
    ``date``; the commit's hash, as git itself gives it."""
    (repo / name).parent.mkdir(parents=True, exist_ok=True)
    (repo / name).write_text(text)
    env = {**os.environ, "GIT_COMMITTER_DATE": date, "GIT_AUTHOR_DATE": date}
    git = ["git", "-C", str(repo), "-c", "user.name=Test", "-c", "user.email=test@example.org"]
    if not (repo / ".git").exists():
        subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", name], check=True, env=env)
    subprocess.run([*git, "-c", "commit.gpgsign=false", "commit", "-q", "-m", "protocol"], check=True, env=env)
    return subprocess.run([*git, "rev-parse", "HEAD"], check=True, capture_output=True, text=True).stdout.strip()


PROTOCOL_FILES = {
    "absolute": ("/etc/hostname", "protocol_file: '/etc/hostname' is not allowed (an absolute path)"),
    "climbs out": ("../outside.md", "protocol_file: '../outside.md' is not allowed (it climbs out with '..')"),
    "climbs out inside": ("docs/../../outside.md", "is not allowed (it climbs out with '..')"),
    "missing": ("docs/nope.md", "protocol_file: 'docs/nope.md' is not allowed (no such file)"),
    "a folder": ("docs", "protocol_file: 'docs' is not allowed (a folder, not a file)"),
    "a link out": ("docs/link.md", "is not allowed (it leads out of the repository through a link)"),
    "not a string": (5, "protocol_file: Input should be a valid string (got 5)"),
    "empty": ("", "protocol_file: String should have at least 1 character"),
}


@needs_git
@pytest.mark.parametrize("case", list(PROTOCOL_FILES))
def test_a_protocol_file_not_in_the_repository_is_refused_by_field_before_a_store_exists(case, tmp_path, capsys):
    repo = tmp_path / "repo"
    commit_protocol(repo, "# protocol\n", "2000-01-01T00:00:00Z")
    (tmp_path / "outside.md").write_text("not the repository's")
    (repo / "docs" / "link.md").symlink_to(tmp_path / "outside.md")
    (repo / "studies").mkdir()
    value, words = PROTOCOL_FILES[case]
    path = write_study(repo / "studies", {**TINY_STUDY, "protocol_file": value})
    assert main(["study", str(path), "--store", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert words in err
    if isinstance(value, str) and value:
        assert f"it must be a relative path inside the repository ({repo.resolve()}) to an existing file" in err
    assert not (tmp_path / "never").exists()
    # the same file naming the protocol as written is read, from any folder: the path is the repository's
    ok = write_study(repo / "studies", {**TINY_STUDY, "protocol_file": "docs/protocol.md"})
    assert studies.StudySpec.from_file(ok).protocol_file == "docs/protocol.md"


def dated_report(repo: Path, first_results: dict[str, str | None]) -> dict:
    """A synthetic report of rows named as ``first_results``'s keys, each with that first result (None: none
    recorded), whose study names ``repo``'s protocol file."""
    rep = synthetic_report({"fixed": per_seed_rows([1.0] * 10, [1.0] * 10)})
    row = rep["environments"][0]
    rep["environments"] = [{**row, "name": n, "first_result": t} for n, t in first_results.items()]
    rep["protocol_file"] = study_protocol.protocol_record("docs/protocol.md", repo)
    study_protocol.date_results(rep)
    return rep


@needs_git
def test_the_report_names_the_protocols_commit_and_whether_it_precedes_each_rows_results(tmp_path):
    repo = tmp_path / "repo"
    first = commit_protocol(repo, "# protocol\n", "2026-06-01T12:00:00+02:00")
    rep = dated_report(repo, {"early": "2026-06-01 09:59:59 UTC", "late": "2026-06-01 10:00:01 UTC"})
    protocol = rep["protocol_file"]
    assert {k: protocol[k] for k in ("path", "commit", "committed", "changed_since_commit", "problem")} == {
        "path": "docs/protocol.md",
        "commit": first,
        "committed": "2026-06-01T12:00:00+02:00",  # git's committer date: 10:00:00 UTC
        "changed_since_commit": False,
        "problem": None,
    }
    assert [(r["name"], r["precedes"]) for r in protocol["results"]] == [("early", False), ("late", True)]
    md = study_markdown.to_markdown(rep)
    head = f"Protocol: `docs/protocol.md` at commit {first[:12]} (committed 2026-06-01 10:00:00 UTC)"
    assert (
        f"{head}, before the results of late (first stored run or grid training 2026-06-01 10:00:01 UTC);"
        " after the results of early (first stored run or grid training 2026-06-01 09:59:59 UTC) were run before"
        " it was committed, so it does not precede them." in md
    )
    assert md.index(head) < md.index("## Table 6.7 side by side")
    later = dated_report(repo, {"late": "2026-06-01 10:00:01 UTC"})
    assert (
        f"{head}, before every result below (late: first stored run or grid training 2026-06-01 10:00:01 UTC)."
        in study_markdown.to_markdown(later)
    )

    # A later change to the protocol is its commit now: the results came before it. An edit not committed is said.
    second = commit_protocol(repo, "# protocol, amended\n", "2026-07-01T00:00:00Z")
    rep = dated_report(repo, {"late": "2026-06-01 10:00:01 UTC"})
    assert rep["protocol_file"]["commit"] == second != first
    assert [r["precedes"] for r in rep["protocol_file"]["results"]] == [False]
    (repo / "docs" / "protocol.md").write_text("# protocol, edited since\n")
    rep = dated_report(repo, {"late": "2026-06-01 10:00:01 UTC"})
    assert rep["protocol_file"]["commit"] == second and rep["protocol_file"]["changed_since_commit"] is True
    md = study_markdown.to_markdown(rep)
    assert f"at commit {second[:12]} (committed 2026-07-01 00:00:00 UTC), with changes in the working tree since" in md
    assert "after every result below: late (first stored run or grid training 2026-06-01 10:00:01 UTC)" in md

    # A carried row whose report recorded no run times is bounded by that report's date, which came after them:
    # written before the protocol's commit, its results came before it; written after, the report cannot tell.
    rep = dated_report(repo, {"old": None, "new": None, "timed": "2026-08-01 00:00:00 UTC"})
    for row, written in zip(rep["environments"], ("2026-06-30 23:59 UTC", "2026-07-01 00:00 UTC", "x"), strict=True):
        row["carried"] = {"from": "old.json", "written": written}
    study_protocol.date_results(rep)
    results = rep["protocol_file"]["results"]
    assert [r["precedes"] for r in results] == [False, None, True]  # 00:00 UTC is any second of that minute
    assert [r["carried_from_report_written"] for r in results] == ["2026-06-30 23:59 UTC", "2026-07-01 00:00 UTC", "x"]
    md = study_markdown.to_markdown(rep)
    assert "after the results of old (carried from a report written 2026-06-30 23:59 UTC) were run" in md
    assert "for new (carried from a report written 2026-07-01 00:00 UTC) it cannot be shown" in md
    # the same line from the JSON it is written to, and nothing where a study names no protocol file
    assert study_markdown.to_markdown(json.loads(json.dumps(rep))) == md
    rep.pop("protocol_file")
    assert "Protocol:" not in study_markdown.to_markdown(rep)


@needs_git
def test_without_git_a_repository_or_a_commit_the_report_says_it_cannot_show_the_protocol_precedes(
    tmp_path, monkeypatch
):
    plain = tmp_path / "plain"
    (plain / "docs").mkdir(parents=True)
    (plain / "docs" / "protocol.md").write_text("# protocol\n")
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))  # git looks no higher for a repository
    rep = dated_report(plain, {"a": "2026-06-01 10:00:01 UTC"})
    assert rep["protocol_file"]["commit"] is None and rep["protocol_file"]["results"][0]["precedes"] is None
    assert f"Protocol: `docs/protocol.md`: {plain} is not in a git repository, so this report cannot show" in (
        study_markdown.to_markdown(rep)
    )
    repo = tmp_path / "repo"
    commit_protocol(repo, "# another file\n", "2026-06-01T00:00:00Z", name="other.md")
    (repo / "docs").mkdir()
    (repo / "docs" / "protocol.md").write_text("# protocol, never committed\n")
    rep = dated_report(repo, {"a": "2026-06-01 10:00:01 UTC"})
    assert rep["protocol_file"]["problem"] == "it is not committed: no commit in the repository changed it"
    monkeypatch.setenv("PATH", str(tmp_path / "no-git-here"))
    rep = dated_report(repo, {"a": "2026-06-01 10:00:01 UTC"})
    assert rep["protocol_file"]["problem"] == "git could not be run here (FileNotFoundError)"
    assert "git could not be run here (FileNotFoundError), so this report cannot show that it precedes" in (
        study_markdown.to_markdown(rep)
    )


@needs_git
@ON_FINISHED_STUDY
def test_a_rows_results_are_dated_by_its_first_stored_run_or_grid_training(finished_study, tmp_path):
    _, store = finished_study
    repo = tmp_path / "repo"
    commit = commit_protocol(repo, "# protocol\n", "2000-01-01T00:00:00Z")
    study = studies.StudySpec.parse({**TINY_STUDY, "protocol_file": "docs/protocol.md"}, repo)
    planned = studies.expand(study, {})
    with Store(store) as s:
        rep = study_report.report(study, s, planned, root=repo)
    db = sqlite3.connect(store / "store.db")
    for row in rep["environments"]:
        ids = [q["experiment_id"] for q in row["policies"]]
        runs = db.execute(f"SELECT MIN(created) FROM runs WHERE experiment_id IN ({','.join('?' * len(ids))})", ids)
        keys = list(grid_keys(next(p.spec for p in planned if p.environment == row["name"])).values())
        grid = db.execute(f"SELECT MIN(created) FROM trainings WHERE key IN ({','.join('?' * len(keys))})", keys)
        earliest = min(runs.fetchone()[0], grid.fetchone()[0])
        assert row["first_result"] == time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(earliest))
    assert rep["protocol_file"]["commit"] == commit
    assert [(r["name"], r["precedes"]) for r in rep["protocol_file"]["results"]] == [("pend", True), ("acro", True)]
    head = f"Protocol: `docs/protocol.md` at commit {commit[:12]} (committed 2000-01-01 00:00:00 UTC)"
    assert f"{head}, before every result below (pend: first stored run or grid training" in (
        study_markdown.to_markdown(rep)
    )
    # carried on, a row keeps its first result, and the report its comparison
    Store(tmp_path / "empty", create=True).close()
    with Store(tmp_path / "empty") as s:
        again = study_report.report(study, s, planned, root=repo)
    assert again["protocol_file"]["results"] == []
    study_carry.carry(again, json.loads(json.dumps(rep)), "rep.json")
    assert again["protocol_file"]["results"] == [
        {**r, "carried_from_report_written": rep["written"]} for r in rep["protocol_file"]["results"]
    ]


PROTOCOL_PARTS = {"study-protocol-part-lunar_lander": {"lunar_lander": list(range(5))}}
"""The committed parts of the protocol's study run in parts by seed (README): each one's environments on the seeds
it ran, the others (carried whole) on all 10."""


@pytest.mark.parametrize("name", ["study", "study-first-pass", "study-protocol-run", *PROTOCOL_PARTS])
def test_the_thesis_study_names_its_protocol_and_the_committed_report_that_protocols_commit(name):
    study = studies.StudySpec.from_file(ROOT / "studies" / "thesis.yaml")
    assert study.protocol_file == "docs/study-protocol.md"
    rep = study_report.read_report(ROOT / "docs" / f"{name}.json")
    protocol = rep["protocol_file"]
    assert protocol["path"] == study.protocol_file and protocol["changed_since_commit"] is False
    done = [e["name"] for e in rep["environments"] if e["status"] not in ("not run", "excluded")]
    assert [r["name"] for r in protocol["results"]] == done
    if name != "study-first-pass":  # every row is the protocol's: its results came after it, on its seeds
        assert done and all(r["precedes"] for r in protocol["results"]), protocol["results"]
        excluded = {e["name"] for e in rep["environments"] if e["status"] == "excluded"}
        tuning = (ROOT / "docs" / "study-protocol-tuning.md").read_text().split("\n## ")[1:]
        unreachable = {t.split(" ")[0] for t in tuning if "**No reachable hard target among the written" in t}
        not_run = {e["name"] for e in rep["environments"] if e["status"] == "not run"}
        # a part written before an environment's tuning pass ended shows that environment as not run yet
        assert excluded and excluded <= unreachable <= excluded | not_run, "excluded where the rule found no target"
        if name == "study":  # the protocol's report, put together from every part: nothing is left not run
            assert excluded == unreachable and not not_run and len(done) == len(rep["environments"]) - len(excluded)
        runs = {e["name"]: e for e in rep["environments"] if e["name"] in done}
        envs = yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text())["environments"]
        for env_name, env in runs.items():
            seeds = PROTOCOL_PARTS.get(name, {}).get(env_name, list(range(10)))
            assert env["scale"] == 1 and env["seeds"] == seeds, env_name
            asked = envs[env_name].get("spec", {}).get("trainer", "sb3")
            assert env["run_trainers"] == [asked] and env["training"]["run_trainer"] == asked, env_name
    if full_history():  # a commit that changed the protocol, dated as git says
        log = ["git", "-C", str(ROOT), "log", "--format=%H%x09%cI", "--", study.protocol_file]
        changes = subprocess.run(log, capture_output=True, text=True, check=True).stdout.splitlines()
        assert f"{protocol['commit']}\t{protocol['committed']}" in changes


@ON_FINISHED_STUDY
def test_an_environment_whose_runs_trained_batched_says_whether_that_trainer_is_shown_equivalent(finished_study):
    """Where an environment's runs trained batched, the report says beside the figures whether the family's TOST pass
    shows batched runs learning as SB3's do, as the family said when the report was written (``batched_runs``,
    checked against the pass's record in test_envs.py); a report written before the field existed says "not shown",
    as it was then; and where SB3 trained them it says nothing of it."""
    from engine.envs import get_family
    from engine.reports.study_environments import environment_section

    folder, _ = finished_study
    shown, not_shown = "Batched runs are shown to learn as SB3's do", "Batched runs are not shown to learn as SB3's do"
    first = json.loads((folder / "report.json").read_text())["environments"][0]
    assert first["batched_runs_shown"] is get_family(first["environment"]).batched_runs is True
    old = {k: v for k, v in first.items() if k != "batched_runs_shown"}
    unshown = {**first, "environment": "acrobot", "batched_runs_shown": False}
    for env, trainers, said in (
        (first, ["batched"], shown),
        (old, ["batched"], not_shown),
        (unshown, ["batched"], not_shown),
        (first, ["sb3"], None),
    ):
        text = "\n".join(environment_section({**env, "run_trainers": trainers}, randomized=True))
        assert f"- Curriculum and baseline runs trained by the {trainers[0]} trainer" in text
        assert [m for m in (shown, not_shown) if m in text] == ([said] if said else []), text


def test_an_excluded_environment_is_not_trained_even_when_named_and_its_rows_say_why(tmp_path):
    """``excluded`` (docs/study-protocol.md: no reachable hard target among the written candidates): the study
    trains nothing of it, not even with ``--only``, and every place its row would stand says it was excluded and
    why, apart from the environments merely not run yet."""
    why = "no reachable hard target among the written candidates at scale 1 (the tuning record)"
    data = json.loads(json.dumps(TINY_STUDY))
    data["environments"]["acro"]["excluded"] = why
    proc = run_here("study", str(write_study(tmp_path, data)), "--only", "acro", "--store", str(tmp_path / "s"),
                    "--out", str(tmp_path / "r.md"))  # fmt: skip
    assert f"acro: excluded by the study, not run: {why}" in proc.stdout
    with Store(tmp_path / "s") as s:
        assert s.experiments() == [], "nothing was trained"
    rep = json.loads((tmp_path / "r.json").read_text())
    pend, acro = rep["environments"]
    assert (pend["status"], pend["excluded"]) == ("not run", None)
    assert (acro["status"], acro["excluded"]) == ("excluded", why)
    assert {p["status"] for p in acro["policies"]} == {"excluded"}
    md = (tmp_path / "r.md").read_text()
    assert md == study_markdown.to_markdown(study_report.read_report(tmp_path / "r.json"))
    row = next(line for line in md.splitlines() if line.startswith("| acro | 1 |"))
    assert "*excluded*" in row and "*not run*" in next(x for x in md.splitlines() if x.startswith("| pend | 1 |"))
    assert f"Excluded by the study's protocol, not run: {why}" in md.split("### acro")[1]
    assert f"- Excluded by the study's protocol, not run: acro ({why})" in md.split("## The bar")[1]
    assert "- Environments with results: 0 of 2." in md


@ON_FINISHED_STUDY
def test_a_study_run_in_two_parts_by_seed_reports_what_one_run_on_every_seed_reports(finished_study, tmp_path):
    """acro (per-seed ordering) run as two parts, each on its own fresh store: seeds 0-1 (``--seeds acro=2``),
    then seed 2 (``--seeds acro=2-2``) carrying the first part's report. The merged row is the one-run-on-every-
    seed row of ``finished_study``, field for field (every seed's rewards, each policy's comparisons, spec hashes
    and baseline runs, the cost lines but their seconds, the paths), and its figures are the same; it names both
    parts. A report of the same seeds is not merged again, and a part planned otherwise is refused, saying why."""
    folder, _ = finished_study
    whole = next(e for e in json.loads((folder / "report.json").read_text())["environments"] if e["name"] == "acro")
    study = write_study(tmp_path)

    def part(seeds: str, store: str, out: str, *more: str):
        where = ["--store", str(tmp_path / store), "--out", str(tmp_path / f"{out}.md")]
        return run_here("study", str(study), "--only", "acro", "--seeds", seeds, *where, *more)

    part("acro=2", "p1", "p1")
    second = part("acro=2-2", "p2", "p2", "--carry", str(tmp_path / "p1.json"))
    assert f"acro: seeds 0–1 from {tmp_path / 'p1.json'} (matched on plan fields" in second.stdout
    first = json.loads((tmp_path / "p1.json").read_text())
    assert next(e for e in first["environments"] if e["name"] == "acro")["seeds"] == [0, 1]
    rep = json.loads((tmp_path / "p2.json").read_text())
    merged = next(e for e in rep["environments"] if e["name"] == "acro")
    assert merged["seeds"] == whole["seeds"] == [0, 1, 2]
    assert [p["seeds"] for p in merged["seed_parts"]] == [[0, 1], [2]]
    assert (
        merged["seed_parts"][0]["from"] == str(tmp_path / "p1.json") and merged["seed_parts"][1]["from"] == "this store"
    )
    same = ("ordering", "start", "target", "ordering_matches_intuition", "own_orderings_agree", "paths", "seed_paths",
            "held_out", "scoring", "run_trainers", "status")  # fmt: skip
    assert {k: merged[k] for k in same} == {k: whole[k] for k in same}
    untimed = lambda cost: {k: v for k, v in cost.items() if not k.endswith("_seconds")}  # noqa: E731
    assert untimed(merged["cost"]) == untimed(whole["cost"])
    for ours, theirs in zip(merged["policies"], whole["policies"], strict=True):
        assert ours["per_seed"] == theirs["per_seed"], ours["policy"]
        for key in ("vs_vanilla", "vs_vanilla_design_cost", "vs_domain_randomization", "spec_hash", "timesteps",
                    "design_cost", "held_out", "scoring"):  # fmt: skip
            assert ours[key] == theirs[key], (ours["policy"], key)
        drop = lambda runs: [{k: v for k, v in r.items() if k != "seconds"} for r in runs]  # noqa: E731
        assert drop(ours["baseline_runs"]) == drop(theirs["baseline_runs"])
    assert study_report.policy_figures(merged) == study_report.policy_figures(whole)
    md = (tmp_path / "p2.md").read_text()
    assert "Run in parts by seed, each part from its own store, with the same plan but for its seeds: acro (seeds" in md
    assert "| 2 |" in md and "| 0 |" in md  # every seed's row, both parts'
    # the whole run's report holds seed 2 as well: nothing is merged twice
    again = part("acro=2-2", "p2", "p3", "--report-only", "--carry", str(folder / "report.json"))
    assert "acro: not carried from" in again.stdout and "this store holds its runs" in again.stdout
    assert next(e for e in json.loads((tmp_path / "p3.json").read_text())["environments"] if e["name"] == "acro")[
        "seeds"
    ] == [2]
    # a first part planned otherwise (another t) is refused, and says so
    changed = json.loads((tmp_path / "p1.json").read_text())
    next(e for e in changed["environments"] if e["name"] == "acro")["t"] = 4096
    (tmp_path / "changed.json").write_text(json.dumps(changed))
    refused = part("acro=2-2", "p2", "p4", "--report-only", "--carry", str(tmp_path / "changed.json"))
    assert "acro: seeds 0–1 not reported with this store's from" in refused.stdout and "its plan differs (t" in (
        refused.stdout
    )
    assert "--seeds acro=2-2" in rep["command"] and "--seeds acro=2" in first["command"]
    # parts are reported together under a per-seed ordering only: any other reads every seed's grid
    spec = studies.StudySpec.from_file(study)
    planned = studies.expand(spec, {}, {"acro": [2]})
    with Store(tmp_path / "p2") as s:
        fresh = study_report.report(spec, s, planned)
    hashes = lambda env, seeds: {  # noqa: E731
        p.policy: p.spec.spec_hash for p in studies.expand(spec, {}, {env: list(seeds)}) if p.environment == env
    }
    for r in (*fresh["environments"], *first["environments"]):
        r["ordering_rule"] = "experiment"
    said = study_carry.carry(fresh, first, "p1.json", study_carry.Replan(tuple(spec.seeds), hashes))
    assert any("its ordering rule is 'experiment'" in line and "only 'per-seed' parts" in line for line in said), said
    assert next(e for e in fresh["environments"] if e["name"] == "acro")["seeds"] == [2]
    # the merged row carried whole into another report: both parts named by the reports that ran them
    Store(tmp_path / "empty", create=True).close()
    run_here("study", str(study), "--report-only", "--store", str(tmp_path / "empty"), "--carry",
             str(tmp_path / "p2.json"), "--out", str(tmp_path / "p5.md"))  # fmt: skip
    again = next(e for e in json.loads((tmp_path / "p5.json").read_text())["environments"] if e["name"] == "acro")
    assert again["carried"]["from"] == str(tmp_path / "p2.json") and again["seeds"] == [0, 1, 2]
    assert [(p["seeds"], p["from"]) for p in again["seed_parts"]] == [
        ([0, 1], str(tmp_path / "p1.json")),
        ([2], str(tmp_path / "p2.json")),
    ]
    assert study_report.policy_figures(again) == study_report.policy_figures(whole)


@pytest.mark.parametrize(
    "change, words",
    [
        ({"seeds": [[0], 1]}, "its seeds are not a list of distinct whole numbers"),
        ({"seeds": [0, 0]}, "its seeds are not a list of distinct whole numbers"),
        ({"seeds": [0, True]}, "its seeds are not a list of distinct whole numbers"),
        ({"per_seed": [{"seed": 0}, {"seed": 1}, {"seed": 2}]}, "policy 'fixed''s rows are not one for each of its"),
        ({"baseline_runs": [{"seed": 7}]}, "policy 'fixed''s baseline runs are not all on its seeds"),
        ({"seed_paths": {"5": "(1) → (0.6)"}}, "its paths are not all of its seeds"),
        ({"seed_parts": [{"seeds": [], "from": "a", "written": "b"}]}, "its parts are not each a non-empty list"),
        ({"seed_parts": ["x"]}, "its parts are not each a non-empty list"),
        ({"seed_parts": [{"seeds": [0], "from": "a", "written": "b"}]}, "its parts do not cover its seeds once each"),
    ],
)
def test_a_malformed_part_of_a_carried_report_is_refused_saying_why_not_merged_or_raised(change, words):
    """A carried row that cannot be a part (a report edited by hand, say) is not merged and raises nothing: the
    line says what is wrong with it, whether this store ran another part of that environment or none of it."""
    policy = {"policy": "fixed", "status": "done", "per_seed": [{"seed": 0}, {"seed": 1}], "baseline_runs": []}
    old = {"name": "acro", "status": "done", "seeds": [0, 1], "policies": [policy], "seed_paths": {}}
    for key in ("per_seed", "baseline_runs"):
        if key in change:
            old["policies"] = [{**policy, key: change[key]}]
    old.update({k: v for k, v in change.items() if k not in ("per_seed", "baseline_runs")})
    replan = study_carry.Replan((0, 1, 2), lambda env, seeds: {})
    for status in ("done", "not run"):  # this store ran seed 2; or none of it
        if status == "not run" and "seed_parts" not in change:
            continue  # a row carried whole is checked as a part only where it lists parts
        ours = {"name": "acro", "status": status, "seeds": [2], "policies": [{**policy, "status": status}]}
        rep = {"environments": [ours]}
        said = study_carry.carry(rep, {"environments": [old]}, "edited.json", replan)
        assert len(said) == 1 and said[0].startswith(f"acro: not carried from edited.json: {words}"), said
        assert rep["environments"] == [ours], "nothing merged or carried"
