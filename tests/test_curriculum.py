"""The curriculum taken home: ``engine export``, ``CurriculumCallback`` in a plain SB3 script, ``CurriculumEnv``."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from engine.errors import SpecError
from engine.running.pipeline import exported_curriculum
from engine.spec import ExperimentSpec
from engine.store import Store
from engine.training.curriculum import Curriculum, CurriculumEnv
from tests.conftest import ROOT, TINY_SPEC, run_here, write_spec

# Its finished experiment is trained once, not once per xdist worker.
pytestmark = pytest.mark.xdist_group("test_curriculum")

# Phases that can end early (R = -1300 is within reach of a fresh agent on g = 10), then B.
SPEC = {
    **TINY_SPEC,
    "name": "tiny pendulum, threshold and budget",
    "trainer": "sb3",  # the README's script reproduces an sb3 run (pendulum's runs are batched by default)
    "n_envs": 2,
    "grid": {"timesteps": 512, "last_episodes": 2},  # 256 per environment: an episode each
    "domain_randomization": False,  # what these tests read is the curriculum and its export
    "curriculum": {
        "phase_timesteps": 768,
        "reward_threshold": -1300.0,
        "window": 2,
        "min_episodes": 2,
        "total_timesteps": 2560,
    },
}


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    """A finished tiny experiment (id 1) whose curriculum runs switch on a threshold and end at B."""
    folder = tmp_path_factory.mktemp("curriculum")
    run_here("run", str(write_spec(folder, SPEC)), "--store", str(folder / "store"), "--workers", "1")
    return folder / "store"


def readme_script() -> str:
    """The plain SB3 script of the README's "Take the curriculum home"."""
    text = (ROOT / "README.md").read_text()
    return re.search(r"<!-- curriculum-script -->\n```python\n(.*?)```", text, re.S).group(1)


@pytest.mark.parametrize("seed", [0])
def test_the_readme_script_reproduces_the_engines_curriculum_run_exactly(experiment, tmp_path, seed):
    run_here("export", "1", "--seed", str(seed), "--out", str(tmp_path / "curriculum.yaml"), store=experiment)
    script = readme_script() + "import json\njson.dump([callback.timesteps, callback.curve], open('out.json', 'w'))\n"
    (tmp_path / "train.py").write_text(script)
    proc = subprocess.run(
        [sys.executable, "train.py"], cwd=tmp_path, capture_output=True, text=True, env={"PYTHONPATH": str(ROOT)}
    )
    assert proc.returncode == 0, proc.stderr
    timesteps, curve = json.loads((tmp_path / "out.json").read_text())
    with Store(experiment) as store:
        run = store.runs(1)[(seed, "curriculum")]
    assert timesteps == run["timesteps"] == 2560
    assert curve == run["curve"], "the same episodes, at the same steps, with the same returns"
    assert f"phases began at steps {run['phase_starts']}" in proc.stdout
    # And the same agent: evaluated as the engine evaluates, it scores what the engine's scored.
    from stable_baselines3 import PPO

    from engine.training.evaluation import evaluate_policy_on

    model = PPO.load(tmp_path / "agent.zip", device="cpu")
    target = run["phases"][-1]
    final = ExperimentSpec.parse(SPEC).evaluation  # the held-out episodes that scored the run
    assert evaluate_policy_on(model, "pendulum", target, final.final_episodes, final.final_seed) == run["eval_returns"]


def test_export_writes_yaml_and_json_that_load_back_to_the_same_curriculum(experiment, tmp_path):
    with Store(experiment) as store:
        expected = exported_curriculum(store, 1, 1)
        plan = store.plans(1)[1]
    for fmt in ("yaml", "json"):
        text = run_here("export", "1", "--seed", "1", "--format", fmt, store=experiment).stdout
        (tmp_path / f"c.{fmt}").write_text(text)
        assert Curriculum.load(tmp_path / f"c.{fmt}") == expected
    data = json.loads((tmp_path / "c.json").read_text())
    assert data["phases"] == plan["path"], "the phases are the stored plan's path"
    assert data["thresholds"] == [-1300.0] * (len(plan["path"]) - 1) + [-1300.0]
    assert (data["phase_timesteps"], data["total_timesteps"], data["window"], data["min_episodes"]) == (768, 2560, 2, 2)
    assert data["source"] == {"experiment_id": 1, "name": SPEC["name"], "seed": 1, "target_reward": -200.0}


@pytest.mark.parametrize(
    "args, words",
    [
        (["export", "7"], "no experiment with id 7"),
        (["export", "1", "--seed", "5"], "--seed: 5 is not allowed; experiment 1 has seeds [0, 1]"),
    ],
)
def test_export_refuses_what_the_store_does_not_hold(experiment, args, words):
    proc = run_here(*args, store=experiment, check=False)
    assert proc.returncode == 2 and words in proc.stderr, proc.stderr


def test_export_of_an_experiment_without_a_path_says_so(tmp_path):
    with Store(tmp_path / "s") as store:
        store.create_experiment({**TINY_SPEC}, "abc", status="queued")
    proc = run_here("export", "1", "--store", str(tmp_path / "s"), check=False)
    assert proc.returncode == 2 and "has no path for seed 0 yet (queued)" in proc.stderr
    proc = run_here("export", "1", "--store", str(tmp_path / "none"), check=False)
    assert proc.returncode == 2 and not (tmp_path / "none").exists()


@pytest.mark.parametrize(
    "change, field",
    [
        ({"format": 2}, "format"),
        ({"phases": []}, "phases"),
        ({"phases": [{"g": "heavy"}]}, "phases"),
        ({"thresholds": ["x"]}, "thresholds"),
        ({"seed": -1}, "seed"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_a_bad_curriculum_file_is_refused_by_field(change, field):
    good = SCRIPTED.to_dict()
    with pytest.raises(SpecError) as err:
        Curriculum.from_dict({**good, **change})
    assert field in [path for path, _ in err.value.issues]


class Constant(gym.Env):
    """Episodes of ``length`` steps, each paying ``p`` per step: a return of ``p × length``."""

    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Discrete(2)

    def __init__(self, p: float, length: int = 10):
        self.p, self.length, self.t = p, length, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(1, np.float32), self.p, self.t >= self.length, False, {}


SCRIPTED = Curriculum(
    environment="constant",
    phases=({"p": 1.0}, {"p": 2.0}, {"p": 3.0}),
    thresholds=(5.0, None, None),
    phase_timesteps=100,
    window=2,
    min_episodes=2,
    total_timesteps=200,
    seed=0,
    n_envs=1,
    algorithm="PPO",
    hyperparameters={},
)


def play(env: CurriculumEnv, steps: int) -> list[tuple[int, int]]:
    """(step, phase) at every reset, over ``steps`` steps of any action."""
    seen = []
    env.reset()
    seen.append((0, env.phase))
    for i in range(1, steps + 1):
        *_, terminated, truncated, _ = env.step(0)
        if terminated or truncated:
            env.reset()
            seen.append((i, env.phase))
    return seen


def test_curriculum_env_switches_by_the_rule_at_episode_ends():
    env = CurriculumEnv(SCRIPTED, lambda phase, params: Constant(params["p"]))
    seen = play(env, 260)
    starts = {phase: step for step, phase in reversed(seen)}
    # Phase 0's episodes return 10 ≥ 5: it ends after its 2 required episodes (step 20).
    # Phase 1 has no threshold: it ends at the first episode end after 100 of its steps (step 120).
    # Phase 2 is the last, with B = 200: the curriculum is over at the first episode end at or after 200.
    assert (starts[0], starts[1], starts[2]) == (0, 20, 120)
    assert env.finished and env.phase == 2


def test_curriculum_env_finishes_at_b_and_says_so_in_info():
    env = CurriculumEnv(SCRIPTED, lambda phase, params: Constant(params["p"]))
    env.reset()
    finished_at = None
    for i in range(1, 300):
        *_, terminated, truncated, info = env.step(0)
        if info["curriculum_finished"]:
            finished_at = i
            break
        if terminated or truncated:
            env.reset()
    assert finished_at == 200 and info["phase"] == 2


def test_curriculum_env_moves_by_hand_and_refuses_a_phase_it_lacks():
    env = CurriculumEnv(SCRIPTED, lambda phase, params: Constant(params["p"]), auto=False)
    play(env, 150)
    assert env.phase == 0, "without auto it never moves by itself"
    env.set_phase(2)
    _, info = env.reset()
    assert env.phase == 2 and info["phase"] == 2 and env.env.p == 3.0
    with pytest.raises(ValueError, match="phase 3 is not allowed"):
        env.set_phase(3)


def test_tensorboard_export_reads_back_with_tensorboards_own_reader(experiment, tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out = tmp_path / "tb"
    run_here("export", "1", "--tensorboard", str(out), store=experiment)
    with Store(experiment) as store:
        runs = store.runs(1)
        trainings = store.trainings(store_keys(store))
    folders = sorted(p.parent.relative_to(out).as_posix() for p in out.rglob("events.out.tfevents.*"))
    assert len(folders) == len(runs) + len(trainings) == 2 * 3 + 2 * 4  # 2 seeds × 3 runs (no D), 2 × 4 grid trainings
    for (seed, kind), run in runs.items():
        acc = EventAccumulator(str(out / f"seed{seed}" / kind))
        acc.Reload()
        returns = [(e.step, e.value) for e in acc.Scalars("episode/return")]
        assert returns == [(int(s), pytest.approx(r, rel=1e-6)) for s, r in run["curve"]]
        if kind == "curriculum":
            assert [e.step for e in acc.Scalars("curriculum/phase")] == run["phase_starts"]
        assert run["metrics"], "every run keeps its training metrics"
        for tag in ("train/value_loss", "train/approx_kl", "train/clip_fraction", "time/fps"):
            logged = [(e.step, e.value) for e in acc.Scalars(tag)]
            assert logged == [(int(m["step"]), pytest.approx(m[tag], rel=1e-6)) for m in run["metrics"]], tag
    acc = EventAccumulator(str(out / "seed0" / "grid" / "g=10,m=1"))
    acc.Reload()
    assert len(acc.Scalars("episode/return")) > 0
    assert len(acc.Scalars("train/explained_variance")) > 0, "grid trainings keep their metrics too"
    again = run_here("export", "1", "--tensorboard", str(out), store=experiment, check=False)
    assert again.returncode == 2 and "is not an empty folder" in again.stderr


def test_an_export_to_a_place_it_cannot_write_is_an_error_naming_the_option(experiment, tmp_path):
    """A folder that cannot be made (a file stands where its parent should be) is bad input, not a traceback."""
    (tmp_path / "a-file").write_text("not a folder")
    for option in ("--tensorboard", "--out"):
        target = tmp_path / "a-file" / "inside"
        proc = run_here("export", "1", option, str(target), store=experiment, check=False)
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.splitlines() == [
            "error: the command line has 1 problem:",
            f"  - {option}: '{target}' cannot be written (Not a directory); give a path you can write to",
        ], proc.stderr
        assert not target.exists()


def store_keys(store: Store) -> list[str]:
    from engine.spec import ExperimentSpec
    from engine.spec.keys import grid_keys

    return list(grid_keys(ExperimentSpec.parse(store.experiment(1)["spec"])).values())
