"""Environments guarded during the work, and jobs that stall: one line naming where, never a traceback wall.

Preflight steps each combination 10 times (``tests/test_custom_envs.py``); these faults start later,
at step 20 of an episode, as a simulator that blows up mid-run does. A real ``engine run`` trains
them; the guard's own messages are checked on the fixture's environment directly.
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np
import pytest

from engine.errors import EnvironmentFailed, JobStalled, SpecError
from engine.running.executors import LocalExecutor, stall_seconds
from engine.store import Store
from engine.training.env_guard import Guarded, check_batch
from tests.conftest import run_here, write_spec
from tests.fixtures import misbehaving

WHERE = "environment tests.fixtures.misbehaving:Misbehaving-v0 (custom) at fault="


@pytest.mark.parametrize(
    ("fault", "said"),
    [
        (1, "step 20 returned an observation holding nan: it must be finite"),
        (2, "step 20 returned an observation of shape (3,), where its space has (2,)"),
        (3, "step 20 returned the reward nan: it must be finite"),
        (4, "step 20 returned the reward 1e+300: beyond ±3.4e+38, the float32 range training keeps rewards in"),
        (5, "step() raised RuntimeError: the simulator lost its state at step 20"),
    ],
    ids=[misbehaving.FAULTS[f] for f in range(1, 6)],
)
def test_the_guard_names_the_environment_the_combination_the_step_and_the_value(fault, said):
    env = Guarded(misbehaving.Misbehaving(fault, start=20), "gym:x", {"fault": float(fault)})
    env.reset(seed=0)
    for _ in range(19):  # the steps before the fault pass untouched, with their own values
        obs, reward, *_ = env.step(np.zeros(1, np.float32))
    assert reward == -1.0 and obs.shape == (2,)
    with pytest.raises(EnvironmentFailed) as caught:
        env.step(np.zeros(1, np.float32))
    assert str(caught.value).endswith(f"at fault={fault}: {said}"), str(caught.value)
    env.reset(seed=0)  # a new episode counts its steps from 1 again
    with pytest.raises(EnvironmentFailed, match=r"step 20\b"):
        for _ in range(20):
            env.step(np.zeros(1, np.float32))


def test_a_vectorised_batch_names_the_instance_that_went_wrong():
    obs, rewards = np.zeros((3, 2), np.float32), np.array([-1.0, -1.0, -1.0])
    check_batch("pendulum", [{"g": 1.0}] * 3, obs, rewards, 7)  # all finite: nothing
    obs[2, 1] = np.inf
    with pytest.raises(EnvironmentFailed, match=r"at g=12: step 7 returned an observation holding inf"):
        check_batch("pendulum", [{"g": 1.0}, {"g": 1.0}, {"g": 12.0}], obs, rewards, 7)
    rewards[0] = np.nan
    with pytest.raises(EnvironmentFailed, match=r"at g=1: step 7 returned the reward nan"):
        check_batch("pendulum", lambda i: {"g": float(i + 1)}, obs, rewards, 7)


@pytest.mark.parametrize("trainer", ["sb3", "batched"])
def test_an_environment_that_fails_mid_run_fails_its_experiment_with_one_line(tmp_path, trainer):
    """The probe's case: 58-213 lines of traceback and a 3.6 kB error stored. Now one line on the terminal
    and in the store, naming the environment, the combination, the step and the value; the traceback
    goes to the store's worker log."""
    store = tmp_path / "store"
    fault = 5 if trainer == "sb3" else 1
    spec = {**misbehaving.spec(fault, start=20), "trainer": trainer}
    proc = run_here("run", str(write_spec(tmp_path, spec)), "--store", str(store), check=False)
    said = "step() raised RuntimeError: the simulator lost its state" if fault == 5 else "returned an observation"
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert lines[0].startswith(f"experiment 1 failed: {WHERE}{fault}: ") and said in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr and "worker.log" in lines[1], proc.stderr
    assert all(" steps " in line for line in lines[2:]), proc.stderr  # the rest: the progress bars as they stood
    (experiment,) = Store(store).experiments()
    assert experiment["status"] == "failed" and experiment["error"] == lines[0].removeprefix("experiment 1 failed: ")
    log = (store / "worker.log").read_text()
    assert "Traceback (most recent call last)" in log and said in log, log[-2000:]


def test_a_job_whose_environment_hangs_is_stopped_and_its_experiment_fails_naming_it(tmp_path):
    """The probe's case: a step() that sleeps 30 s once kept a run at "evaluate 2/4" for 300 s with no word."""
    store = tmp_path / "store"
    spec = write_spec(tmp_path, misbehaving.spec(6, start=20, sleep=600.0))
    began = time.monotonic()
    proc = run_here("run", str(spec), "--store", str(store), "--workers", "2", "--stall-seconds", "8", check=False)
    took = time.monotonic() - began
    assert proc.returncode == 1, proc.stderr
    line = proc.stderr.strip().splitlines()[0]
    assert "TrainJob" in line and "at fault=6" in line and "no progress for " in line, proc.stderr
    assert "raise CURRIGRAPH_STALL_SECONDS (now 8)" in line, line
    assert took < 300, f"the hang was cut short by the stall limit, not waited out ({took:.0f} s)"
    (experiment,) = Store(store).experiments()
    assert experiment["status"] == "failed" and "no progress for " in experiment["error"]
    assert "\n" not in experiment["error"]


def test_a_pool_job_silent_past_the_limit_is_stopped_where_a_shorter_silence_goes_on():
    executor = LocalExecutor(2, stall=3.0)
    try:
        assert [r for _, r in executor.run(time.sleep, [1.0, 1.0])] == [None, None], "silent, but under the limit"
        began = time.monotonic()
        with pytest.raises(JobStalled, match=r"^float: no progress for [34] s"):
            list(executor.run(time.sleep, [60.0]))
        assert time.monotonic() - began < 30
    finally:
        executor.abort()


@pytest.mark.parametrize("raw", ["abc", "-1", "nan", "1e12"])
def test_a_stall_limit_that_is_no_number_of_seconds_is_refused_naming_the_setting(raw, monkeypatch):
    monkeypatch.setenv("CURRIGRAPH_STALL_SECONDS", raw)
    with pytest.raises(SpecError, match=r"CURRIGRAPH_STALL_SECONDS: .* is not a number of seconds from 0"):
        stall_seconds()
    with pytest.raises(SpecError, match=r"--stall-seconds: .* is not a number of seconds"):
        stall_seconds(raw)
    monkeypatch.setenv("CURRIGRAPH_STALL_SECONDS", "")
    assert stall_seconds() == 300.0 and stall_seconds(0) == 0.0


def test_gymnasium_accepts_the_guard_as_a_wrapper():
    env = Guarded(gym.make("Pendulum-v1"), "pendulum", {})
    obs, _ = env.reset(seed=3)
    twin = gym.make("Pendulum-v1")
    assert np.array_equal(obs, twin.reset(seed=3)[0]), "the guard changes nothing it lets through"
    assert env.observation_space == twin.observation_space and env.unwrapped.spec.id == "Pendulum-v1"
