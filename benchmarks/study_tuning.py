"""Which value set does each study environment get? The value rule of ``docs/study-protocol.md`` (issue 33 #2).

A benchmark (a script, not a test): ``python -m benchmarks.study_tuning --env pendulum``. It carries out the
protocol's section "Reachable targets: the rule for choosing values", which was committed before any of
these runs; read that first. In short, each environment takes the first of its written candidates (a value
set easy → hard, its target the last values) that passes two tests on the tuning seeds 200-204, at scale 1
(Breakout at its ``SCALES`` entry):

1. **Hard:** vanilla at t on the target reaches T (scored on the held-out episodes, as the study scores its
   runs) on at most 1 of the 5 seeds.
2. **Reachable:** pendulum: the energy bound of ``benchmarks/pendulum_reach.py`` is at least 0 at the target
   and its swing-up controller reaches T from more than 50 % of its starts; every other environment: a vanilla
   run of 4 × t on the target reaches T on at least 3 of the 5 seeds.

A candidate that fails one test is not given the other (its outcome cannot change): pendulum's cheap controller
test goes first, elsewhere the cheaper hard test. Vanilla runs train with SB3 (no family's batched runs are
shown equivalent yet, ``docs/trainer-equivalence-protocol.md``), with the study's settings for that
environment (``studies/thesis.yaml``) and only the values replaced. Every finished seed is saved at once in
``benchmarks/results/study_tuning_runs.json``, so a killed pass resumes; ``--write`` puts the evidence in
``docs/study-protocol-tuning.md``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import multiprocessing
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
STUDY = ROOT / "studies" / "thesis.yaml"
RUNS = ROOT / "benchmarks" / "results" / "study_tuning_runs.json"
"""Every finished tuning seed, by ``environment/candidate/test/seed``: the resumable record."""
OUT = ROOT / "docs" / "study-protocol-tuning.md"
PROTOCOL = "docs/study-protocol.md"
TUNING_SEEDS = (200, 201, 202, 203, 204)
HARD_MOST = 1
"""The hard test passes when at most this many tuning seeds' vanilla runs at t reach T."""
REACH_LEAST = 3
"""The reachable test (a vanilla run of 4 × t) passes when at least this many reach T."""
REACH_FACTOR = 4
CONTROLLER_SHARE = 0.5
"""Pendulum's reachable test: the controller reaches T from more than this share of its starts."""

_LANDER = (
    {"gravity": [-6.0, -9.0, -11.5], "initial_random": [0.0, 1000.0, 2000.0]},
    {"gravity": [-6.0, -8.0, -10.0], "initial_random": [0.0, 750.0, 1500.0]},
    {"gravity": [-6.0, -7.5, -9.0], "initial_random": [0.0, 500.0, 1000.0]},
)
CANDIDATES: dict[str, tuple[dict[str, list[float]], ...]] = {
    "pendulum": (
        {"g": [10.0, 14.0, 18.0], "m": [1.0, 1.4, 1.8]},
        {"g": [8.0, 11.0, 14.0], "m": [0.8, 1.1, 1.4]},
        {"g": [6.0, 9.0, 12.0], "m": [0.6, 0.9, 1.2]},
    ),
    "lunar_lander": _LANDER,
    "lunar_lander_continuous": _LANDER,
    "bipedal_walker": (
        {"gravity": [-6.0, -10.0, -14.0], "initial_random": [0.0, 5.0, 15.0]},
        {"gravity": [-6.0, -9.0, -12.0], "initial_random": [0.0, 4.0, 10.0]},
        {"gravity": [-6.0, -8.0, -10.0], "initial_random": [0.0, 3.0, 6.0]},
    ),
    "acrobot_continuous": (
        {"torque_multiplier": [1.5, 1.0, 0.6], "link_mass": [0.8, 1.0, 1.3]},
        {"torque_multiplier": [1.5, 1.0, 0.75], "link_mass": [0.8, 1.0, 1.15]},
        {"torque_multiplier": [1.5, 1.1, 0.9], "link_mass": [0.8, 0.95, 1.05]},
    ),
    "breakout": (
        {"paddle_width": [20.0, 12.0, 6.0], "paddle_speed": [5.0, 3.0, 2.0]},
        {"paddle_width": [20.0, 14.0, 9.0], "paddle_speed": [5.0, 3.5, 2.5]},
        {"paddle_width": [20.0, 16.0, 12.0], "paddle_speed": [5.0, 4.0, 3.0]},
    ),
}
"""The protocol's candidates, as its table writes them, hardest target first."""

SCALES = {"breakout": 0.04}
"""The scale each environment is tuned and reported at: 1 (the thesis's budgets), except Breakout.

The protocol runs Breakout "at scale 1 on a GPU where one is lent; otherwise at the largest scale the machine
affords within one session, stated". No GPU is lent for hours (a session's device time is 15 minutes), so the
number is settled here, from measured costs, before any Breakout run it governs:

- Breakout's first pass (``docs/study-scale-0.05.json``: scale 0.03, t = 19,354, 3 seeds, 2 workers on this
  2-core machine) spent 3,280.0 worker-seconds on its runs and grid (curriculum 1,681.6, vanilla 1,108.0, grid
  490.4): 0.0565 worker-seconds per step of t per seed, so 364,400 × s for 10 seeds at scale s.
- A session is 180 minutes; keep 30 for set-up, tests and the report: 150 minutes on 2 cores, 18,000
  worker-seconds. So s ≤ 0.049, rounded down to 0.04: t = 25,805, about 14,600 worker-seconds (2.0 h).
- Its tuning pass runs first, in a session of its own: at most 3 candidates × (5 runs at t + 5 at 4 × t),
  75 t = 1.94 M steps, about 9,700 worker-seconds at the first pass's 200 steps/s.

Its claim is limited to that scale: the report states it, and so does ``docs/study-protocol-tuning.md``."""


def spec_of(environment: str, values: dict[str, list[float]]):
    """The study's experiment for ``environment`` at its scale (``SCALES``, else 1; its first policy), with
    ``values`` as its parameters and their last values as its target: the settings every vanilla run here
    trains with."""
    from engine.running import study as studies

    data = yaml.safe_load(STUDY.read_text())
    entry = data["environments"][environment]
    entry["parameters"] = values
    entry["spec"] = {**entry.get("spec", {}), "target": {k: v[-1] for k, v in values.items()}}
    data["environments"] = {environment: entry}
    study = studies.StudySpec.parse(data, ROOT)
    return studies.expand(study, {environment: SCALES.get(environment, 1.0)})[0].spec


def target_of(values: dict[str, list[float]]) -> dict[str, float]:
    return {k: float(v[-1]) for k, v in values.items()}


def _work(item: tuple[str, int, str, int]) -> tuple[int, dict[str, Any]]:
    """One vanilla run on a candidate's target for ``factor`` × t steps, trained and scored as the study does."""
    environment, candidate, test, seed = item
    from engine.running.executors import _init_worker
    from engine.training import sb3
    from engine.training.jobs import CurriculumJob

    _init_worker()
    spec = spec_of(environment, CANDIDATES[environment][candidate])
    c, ev = spec.curriculum, spec.evaluation
    job = CurriculumJob(
        phases=[target_of(CANDIDATES[environment][candidate])],
        seed=seed,
        phase_timesteps=c.phase_timesteps,
        reward_threshold=c.reward_threshold,
        window=c.window,
        min_episodes=c.min_episodes,
        total_timesteps=c.total_timesteps,
        eval_episodes=ev.final_episodes,
        eval_seed=ev.final_seed,
        **spec.job_settings(),
    )
    factor = 1 if test == "hard" else REACH_FACTOR
    began = time.perf_counter()
    result = sb3.train_vanilla(job, spec.trained_steps(factor * c.total_timesteps))
    return seed, {
        "final": float(result.eval_reward),
        "eval_returns": [float(x) for x in result.eval_returns],
        "timesteps": int(result.timesteps),
        "seconds": round(time.perf_counter() - began, 1),
    }


def load_runs() -> dict[str, dict[str, Any]]:
    return json.loads(RUNS.read_text()) if RUNS.exists() else {}


def _key(environment: str, candidate: int, test: str) -> str:
    return f"{environment}/{candidate + 1}/{test}"


class NotRecorded(LookupError):
    """A tuning seed the record does not hold yet, asked for without training (``train=False``)."""


def vanilla_seeds(
    environment: str, candidate: int, test: str, workers: int, train: bool = True
) -> dict[str, dict[str, Any]]:
    """Every tuning seed's vanilla run for ``test``, training those not yet recorded (each saved as it ends); with
    ``train`` False, raise ``NotRecorded`` instead of training."""
    runs = load_runs()
    key = _key(environment, candidate, test)
    left = [s for s in TUNING_SEEDS if str(s) not in runs.get(key, {})]
    if left and not train:
        raise NotRecorded(f"{key}: seeds {left} are not in {RUNS.relative_to(ROOT)}")
    if left:
        print(f"{environment} · candidate {candidate + 1} · {test}: {len(left)} seed(s) to train", flush=True)
        items = [(environment, candidate, test, s) for s in left]
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for seed, outcome in pool.imap_unordered(_work, items):
                runs = load_runs()
                runs.setdefault(key, {})[str(seed)] = outcome
                part = RUNS.with_suffix(".part")  # whole or not at all: a kill mid-write keeps the last record
                part.write_text(json.dumps(runs, indent=0, sort_keys=True))
                part.replace(RUNS)
                print(f"  seed {seed}: final {outcome['final']:.1f} ({outcome['seconds']:.0f} s)", flush=True)
    return load_runs()[key]


def controller(environment: str, candidate: int) -> dict[str, Any]:
    """Pendulum's reachable test at the candidate's target: the energy bound and the swing-up controller."""
    from benchmarks.pendulum_reach import measure
    from engine.envs import get_family

    target = target_of(CANDIDATES[environment][candidate])
    row = measure({k: [v] for k, v in target.items()}, get_family(environment).target_reward)[0]
    row["passes"] = row["bound"] >= 0 and row["above_target"] > CONTROLLER_SHARE
    return row


def tuning(environment: str, workers: int, train: bool = True) -> dict[str, Any]:
    """The rule, candidate by candidate, until one passes both tests: every test's evidence, and the choice. With
    ``train`` False, from the record alone (``NotRecorded`` where it lacks a seed the rule asks for)."""
    from engine.envs import get_family

    target_reward = get_family(environment).target_reward
    out: dict[str, Any] = {"environment": environment, "target_reward": target_reward, "candidates": [], "chosen": None}

    def seeds_test(candidate: int, test: str) -> dict[str, Any]:
        seeds = vanilla_seeds(environment, candidate, test, workers, train)
        finals = {int(s): seeds[str(s)]["final"] for s in TUNING_SEEDS}
        reached = sum(f >= target_reward for f in finals.values())
        passes = reached <= HARD_MOST if test == "hard" else reached >= REACH_LEAST
        return {"seeds": {str(s): seeds[str(s)] for s in TUNING_SEEDS}, "reached": reached, "passes": passes}

    for i, values in enumerate(CANDIDATES[environment]):
        spec = spec_of(environment, values)
        entry: dict[str, Any] = {"candidate": i + 1, "values": values, "t": spec.curriculum.total_timesteps}
        order = ("reachable", "hard") if environment == "pendulum" else ("hard", "reachable")
        for test in order:
            if test == "reachable" and environment == "pendulum":
                entry["reachable"] = {"controller": controller(environment, i)}
                entry["reachable"]["passes"] = entry["reachable"]["controller"]["passes"]
            else:
                entry[test] = seeds_test(i, test)
            if not entry[test]["passes"]:
                break
        entry["passes"] = all(entry.get(t, {}).get("passes") for t in order)
        out["candidates"].append(entry)
        if entry["passes"]:
            out["chosen"] = i + 1
            break
    return out


def _seed_cells(test: dict[str, Any], target_reward: float) -> str:
    return ", ".join(
        f"{s}: {v['final']:.1f}{' ✓' if v['final'] >= target_reward else ''}" for s, v in test["seeds"].items()
    )


def markdown(results: Sequence[dict[str, Any]], commit: str) -> str:
    """The evidence, environment by environment: each candidate's tests, per tuning seed, and the choice."""
    lines = [
        "# The study's value sets, chosen on the tuning seeds (issue 33 #2)",
        "",
        f'The rule is `{PROTOCOL}`\'s section "Reachable targets: the rule for choosing values", committed before',
        f"these runs. Written by `python -m benchmarks.study_tuning --write` at {commit}. Tuning seeds:",
        f"{', '.join(map(str, TUNING_SEEDS))}, never reported as results. Vanilla runs train with SB3, with",
        "`studies/thesis.yaml`'s settings for the environment, and are scored on the held-out episodes as the",
        "study scores its runs; ✓ marks a seed whose score reaches T. A candidate that failed one test was not",
        "given the other.",
    ]
    for res in results:
        env, target_reward = res["environment"], res["target_reward"]
        scale = SCALES.get(env, 1.0)
        lines += ["", f"## {env} (T = {target_reward:g})", ""]
        if scale != 1.0:
            lines += [
                f"Tuned and reported at scale {scale:g}, the largest this 2-core machine affords within one session",
                "(`benchmarks/study_tuning.py`'s `SCALES`, settled from measured costs before any of its runs);",
                "what it finds holds at that scale only.",
                "",
            ]
        lines += ["| candidate | values (easy → hard) | t | hard: vanilla at t | reachable | passes |"]
        lines += ["|---:|---|---:|---|---|---|"]
        for c in res["candidates"]:
            values = "; ".join(f"{k} {'/'.join(f'{x:g}' for x in v)}" for k, v in c["values"].items())
            hard = c.get("hard")
            hard_cell = "not run" if hard is None else f"{hard['reached']} of {len(hard['seeds'])} reach T"
            reach = c.get("reachable")
            if reach is None:
                reach_cell = "not run"
            elif "controller" in reach:
                r = reach["controller"]
                reach_cell = (
                    f"bound {r['bound']:+.1f}; controller above T from {100 * r['above_target']:.0f} % of starts"
                )
            else:
                reach_cell = f"4 × t: {reach['reached']} of {len(reach['seeds'])} reach T"
            lines.append(
                f"| {c['candidate']} | {values} | {c['t']:,} | {hard_cell} | {reach_cell} | "
                f"{'yes' if c['passes'] else 'no'} |"
            )
        lines.append("")
        for c in res["candidates"]:
            for test in ("hard", "reachable"):
                if c.get(test) and "seeds" in c[test]:
                    what = "vanilla at t" if test == "hard" else f"vanilla at {REACH_FACTOR} × t"
                    lines.append(
                        f"- Candidate {c['candidate']}, {what}, each seed's held-out score: "
                        f"{_seed_cells(c[test], target_reward)}."
                    )
        if res["chosen"]:
            lines += ["", f"**Chosen: candidate {res['chosen']}.**"]
        elif len(res["candidates"]) == len(CANDIDATES[env]):
            lines += [
                "",
                f"**No reachable hard target among the written candidates at scale {scale:g}.** It is not run on",
            ]
            lines += ["the reported seeds (the protocol's rule); that is a result."]
        else:
            lines += ["", "*Not finished: the candidates after the last one above have not been tried yet.*"]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    import subprocess

    parser = argparse.ArgumentParser(prog="python -m benchmarks.study_tuning", description=__doc__.split("\n")[0])
    parser.add_argument("--env", action="append", choices=sorted(CANDIDATES), required=True, help="repeatable")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument(
        "--write",
        action="store_true",
        help=f"write the evidence to {OUT.relative_to(ROOT)}: the named environments', and every other one's that the"
        " record settles (a finished environment need not be named again)",
    )
    args = parser.parse_args(argv)
    if args.workers < 1:
        parser.error(f"--workers: {args.workers} is not allowed; it must be at least 1")
    results = {env: tuning(env, args.workers) for env in args.env}
    if args.write:  # the evidence of every environment the record settles, not only of those named
        for env in CANDIDATES:
            if env not in results:
                with contextlib.suppress(NotRecorded):  # not settled yet: it waits for its own run
                    results[env] = tuning(env, args.workers, train=False)
    results = [results[env] for env in CANDIDATES if env in results]
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True)
    text = markdown(results, commit.stdout.strip() or "an unknown commit")
    print(text)
    if args.write:
        OUT.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
