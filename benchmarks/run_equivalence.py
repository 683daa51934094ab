"""Do batched curriculum and vanilla runs learn what SB3's learn? 10 seeds, paired on the same plans.

A benchmark (a script, not a test): ``python -m benchmarks.run_equivalence`` (``make run-equivalence``).

The protocol, fixed before any run; nothing in it was tuned on the seeds it reports:

- **What runs.** pendulum (the study's spec: gSDE off, 4 × 512-step rollouts) at scale 0.05 (t =
  39,697: what 2 cores afford for 10 seeds × 2 trainers × 2 policies) and acrobot_continuous at
  scale 1 (t = 17,204, the thesis's own budget; at 0.05 its t would be 860 steps, under one
  2,048-step rollout), each the experiment of ``studies/thesis.yaml``, seeds 0–9, policies
  ``threshold`` and ``grid-matched+warm``. ``--scale`` sets one scale for every environment.
- **Paired on one plan.** For each (environment, policy) the experiment runs whole with
  ``trainer: batched`` (``engine run``). Then the very jobs its curriculum and vanilla stages
  trained (``stages.curriculum.curriculum_job``: the same paths, thresholds, warm starts and
  budgets, vanilla at t and at t + design cost) train again one by one with SB3
  (``training.train_curriculum`` / ``train_vanilla``). Only the runs' trainer differs. The
  vanilla runs are compared once, the first policy's (the second's vanilla at t is the same run).
- **What is compared**, per (environment, run), paired by seed, batched − SB3:
  the final reward (the held-out evaluation on the target), its mean difference with a 95 %
  Student-t interval over the 10 paired differences (``engine.method.stats.mean_interval``); the curves
  by tenths of the run (the mean return of the episodes ending in each tenth); and each phase
  switch's step.
- **The rule.** Batched runs may become an environment's default only where the final reward's
  interval includes 0 and its half-width is at most 10 % of the scale: the distance from a
  random policy's return to the family's target (``grid_equivalence.random_return``).

The store stays in ``benchmarks/results/run_equivalence/``, and each finished (environment,
policy)'s SB3 runs in ``sb3_runs.json`` there, so an interrupted run resumes where it stopped; the figures go to
``benchmarks/results/run_equivalence.json`` and, with ``--write``, to ``docs/benchmarks.md``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from benchmarks.grid_equivalence import HALF_WIDTH_SHARE, random_return
from benchmarks.render_bench import write_section
from engine.envs import get_family
from engine.method.stats import format_figure, mean_interval
from engine.running.study import StudySpec, expand
from engine.store import Store

ROOT = Path(__file__).resolve().parent.parent
FOLDER = ROOT / "benchmarks" / "results" / "run_equivalence"
RESULTS = ROOT / "benchmarks" / "results" / "run_equivalence.json"
SECTION = "## Batched runs against SB3 runs"
SCALES = {"pendulum": 0.05, "acrobot_continuous": 1.0}
"""Each environment's scale, fixed with the protocol."""
POLICIES = ("threshold", "grid-matched+warm")
TRAINERS = ("sb3", "batched")
BINS = 10


def specs(environment: str, scale: float) -> dict[str, dict[str, Any]]:
    """The study's experiment of ``environment`` for each of ``POLICIES``, at ``scale``, as spec mappings."""
    study = StudySpec.parse(yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text()))
    planned = [p for p in expand(study, {environment: scale}) if p.environment == environment]
    return {p.policy: p.spec.to_dict() for p in planned if p.policy in POLICIES}


def run(spec: dict[str, Any], name: str) -> int:
    """``engine run`` of ``spec`` with ``trainer: batched`` in the benchmark's store (resumes a stored one); its id."""
    data = spec | {"trainer": "batched", "name": name[:120]}
    FOLDER.mkdir(parents=True, exist_ok=True)
    path = FOLDER / f"{name.replace(' · ', '-').replace(' ', '_')}.yaml"
    path.write_text(yaml.safe_dump(data))
    proc = subprocess.run(
        [sys.executable, "-m", "engine", "run", str(path), "--store", str(FOLDER / "store"), "--workers", "2"],
        cwd=ROOT, capture_output=True, text=True,
    )  # fmt: skip
    if proc.returncode != 0:
        raise SystemExit(f"{name} failed (exit {proc.returncode}):\n{proc.stderr[-2000:]}")
    with Store(FOLDER / "store", create=False) as store:
        return max(e["id"] for e in store.experiments() if e["name"] == name[:120])


def sb3_runs(spec: dict[str, Any], experiment_id: int, kinds: tuple[str, ...]) -> dict[str, dict]:
    """The experiment's jobs of ``kinds`` (curriculum, vanilla, vanilla_design_cost) trained again with SB3,
    on its stored plans: by ``seed/kind``."""
    from engine.running.executors import make_executor
    from engine.running.stages import curriculum, grid, plan, vanilla
    from engine.running.stages.state import StageRun, sb3_run
    from engine.spec import ExperimentSpec

    parsed = ExperimentSpec.parse(spec | {"trainer": "batched"})
    executor = make_executor(2)
    with Store(FOLDER / "store", create=False) as store:
        stages = StageRun(parsed, store, experiment_id, executor, None)
        rewards = grid.train_rewards(stages)
        plans = plan.plan(stages, rewards)  # stored: read, not planned again
        cost = vanilla.design_cost(stages, plan.needed_evaluations(stages, rewards), plans)
        stored = store.runs(experiment_id)
        names, items = [], []
        for seed in parsed.seeds:
            job = curriculum.curriculum_job(stages, seed, plans[seed])
            t = stored[(seed, "curriculum")]["timesteps"]
            whole = t + cost[seed]["total"] - cost[seed]["warm_start"]
            for kind, steps in (("curriculum", None), ("vanilla", t), ("vanilla_design_cost", whole)):
                if kind in kinds:
                    names.append(f"{seed}/{kind}")
                    items.append((job, steps, None))
        out = {}
        for i, result in executor.run(sb3_run, items):
            out[names[i]] = {
                "eval_reward": result.eval_reward,
                "timesteps": result.timesteps,
                "curve": result.curve,
                "phase_starts": result.phase_starts,
            }
    executor.close()
    return out


def tenths(curve: list, t: int) -> list[float]:
    """The mean return of the episodes that end in each tenth of ``t`` steps (NaN for an empty tenth)."""
    out = []
    for k in range(BINS):
        low, high = k * t / BINS, (k + 1) * t / BINS
        inside = [r for s, r in curve if low < s <= high]
        out.append(float(np.mean(inside)) if inside else float("nan"))
    return out


def paired(sb3: list[float], batched: list[float]) -> dict[str, float]:
    """batched − sb3 over seeds: the mean difference and its 95 % Student-t interval."""
    diff = np.asarray(batched, float) - np.asarray(sb3, float)
    low, high = mean_interval(diff)
    return {"mean": float(diff.mean()), "low": float(low), "high": float(high)}


def collect(environment: str, scale: float) -> dict[str, Any]:
    """Every run of the environment's experiments, by run and trainer: per seed, reward, curve by tenths, switches."""
    done = json.loads((FOLDER / "sb3_runs.json").read_text()) if (FOLDER / "sb3_runs.json").exists() else {}
    out: dict[str, Any] = {}

    def add(label: str, trainer: str, seed: int, r: dict) -> None:
        out.setdefault(label, {}).setdefault(trainer, {})[seed] = {
            "reward": r["eval_reward"],
            "timesteps": r["timesteps"],
            "tenths": tenths(r["curve"], r["timesteps"]),
            "switches": (r.get("phase_starts") or [])[1:],
        }

    with Store(FOLDER / "store", create=False) as store:
        for policy in POLICIES:
            key = f"{environment} · {policy} · {scale:g}"
            (exp,) = [e for e in store.experiments() if e["name"] == f"run equivalence · {key}"][-1:]
            for (seed, kind), r in store.runs(exp["id"]).items():
                if kind == "curriculum" or (policy == POLICIES[0] and kind in ("vanilla", "vanilla_design_cost")):
                    add(f"{policy} curriculum" if kind == "curriculum" else kind, "batched", seed, r)
            for name, r in done[key].items():
                seed, kind = name.split("/")
                add(f"{policy} curriculum" if kind == "curriculum" else kind, "sb3", int(seed), r)
    return out


def summarise(environment: str, runs: dict[str, Any]) -> list[dict[str, Any]]:
    scale = abs(get_family(environment).target_reward - random_return(environment))
    rows = []
    for label, by_trainer in runs.items():
        if set(by_trainer) != set(TRAINERS):
            continue
        seeds = sorted(set(by_trainer["sb3"]) & set(by_trainer["batched"]))
        a, b = ([by_trainer[t][s] for s in seeds] for t in ("sb3", "batched"))
        final = paired([r["reward"] for r in a], [r["reward"] for r in b])
        half = (final["high"] - final["low"]) / 2
        curve = [paired([r["tenths"][k] for r in a], [r["tenths"][k] for r in b]) for k in range(BINS)]
        switches = [
            paired([r["switches"][k] for r in a], [r["switches"][k] for r in b])
            for k in range(min(min(len(r["switches"]) for r in a + b), 2))
        ]
        rows.append(
            {
                "environment": environment,
                "run": label,
                "seeds": seeds,
                "sb3": [r["reward"] for r in a],
                "batched": [r["reward"] for r in b],
                "final": final,
                "half_width": half,
                "scale": scale,
                "holds": final["low"] <= 0 <= final["high"] and half <= HALF_WIDTH_SHARE * scale,
                "tenths": curve,
                "tenths_off": sum(1 for c in curve if not (c["low"] <= 0 <= c["high"])),
                "switches": switches,
            }
        )
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    f = lambda v: format_figure(v, digits=1)  # noqa: E731
    lines = [
        "| environment | run | SB3 mean | batched mean | batched − SB3 [95 % CI] | half-width / scale "
        "| tenths whose CI excludes 0 | switch steps, batched − SB3 | rule |",
        "|---|---|---:|---:|---|---:|---:|---|---|",
    ]
    for r in rows:
        d = r["final"]
        switches = "; ".join(f"{f(s['mean'])} [{f(s['low'])}, {f(s['high'])}]" for s in r["switches"]) or "—"
        lines.append(
            f"| {r['environment']} | {r['run']} | {f(np.mean(r['sb3']))} | {f(np.mean(r['batched']))} "
            f"| {format_figure(d['mean'], signed=True)} [{f(d['low'])}, {f(d['high'])}] "
            f"| {r['half_width']:.1f} / {r['scale']:.0f} | {r['tenths_off']} / {BINS} | {switches} "
            f"| {'holds' if r['holds'] else 'does not hold'} |"
        )
    lines += ["", "Every seed's final reward (seeds in order):", "", "| environment | run | trainer | seeds |"]
    lines.append("|---|---|---|---|")
    for r in rows:
        for trainer in TRAINERS:
            values = ", ".join(f(v) for v in r[trainer])
            lines.append(f"| {r['environment']} | {r['run']} | {trainer} | {values} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.run_equivalence", description=__doc__.split("\n")[0])
    parser.add_argument("--envs", nargs="+", default=list(SCALES), help="environments of studies/thesis.yaml")
    parser.add_argument("--scale", type=float, help="one scale for every environment (default: SCALES)")
    parser.add_argument("--write", type=Path, help=f"record the table under '{SECTION}' in this file")
    args = parser.parse_args(argv)
    rows = []
    scales = {env: args.scale or SCALES.get(env, 0.05) for env in args.envs}
    for env in args.envs:
        for n, (policy, spec) in enumerate(specs(env, scales[env]).items()):
            key = f"{env} · {policy} · {scales[env]:g}"
            experiment_id = run(spec, f"run equivalence · {key}")
            print(f"{key}: batched experiment done", flush=True)
            saved = FOLDER / "sb3_runs.json"
            done = json.loads(saved.read_text()) if saved.exists() else {}
            if key not in done:  # the vanilla runs are compared once, the first policy's
                kinds = ("curriculum", "vanilla", "vanilla_design_cost") if n == 0 else ("curriculum",)
                done[key] = sb3_runs(spec, experiment_id, kinds)
                saved.write_text(json.dumps(done))
            print(f"{key}: sb3 runs done", flush=True)
        rows += summarise(env, collect(env, scales[env]))
    RESULTS.write_text(json.dumps(rows, indent=1))
    text = table(rows)
    print(text)
    if args.write:
        protocol = (
            "Each environment's experiments of `studies/thesis.yaml` at scale "
            f"{', '.join(f'{s:g} ({e})' for e, s in scales.items())} (policies "
            f"{' and '.join(f'`{p}`' for p in POLICIES)}, seeds 0–9), run whole with `trainer: batched`; then the "
            "same curriculum and vanilla jobs (paths, thresholds, warm starts, budgets) again with SB3. "
            "Differences are paired by seed; the interval is Student-t over the 10 differences. "
            "The rule: the interval includes 0 and its half-width is at most "
            f"{100 * HALF_WIDTH_SHARE:.0f} % of the scale (random policy to target)."
        )
        write_section(args.write, SECTION, "benchmarks.run_equivalence", argv, protocol, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
