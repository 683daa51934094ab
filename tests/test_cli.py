"""End to end through ``python -m engine``: real tiny experiments in temporary stores."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from engine.method import planning
from engine.running import estimates
from engine.spec import ExperimentSpec
from engine.spec.keys import grid_keys
from engine.store import Store
from tests.conftest import (
    EPISODES,
    IMPORT_TIME,
    ROOT,
    TINY_SPEC,
    imported_modules,
    run_cli,
    run_here,
    without_clock,
    write_spec,
)


def show(store, experiment_id=1) -> dict:
    return json.loads(run_here("show", str(experiment_id), "--store", str(store), "--json").stdout)


def tuples(names, combos):
    return [tuple(c[n] for n in names) for c in combos]


def test_every_stored_stage_matches_what_its_inputs_give(finished_store):
    report = show(finished_store)
    assert report["status"] == "done"
    names = list(TINY_SPEC["parameters"])
    params = TINY_SPEC["parameters"]
    summary = report["summary"]
    train_by_seed = {
        e["seed"]: {tuple(r["combination"][n] for n in names): r["reward"] for r in e["train_rewards"]}
        for e in report["seeds"]
    }
    mean = {c: np.mean([t[c] for t in train_by_seed.values()]) for c in train_by_seed[0]}
    # the experiment's ordering, by a second method: pandas group means of the seed-averaged rewards
    table = pd.DataFrame([{**dict(zip(names, c, strict=True)), "reward": r} for c, r in mean.items()])
    easy_to_hard = {n: list(table.groupby(n)["reward"].mean().sort_values(ascending=False).index) for n in names}
    start, target = tuple(v[0] for v in easy_to_hard.values()), tuple(v[-1] for v in easy_to_hard.values())
    assert summary["start"] == dict(zip(names, start, strict=True))
    assert summary["target"] == dict(zip(names, target, strict=True))
    assert summary["ordering"] == easy_to_hard and summary["ordering_rule"] == "experiment"
    for entry in report["seeds"]:
        train = train_by_seed[entry["seed"]]
        evals = {
            (tuple(e["trained_on"][n] for n in names), tuple(e["evaluated_on"][n] for n in names)): e["reward"]
            for e in entry["evaluations"]
        }
        # scope "edges": each model on its own combination, and on each combination at least as hard in both
        # parameters (by the pandas ordering above) and harder in one: 4 + 5 pairs on a 2 × 2 grid
        rank = {n: {v: i for i, v in enumerate(easy_to_hard[n])} for n in names}
        wanted = {
            (a, b) for a in train for b in train if all(rank[n][b[i]] >= rank[n][a[i]] for i, n in enumerate(names))
        }
        assert len(train) == 4 and set(evals) == wanted and len(wanted) == 9
        plan = planning.make_plan(params, train, evals, ordering_rewards=mean).to_json()
        assert entry["ordering"] == plan["ordering"] == easy_to_hard
        assert entry["own_ordering"] == planning.order_values(params, train), "each seed's own, kept as a diagnostic"
        assert entry["marginal_means"] == plan["marginal_means"]
        assert entry["edges"] == plan["edges"]
        assert entry["path"] == plan["path"] and entry["path_cost"] == pytest.approx(plan["path_cost"])
        # every seed's path joins the experiment's easiest and hardest combination
        path = tuples(names, entry["path"])
        assert path[0] == start and path[-1] == target
        # the curriculum trained one phase per node, the vanillas for t and t + design cost
        cur, van, full = entry["curriculum"], entry["vanilla"], entry["vanilla_design_cost"]
        assert cur["phases"] == entry["path"] and len(cur["phase_starts"]) == len(path)
        assert cur["phase_starts"][0] == 0 and cur["phase_starts"] == sorted(cur["phase_starts"])
        assert van["timesteps"] == cur["timesteps"]
        # the design cost, counted by hand: the experiment's ordering read both seeds' grids, so each seed is
        # charged 2 × 4 grid trainings of 256 steps, plus its own 9 evaluations of EPISODES Pendulum episodes of 200
        design_cost = 2 * 4 * 256 + 9 * EPISODES * 200
        # trained in whole rollouts of n_steps × n_envs = 128 steps: t + design cost rounded up to one
        rollout = TINY_SPEC["hyperparameters"]["n_steps"] * TINY_SPEC["n_envs"]
        assert full["timesteps"] == math.ceil((cur["timesteps"] + design_cost) / rollout) * rollout
        row = next(r for r in summary["per_seed"] if r["seed"] == entry["seed"])
        assert row["design_cost_parts"] == {
            "own_grid": 4 * 256,
            "other_grids": 4 * 256,
            "evaluations": 9 * EPISODES * 200,
            "warm_start": 0,
            "total": design_cost,
        }
        assert entry["grid_target"] == evals[(target, target)]
        shortfall = lambda r: max(0.0, -200.0 - r)  # noqa: E731
        expected = (shortfall(van["eval_reward"]) - shortfall(cur["eval_reward"])) / shortfall(van["eval_reward"])
        assert entry["improvement"] == pytest.approx(expected)
        # scored on the held-out final episodes, not the design's
        final = ExperimentSpec.parse(TINY_SPEC).evaluation.final_episodes
        assert len(cur["eval_returns"]) == len(van["eval_returns"]) == final != TINY_SPEC["evaluation"]["episodes"]
    rows = summary["per_seed"]
    assert [r["seed"] for r in rows] == TINY_SPEC["seeds"] and all(r["design_cost"] == design_cost for r in rows)
    c, v = np.array([r["curriculum"] for r in rows]), np.array([r["vanilla"] for r in rows])
    vs = summary["vs_vanilla"]
    assert vs["curriculum"]["value"] == pytest.approx(c.mean()) and vs["gain"]["value"] == pytest.approx((c - v).mean())
    assert vs["improvement"]["value"] == pytest.approx(
        (shortfall(v.mean()) - shortfall(c.mean())) / shortfall(v.mean())
    )
    assert vs["gain"]["low"] is None, "two seeds are too few for an interval"
    listing = json.loads(run_here("list", "--store", str(finished_store), "--json").stdout)
    assert [(r["id"], r["name"], r["status"]) for r in listing] == [(1, "tiny pendulum", "done")]


def test_per_seed_ordering_charges_each_seed_its_own_grid_and_ends_at_the_named_target(tmp_path):
    spec = {**TINY_SPEC, "name": "tiny per-seed", "ordering": "per-seed", "target": {"g": 14.0, "m": 1.4}}
    spec["evaluation"] = {**TINY_SPEC["evaluation"], "scope": "edges"}
    run_here("run", str(write_spec(tmp_path, spec)), "--store", str(tmp_path / "s"), "--workers", "2")
    report = show(tmp_path / "s")
    names = list(spec["parameters"])
    rows = {r["seed"]: r for r in report["summary"]["per_seed"]}
    for entry in report["seeds"]:
        assert entry["ordering"] == entry["own_ordering"], "each seed orders on its own rewards"
        assert tuples(names, entry["path"])[-1] == (14.0, 1.4)
        # by hand: its own 4 grid trainings of 256 steps, and the env steps of the evaluations its graph read
        with Store(tmp_path / "s") as store:
            keys = grid_keys(ExperimentSpec.parse(spec), [entry["seed"]]).values()
            evaluation_steps = sum(store.evaluation_steps(keys, EPISODES, 100).values())
        parts = rows[entry["seed"]]["design_cost_parts"]
        assert parts["own_grid"] == 4 * 256 and parts["other_grids"] == 0
        assert parts["evaluations"] == evaluation_steps > 0
        charged = entry["curriculum"]["timesteps"] + 4 * 256 + evaluation_steps
        assert entry["vanilla_design_cost"]["timesteps"] >= charged
    assert report["summary"]["ordering_rule"] == "per-seed"


def test_show_json_is_strict_json(finished_store):
    def refuse(constant: str):
        raise ValueError(f"{constant} is not JSON")

    text = run_here("show", "1", "--store", str(finished_store), "--json").stdout
    json.loads(text, parse_constant=refuse)


def test_worker_count_does_not_change_the_numbers(finished_store, tmp_path):
    run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(tmp_path / "s"), "--workers", "1")
    one, two = show(tmp_path / "s"), show(finished_store)
    for a, b in zip(one["seeds"], two["seeds"], strict=True):
        for field in ("train_rewards", "evaluations", "path", "curriculum", "vanilla"):
            a_field, b_field = (without_clock(x[field]) for x in (a, b))
            assert a_field == b_field, field


def test_rerunning_a_finished_spec_trains_nothing(finished_store, tmp_path):
    import shutil

    store = tmp_path / "copy"
    shutil.copytree(finished_store, store)
    before = sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall()
    out = run_cli("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(store), python=IMPORT_TIME)
    assert "resuming" in out.stdout
    after = sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall()
    assert sorted(before) == sorted(after)
    # nothing to train, so no pool process starts: neither the head nor any child loads torch for the start-up check
    loaded = imported_modules(out.stderr)
    assert "engine.cli" in loaded and "torch" not in loaded


def test_a_resumed_experiment_scores_old_runs_again_on_held_out_episodes_and_retrains_a_short_vanilla(
    finished_store, tmp_path
):
    """As a store made before held-out scoring and honest accounting: its runs say nothing of their episodes
    (or name the design's), and its vanilla at t + design cost had the smaller, own-grid budget."""
    import shutil

    store = tmp_path / "old"
    shutil.copytree(finished_store, store)
    with Store(store) as s:
        runs = s.runs(1)
        kept = {k: dict(r) for k, r in runs.items()}
        old = {**runs[(0, "curriculum")], "eval_reward": 123.0, "eval_returns": [123.0] * 2}
        old.pop("eval_episodes"), old.pop("eval_seed")
        s.put_run(1, 0, "curriculum", old)
        design = {**runs[(1, "vanilla")], "eval_episodes": EPISODES, "eval_seed": 100, "eval_reward": -1.0}
        s.put_run(1, 1, "vanilla", design)
        short = {
            **runs[(0, "vanilla_design_cost")],
            "timesteps": runs[(0, "curriculum")]["timesteps"] + 4 * 256,
            "key": "the key of a run at the old, own-grid budget",
        }
        s.put_run(1, 0, "vanilla_design_cost", short)
    run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(store))
    with Store(store) as s:
        now = s.runs(1)
    final = ExperimentSpec.parse(TINY_SPEC).evaluation
    # scored again on the held-out episodes: the same agent on the same episodes gives what it gave first
    for key in ((0, "curriculum"), (1, "vanilla")):
        assert now[key]["eval_returns"] == kept[key]["eval_returns"]
        assert (now[key]["eval_episodes"], now[key]["eval_seed"]) == (final.final_episodes, final.final_seed)
        assert now[key]["curve"] == kept[key]["curve"], "scored, not trained again"
    # the short vanilla run was trained again at t + every step the plan read
    budget = now[(0, "curriculum")]["timesteps"] + 2 * 4 * 256 + 9 * EPISODES * 200  # 9 evaluations: scope "edges"
    assert now[(0, "vanilla_design_cost")]["timesteps"] >= budget > short["timesteps"]
    assert show(store)["summary"]["held_out"] is True


# sb3: one training per job, so a run can be stopped between two trainings (a batch lands whole)
SIX_COMBINATIONS = {
    **TINY_SPEC,
    "parameters": {"g": [10.0, 12.0, 14.0], "m": [1.0, 1.4]},
    "seeds": [0],
    "trainer": "sb3",
}


def start_run(path, store, workers: int) -> subprocess.Popen:
    """``python -m engine run`` in the background, for tests that interrupt it."""
    return subprocess.Popen(
        [sys.executable, "-m", "engine", "run", str(path), "--store", str(store), "--workers", str(workers)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_killed_run_resumes_without_retraining_finished_work(tmp_path):
    path, store = write_spec(tmp_path, SIX_COMBINATIONS), tmp_path / "s"
    proc = start_run(path, store, workers=1)
    deadline = time.monotonic() + 120
    done = []
    while time.monotonic() < deadline and len(done) < 2:
        time.sleep(0.2)
        if (store / "store.db").exists():
            try:
                done = sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall()
            except sqlite3.OperationalError:
                done = []
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert 2 <= len(done) < 6, "the run should be killed midway through the grid"
    killed_at = dict(sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall())
    run_here("run", str(path), "--store", str(store), "--workers", "1")
    rows = dict(sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall())
    assert len(rows) == 6
    assert all(rows[k] == t for k, t in killed_at.items()), "a finished training was trained again"
    assert show(store)["status"] == "done"


BAD_SPECS = {
    "unknown parameter": ({"parameters": {"g": [10.0], "gravity": [9.8]}}, "parameters.gravity"),
    "out of range": ({"parameters": {"g": [10.0, 50.0]}}, "value 50.0 is out of range"),
    "empty values": ({"parameters": {"g": []}}, "parameters.g: the list of values is empty"),
    "duplicate values": ({"parameters": {"g": [10.0, 10.0]}}, "duplicate values"),
    "NaN": ({"parameters": {"g": [".nan"]}}, "parameters.g.0"),
    "text for a number": ({"grid": {"timesteps": "lots"}}, "grid.timesteps"),
    "unknown field": ({"colour": "red"}, "colour: Extra inputs"),
    "too many combinations": ({"max_combinations": 3}, "the grid has 4 combinations, over the limit of 3"),
    "hyperparameter SB3 refuses": ({"hyperparameters": {**TINY_SPEC["hyperparameters"], "n_steps": 1}}, "n_steps"),
}


@pytest.mark.parametrize("case", list(BAD_SPECS))
def test_bad_spec_is_refused_and_nothing_is_written(case, tmp_path, finished_store):
    import shutil

    change, words = BAD_SPECS[case]
    spec = {**TINY_SPEC, **change}
    text = write_spec(tmp_path, spec).read_text().replace("'.nan'", ".nan")
    (tmp_path / "spec.yaml").write_text(text)
    store = tmp_path / "store"
    shutil.copytree(finished_store, store)
    before = (store / "store.db").read_bytes()
    proc = run_here("run", str(tmp_path / "spec.yaml"), "--store", str(store), check=False)
    assert proc.returncode == 2, proc.stderr
    assert words in proc.stderr
    assert (store / "store.db").read_bytes() == before, "the store was written to"
    with Store(store) as s:
        assert [e["id"] for e in s.experiments()] == [1]


def test_bad_spec_in_an_empty_folder_creates_no_store(tmp_path):
    path = write_spec(tmp_path, {**TINY_SPEC, "parameters": {"g": [99.0]}})
    proc = run_here("run", str(path), "--store", str(tmp_path / "never"), check=False)
    assert proc.returncode == 2 and "parameters.g.0" in proc.stderr
    assert not (tmp_path / "never").exists()


def test_pooled_mode_and_edges_only_evaluation(tmp_path):
    spec = {**TINY_SPEC, "mode": "pooled", "evaluation": {"episodes": 1, "seed": 5, "scope": "edges"}}
    run_here("run", str(write_spec(tmp_path, spec)), "--store", str(tmp_path / "s"), "--workers", "2")
    report = show(tmp_path / "s")
    names = list(spec["parameters"])
    seeds = report["seeds"]
    # one path serves every seed, planned from the seed-averaged rewards
    assert seeds[0]["path"] == seeds[1]["path"] == report["pooled"]["path"]
    mean_train = planning.mean_over_seeds(
        [{tuple(r["combination"][n] for n in names): r["reward"] for r in s["train_rewards"]} for s in seeds]
    )
    mean_evals = planning.mean_over_seeds(
        [
            {
                (tuple(e["trained_on"][n] for n in names), tuple(e["evaluated_on"][n] for n in names)): e["reward"]
                for e in s["evaluations"]
            }
            for s in seeds
        ]
    )
    assert planning.make_plan(spec["parameters"], mean_train, mean_evals).to_json()["path"] == report["pooled"]["path"]
    # edges only: a 2x2 dominance graph has 5 edges, so 4 own + 5 edge pairs instead of 16
    assert all(len(s["evaluations"]) == 9 for s in seeds)
    assert all(s["curriculum"]["phases"] == report["pooled"]["path"] for s in seeds)
    # the pooled design cost is every seed's grid and evaluations: 2 seeds × (4 × 256 + 9 × 1 episode × 200)
    pooled_cost = 2 * (4 * 256 + 9 * 200)
    assert [r["design_cost"] for r in report["summary"]["per_seed"]] == [pooled_cost, pooled_cost]
    assert all(s["vanilla_design_cost"]["timesteps"] >= s["curriculum"]["timesteps"] + pooled_cost for s in seeds)


WORKED = {
    "parameters": {"mass": [2.0, 1.0, 1.5], "torque": [0.5, 1.0]},
    "train_rewards": [
        {"combination": {"mass": m, "torque": t}, "reward": r}
        for (m, t), r in {
            (2.0, 0.5): -400,
            (2.0, 1.0): -250,
            (1.0, 0.5): -200,
            (1.0, 1.0): -100,
            (1.5, 0.5): -300,
            (1.5, 1.0): -180,
        }.items()
    ],
}
COLS = [(1.0, 1.0), (1.0, 0.5), (1.5, 1.0), (1.5, 0.5), (2.0, 1.0), (2.0, 0.5)]
ROWS = [
    [-120, -230, -420, -270, -300, -520],
    [None, -210, None, -330, None, -450],
    [None, None, -300, -100, -390, -610],
    [None, None, None, -320, None, -400],
    [None, None, None, None, -260, -430],
    [None, None, None, None, None, -420],
]
WORKED_EVALS = [
    {
        "trained_on": dict(zip(("mass", "torque"), a, strict=True)),
        "evaluated_on": dict(zip(("mass", "torque"), b, strict=True)),
        "reward": r,
    }
    for a, row in zip(COLS, ROWS, strict=True)
    for b, r in zip(COLS, row, strict=True)
    if r is not None
]


def test_plan_brings_your_own_results(tmp_path):
    path = tmp_path / "in.json"
    path.write_text(json.dumps({**WORKED, "evaluations": WORKED_EVALS}))
    out = json.loads(run_here("plan", str(path)).stdout)
    assert out["ordering"] == {"mass": [1.0, 1.5, 2.0], "torque": [1.0, 0.5]}
    assert [tuple(c.values()) for c in out["path"]] == [(1.0, 1.0), (1.5, 1.0), (1.5, 0.5), (2.0, 0.5)]
    assert out["path_cost"] == 180 and len(out["edges"]) == 12
    assert math.isclose(out["marginal_means"]["torque"]["1.0"], -530 / 3)


def test_plan_without_evaluations_gives_only_the_ordering(tmp_path):
    path = tmp_path / "in.json"
    path.write_text(json.dumps(WORKED))
    out = json.loads(run_here("plan", str(path)).stdout)
    assert set(out) == {"ordering", "marginal_means"}


def test_plan_names_a_missing_evaluation(tmp_path):
    evals = [
        e
        for e in WORKED_EVALS
        if not (e["trained_on"] == {"mass": 1.5, "torque": 1.0} and e["evaluated_on"] == {"mass": 1.5, "torque": 0.5})
    ]
    path = tmp_path / "in.json"
    path.write_text(json.dumps({**WORKED, "evaluations": evals}))
    proc = run_here("plan", str(path), check=False)
    assert proc.returncode == 2
    assert "missing evaluation" in proc.stderr and "(1.5, 1.0) -> (1.5, 0.5)" in proc.stderr


def test_plan_refuses_malformed_input_listing_each_problem(tmp_path):
    path = tmp_path / "in.json"
    bad = {**WORKED, "train_rewards": [{"combination": {"mass": 9.0, "torque": 1.0}, "reward": "x"}], "extra": 1}
    path.write_text(json.dumps(bad))
    proc = run_here("plan", str(path), check=False)
    assert proc.returncode == 2
    for words in ("extra: unknown field", "train_rewards.0.reward", "train_rewards.0.combination.mass"):
        assert words in proc.stderr


def test_envs_lists_every_family_with_its_parameters():
    rows = json.loads(run_here("envs", "--json").stdout)
    by_name = {r["name"]: r for r in rows}
    assert set(by_name) >= {
        "pendulum",
        "acrobot",
        "lunar_lander",
        "lunar_lander_continuous",
        "bipedal_walker",
        "cartpole",
    }
    assert [p["name"] for p in by_name["cartpole"]["parameters"]] == ["gravity", "masspole", "length", "force_mag"]
    assert by_name["pendulum"]["target_reward"] == -200
    assert "torque_multiplier" in run_here("envs").stdout


def test_a_new_spec_reuses_the_trainings_it_shares_with_an_old_one(finished_store, tmp_path):
    import shutil

    store = tmp_path / "copy"
    shutil.copytree(finished_store, store)
    before = dict(sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall())
    # one of the old experiment's two seeds: what is shared is still reused, at half the training
    wider = {**TINY_SPEC, "name": "one more g", "parameters": {"g": [10.0, 14.0, 18.0], "m": [1.0, 1.4]}, "seeds": [0]}
    run_here("run", str(write_spec(tmp_path, wider)), "--store", str(store))
    after = dict(sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall())
    assert len(after) == len(before) + 2  # only g = 18 with both masses, for seed 0
    assert all(after[k] == t for k, t in before.items())
    report = show(store, 2)
    assert report["status"] == "done"
    with Store(store) as s:
        states = {(t["seed"], json.loads(t["combination"])["g"]): t["state"] for t in s.tasks(2, "grid")}
        estimate = estimates.estimate(
            ExperimentSpec.parse(wider), 1000.0, reused=estimates.stored_work(s, ExperimentSpec.parse(wider))
        )
    assert all(state == "reused" for (_, g), state in states.items() if g != 18.0), "trained by experiment 1"
    assert states[(0, 18.0)] == "done" and {seed for seed, _ in states} == {0}
    assert (estimate.reused_trainings, estimate.trainings) == (6, 6), "all stored now: nothing left to train"
    assert estimate.steps["grid"] == 0
    steps = {r["stage"]: r["steps_done"] for r in report["progress"]}
    # every stage counts its env steps: grid 6 × 256; 1 seed × 18 pairs × EPISODES × 200. Scope "edges" on a 3 × 2
    # grid: a model on each combination at least as hard in both parameters, itself included: 6 × 3 pairs of ranks
    # (i <= j of 3 values of g, times i <= j of 2 values of m)
    assert steps["grid"] == 6 * 256 and steps["evaluate"] == 18 * EPISODES * 200
    kinds = ("curriculum", "vanilla", "vanilla_design_cost", "domain_randomization")
    runs = [e[kind]["timesteps"] for e in report["seeds"] for kind in kinds]
    assert steps["curriculum"] + steps["vanilla"] == sum(runs), "the vanilla stage trains the baseline too"


def test_cancel_stops_a_running_experiment_and_a_rerun_resumes_it(tmp_path):
    path, store = write_spec(tmp_path, SIX_COMBINATIONS), tmp_path / "s"
    proc = start_run(path, store, workers=2)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline:
        time.sleep(0.2)
        if (store / "store.db").exists():
            with Store(store) as s:
                if s.experiments() and any(t["state"] == "done" for t in s.tasks(1, "grid")):
                    break
    with Store(store) as s:
        assert s.request_cancel(1)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    with Store(store) as s:
        assert s.experiment(1)["status"] == "cancelled"
        done_before = sum(t["state"] == "done" for t in s.tasks(1, "grid"))
    assert 1 <= done_before < 6
    run_here("run", str(path), "--store", str(store))
    report = show(store)
    assert report["status"] == "done" and len(report["seeds"][0]["train_rewards"]) == 6


def test_budgets_that_are_no_whole_rollouts_are_said_before_the_run_and_counted_as_trained(tmp_path):
    """The probe's case: Setup took grid 2,048 for a 4,096-step rollout, the store held 4,096-step trainings,
    and Runs read "16,384 / 16,384" where 32,768 steps were trained."""
    spec = {**TINY_SPEC, "seeds": [0], "grid": {"timesteps": 300, "last_episodes": 1}}  # rollouts of 128 steps
    path, store = write_spec(tmp_path, spec), tmp_path / "store"
    plan = run_here("run", str(path), "--store", str(store), "--dry-run").stdout
    assert "Trainings stop at whole rollouts of 128 env steps (n_steps 128 × 1 environment), so grid steps per " in plan
    assert "training 300 train 384 and phase steps k 256" not in plan, "k is 2 whole rollouts: not rounded"
    run_here("run", str(path), "--store", str(store))
    with Store(store) as s:
        trained = [r[0] for r in s._db.execute("SELECT timesteps FROM trainings")]
        progress = {r["stage"]: r for r in s.progress(1)}
    assert trained == [384] * 4, "3 rollouts of 128: the first whole rollouts past 300"
    grid = progress["grid"]
    assert grid["steps_done"] == grid["steps_total"] == sum(trained), grid
    for stage in ("curriculum", "vanilla"):
        assert progress[stage]["steps_done"] <= progress[stage]["steps_total"], progress[stage]


def test_a_truncated_model_is_trained_again_and_said_so(finished_store, tmp_path):
    import shutil

    store = tmp_path / "copy"
    shutil.copytree(finished_store, store)
    model = sorted((store / "models").glob("*.zip"))[0]
    model.write_bytes(model.read_bytes()[:100])  # a crash mid-write, or a disk that lost the tail
    with Store(store) as s:
        s.clear_results(1)  # so that the rerun evaluates and plans again, which needs every model
        assert not s.model_ok(model.stem)
    before = dict(sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall())
    proc = run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(store))
    assert f"trainings {model.stem}: its model file {model.name} is not the one stored" in proc.stderr
    assert "recomputing it" in proc.stderr
    after = dict(sqlite3.connect(store / "store.db").execute("SELECT key, created FROM trainings").fetchall())
    assert after.keys() == before.keys() and after[model.stem] > before[model.stem], "retrained"
    assert all(after[k] == t for k, t in before.items() if k != model.stem), "only the broken one"
    with Store(store) as s:
        assert s.model_ok(model.stem) and s.experiment(1)["status"] == "done"


def test_a_name_with_rich_markup_prints_its_summary(finished_store, capsys):
    """``ablation [/] run`` is a valid name; printed through rich, it must be shown, not parsed as markup."""
    from engine.console import print_summary

    report = show(finished_store)
    spec = ExperimentSpec.parse({**TINY_SPEC, "name": "ablation [/] run [bold]x[/bold]"})
    print_summary(1, spec, report["summary"])
    out = capsys.readouterr().out
    assert "ablation [/] run [bold]x[/bold]" in out and "How to read this" in out


def test_engine_run_piped_into_head_ends_as_a_closed_pipe_and_its_progress_stays_on_stderr(finished_store, tmp_path):
    """``engine run spec | head -1``: the summary's reader hangs up; exit 141 as ``show`` does, no traceback."""
    import shutil
    import subprocess
    import sys

    store = tmp_path / "copy"
    shutil.copytree(finished_store, store)
    command = [sys.executable, "-m", "engine", "run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(store)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    assert proc.stdout is not None and b"experiment 1: resuming" in proc.stdout.readline()
    proc.stdout.close()  # like `| head -1`
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 141 and b"Traceback" not in err, err[-2000:]
    assert b"compare" in err, "the progress bars are on stderr"
    full = subprocess.run(command, capture_output=True, cwd=ROOT, timeout=120)
    assert full.returncode == 0 and b"left 0:00" not in full.stdout and b"left 0:00" in full.stderr, "bars: stderr only"


def test_engine_show_prints_each_seeds_own_ordering_beside_the_experiments(finished_store):
    """Each seed's own ordering, recomputed here from its training rewards with pandas, as Ordering shows it."""
    import pandas as pd

    text = run_here("show", "1", "--store", str(finished_store)).stdout
    report = show(finished_store)
    shared = report["summary"]["ordering"]
    assert (
        "  ordering (experiment, the one the edges use): "
        + "; ".join(f"{n} " + " → ".join(f"{v:g}" for v in vs) for n, vs in shared.items())
        in text
    )
    for entry in report["seeds"]:
        table = pd.DataFrame([{**r["combination"], "reward": r["reward"]} for r in entry["train_rewards"]])
        own = {}
        for name in shared:
            means = table.groupby(name)["reward"].mean()
            own[name] = sorted(means.index, key=lambda v, m=means: -m[v])  # easy (high reward) first
        line = next(x for x in text.splitlines() if x.startswith(f"  seed {entry['seed']}: "))
        assert "own ordering " + "; ".join(f"{n} " + " → ".join(f"{v:g}" for v in vs) for n, vs in own.items()) in line
        assert ("differs from the one its plan used" in line) == (own != shared), line


HUGE = {  # 10 combinations x 10 seeds at 1e9 grid steps each: years of training
    "name": "huge",
    "environment": "pendulum",
    "parameters": {"g": [10.0 + i for i in range(10)]},
    "seeds": list(range(10)),
    "grid": {"timesteps": 1_000_000_000},
}


def test_dry_run_prints_the_plan_at_the_stores_pace_and_writes_nothing(finished_store, tmp_path):
    import hashlib
    import shutil

    finished_store = shutil.copytree(finished_store, tmp_path / "copy")  # no other test writes to it meanwhile
    before = hashlib.sha256((finished_store / "store.db").read_bytes()).hexdigest()
    out = run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(finished_store), "--dry-run").stdout
    assert hashlib.sha256((finished_store / "store.db").read_bytes()).hexdigest() == before
    assert "4 combinations x 2 seeds: 8 grid trainings (8 stored), 18 evaluations (18 stored)" in out  # 2 × (4 + 5)
    assert "measured on this machine over 8 stored pendulum PPO trainings" in out
    assert "within the bounds: engine run starts it" in out
    # the vanilla stage's runs, each on its line: by hand, t is at most 3 phases of 256 steps, and a seed's
    # design cost every seed's grid (2 × 4 × 256) and its 9 evaluations of EPISODES × 200 steps
    t, design_cost = 3 * 256, 2 * 4 * 256 + 9 * EPISODES * 200
    part = next(line for line in out.splitlines() if "vanilla run (t + design cost)" in line)
    assert part.split()[-3] == f"{2 * (t + design_cost):,}", part  # 2 seeds
    assert any(line.split()[:4] == ["vanilla", "run", "(same", "t)"] and line.split()[4] == f"{2 * t:,}"
               for line in out.splitlines()), out  # fmt: skip
    fresh = tmp_path / "none"
    out = run_here("run", str(write_spec(tmp_path, TINY_SPEC)), "--store", str(fresh), "--dry-run").stdout
    assert "8 grid trainings (0 stored)" in out and "rough: no store to measure from" in out
    assert "the time is rough: `python -m engine probe SPEC` times a few seconds" in out
    assert not fresh.exists(), "a dry run makes no store"


def test_engine_probe_refuses_bad_options_and_times_nothing_a_store_measures_already(finished_store, tmp_path):
    spec = str(write_spec(tmp_path, TINY_SPEC))
    for option, value in (("--seconds", "nan"), ("--workers", "0")):
        bad = run_here("probe", spec, "--store", str(tmp_path / "s"), option, value, check=False)
        said = f"{float(value):g}" if option == "--seconds" else value
        assert bad.returncode == 2 and f"{option}: {said} is not allowed" in bad.stderr, bad.stderr
        assert "Traceback" not in bad.stderr
    assert not (tmp_path / "s").exists(), "refused before any store is made"
    # the finished store holds pendulum trainings and runs already: both paces are measured
    out = run_here("probe", spec, "--store", str(finished_store)).stdout
    assert out.startswith("nothing to time: the store measures pendulum PPO training already"), out


def test_a_run_estimated_over_a_week_is_refused_before_anything_starts_unless_asked_twice(tmp_path):
    path, store = write_spec(tmp_path, HUGE), tmp_path / "s"
    refused = run_here("run", str(path), "--store", str(store), check=False)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    assert "--yes: this run was not started: it is estimated at" in refused.stderr
    assert "years" in refused.stderr and "over the bound of 7 days" in refused.stderr
    assert not store.exists(), "nothing was stored"
    # the steps it names, against a count by hand: 100 grid trainings of 1e9 steps, and each of the 10
    # seeds' vanilla run at t + design cost reads every seed's grid (1e11 steps) at least
    steps = int(refused.stderr.split("(")[1].split(" env steps")[0].replace(",", ""))
    assert 1.1e12 <= steps <= 1.11e12
    plan = run_here("run", str(path), "--store", str(store), "--dry-run").stdout
    assert f"{steps:,}" in plan and "too big to start without --yes" in plan
    proc = subprocess.Popen(  # asked twice, it starts: its experiment is stored, then it is stopped
        [sys.executable, "-m", "engine", "run", str(path), "--store", str(store), "--yes"],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (store / "store.db").exists():
            time.sleep(0.2)
        while time.monotonic() < deadline:
            with Store(store) as s:
                if s.experiments():
                    break
            time.sleep(0.2)
    finally:
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    assert "experiment 1: huge (10 combinations, 10 seeds)" in out, err
    assert proc.returncode == 130, err


def test_a_command_called_in_process_leaves_no_connection_to_its_store_open(finished_store, tmp_path):
    """``main`` is also called in processes that live on (a test, a notebook). A connection a command left open
    would be closed at some later moment, folding its write-ahead log into a store its caller thought untouched."""
    import shutil

    store = tmp_path / "copy"
    shutil.copytree(finished_store, store)

    def open_in_store() -> list[str]:
        fds = Path("/proc/self/fd")
        names = []
        for fd in fds.iterdir():
            with contextlib.suppress(OSError):
                names.append(os.readlink(fd))
        return sorted(n for n in names if n.startswith(str(store)))

    spec = write_spec(tmp_path, TINY_SPEC)
    for args in (["show", "1", "--json"], ["list"], ["check"], ["export", "1"], ["run", str(spec)]):
        run_here(*args, "--store", str(store))
        assert open_in_store() == [], args
