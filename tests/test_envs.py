"""The parametrized environments: gymnasium's checker, per-instance parameters, parameters
that take effect, the gymnasium ids and the rejection of bad values, for every family."""

from __future__ import annotations

import math
import pickle
import warnings

import gymnasium as gym
import gymnasium.envs.box2d.bipedal_walker as gym_bipedal_walker
import gymnasium.envs.box2d.lunar_lander as gym_lunar_lander
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.envs.classic_control.acrobot import AcrobotEnv
from gymnasium.utils.env_checker import check_env

from engine.envs import EnvFamily, Parameter, check_values, families, get_family
from engine.envs.custom import CustomFamily
from engine.errors import ParameterError, SpecError

# The built-in families: a package installed beside (one that publishes its own) is tested by its own tests.
FAMILIES = [f for f in families() if not isinstance(f, CustomFamily)]
NAMES = [f.name for f in FAMILIES]
STEPS = 40

# The original environment each family's defaults must reproduce, with the keyword arguments
# that make it so.
ORIGINALS = {
    "pendulum": ("Pendulum-v1", {}),
    "acrobot": ("Acrobot-v1", {}),
    "cartpole": ("CartPole-v1", {}),
    "lunar_lander": ("LunarLander-v3", {}),
    "lunar_lander_continuous": ("LunarLander-v3", {"continuous": True}),
    "bipedal_walker": ("BipedalWalker-v3", {}),
}


# Warnings check_env gives on the original environments themselves.
EXPECTED_CHECKER_WARNINGS = {
    # Pendulum-v1's torque is a Box(-2, 2); the checker recommends [-1, 1].
    "pendulum": ("we recommend using a symmetric and normalized space",),
    # CartPole-v1 leaves both velocities unbounded.
    "cartpole": ("observation space minimum value is -infinity", "observation space maximum value is infinity"),
}


def values_at(family: EnvFamily, which: str) -> dict[str, float]:
    """Every parameter of ``family`` at its default, its low or its high end."""
    attribute = {"defaults": "default", "lows": "low", "highs": "high"}[which]
    return {p.name: getattr(p, attribute) for p in family.parameters}


def action_sequence(family: EnvFamily, n: int = STEPS, seed: int = 0) -> list:
    """A fixed, seeded sequence of valid actions for ``family``."""
    space = family.make().action_space
    space.seed(seed)
    return [space.sample() for _ in range(n)]


def rollout(env: gym.Env, actions: list, seed: int = 0) -> np.ndarray:
    """The observations from a seeded reset through ``actions``, stopping at termination."""
    obs, _ = env.reset(seed=seed)
    observations = [obs]
    for action in actions:
        obs, _, terminated, truncated, _ = env.step(action)
        observations.append(obs)
        if terminated or truncated:
            break
    return np.array(observations)


def interleaved_rollouts(first: gym.Env, second: gym.Env, actions: list, seed: int = 0) -> tuple[np.ndarray, ...]:
    """``rollout`` of two environments at once, one step of each in turn."""
    runs = [[first.reset(seed=seed)[0]], [second.reset(seed=seed)[0]]]
    done = [False, False]
    for action in actions:
        for i, env in enumerate((first, second)):
            if not done[i]:
                obs, _, terminated, truncated, _ = env.step(action)
                runs[i].append(obs)
                done[i] = terminated or truncated
    return tuple(np.array(run) for run in runs)


def same(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two rollouts are identical, length included."""
    return a.shape == b.shape and np.array_equal(a, b)


# --- the registry ---


def test_registry_holds_every_family():
    assert NAMES == [
        "pendulum",
        "acrobot",
        "acrobot_continuous",
        "cartpole",
        "lunar_lander",
        "lunar_lander_continuous",
        "bipedal_walker",
        "breakout",
    ]
    assert get_family("breakout") is FAMILIES[-1]
    with pytest.raises(SpecError, match="unknown environment 'walker'; known: pendulum"):
        get_family("walker")


@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_declarations_are_consistent(family: EnvFamily):
    names = [p.name for p in family.parameters]
    assert len(set(names)) == len(names)
    for p in family.parameters:
        assert p.low < p.high
        assert p.low <= p.default <= p.high
        assert p.description
    assert set(family.hyperparameters) <= set(family.algorithms)
    assert family.n_envs >= 1 and family.max_episode_steps >= 1


def tost_pass_holds(family: str) -> bool:
    """Whether the committed record of docs/trainer-equivalence-protocol.md's TOST pass
    (benchmarks/results/trainer_equivalence.json) holds for ``family``: complete (every run kind and outcome),
    every test holding, none underpowered."""
    import json

    from benchmarks.trainer_equivalence import SUMMARY, deciding_rows, verdict

    return verdict(deciding_rows(json.loads(SUMMARY.read_text()), family)) == "batched"


def test_a_familys_runs_train_batched_by_default_only_where_its_tost_pass_holds():
    """``batched_runs`` against the committed record of the TOST pass (``tost_pass_holds``): set exactly on the
    families whose pass is complete, powered and holds for every run kind and outcome; and then a spec that names
    no trainer trains its runs batched where its grid trains batched, and with sb3 where gSDE keeps the grid on
    sb3."""
    from engine.spec import ExperimentSpec

    assert {f.name for f in FAMILIES if f.batched_runs} == {n for n in NAMES if tost_pass_holds(n)} == {"pendulum"}
    base = {"name": "defaults", "environment": "pendulum", "parameters": {"g": [8.0, 14.0]}}
    no_sde = ExperimentSpec.parse({**base, "hyperparameters": {"use_sde": False}})
    assert (no_sde.resolved_trainer(), no_sde.resolved_run_trainer()) == ("batched", "batched")
    assert ExperimentSpec.parse({**no_sde.to_dict(), "trainer": "sb3"}).resolved_run_trainer() == "sb3"
    with_sde = ExperimentSpec.parse(base)
    assert (with_sde.resolved_trainer(), with_sde.resolved_run_trainer()) == ("sb3", "sb3")
    acrobot = ExperimentSpec.parse({"name": "a", "environment": "acrobot", "parameters": {"link_mass": [1.0, 1.3]}})
    assert (acrobot.resolved_trainer(), acrobot.resolved_run_trainer()) == ("batched", "sb3")


@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_spaces_do_not_depend_on_the_values(family: EnvFamily):
    envs = [family.make(values_at(family, which)) for which in ("defaults", "lows", "highs")]
    for env in envs[1:]:
        assert env.observation_space == envs[0].observation_space
        assert env.action_space == envs[0].action_space
    assert isinstance(envs[0].action_space, spaces.Box) == family.continuous


# --- gymnasium's checker ---


@pytest.mark.parametrize("which", ["defaults", "lows", "highs"])
@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_check_env_passes(family: EnvFamily, which: str):
    env = family.make(values_at(family, which)).unwrapped
    # check_env reports what it dislikes as warnings: each one fails the test unless it is a
    # known property of the original environment. Rendering is checked on its own below, as
    # the checker would also open a "human" window.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    env.close()
    expected = EXPECTED_CHECKER_WARNINGS.get(family.name, ())
    unexpected = [str(w.message) for w in caught if not any(part in str(w.message) for part in expected)]
    assert unexpected == []


@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_renders_rgb_arrays(family: EnvFamily):
    env = family.make(values_at(family, "highs"), render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    env.close()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8


# --- the defaults are the original environment ---


@pytest.mark.parametrize("family", [f for f in FAMILIES if f.name in ORIGINALS], ids=list(ORIGINALS))
def test_defaults_reproduce_the_original_environment(family: EnvFamily):
    gym_id, kwargs = ORIGINALS[family.name]
    actions = action_sequence(family)
    ours = rollout(family.make(), actions)
    original = rollout(gym.make(gym_id, **kwargs), actions)
    assert len(ours) > 10
    assert same(ours, original)


def test_continuous_acrobot_at_torques_minus_1_0_1_is_acrobot_v1():
    """The thesis's continuous acrobot: u = -1, 0, +1 give Acrobot-v1's actions 0, 1, 2 to the bit,
    and a u beyond [-1, 1] is clipped."""
    family = get_family("acrobot_continuous")
    assert family.make().action_space == spaces.Box(-1.0, 1.0, (1,), np.float32)
    discrete = action_sequence(get_family("acrobot"), n=200)
    continuous = [np.array([float(a) - 1.0], np.float32) for a in discrete]
    ours = rollout(family.make(), continuous)
    assert len(ours) > 10 and same(ours, rollout(gym.make("Acrobot-v1"), discrete))
    beyond = [np.array([3.0 * (float(a) - 1.0)], np.float32) for a in discrete]
    assert same(rollout(family.make(), beyond), ours)
    half = rollout(family.make({"torque_multiplier": 2.0}), [u * 0.5 for u in continuous])
    assert same(half, ours)  # u × τ is the torque: 0.5 × 2 = 1 × 1


@pytest.mark.parametrize("name", ["lunar_lander", "lunar_lander_continuous"])
def test_lunar_lander_wind_15_is_gymnasiums_default_wind(name: str):
    family = get_family(name)
    actions = action_sequence(family)
    ours = rollout(family.make({"wind_power": 15.0}), actions)
    original = rollout(gym.make("LunarLander-v3", continuous=family.continuous, enable_wind=True), actions)
    assert same(ours, original)
    env = family.make({"wind_power": 20.0}).unwrapped
    assert env.enable_wind and env.turbulence_power == pytest.approx(2.0)
    env = family.make({"wind_power": 0.0}).unwrapped
    assert not env.enable_wind and env.turbulence_power == 0.0


# --- every parameter takes effect ---


@pytest.mark.parametrize(
    ("family", "parameter"),
    [(f, p) for f in FAMILIES for p in f.parameters],
    ids=[f"{f.name}-{p.name}" for f in FAMILIES for p in f.parameters],
)
def test_every_parameter_changes_the_dynamics(family: EnvFamily, parameter: Parameter):
    # The middle of the range against its top, the other parameters at their defaults, the same
    # seed and the same actions: a parameter the environment never reads gives equal rollouts.
    actions = action_sequence(family)
    middle = rollout(family.make({parameter.name: (parameter.low + parameter.high) / 2}), actions)
    high = rollout(family.make({parameter.name: parameter.high}), actions)
    assert len(middle) > 1 and len(high) > 1
    assert not same(middle, high)


@pytest.mark.parametrize("name", ["lunar_lander", "lunar_lander_continuous"])
def test_lunar_lander_initial_random_scales_the_push(name: str):
    family = get_family(name)
    for seed in range(5):
        still, _ = family.make({"initial_random": 0.0}).reset(seed=seed)
        once, _ = family.make({"initial_random": 1000.0}).reset(seed=seed)
        twice, _ = family.make({"initial_random": 2000.0}).reset(seed=seed)
        assert abs(still[2]) < 1e-6  # no horizontal velocity without a push
        assert abs(once[2]) > 1e-3
        assert twice[2] == pytest.approx(2 * once[2], rel=1e-4)


def test_bipedal_walker_initial_random_scales_the_push():
    family = get_family("bipedal_walker")
    for seed in range(5):
        still, _ = family.make({"initial_random": 0.0}).reset(seed=seed)
        once, _ = family.make({"initial_random": 5.0}).reset(seed=seed)
        tenfold, _ = family.make({"initial_random": 50.0}).reset(seed=seed)
        assert abs(still[2]) < 1e-6
        assert abs(once[2]) > 1e-6
        assert tenfold[2] == pytest.approx(10 * once[2], rel=1e-3)


@pytest.mark.parametrize("name", ["lunar_lander", "bipedal_walker"])
def test_box2d_gravity_is_the_worlds(name: str):
    family = get_family(name)
    env = family.make({"gravity": -3.0}).unwrapped
    env.reset(seed=0)
    assert tuple(env.world.gravity) == (0.0, -3.0)


def test_cartpole_derived_masses_follow_the_parameters():
    env = get_family("cartpole").make({"masspole": 2.0, "length": 1.5}).unwrapped
    assert env.total_mass == pytest.approx(2.0 + env.masscart)
    assert env.polemass_length == pytest.approx(2.0 * 1.5)


# --- per-instance parameters ---


@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_instances_do_not_interfere(family: EnvFamily):
    lows, highs = values_at(family, "lows"), values_at(family, "highs")
    actions = action_sequence(family)
    low_alone = rollout(family.make(lows), actions)
    high_alone = rollout(family.make(highs), actions)
    low_together, high_together = interleaved_rollouts(family.make(lows), family.make(highs), actions)
    assert same(low_together, low_alone)
    assert same(high_together, high_alone)
    assert not same(low_alone, high_alone)


def test_gymnasium_constants_are_untouched():
    envs = [f.make(values_at(f, which)) for f in FAMILIES for which in ("lows", "highs")]
    for env in envs:
        env.reset(seed=0)
    assert AcrobotEnv.LINK_MASS_1 == 1.0 and AcrobotEnv.LINK_MASS_2 == 1.0
    assert AcrobotEnv.AVAIL_TORQUE == [-1.0, 0.0, 1.0]
    assert gym_lunar_lander.INITIAL_RANDOM == 1000.0
    assert gym_bipedal_walker.INITIAL_RANDOM == 5
    low, high = (get_family("acrobot").make(values_at(get_family("acrobot"), w)).unwrapped for w in ("lows", "highs"))
    assert (low.LINK_MASS_1, low.LINK_MASS_2, low.AVAIL_TORQUE) == (0.1, 0.1, [-0.1, 0.0, 0.1])
    assert (high.LINK_MASS_1, high.LINK_MASS_2, high.AVAIL_TORQUE) == (5.0, 5.0, [-5.0, 0.0, 5.0])
    low, high = (get_family("lunar_lander").make({"initial_random": v}).unwrapped for v in (0.0, 3000.0))
    assert (low.initial_random, high.initial_random) == (0.0, 3000.0)


@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_a_pickled_copy_keeps_the_values(family: EnvFamily):
    env = family.env_class(**values_at(family, "highs"))
    copy = pickle.loads(pickle.dumps(env))
    assert type(copy) is type(env)
    actions = action_sequence(family)
    assert same(rollout(copy, actions), rollout(env, actions))


# --- the gymnasium ids ---


@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_gym_make_by_id(family: EnvFamily):
    highs = values_at(family, "highs")
    env = gym.make(family.gym_id, **highs)
    assert isinstance(env.unwrapped, family.env_class)
    assert env.spec.max_episode_steps == family.max_episode_steps
    actions = action_sequence(family)
    assert same(rollout(env, actions), rollout(family.env_class(**highs), actions))
    assert isinstance(gym.make(f"engine.envs:{family.gym_id}").unwrapped, family.env_class)


# --- bad values ---

BAD_VALUES = {
    "above": lambda p: p.high + 1.0,
    "below": lambda p: p.low - 1.0,
    "nan": lambda p: math.nan,
    "inf": lambda p: math.inf,
    "string": lambda p: str(p.default),
    "bool": lambda p: True,
    "none": lambda p: None,
}


@pytest.mark.parametrize("case", list(BAD_VALUES))
@pytest.mark.parametrize(
    ("family", "parameter"),
    [(f, p) for f in FAMILIES for p in f.parameters],
    ids=[f"{f.name}-{p.name}" for f in FAMILIES for p in f.parameters],
)
def test_bad_values_are_rejected(family: EnvFamily, parameter: Parameter, case: str):
    value = BAD_VALUES[case](parameter)
    for make in (lambda: family.make({parameter.name: value}), lambda: family.env_class(**{parameter.name: value})):
        with pytest.raises(ParameterError) as info:
            make()
        message = str(info.value)
        assert info.value.parameter == parameter.name
        assert repr(parameter.name) in message
        assert repr(value) in message
        assert f"[{parameter.low:g}, {parameter.high:g}]" in message


@pytest.mark.parametrize("family", FAMILIES, ids=NAMES)
def test_unknown_parameters_are_rejected(family: EnvFamily):
    with pytest.raises(ParameterError) as info:
        family.make({"gravity_typo": 1.0})
    message = str(info.value)
    assert "'gravity_typo'" in message and "1.0" in message
    assert "known: " + ", ".join(p.name for p in family.parameters) in message
    with pytest.raises(ParameterError, match="'gravity_typo'"):
        family.parameter("gravity_typo")


@pytest.mark.parametrize("value", [2, np.float32(2.0), np.float64(2.0), np.int64(2)], ids=repr)
def test_numbers_of_any_numeric_type_are_accepted(value: object):
    checked = check_values(get_family("pendulum").parameters, {"m": value})
    assert checked == {"m": 2.0} and type(checked["m"]) is float


def test_numpy_bools_are_rejected():
    with pytest.raises(ParameterError, match="'m'"):
        check_values(get_family("pendulum").parameters, {"m": np.True_})


VECTORISED = {
    "pendulum": [{"g": 10.0}, {"g": 14.0, "m": 1.4, "l": 0.7}] * 3,
    "cartpole": [{"gravity": 9.8}, {"gravity": 15.0, "masspole": 0.5, "length": 1.0, "force_mag": 12.0}] * 3,
    "acrobot": [{}, {"torque_multiplier": 1.5, "link_mass": 1.3}] * 3,
    "acrobot_continuous": [{}, {"torque_multiplier": 1.5, "link_mass": 1.3}] * 3,
}


@pytest.mark.parametrize("name", list(VECTORISED))
def test_a_vectorised_family_steps_as_its_gymnasium_twins_do_to_the_bit(name):
    """3,000 random steps of 6 instances, resets included, never resynchronised: the same observations,
    rewards and episode ends, bit for bit (acrobot is chaotic, so one ulp off anywhere would grow into
    a visible difference within a few hundred steps). So the evaluations may step them, and a batched
    training steps the environments an SB3 one does.
    """
    from engine.training.batched import LoopBatchEnv

    family = get_family(name)
    combos = VECTORISED[name]
    vec, loop = family.batch_env(combos), LoopBatchEnv([family.make(c) for c in combos])
    seeds = list(range(10, 16))
    assert np.array_equal(vec.reset(seeds), loop.reset(seeds))
    rng = np.random.default_rng(0)
    episodes = 0
    for _ in range(3000):
        if family.continuous:
            actions = rng.uniform(-2.5, 2.5, (6, 1)).astype(np.float32)  # beyond the limits: both must clip
        else:
            actions = rng.integers(0, loop.single_action_space.n, 6)
        (o1, r1, te1, tr1, f1), (o2, r2, te2, tr2, f2) = vec.step(actions), loop.step(actions)
        assert np.array_equal(te1, te2) and np.array_equal(tr1, tr2)
        episodes += int((te1 | tr1).sum())
        assert np.array_equal(o1, o2) and np.array_equal(r1, r2)
        assert (f1 is None) == (f2 is None)
        if f1 is not None:  # the last observation of each episode that ended
            ended = te1 | tr1
            assert np.array_equal(f1[ended], f2[ended])
    assert episodes >= 30  # the resets were exercised


def test_squares_are_gymnasiums_pow_not_a_product():
    """The one operation where array maths and gymnasium's scalar maths part: ``x ** 2`` on a numpy scalar is
    C's ``pow``, and numpy squares an array (and on a CPU with AVX-512, raising an array to an array of 2s is not
    ``pow`` either). Checked against Python's own ``float ** 2`` (also ``pow``)."""
    from engine.envs.vector import _pow2

    x = np.random.default_rng(0).uniform(-30.0, 30.0, 20_000)
    by_python = np.array([float(v) ** 2 for v in x])
    assert np.array_equal(_pow2(x), by_python)
    assert not np.array_equal(x * x, by_python), "no value where they differ: the test would test nothing"
    u = x.astype(np.float32)
    assert np.array_equal(_pow2(u), np.array([v**2 for v in u], dtype=np.float32))  # float32 scalars: powf
    assert [_pow2(np.asarray(v)) for v in x[:2000]] == [float(v) ** 2 for v in x[:2000]]  # 0-d arrays too


def test_every_family_whose_vectorised_step_claims_the_bit_is_stepped_against_its_twin_above():
    from engine.envs import families

    exact = {f.name for f in families() if f.batch_env is not None and f.batch_env_exact}
    assert exact == set(VECTORISED)


def test_breakout_frames_are_deterministic_for_a_seed_and_stack_the_last_four():
    family = get_family("breakout")
    actions = action_sequence(family, n=60)
    a, b = rollout(family.make(), actions, seed=3), rollout(family.make(), actions, seed=3)
    assert same(a, b) and not same(a, rollout(family.make(), actions, seed=4))
    env = family.make()
    first, _ = env.reset(seed=0)
    assert first.shape == (4, 84, 84) and first.dtype == np.uint8
    nxt, *_ = env.step(0)
    assert np.array_equal(nxt[:3], first[1:])  # the stack shifts by one frame per step
    assert not np.array_equal(nxt[3], first[3])  # the ball moved


def test_breakout_pays_6_to_1_by_row_and_ends_when_the_ball_is_lost():
    env = get_family("breakout").make().unwrapped
    env.reset(seed=0)
    env.ball, env.velocity = np.array([40.0, 13.0 + 0.5]), np.array([0.0, -1.0])  # just below the top row's top
    _, reward, terminated, _, _ = env.step(0)
    assert reward == 6.0 and not env.bricks[0, 5] and not terminated
    env.ball, env.velocity = np.array([40.0, 28.5]), np.array([0.0, -1.0])  # the bottom row
    _, reward, *_ = env.step(0)
    assert reward == 1.0
    env.paddle, env.ball, env.velocity = 10.0, np.array([70.0, 82.0]), np.array([0.0, 2.0])
    *_, terminated, _, _ = env.step(0)
    assert terminated  # past the paddle, far from it
