"""Evaluations, side by side: SB3's ``predict`` against ``training.deterministic_actions`` (the same actions),
and (``--step``) one gymnasium environment per episode against the family's vectorised step.

An evaluation plays ``EPISODES`` deterministic episodes of one model on each of ``COMBINATIONS``
combinations (``training.evaluate_job``, what the pipeline's evaluate stage runs): each step is
one forward pass for the episodes still running, and one step of each environment. This runs the
same job both ways, in one process on one core, in rounds that alternate the two (``--repeat``,
default 3), and prints the best of each: the env steps per second and the ratio. It also checks
that both ways return the same returns, to the bit.

With ``--step``, both ways act through ``deterministic_actions``; one steps a gymnasium environment
per episode (``evaluate_episodes``' loop), the other every episode of every combination in one
numpy step (``training.evaluate_combinations``, where the family has ``batch_env``). Families
without a vectorised step are skipped.

Run: ``python -m benchmarks.eval_bench [--step] [--write docs/benchmarks.md]`` (about 2 minutes)
"""

from __future__ import annotations

import argparse
import io
import time
from pathlib import Path

import torch

from engine.envs import get_family
from engine.training import sb3 as training

FAMILIES = ("pendulum", "acrobot_continuous", "cartpole", "lunar_lander")
EPISODES = 5
COMBINATIONS = 4
SECTION = "## Evaluations: one forward pass without SB3's per-call overhead"
PROTOCOL = (
    f"One `training.evaluate_job` per family ({EPISODES} episodes on each of {COMBINATIONS} combinations of the "
    "family's first parameter, a PPO model with the family's settings trained for 2 rollouts), in one process on "
    "one core, alternating `model.predict` (before) and `training.deterministic_actions` (after) in rounds; the "
    "best round of each. Both return the same returns, to the bit (checked in the run and by "
    "`tests/test_training.py::test_deterministic_actions_are_sb3s_predict_bit_for_bit`)."
)


STEP_SECTION = "## Evaluations: every episode in one vectorised step"
STEP_PROTOCOL = (
    f"One `training.evaluate_job` per family ({EPISODES} episodes on each of {COMBINATIONS} combinations of the "
    "family's first parameter, a PPO model with the family's settings trained for 2 rollouts), in one process on "
    "one core, alternating one gymnasium environment per episode (before) and the family's vectorised step for "
    "every episode at once (after, `training.evaluate_combinations`) in rounds; the best round of each. Both act "
    "through `training.deterministic_actions` on each combination's running episodes, and return the same "
    "returns, to the bit (checked in the run and by `tests/test_training.py::"
    "test_evaluating_several_combinations_at_once_gives_gymnasiums_numbers_to_the_bit`)."
)


def _job(environment: str) -> training.EvalJob:
    family = get_family(environment)
    hp = {**family.hyperparameters.get("PPO", {}), "use_sde": False}
    env = training.make_vec_env(environment, {}, family.n_envs, 0)
    model = training.build_model("PPO", env, hp, 0, family.policy)
    model.learn(2 * model.n_steps * family.n_envs)
    buffer = io.BytesIO()
    model.save(buffer)
    first = family.parameters[0]
    combos = [
        {first.name: first.default + k * (first.high - first.default) / (2 * COMBINATIONS)} for k in range(COMBINATIONS)
    ]
    return training.EvalJob("bench", buffer.getvalue(), environment, "PPO", combos, EPISODES, 10_000)


def _timed(job: training.EvalJob, lean: bool) -> tuple[float, list]:
    chosen = training.deterministic_actions
    if not lean:  # the evaluation as it was: SB3's predict on every step
        training.deterministic_actions = lambda model: lambda obs: model.predict(obs, deterministic=True)[0]
    try:
        began = time.perf_counter()
        out = training.evaluate_job(job)
        seconds = time.perf_counter() - began
    finally:
        training.deterministic_actions = chosen
    steps = sum(sum(lengths) for _, lengths in out)
    return steps / seconds, out


def _timed_step(job: training.EvalJob, vectorised: bool) -> tuple[float, list]:
    family = get_family(job.environment)
    batch_env = family.batch_env
    if not vectorised:  # one gymnasium environment per episode, as every evaluation stepped before
        object.__setattr__(family, "batch_env", None)
    try:
        began = time.perf_counter()
        out = training.evaluate_job(job)
        seconds = time.perf_counter() - began
    finally:
        object.__setattr__(family, "batch_env", batch_env)
    return sum(sum(lengths) for _, lengths in out) / seconds, out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--families", nargs="*", default=None)
    parser.add_argument("--step", action="store_true", help="gymnasium environments against the vectorised step")
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--write", type=Path, help="record the table in this Markdown file")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    families = args.families or [f for f in FAMILIES if not args.step or get_family(f).batch_env is not None]
    timed = _timed_step if args.step else _timed
    lines = [
        "| family | env steps per evaluation | "
        + (
            "gymnasium envs: steps/s | vectorised step: steps/s"
            if args.step
            else "predict: steps/s | deterministic_actions: steps/s"
        )
        + " | ratio | same |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for environment in families:
        job = _job(environment)
        best = {False: 0.0, True: 0.0}
        results = {}
        for i in range(args.repeat):
            for lean in (False, True) if i % 2 == 0 else (True, False):
                rate, out = timed(job, lean)
                best[lean] = max(best[lean], rate)
                results[lean] = out
        steps = sum(sum(lengths) for _, lengths in results[True])
        same = "yes" if results[True] == results[False] else "**no**"
        row = (
            f"| {environment} | {steps:,} | {best[False]:,.0f} | {best[True]:,.0f} | "
            f"{best[True] / best[False]:.2f}× | {same} |"
        )
        lines.append(row)
        print(row, flush=True)
    if args.write:
        from benchmarks.render_bench import write_section

        section, protocol = (STEP_SECTION, STEP_PROTOCOL) if args.step else (SECTION, PROTOCOL)
        write_section(args.write, section, "benchmarks.eval_bench", argv, protocol, "\n".join(lines))


if __name__ == "__main__":
    main()
