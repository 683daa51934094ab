"""Bring your own environment: a gymnasium id with declared parameters, a published family, the dashboard's limits."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from engine.cli import main
from engine.errors import SpecError
from engine.spec import ExperimentSpec
from engine.spec.keys import grid_keys
from engine.store import Store
from tests.conftest import ROOT, run_cli, run_here, write_spec

TESTPKG = ROOT / "tests" / "fixtures" / "testpkg"
HP = {"n_steps": 128, "batch_size": 64, "n_epochs": 1, "policy_kwargs": {"net_arch": [16]}}
BYO = {
    "name": "Pendulum-v1, g declared",
    "environment": {
        "gym_id": "Pendulum-v1",
        "parameters": {"g": {"low": 1.0, "high": 20.0, "default": 10.0, "description": "gravity (m/s²)"}},
    },
    "parameters": {"g": [8.0, 12.0]},
    "target_reward": -200.0,
    "n_envs": 2,
    "hyperparameters": HP,
    "grid": {"timesteps": 512, "last_episodes": 2},
    "evaluation": {"episodes": 1, "seed": 100},
    "curriculum": {"phase_timesteps": 256},
    "seeds": [0, 1],
}


def with_testpkg() -> dict:
    """The environment of a process in which the tests' package is installed (on its path, with its dist-info)."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), str(TESTPKG)])}


def test_a_gymnasium_id_with_a_declared_parameter_trains_as_its_built_in_twin(tmp_path):
    # gymnasium's Pendulum-v1 with g as a declared keyword argument, and the built-in pendulum family
    # (tested step for step against Pendulum-v1) under the same settings: the same numbers.
    resolved = ExperimentSpec.parse({**BYO, "environment": "pendulum", "trainer": "sb3"}).resolved_hyperparameters()
    byo = {**BYO, "hyperparameters": resolved, "seeds": [0]}  # one seed: a second would only repeat the check
    twin = {**byo, "environment": "pendulum", "trainer": "sb3", "name": "built-in twin"}
    for name, spec in (("byo", byo), ("twin", twin)):
        run_here("run", str(write_spec(tmp_path, spec, f"{name}.yaml")), "--store", str(tmp_path / name))
    curves = {}
    for name, spec in (("byo", byo), ("twin", twin)):
        parsed = ExperimentSpec.parse(spec)
        with Store(tmp_path / name) as store:
            trainings = store.trainings(grid_keys(parsed).values())
            curves[name] = [trainings[k]["curve"] for k in grid_keys(parsed).values()]
            assert store.experiment(1)["status"] == "done"
    assert curves["byo"] == curves["twin"] and all(curves["byo"])
    shown = json.loads(run_here("show", "1", "--store", str(tmp_path / "byo"), "--json").stdout)
    twin_shown = json.loads(run_here("show", "1", "--store", str(tmp_path / "twin"), "--json").stdout)
    assert [s["curriculum"]["eval_reward"] for s in shown["seeds"]] == [
        s["curriculum"]["eval_reward"] for s in twin_shown["seeds"]
    ]


def test_a_published_family_is_listed_and_runs_end_to_end(tmp_path):
    import subprocess
    import sys

    env = with_testpkg()
    listed = subprocess.run(
        [sys.executable, "-m", "engine", "envs", "--json"], env=env, capture_output=True, text=True, check=True
    )
    corridor = next(f for f in json.loads(listed.stdout) if f["name"] == "corridor")
    assert [p["name"] for p in corridor["parameters"]] == ["config.length", "config.slip"]
    assert corridor["target_reward"] == -10.0 and corridor["gym_id"] == "currigraph_testpkg:Corridor-v0"
    assert corridor["reward_floor"] == -60.0  # published beside T: 60 steps of -1, never reaching the end
    spec = {
        "name": "corridor lengths",
        "environment": "corridor",
        "parameters": {"config.length": [3, 6]},  # an integer key of the config dict
        "grid": {"timesteps": 512, "last_episodes": 3},
        "evaluation": {"episodes": 2},
        "curriculum": {"phase_timesteps": 256},
        "seeds": [0, 1],
    }
    path = write_spec(tmp_path, spec)
    proc = subprocess.run(
        [sys.executable, "-m", "engine", "run", str(path), "--store", str(tmp_path / "s"), "--workers", "2"],
        env=env,
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    with Store(tmp_path / "s") as store:
        exp = store.experiment(1)
    assert exp["status"] == "done"
    # Each step pays -1 and a corridor of n cells takes at least n steps: every episode returns at most -n.
    # (Run in the package's presence: building the spec's keys needs the family.)
    check = (
        "import json, sys\n"
        "from engine.spec.keys import grid_keys\nfrom engine.spec import ExperimentSpec\n"
        "from engine.store import Store\n"
        "s = Store(sys.argv[1]); spec = ExperimentSpec.parse(s.experiment(1)['spec'])\n"
        "ts = s.trainings(grid_keys(spec).values()).values()\n"
        "print(json.dumps([[t['combination']['config.length'], [r for _, r in t['curve']]] for t in ts]))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", check, str(tmp_path / "s")], env=env, capture_output=True, text=True, check=True
    )
    trainings = json.loads(out.stdout)
    assert len(trainings) == 4 and all(returns for _, returns in trainings)
    assert all(r <= -n for n, returns in trainings for r in returns)
    # The published floor reaches the comparison: a seed sits at it where its vanilla run scored within 1 % of
    # -60 (the protocol's rule, counted here by hand), and the comparison is at the floor where half the seeds do.
    with Store(tmp_path / "s") as store:
        summary, runs = store.experiment(1)["summary"], store.runs(1)
    vanilla = [runs[(seed, "vanilla")]["eval_reward"] for seed in (0, 1)]
    assert summary["reward_floor"] == -60.0
    assert summary["vs_vanilla"]["at_floor"] == (sum(abs(v + 60.0) <= 0.6 for v in vanilla) >= 1)
    # Without the package, the family is unknown and the error says so.
    alone = run_cli("run", str(path), "--store", str(tmp_path / "t"), check=False)
    assert alone.returncode == 2 and "unknown environment 'corridor'" in alone.stderr


def test_a_published_familys_reward_floor_is_kept_and_a_bad_one_is_refused_naming_it():
    from engine.envs.custom import published_family

    declared = {"gym_id": "Pendulum-v1", "parameters": BYO["environment"]["parameters"], "target_reward": -200.0}
    assert published_family("p", declared, "cfg: p").reward_floor is None
    assert published_family("p", {**declared, "reward_floor": -1600}, "cfg: p").reward_floor == -1600.0
    for bad in ("low", True, float("nan"), float("inf")):
        with pytest.raises(SpecError) as info:
            published_family("p", {**declared, "reward_floor": bad}, "cfg: p")
        assert info.value.issues == [("cfg: p.reward_floor", f"{bad!r} is not allowed; it must be a finite number")]


BAD = {
    "unknown gym id": ({"environment": {**BYO["environment"], "gym_id": "NoSuchEnv-v9"}}, "environment.gym_id"),
    "default out of its range": (
        {"environment": {"gym_id": "Pendulum-v1", "parameters": {"g": {"low": 1, "high": 5, "default": 10.0}}}},
        "environment.parameters.g: needs low ≤ default ≤ high",
    ),
    "value out of the declared range": (
        {"parameters": {"g": [8.0, 25.0]}},
        "parameters.g.1: value 25.0 is out of range",
    ),
    "an argument the environment does not take": (
        {
            "environment": {
                "gym_id": "Pendulum-v1",
                "parameters": {"gravity": {"low": 1, "high": 20, "default": 10.0}},
            },
            "parameters": {"gravity": [8.0]},
        },
        "environment: Pendulum-v1 cannot be built with its parameters' defaults",
    ),
    "no target reward": ({"target_reward": None}, "target_reward: required: Pendulum-v1 has no default target reward"),
    "a wrapper off the list": (
        {"environment": {**BYO["environment"], "wrappers": ["os.system"]}},
        "environment.wrappers.0",
    ),
    "an unknown field": ({"environment": {**BYO["environment"], "entry": "x:y"}}, "environment.entry"),
    "a fixed and a varied value at once": (
        {"environment": {**BYO["environment"], "kwargs": {"g": 3.0}}},
        "environment.parameters.g: 'g' is also in kwargs",
    ),
    "a name that is not one": ({"environment": "gym:{not json"}, "environment: not a custom environment name"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_custom_environment_is_refused_by_field_before_a_store_exists(case, tmp_path, capsys):
    change, words = BAD[case]
    spec = {**BYO, **change}
    if spec.get("target_reward") is None:
        spec.pop("target_reward")
    assert main(["run", str(write_spec(tmp_path, spec)), "--store", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert words in err, err
    assert not (tmp_path / "never").exists()


def setup_page(monkeypatch, store: Path, environments: Path | None = None):
    from streamlit.testing.v1 import AppTest

    monkeypatch.setenv("CURRIGRAPH_STORE", str(store))
    if environments is not None:
        monkeypatch.setenv("CURRIGRAPH_ENVIRONMENTS", str(environments))
    at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=120)
    at.run()
    at.switch_page("pages/setup.py")
    at.run()
    assert not at.exception, [e.value for e in at.exception]
    return at


@pytest.mark.parametrize(
    "environment",
    [
        BYO["environment"],  # a declaration: the dashboard never builds what a browser declares
        'gym:{"gym_id":"os:system","parameters":{"g":{"low":1,"high":2,"default":1}}}',  # a module to import
        "LunarLander-v3",  # a gymnasium id the server has not declared
    ],
)
def test_the_dashboard_refuses_an_environment_the_server_does_not_offer(monkeypatch, tmp_path, environment):
    import sys

    from dashboard.setup_form import form_from_spec
    from engine.errors import SpecError

    before = set(sys.modules)
    with pytest.raises(SpecError) as err:
        form_from_spec({**BYO, "environment": environment})
    assert "is not an environment this dashboard offers" in str(err.value)
    assert "CURRIGRAPH_ENVIRONMENTS" in str(err.value)
    assert not {m for m in set(sys.modules) - before if m.startswith("os")}  # nothing was imported for it


def test_an_environment_the_server_declares_runs_end_to_end_from_setup(monkeypatch, tmp_path):
    import subprocess
    import sys

    from streamlit.testing.v1 import AppTest

    from engine.envs import refresh_published

    declared = tmp_path / "environments.yaml"
    declared.write_text(
        json.dumps(
            {
                "windy_pendulum": {
                    "gym_id": "Pendulum-v1",
                    "parameters": {"g": {"low": 2.0, "high": 20.0, "default": 10.0}},
                    "target_reward": -200.0,
                    "summary": "Pendulum-v1 with gravity as a parameter",
                }
            }
        )
    )
    store = tmp_path / "store"
    monkeypatch.setenv("CURRIGRAPH_STORE", str(store))
    monkeypatch.setenv("CURRIGRAPH_ENVIRONMENTS", str(declared))
    monkeypatch.setenv("CURRIGRAPH_NO_WORKER", "1")  # the page only queues; the worker runs below
    refresh_published()  # this process read the published families already, without the server's file
    try:
        at = AppTest.from_file(str(ROOT / "app.py"), default_timeout=120)
        at.run()
        at.switch_page("pages/setup.py")
        at.run()
        assert any(
            o.startswith("windy_pendulum — Pendulum-v1 with gravity")
            for o in at.selectbox(key="setup.environment").options
        )
        # A spec handed to the form (as an upload or another page does), at a tiny budget.
        at.session_state["setup.draft"] = {
            **{k: v for k, v in BYO.items() if k not in ("environment", "target_reward")},
            "name": "windy from the browser",
            "environment": "windy_pendulum",
            "seeds": [0],
        }
        at.run()
        assert not at.exception, [e.value for e in at.exception]
        assert at.selectbox(key="setup.environment").value.startswith("windy_pendulum")
        next(b for b in at.button if b.label == "Launch").click().run()
        assert not at.exception, [e.value for e in at.exception]
    finally:
        monkeypatch.delenv("CURRIGRAPH_ENVIRONMENTS")
        refresh_published()
    (exp,) = Store(store).experiments()
    assert exp["status"] == "queued" and exp["spec"]["environment"] == "windy_pendulum"
    env = {**os.environ, "PYTHONPATH": str(ROOT), "CURRIGRAPH_ENVIRONMENTS": str(declared)}
    subprocess.run(
        [sys.executable, "-m", "engine", "worker", "--store", str(store), "--once", "--workers", "1"],
        env=env,
        check=True,
        capture_output=True,
        timeout=300,
    )
    with Store(store) as s:
        done = s.experiment(exp["id"])
    assert done["status"] == "done", done.get("error")
    assert done["summary"]["target"] == {"g": 12.0}


def test_the_readmes_own_environment_spec_is_valid_and_every_combination_builds():
    import re

    import yaml

    from engine.running.pipeline import preflight

    text = (ROOT / "README.md").read_text()
    block = re.search(r"## Bring your own environment.*?```yaml\n(.*?)```", text, re.S).group(1)
    spec = ExperimentSpec.parse(yaml.safe_load(block))
    assert spec.resolved_target_reward() == 200 and spec.n_combinations == 4
    preflight(spec)  # builds, resets and steps LunarLander-v3 at every combination


@pytest.mark.parametrize("example, grid", [("minigrid_size", 1024), ("highway_density", 32)])
def test_a_third_party_example_runs_end_to_end_at_a_tiny_budget(example, grid, tmp_path):
    """Each example as shipped, on two values of one parameter, one seed, budgets cut to a few rollouts
    (minigrid's 11 × 11 room ends an episode within 484 steps; highway-env's within 30). highway-env steps
    about 20 times a second at these densities, so its phases are one 32-step rollout of one environment,
    and each final run is scored on one held-out episode."""
    import yaml

    spec = yaml.safe_load((ROOT / "examples" / f"{example}.yaml").read_text())
    first = {n: vs[:2] for n, vs in list(spec["parameters"].items())[:1]}  # two values of one parameter
    rest = {n: vs[:1] for n, vs in list(spec["parameters"].items())[1:]}
    tiny = {
        **spec,
        "parameters": {**first, **rest},
        "n_envs": 1,
        "hyperparameters": {**spec["hyperparameters"], "n_steps": 32, "batch_size": 32, "n_epochs": 1},
        "grid": {"timesteps": grid, "last_episodes": 1},
        "evaluation": {"episodes": 1, "seed": 10000, "final_episodes": 1},
        "curriculum": {"phase_timesteps": 32, "total_timesteps": 64},
        "seeds": [0],
    }
    run_here("run", str(write_spec(tmp_path, tiny)), "--store", str(tmp_path / "s"), "--workers", "1")
    shown = json.loads(run_here("show", "1", "--store", str(tmp_path / "s"), "--json").stdout)
    assert shown["status"] == "done"
    seed = shown["seeds"][0]
    assert seed["curriculum"]["timesteps"] == 64 and len(seed["path"]) == 2


def test_box2d_rendering_still_works_with_pygame_ce():
    import gymnasium as gym
    import numpy as np
    import pygame

    assert "pygame-ce" in pygame.version.ver or getattr(pygame, "IS_CE", False)
    for gym_id in ("LunarLander-v3", "BipedalWalker-v3"):
        env = gym.make(gym_id, render_mode="rgb_array")
        env.reset(seed=0)
        frame = env.render()
        env.close()
        assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8 and frame.std() > 0


@pytest.mark.parametrize(
    ("fault", "said"),
    [
        (1, "step 3 returned an observation holding array([nan], dtype=float32): it must be finite"),
        (2, "step 3 returned an observation of shape (3,), where the observation space has (2,)"),
        (3, "step 3 returned the reward nan: it must be finite"),
    ],
    ids=["NaN observation", "wrong shape", "NaN reward"],
)
def test_an_environment_that_returns_what_its_spaces_forbid_is_refused_before_the_run_naming_where(
    tmp_path, fault, said
):
    """A few random steps of every combination in preflight catch what a run found minutes later in a
    58-213-line traceback: one line naming the environment, the combination and the value; nothing stored."""
    from tests.fixtures import misbehaving

    store = tmp_path / "store"
    proc = run_here("run", str(write_spec(tmp_path, misbehaving.spec(fault))), "--store", str(store), check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    where = "tests.fixtures.misbehaving:Misbehaving-v0 (custom) at fault=" + f"{fault:g}: "
    assert f"environment: {where}{said}" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 2, proc.stderr  # the error's heading and its one line
    assert not store.exists() or not Store(store).experiments()
