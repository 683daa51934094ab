"""The batched PPO trainer against stable-baselines3 itself.

One update on the same rollout buffer, from the same weights, with the same minibatch
order, must give SB3's loss terms, gradients and weights to floating-point tolerance: the
expected values come from running SB3's own ``PPO.train``.
"""

from __future__ import annotations

import contextlib
import io
import math
import signal
import sqlite3
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import CallbackList

from engine.envs import get_family
from engine.errors import SpecError
from engine.running.executors import split_even
from engine.spec import ExperimentSpec, keys
from engine.spec.keys import grid_keys
from engine.store import Store
from engine.training import batched
from engine.training.sb3 import build_model, make_vec_env
from tests.conftest import PINNED_SPEC, ROOT, TINY_SPEC, run_here, without_clock, write_spec


def sb3_after_one_rollout(environment: str, hp: dict, n_envs: int, seed: int = 3) -> PPO:
    """An SB3 PPO agent that has collected one rollout and not trained on it yet."""
    env = make_vec_env(environment, {}, n_envs, seed)
    model = build_model("PPO", env, hp, seed)
    total, callback = model._setup_learn(model.n_steps * n_envs, CallbackList([]))
    callback.on_training_start(locals(), globals())
    assert model.collect_rollouts(model.env, callback, model.rollout_buffer, n_rollout_steps=model.n_steps)
    return model


def batch_from(model: PPO) -> dict[str, torch.Tensor]:
    """SB3's rollout buffer as the batched trainer's (1, R, ...) tensors, in SB3's flattened order."""
    buf = model.rollout_buffer
    flat = {
        "observations": buf.observations,
        "actions": buf.actions,
        "values": buf.values,
        "log_probs": buf.log_probs,
        "advantages": buf.advantages,
        "returns": buf.returns,
    }
    out = {}
    for k, v in flat.items():
        v = buf.swap_and_flatten(v.copy())  # (S, E, ...) -> (E * S, ...)
        if k in ("values", "log_probs", "advantages", "returns") or (k == "actions" and not batched_continuous(model)):
            v = v.reshape(len(v))
        out[k] = torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32)).unsqueeze(0)
    return out


def batched_continuous(model: PPO) -> bool:
    return isinstance(model.action_space, gym.spaces.Box)


CASES = {
    "pendulum (Gaussian)": ("pendulum", {"use_sde": False, "n_steps": 64, "batch_size": 32, "n_epochs": 3}, 2),
    "cartpole (categorical)": ("cartpole", {"n_steps": 32, "batch_size": 48, "n_epochs": 2}, 4),
    "acrobot, value clipping and entropy": (
        "acrobot",
        {"n_steps": 32, "batch_size": 64, "n_epochs": 2, "clip_range_vf": 0.1, "ent_coef": 0.01, "vf_coef": 0.7},
        4,
    ),
}


@pytest.mark.parametrize("case", CASES, ids=list(CASES))
def test_one_update_matches_sb3_ppo_train_on_the_same_buffer(case):
    environment, overrides, n_envs = CASES[case]
    hp = {**get_family(environment).hyperparameters["PPO"], **overrides}
    model = sb3_after_one_rollout(environment, hp, n_envs)
    settings = batched.PPOSettings.parse(hp)
    agents = batched.BatchedAgents(settings, model.observation_space.shape[0], model.action_space, [0])
    batched.load_state_dict(agents, 0, model.policy.state_dict())
    batch = batch_from(model)
    size = batch["advantages"].shape[1]

    orders = np.random.RandomState(1234)  # SB3 draws each epoch's order with np.random.permutation
    np.random.seed(1234)
    model.train()
    terms = agents.update(batch, lambda: orders.permutation(size)[None])

    logged = model.logger.name_to_value
    assert float(terms["policy"].mean()) == pytest.approx(logged["train/policy_gradient_loss"], abs=1e-6)
    assert float(terms["value"].mean()) == pytest.approx(logged["train/value_loss"], rel=1e-5, abs=1e-6)
    assert float(terms["entropy"].mean()) == pytest.approx(logged["train/entropy_loss"], rel=1e-5, abs=1e-6)
    assert float(terms["loss"][-1, 0]) == pytest.approx(logged["train/loss"], rel=1e-5, abs=1e-6)
    (row,) = batched._metric_rows(agents, terms, batch, [0], size, 0.0)  # the row the store keeps, by SB3's tags
    for tag in ("train/approx_kl", "train/clip_fraction", "train/explained_variance", "train/std"):
        if tag in logged or tag in row:
            assert row[tag] == pytest.approx(logged[tag], rel=1e-4, abs=1e-6), tag
    sb3 = dict(model.policy.named_parameters())
    ours = batched.agent_state_dict(agents, 0)
    assert set(ours) == set(sb3)
    for name, p in sb3.items():  # the weights after every Adam step
        torch.testing.assert_close(ours[name], p.detach(), rtol=1e-4, atol=1e-6, msg=name)
    grads = agent_grads(agents)  # the last minibatch's gradients, after clipping
    for name, p in sb3.items():
        torch.testing.assert_close(grads[name], p.grad, rtol=1e-3, atol=1e-6, msg=f"gradient of {name}")


class SB3Streams(batched.Streams):
    """The random numbers SB3 draws: an action as torch's ``Normal.rsample`` or ``Categorical.sample``
    draws it, an epoch's order as ``np.random.permutation``; from generators seeded as the test seeds
    SB3's global ones (the batched trainer's own set-up draws from the global ones meanwhile). Every
    agent of the batch (here one, and its twin) gets the same draws."""

    def __init__(self, seeds):
        super().__init__(seeds)
        self.torch = torch.Generator().manual_seed(123)
        self.numpy = np.random.RandomState(456)

    def gaussian(self, mean, std):
        noise = torch.empty(mean.shape[1:]).normal_(generator=self.torch)  # Normal.rsample's eps
        return mean + std * noise

    def categorical(self, logits):
        probs = torch.distributions.Categorical(logits=logits[0]).probs
        return torch.multinomial(probs, 1, True, generator=self.torch).T.reshape(-1).expand(logits.shape[:2])

    def orders(self, size):
        return np.repeat(self.numpy.permutation(size)[None], len(self.rngs), 0)


WHOLE_RUNS = {  # each passes a time-limit cut (the bootstrap) within its rollouts
    "acrobot_continuous at the thesis target (Gaussian)": (
        "acrobot_continuous",
        {"torque_multiplier": 0.6, "link_mass": 1.3},
        {},
        2,
        3,
    ),
    "pendulum (Gaussian)": ("pendulum", {"g": 14.0}, {"use_sde": False, "n_steps": 128, "batch_size": 64}, 2, 3),
    "cartpole (categorical)": ("cartpole", {}, {"n_steps": 256, "batch_size": 64, "n_epochs": 3}, 2, 3),
}


@pytest.mark.parametrize("case", WHOLE_RUNS, ids=list(WHOLE_RUNS))
def test_a_whole_run_reproduces_sb3_learn_when_both_draw_the_same_random_numbers(case):
    """From SB3's initial weights and SB3's random numbers, ``train_schedules`` gives the weights of SB3's
    own ``learn`` after several updates: the rollouts (sampling, clipping to the bounds, the bootstrap at
    time-limit cuts, GAE), the minibatches, per-agent gradient clipping and Adam across updates are SB3's.
    So the trainers part only in which random numbers they draw: the expected weights are SB3's."""
    environment, combination, overrides, n_envs, updates = WHOLE_RUNS[case]
    hp = {**get_family(environment).hyperparameters["PPO"], **overrides}
    model = build_model("PPO", make_vec_env(environment, combination, n_envs, 3), hp, 3)
    start = io.BytesIO()
    model.save(start)
    steps = updates * model.n_steps * n_envs
    torch.manual_seed(123)
    np.random.seed(456)
    model.learn(total_timesteps=steps)

    schedule = batched.Schedule(((combination,) * n_envs,), 3, steps)
    (run,) = batched.train_schedules(
        environment, [schedule], hp, n_envs, initial={0: start.getvalue()}, streams=SB3Streams
    )
    assert run.timesteps == steps
    ours = PPO.load(io.BytesIO(run.model), device="cpu").policy.state_dict()
    theirs = model.policy.state_dict()
    moved = max(float((theirs[k] - batched.policy_state(start.getvalue())[k]).abs().max()) for k in theirs)
    assert moved > 1e-3, "the weights must have moved for the comparison to mean anything"
    for name, weight in theirs.items():
        torch.testing.assert_close(ours[name], weight, rtol=1e-4, atol=1e-5, msg=name)


def test_the_default_streams_draw_each_agents_numbers_from_its_own_seed():
    """An agent's draws do not depend on the batch it is in: agent 7's are the same beside 3 as beside 9."""
    a, b = batched.Streams([3, 7]), batched.Streams([9, 7, 11])
    mean, std = torch.zeros(3, 4, 2), torch.ones(3, 1, 2)
    assert torch.equal(a.gaussian(mean[:2], std[:2])[1], b.gaussian(mean, std)[1])
    assert np.array_equal(a.orders(10)[1], b.orders(10)[1])
    assert not np.array_equal(a.orders(10)[0], a.orders(10)[1])


def agent_grads(agents: batched.BatchedAgents) -> dict[str, torch.Tensor]:
    """Agent 0's gradients under SB3's names (the same mapping as its weights)."""
    saved = agents.flat.clone()
    agents.flat.copy_(agents.flat_grad)
    grads = batched.agent_state_dict(agents, 0)
    agents.flat.copy_(saved)
    return grads


def test_gradient_clipping_is_per_agent():
    """Two identical agents, one with an enormous value error: only its gradient is clipped."""
    space = get_family("cartpole").make({}).action_space
    rng = np.random.default_rng(0)
    mb = {
        "observations": torch.from_numpy(rng.standard_normal((1, 8, 4), dtype=np.float32)).repeat(2, 1, 1),
        "actions": torch.from_numpy(rng.integers(0, 2, (1, 8)).astype(np.float32)).repeat(2, 1),
        "values": torch.zeros(2, 8),
        "log_probs": torch.full((2, 8), -0.7),
        "advantages": torch.from_numpy(rng.standard_normal((1, 8), dtype=np.float32)).repeat(2, 1),
        "returns": torch.zeros(2, 8),
    }
    mb["returns"][1] = 1e4  # agent 1's value loss, and so its gradient norm, is enormous

    def agents(max_grad_norm: float) -> batched.BatchedAgents:
        settings = batched.PPOSettings(batch_size=8, n_epochs=1, max_grad_norm=max_grad_norm)
        return batched.BatchedAgents(settings, 4, space, [1, 1])  # one seed: identical weights

    free = agents(math.inf)
    norms = free.step({k: v.clone() for k, v in mb.items()})["norm"]
    limit = 2 * float(norms[0])
    assert float(norms[1]) > 100 * limit
    clipped = agents(limit)
    clipped.step(mb)
    for c, f in zip(clipped.grads(), free.grads(), strict=True):
        torch.testing.assert_close(c[0], f[0])  # agent 0: below the limit, untouched
    norm1 = torch.stack([g[1].pow(2).sum() for g in clipped.grads()]).sum().sqrt()
    assert float(norm1) == pytest.approx(limit, rel=1e-4)  # agent 1: scaled down to the limit


INDEPENDENCE = {
    "pendulum": ({"use_sde": False, "n_steps": 64, "batch_size": 32, "n_epochs": 2}, "g", [10.0, 12.0, 14.0, 9.0]),
    "cartpole": ({"n_steps": 16, "batch_size": 32, "n_epochs": 2}, "gravity", [9.8, 15.0, 12.0, 5.0]),
    "acrobot": ({"n_steps": 32, "batch_size": 64, "n_epochs": 2}, "link_mass", [1.0, 1.2, 0.8, 1.4]),
}


@pytest.mark.parametrize("environment", list(INDEPENDENCE))
def test_an_agent_learns_the_same_alone_or_in_any_batch(environment):
    """Independence, to the bit: agent (combination, seed) gives the same curve and weights alone, first
    in a batch of 2, or third in a batch of 4. So no key, resume or worker count depends on its batch-mates."""
    overrides, name, values = INDEPENDENCE[environment]
    hp = {**get_family(environment).hyperparameters["PPO"], **overrides}
    combos = [{name: v} for v in values]
    me, seed = combos[0], 7

    def run(batch_combos, batch_seeds, at):
        out = batched.train_batch(environment, batch_combos, batch_seeds, hp, 2, 512)
        return out[at]

    alone = run([me], [seed], 0)
    first_of_two = run([me, combos[1]], [seed, 8], 0)
    third_of_four = run([combos[1], combos[2], me, combos[3]], [3, 4, seed, 5], 2)
    assert len(alone[1]) > 2 or environment != "cartpole"
    for other in (first_of_two, third_of_four):
        assert other[0] == alone[0] == 512 and other[1] == alone[1]
        a, b = (PPO.load(io.BytesIO(r[2])).policy.state_dict() for r in (alone, other))
        for key in a:
            assert torch.equal(a[key], b[key]), key


def test_the_orthogonal_init_has_sb3s_gains():
    env = get_family("pendulum").make({})
    agents = batched.BatchedAgents(batched.PPOSettings(), 3, env.action_space, [0, 1])
    w = agents.pi_layers[1][0][0]  # (64, 64), gain √2: an orthogonal matrix times √2
    torch.testing.assert_close(w.T @ w, 2 * torch.eye(64), atol=1e-4, rtol=0)
    head = agents.action_head[0][0]  # (64, 1), gain 0.01: a unit column times 0.01
    assert float(head.detach().norm()) == pytest.approx(0.01, rel=1e-4)
    assert not torch.equal(agents.pi_layers[0][0][0], agents.pi_layers[0][0][1])  # each agent its own draw
    assert float(agents.pi_layers[0][1].abs().max()) == 0.0 and float(agents.log_std.abs().max()) == 0.0


@pytest.mark.parametrize(
    ("hp", "field"),
    [
        ({"use_sde": True}, "hyperparameters.use_sde"),
        ({"target_kl": 0.01}, "hyperparameters.target_kl"),
        ({"policy_kwargs": {"squash_output": True}}, "hyperparameters.policy_kwargs.squash_output"),
    ],
)
def test_what_the_batched_trainer_does_not_do_is_refused_by_name(hp, field):
    with pytest.raises(batched.Unsupported) as err:
        batched.PPOSettings.parse(hp)
    assert err.value.field == field and "sb3" in str(err.value)


def test_the_exported_zip_is_an_sb3_ppo_that_acts_like_the_batched_agent():
    hp = {"n_steps": 32, "batch_size": 64, "n_epochs": 1}
    agents_out = batched.train_batch("acrobot", [{}], [5], hp, 2, 64)
    model = PPO.load(io.BytesIO(agents_out[0][2]), device="cpu")
    env = get_family("acrobot").make({})
    settings = batched.PPOSettings.parse(hp)
    agents = batched.BatchedAgents(settings, 6, env.action_space, [0])
    batched.load_state_dict(agents, 0, model.policy.state_dict())
    obs = np.stack([env.reset(seed=i)[0] for i in range(20)]).astype(np.float32)
    with torch.no_grad():
        head, values = agents.forward(torch.from_numpy(obs)[None])
        sb3_values = model.policy.predict_values(torch.from_numpy(obs)).squeeze(-1)
    torch.testing.assert_close(values[0], sb3_values, rtol=1e-5, atol=1e-6)
    actions, _ = model.predict(obs, deterministic=True)
    assert np.array_equal(head[0].argmax(-1).numpy(), actions)


# --- in the product: the spec, the keys and the pipeline ------------------------------------

BATCHED_SPEC = {**TINY_SPEC, "name": "tiny batched pendulum", "trainer": "batched", "seeds": [0, 1, 2]}


def test_an_experiment_trains_its_grid_batched_and_the_numbers_do_not_depend_on_the_workers(tmp_path):
    """``trainer: batched`` end to end, with 1 worker (a batch of 12) and 2 (two of 6): the same numbers.

    Its curriculum runs (3) and vanilla and domain-randomization runs (9) train batched too, split 3 / 2 + 1 and
    9 / 5 + 4. A third run,
    killed while its vanilla batch trains and then resumed, ends with the same numbers too."""
    spec_path = write_spec(tmp_path, BATCHED_SPEC)
    stores = {w: tmp_path / f"store{w}" for w in (1, 2)}
    for workers, store in stores.items():
        run_here("run", str(spec_path), "--store", str(store), "--workers", str(workers))
    killed = tmp_path / "killed"
    proc = subprocess.Popen(
        [sys.executable, "-m", "engine", "run", str(spec_path), "--store", str(killed), "--workers", "1"],
        cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    # The stage's one batch lasts about 2 s here, and a batch reports its steps at most once a second, so a live
    # row is a race to catch; the stage's progress row, written when its batch is sent, is not. Half a second
    # later the batch is training, and its results come only at its end (checked below: none is stored).
    deadline, in_flight = time.monotonic() + 120, 0
    while time.monotonic() < deadline and not in_flight and proc.poll() is None:
        time.sleep(0.05)
        with contextlib.suppress(sqlite3.OperationalError):  # not made yet, or busy
            db = sqlite3.connect(killed / "store.db")
            query = "SELECT COUNT(*) FROM progress WHERE stage = 'vanilla' AND done = 0 AND total > 0"
            in_flight = db.execute(query).fetchone()[0]
            db.close()
    time.sleep(0.5)
    proc.send_signal(signal.SIGKILL)
    proc.communicate()
    assert in_flight, "the run should be killed while its vanilla batch trains"
    with Store(killed) as store:
        assert not [k for k in store.runs(1) if k[1] != "curriculum"], "killed before a vanilla run was stored"
    run_here("run", str(spec_path), "--store", str(killed), "--workers", "1")
    with Store(stores[1]) as one, Store(killed) as resumed:
        assert {k: without_clock(r) for k, r in resumed.runs(1).items()} == {
            k: without_clock(r) for k, r in one.runs(1).items()
        }
    spec = ExperimentSpec.from_file(spec_path)
    keys = grid_keys(spec)
    assert len(keys) == 12
    with Store(stores[1]) as one, Store(stores[2]) as two:
        assert one.experiment(1)["status"] == two.experiment(1)["status"] == "done"
        a, b = one.trainings(keys.values()), two.trainings(keys.values())
        assert set(a) == set(b) == set(keys.values())
        for k in keys.values():
            assert a[k]["curve"] == b[k]["curve"] and a[k]["timesteps"] == b[k]["timesteps"] == 256
        assert one.experiment(1)["summary"] == two.experiment(1)["summary"]  # evaluations, paths, runs: the same
        runs_one, runs_two = one.runs(1), two.runs(1)
        assert len(runs_one) == 12 and set(runs_one) == set(runs_two)
        for kind in runs_one:
            assert without_clock(runs_one[kind]) == without_clock(runs_two[kind]), kind
            assert runs_one[kind]["trainer"] == "batched"
        assert all(len(runs_one[(s, "curriculum")]["phase_starts"]) >= 1 for s in (0, 1, 2))
    sb3 = grid_keys(ExperimentSpec.parse({**BATCHED_SPEC, "trainer": "sb3"}))
    assert not set(sb3.values()) & set(keys.values())  # the trainer is part of the key


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"hyperparameters": {"use_sde": True}}, "hyperparameters.use_sde", "gSDE"),
        ({"hyperparameters": {"use_sde": False, "target_kl": 0.02}}, "hyperparameters.target_kl", "KL"),
        ({"algorithm": "SAC", "hyperparameters": {}}, "trainer", "PPO only"),
    ],
)
def test_a_spec_the_batched_trainer_cannot_train_is_refused_naming_the_field(change, field, words):
    with pytest.raises(SpecError) as err:
        ExperimentSpec.parse({**BATCHED_SPEC, **change})
    assert [f for f, _ in err.value.issues] == [field]
    assert words in err.value.issues[0][1]


def test_the_default_trainer_is_the_familys_where_it_can_train_the_spec(monkeypatch):
    import dataclasses

    from engine import envs

    family = envs.get_family("pendulum")
    monkeypatch.setitem(envs._FAMILIES, "pendulum", dataclasses.replace(family, trainer="batched"))
    plain = {k: v for k, v in BATCHED_SPEC.items() if k != "trainer"}
    assert ExperimentSpec.parse(plain).resolved_trainer() == "batched"
    with_sde = {**plain, "hyperparameters": {**plain["hyperparameters"], "use_sde": True}}
    assert ExperimentSpec.parse(with_sde).resolved_trainer() == "sb3"  # gSDE: only sb3 can
    assert ExperimentSpec.parse({**plain, "trainer": "sb3"}).resolved_trainer() == "sb3"


@pytest.mark.parametrize(
    ("n", "parts", "most", "sizes"),
    [(12, 2, 128, [6, 6]), (9, 2, 128, [5, 4]), (1, 2, 128, [1]), (300, 2, 128, [100, 100, 100]), (0, 2, 8, [])],
)
def test_a_grid_is_split_into_near_equal_batches_one_per_worker_none_too_big(n, parts, most, sizes):
    groups = split_even(list(range(n)), parts, most)
    assert [len(g) for g in groups] == sizes
    assert [i for g in groups for i in g] == list(range(n))


def test_a_batched_key_names_the_trainer_and_is_shared_by_grids_that_hold_the_combination():
    spec = ExperimentSpec.parse(BATCHED_SPEC)
    wider = ExperimentSpec.parse({**BATCHED_SPEC, "parameters": {"g": [10.0, 14.0, 18.0], "m": [1.0, 1.4]}})
    shared = {"g": 10.0, "m": 1.0}
    assert keys.training_key(spec, shared, 0) == keys.training_key(wider, shared, 0)  # reused, as with sb3
    sb3 = ExperimentSpec.parse({**BATCHED_SPEC, "trainer": "sb3"})
    assert keys.training_key(sb3, shared, 0) != keys.training_key(spec, shared, 0)


def test_a_spec_without_a_trainer_keeps_its_hash_so_stored_experiments_still_resume():
    """The hash ``TINY_SPEC`` (``PINNED_SPEC`` now) had before ``trainer`` existed (computed at commit 32fd8ca)."""
    assert ExperimentSpec.parse(PINNED_SPEC).spec_hash == "85039e4b980c707a"
    assert ExperimentSpec.parse({**PINNED_SPEC, "trainer": "sb3"}).spec_hash != "85039e4b980c707a"


def test_early_stop_ends_each_agent_where_the_sb3_trainer_ends_it():
    """The grid's plateau rule: with a gain no curve can make, training ends after ``patience`` stale rollouts,
    at the first step of the next one, as ``training.EarlyStop`` ends an SB3 run (the expected value)."""
    from engine.training.jobs import TrainJob
    from engine.training.sb3 import train_grid

    # 64 steps per env per rollout: every rollout ends episodes (random cartpole episodes last 10-40 steps)
    hp = {**get_family("cartpole").hyperparameters["PPO"], "n_steps": 64, "batch_size": 64, "n_epochs": 1}
    job = TrainJob(
        "k", "cartpole", {}, "PPO", hp, 4, 4096, 0, patience=2, min_timesteps=0, min_delta=1e9, last_episodes=2
    )
    sb3 = train_grid(job)
    (ours,) = batched.train_jobs([job])
    assert sb3.timesteps == 3 * 256 + 4  # 3 rollouts (the best, then 2 stale), then one step of 4 envs
    assert ours.timesteps == sb3.timesteps
    assert ours.curve and all(step <= ours.timesteps for step, _ in ours.curve)
    late = batched.train_jobs([TrainJob(**{**job.__dict__, "min_timesteps": 1024})])[0]
    assert late.timesteps >= 1024 > ours.timesteps  # never before min_timesteps


def test_without_orthogonal_init_weights_and_biases_are_drawn_as_torchs_linear_layers_draws_them():
    """``ortho_init: false`` keeps torch's ``nn.Linear`` init in SB3: weights and biases uniform in ±1/√fan_in.
    The batched agents drew the weights so but set the biases to zero."""
    hp = {**get_family("pendulum").hyperparameters["PPO"], "use_sde": False, "policy_kwargs": {"ortho_init": False}}
    space = get_family("pendulum").make({}).action_space
    agents = batched.BatchedAgents(batched.PPOSettings.parse(hp), 3, space, list(range(16)))
    sb3 = build_model("PPO", make_vec_env("pendulum", {}, 1, 0), hp, 0).policy.state_dict()
    ours = batched.agent_state_dict(agents, 0)
    assert set(ours) == set(sb3)
    for name in [k for k in sb3 if k.endswith(".bias")]:
        fan_in = sb3[name.replace(".bias", ".weight")].shape[1]
        bound = 1 / math.sqrt(fan_in)
        drawn = torch.stack([batched.agent_state_dict(agents, i)[name] for i in range(16)]).flatten()
        assert float(drawn.abs().max()) <= bound and float(sb3[name].abs().max()) <= bound, name
        # uniform on ±bound has standard deviation bound/√3: 16 agents' draws agree with it, as SB3's do
        assert float(drawn.std()) == pytest.approx(bound / math.sqrt(3), rel=0.35), name
    assert len({float(v) for v in drawn}) == len(drawn), "every agent draws its own biases"
