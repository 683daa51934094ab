"""``curriculum.target_share``: earlier phases keep some environments on the target."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import gymnasium as gym
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import engine.envs  # noqa: F401  (registers the currigraph/... gymnasium ids)
from engine import CurriculumCallback
from engine.errors import SpecError
from engine.running.pipeline import exported_curriculum
from engine.spec import ExperimentSpec
from engine.store import Store
from engine.training.curriculum import Curriculum, CurriculumEnv
from engine.training.sb3 import PhaseSwitcher
from tests.conftest import TINY_SPEC, run_here, write_spec
from tests.test_curriculum import SCRIPTED, Constant

MIXED = {
    **TINY_SPEC,
    "name": "tiny pendulum, half the environments on the target",
    "trainer": "sb3",  # the engine's sb3 runs, built again by hand below (pendulum's runs are batched by default)
    "n_envs": 2,
    "grid": {"timesteps": 512, "last_episodes": 2},  # 256 per environment: an episode each
    "seeds": [0],
    "curriculum": {"policy": "fixed", "phase_timesteps": 256, "total_timesteps": 1024, "target_share": 0.5},
}


@pytest.fixture(scope="module")
def experiment(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("target_share")
    run_here("run", str(write_spec(folder, MIXED)), "--store", str(folder / "store"), "--workers", "1")
    return folder / "store"


def _train_along(cur: Curriculum, combinations) -> list:
    """A plain SB3 run along ``cur``, each phase's environments built from ``combinations(phase)``."""

    def make_env(phase, _parameters):
        fns = [lambda p=p: Monitor(gym.make("currigraph/Pendulum-v0", **p)) for p in combinations(phase)]
        env = DummyVecEnv(fns)
        env.seed(cur.phase_seed(phase))
        return env

    model = PPO("MlpPolicy", make_env(0, cur.phases[0]), seed=cur.seed, device="cpu", **cur.model_kwargs())
    callback = CurriculumCallback(cur, make_env)
    model.learn(callback.total_timesteps(model), callback=callback)
    return callback.curve


def test_the_engines_mixed_phases_are_a_plain_vec_env_with_the_target_last(experiment):
    with Store(experiment) as store:
        cur = exported_curriculum(store, 1, 0)
        run = store.runs(1)[(0, "curriculum")]
    assert cur.target_envs == 1 and len(cur.phases) >= 2
    first, target = dict(cur.phases[0]), dict(cur.phases[-1])
    assert first != target
    assert cur.env_combinations(0) == [first, target]
    assert cur.env_combinations(len(cur.phases) - 1) == [target, target]
    # Built by hand as the docstring says, the run is the engine's, episode for episode ...
    assert _train_along(cur, cur.env_combinations) == run["curve"]
    # ... and not the run without the target's environment: the mixing changed what it met.
    unmixed = _train_along(cur, lambda phase: [dict(cur.phases[phase])] * cur.n_envs)
    assert unmixed != run["curve"]


def test_only_the_phases_own_environments_count_towards_its_threshold():
    cur = replace(SCRIPTED, n_envs=3, target_envs=1)
    switcher = PhaseSwitcher(cur, make_env=None)  # type: ignore[arg-type]  # never switches here
    switcher.num_timesteps = 30
    switcher.locals = {"infos": [{"episode": {"r": 10.0}}, {}, {"episode": {"r": 30.0}}]}
    switcher._on_step()
    assert switcher.curve == [[30, 10.0], [30, 30.0]], "the curve has every episode"
    assert switcher.phase_returns == [10.0], "the third environment plays the target"
    switcher.phase = 2  # the target phase: every environment is its own
    switcher._on_step()
    assert switcher.phase_returns == [10.0, 10.0, 30.0]


def test_curriculum_env_plays_the_target_in_its_share_and_keeps_it_out_of_the_threshold():
    # Phase 0 pays 10 an episode and the target 30. A threshold of 15 is reached only if a target
    # episode counts (mean of the last two: 20), so phase 0 must run its full 100 steps.
    cur = replace(SCRIPTED, n_envs=4, target_envs=1, thresholds=(15.0, None, None))
    env = CurriculumEnv(cur, lambda phase, params: Constant(params["p"]))
    seen = []
    _, info = env.reset()
    for i in range(1, 161):
        if (i - 1) % 10 == 0:  # an episode begins
            seen.append((i - 1, env.phase, info["target_episode"], env._playing.p))
        *_, terminated, truncated, info = env.step(0)
        if terminated or truncated:
            _, info = env.reset()
    phase0 = [(s, t, p) for s, ph, t, p in seen if ph == 0]
    assert phase0 == [
        (0, False, 1.0), (10, False, 1.0), (20, False, 1.0), (30, True, 3.0),
        (40, False, 1.0), (50, False, 1.0), (60, False, 1.0), (70, True, 3.0),
        (80, False, 1.0), (90, False, 1.0),
    ]  # fmt: skip
    phase1 = [(s, t, p) for s, ph, t, p in seen if ph == 1]
    assert phase1[:4] == [(100, False, 2.0), (110, False, 2.0), (120, False, 2.0), (130, True, 3.0)]
    assert env.phase_returns == [20.0] * 5, "phase 1's own episodes only"


@pytest.mark.parametrize(
    ("n_envs", "share", "words"),
    [
        (1, 0.25, "0.25 of n_envs 1 rounds to no environment; allowed: 0: one environment cannot be shared"),
        (4, 0.1, "0.1 of n_envs 4 rounds to no environment; allowed: a share from 0.125 to below 0.875"),
        (4, 0.9, "0.9 of n_envs 4 rounds to every environment; allowed: a share from 0.125 to below 0.875"),
    ],
)
def test_a_share_that_rounds_to_none_or_all_is_refused_naming_the_field(n_envs, share, words):
    data = {**TINY_SPEC, "n_envs": n_envs, "curriculum": {"target_share": share}}
    with pytest.raises(SpecError) as err:
        ExperimentSpec.parse(data)
    ((field, reason),) = err.value.issues
    assert field == "curriculum.target_share" and words in reason


@pytest.mark.parametrize("share", [1.0, -0.5, 2])
def test_a_share_outside_zero_to_one_is_refused(share):
    with pytest.raises(SpecError) as err:
        ExperimentSpec.parse({**TINY_SPEC, "curriculum": {"target_share": share}})
    assert [f for f, _ in err.value.issues] == ["curriculum.target_share"]


def test_no_share_keeps_the_hash_of_a_spec_written_before_it_existed():
    plain = ExperimentSpec.parse(TINY_SPEC)
    explicit = ExperimentSpec.parse({**TINY_SPEC, "curriculum": {**TINY_SPEC["curriculum"], "target_share": 0.0}})
    assert plain.spec_hash == explicit.spec_hash
    shares = {share: ExperimentSpec.parse({**TINY_SPEC, "n_envs": 4, "curriculum": {"target_share": share}})
              for share in (0.125, 0.25, 0.6, 0.8)}  # fmt: skip
    # half up: 0.5 of an environment is 1, 2.4 is 2, 3.2 is 3
    assert {share: spec.target_envs() for share, spec in shares.items()} == {0.125: 1, 0.25: 1, 0.6: 2, 0.8: 3}
