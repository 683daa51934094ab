"""Do the batched trainer's runs learn what SB3's learn? The equivalence test (TOST) of issue 32.

A benchmark (a script, not a test): ``python -m benchmarks.trainer_equivalence`` (``make
trainer-equivalence``). It carries out ``docs/trainer-equivalence-protocol.md``, which was committed
before any of its runs; read that first. In short, for each family and each run kind (a grid
training, a ``threshold`` curriculum run, a vanilla run on the target, a domain-randomized run),
both trainers train from the same job, and the final return (20 held-out episodes) and the area
under the learning curve are compared by two one-sided Welch tests against a margin of 10 % of the
family's scale, with Holm's correction within each family.

It runs in two passes, each resumable (every finished seed is saved at once):

1. ``--pass tuning``: seeds 1000-1009. The budget B is the first of ``BUDGETS`` at which SB3's
   vanilla runs reach a median final return 25 % of the way from a random policy to T; then every
   run kind trains at B under both trainers, and their SDs fix each row's seed count n (under
   amendment 2, ``POWER_LADDER``, B climbs ``BUDGETS`` until no row is underpowered: ``climb``). The
   result goes to ``benchmarks/results/trainer_equivalence_tuning.json``, to be committed before:
2. ``--pass reported``: seeds 0 … n − 1, read from that committed file; the table, every seed
   listed, goes to ``benchmarks/results/trainer_equivalence.json`` and, with ``--write``, to
   ``docs/benchmarks.md``.

Amendment 3's second passes (``SECOND_PASSES``: ``--families cartpole-2 acrobot-2``) run the same way on seeds of
their own (``tuning_seeds``, ``reported_seeds``), from the budget above their first pass's, at α / 2.
"""

from __future__ import annotations

import argparse
import io
import json
import math
import multiprocessing
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from engine.method.stats import holm

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
RUNS = RESULTS / "trainer_equivalence_runs.json"
"""Every finished seed of both passes, by ``family/pass/budget/kind/trainer/seed``: the resumable record."""
TUNING = RESULTS / "trainer_equivalence_tuning.json"
SUMMARY = RESULTS / "trainer_equivalence.json"
SECTION = "## Trainer equivalence (TOST)"
PROTOCOL = "docs/trainer-equivalence-protocol.md"

FAMILIES = (
    "cartpole",
    "acrobot",
    "pendulum",
    "acrobot_continuous",
    "lunar_lander",
    "lunar_lander_continuous",
    "bipedal_walker",
)
"""In the order they run: the cheapest first."""
KINDS = ("grid", "curriculum", "vanilla", "randomized")
TRAINERS = ("sb3", "batched")
OUTCOMES = ("final", "auc")
BUDGETS = (25_000, 50_000, 100_000, 200_000, 500_000, 1_000_000, 2_000_000)
LEARNS_SHARE = 0.25
"""B is the first budget where SB3's median vanilla final return is this far from R_random to T."""
MARGIN_SHARE = 0.10
FLOOR_SHARE = 0.05
"""A run is "at the floor" when its final return is within this share of the scale above R_random."""
TUNING_SEEDS = tuple(range(1000, 1010))
EVAL_EPISODES, EVAL_SEED = 20, 10_000
RANDOM_EPISODES, RANDOM_SEED = 100, 20_000
BINS = 10
ALPHA = 0.05
SD_INFLATION = 1.2
MIN_SEEDS, MAX_SEEDS = 20, 60
POWER_FACTOR = 17.13
"""2 (z_0.95 + z_0.90)²: seeds per trainer for 80 % power at a true difference of 0, times (σ/δ)²."""

SECOND_PASSES = {"cartpole-2": ("cartpole", 25_000), "acrobot-2": ("acrobot", 100_000)}
"""Amendment 3: a second pass, on seeds of its own, of each family whose first pass left rows underpowered: its
name, the family it tests and the first pass's B (its ladder starts at the next budget up)."""
SECOND_TUNING_SEEDS = tuple(range(30_000, 30_010))
SECOND_REPORTED_FROM = 40_000
"""A second pass's reported seeds are 40,000 … 40,000 + n − 1. An environment resets from seed + its index (under 16)
+ 1,000 a phase, so the first pass's seeds (0 … 59 and 1,000-1,009) reset from 0 … 3,024: a second pass's, from
30,000 and 40,000 up, share none of those, nor the evaluation (10,000-10,019) or random-policy (20,000-20,099)
episodes' seeds."""
NAMES = (*FAMILIES, *SECOND_PASSES)
"""Every pass the runner knows, by the name its records are kept under."""

POWER_LADDER = ("acrobot_continuous", "lunar_lander", "lunar_lander_continuous", "bipedal_walker")
"""The families amendment 2 governs (every one whose tuning pass had not run when it was written): their B climbs
``BUDGETS`` from the first learning budget until the tuning seeds leave no row underpowered (``climb``). The
second passes of amendment 3 climb it too."""

EXTRA_SETTINGS = {
    # The two families with no entry in studies/thesis.yaml; fixed in the protocol before any run.
    "cartpole": {"parameters": {"gravity": [9.8, 14.7, 19.6], "length": [0.5, 0.35, 0.25]}},
    "acrobot": {"parameters": {"torque_multiplier": [1.5, 1.0, 0.6], "link_mass": [0.8, 1.0, 1.3]}},
}
AMENDED_VALUES = {
    # The protocol's amendment 1: the study's pendulum target (g 18, m 1.8) cannot be swung up from below
    # (benchmarks/pendulum_reach.py), so pendulum runs on the study protocol's candidate 2; the pass stopped
    # on the old values is kept in the record as pendulum-g18/....
    "pendulum": {"g": [8.0, 11.0, 14.0], "m": [0.8, 1.1, 1.4]},
}


# --- settings ----------------------------------------------------------------------------------


def family_of(name: str) -> str:
    """The family a pass tests: its own name, or a second pass's family."""
    return SECOND_PASSES[name][0] if name in SECOND_PASSES else name


def tuning_seeds(name: str) -> tuple[int, ...]:
    return SECOND_TUNING_SEEDS if name in SECOND_PASSES else TUNING_SEEDS


def reported_seeds(name: str, n: int) -> list[int]:
    """A pass's reported seeds for a row of n: 0 … n − 1, or a second pass's 40,000 … 40,000 + n − 1."""
    first = SECOND_REPORTED_FROM if name in SECOND_PASSES else 0
    return list(range(first, first + n))


def alpha_of(name: str) -> float:
    """A test holds where its family-Holm p is below this: α, or α / 2 for a second pass. Its first pass could not
    switch the family (its underpowered rows keep SB3 whatever they show), so a false 'equivalent' can come from
    the second pass only; it is held at α / 2 all the same, the share Bonferroni gives a second try."""
    return ALPHA / 2 if name in SECOND_PASSES else ALPHA


def ladder_from(name: str) -> int:
    """The first budget a pass's search tries: 25 k, or for a second pass the budget above its first pass's B."""
    if name in SECOND_PASSES:
        return min(b for b in BUDGETS if b > SECOND_PASSES[name][1])
    return BUDGETS[0]


def spec_of(family: str):
    """The family's experiment as the protocol fixes it: the study's values (or its amendment's), hyperparameters
    and n_envs. A second pass's is its family's."""
    from engine.spec import ExperimentSpec

    family = family_of(family)
    if family in EXTRA_SETTINGS:
        data = {"environment": family, **EXTRA_SETTINGS[family]}
    else:
        entry = yaml.safe_load((ROOT / "studies" / "thesis.yaml").read_text())["environments"][family]
        spec = entry.get("spec", {})
        data = {"environment": entry["environment"], "parameters": AMENDED_VALUES.get(family, entry["parameters"])}
        for key in ("hyperparameters", "n_envs"):
            if key in spec:
                data[key] = spec[key]
    return ExperimentSpec.parse({"name": f"trainer equivalence · {family}", **data})


def path_of(spec) -> list[dict[str, float]]:
    """The fixed 3-node path: every parameter's first, middle and last value as written (easy → hard)."""
    names = list(spec.parameters)
    return [{n: float(spec.parameters[n][i]) for n in names} for i in (0, 1, 2)]


def random_return(family: str) -> float:
    """A uniform random policy's mean return on the target over 100 episodes, reset seeds 20,000-20,099."""
    from engine.envs import get_family

    env = get_family(family_of(family)).make(path_of(spec_of(family))[-1])
    env.action_space.seed(RANDOM_SEED)
    total = 0.0
    for i in range(RANDOM_EPISODES):
        env.reset(seed=RANDOM_SEED + i)
        done = False
        while not done:
            _, r, term, trunc, _ = env.step(env.action_space.sample())
            total += float(r)
            done = term or trunc
    env.close()
    return total / RANDOM_EPISODES


def scale_of(family: str, rand: float) -> float:
    from engine.envs import get_family

    return abs(get_family(family_of(family)).target_reward - rand)


# --- one seed's outcomes -----------------------------------------------------------------------


def tenths(curve: Sequence[Sequence[float]], budget: int) -> list[float | None]:
    """The mean return of the training episodes ending in each tenth of ``budget`` steps (None: none ended)."""
    out: list[float | None] = []
    for k in range(BINS):
        low, high = k * budget / BINS, (k + 1) * budget / BINS
        inside = [r for s, r in curve if low < s <= high or (k == BINS - 1 and s > high)]
        out.append(float(np.mean(inside)) if inside else None)
    return out


def area(parts: Sequence[float | None]) -> float:
    """The area under the learning curve: the mean over the tenths in which an episode ended."""
    values = [p for p in parts if p is not None]
    return float(np.mean(values)) if values else math.nan


def _jobs(family: str, kind: str, budget: int, seeds: Sequence[int]):
    """Each seed's job: a ``TrainJob`` (grid) or a ``RunJob`` (curriculum, vanilla, randomized)."""
    from engine.training.jobs import CurriculumJob, TrainJob

    spec = spec_of(family)
    family = family_of(family)  # the environment: a second pass trains its family's
    path = path_of(spec)
    hp, n_envs = spec.resolved_hyperparameters(), spec.resolved_n_envs()
    if kind == "grid":
        return [TrainJob(f"tost/{family}/{s}", family, path[0], "PPO", hp, n_envs, budget, s) for s in seeds]
    from engine.method.planning import combinations

    combos = [{n: float(v) for n, v in zip(spec.parameters, c, strict=True)} for c in combinations(spec.parameters)]
    out = []
    for s in seeds:
        job = CurriculumJob(
            environment=family,
            phases=path,
            algorithm="PPO",
            hyperparameters=hp,
            n_envs=n_envs,
            seed=s,
            phase_timesteps=spec.trained_steps(math.ceil(budget / 4)),
            reward_threshold=spec.resolved_target_reward(),
            window=10,
            min_episodes=10,
            total_timesteps=budget,
            eval_episodes=EVAL_EPISODES,
            eval_seed=EVAL_SEED,
        )
        steps = None if kind == "curriculum" else budget
        out.append((job, steps, tuple(combos) if kind == "randomized" else None))
    return out


def _work(item: tuple[str, str, str, int, tuple[int, ...]]) -> list[tuple[int, dict[str, Any]]]:
    """Train ``seeds`` of one (family, kind) with one trainer; each seed's outcomes."""
    trainer, family, kind, budget, seeds = item
    from stable_baselines3 import PPO

    from engine.running.executors import _init_worker
    from engine.training import batched, sb3
    from engine.training.evaluation import evaluate_policy_on

    _init_worker()
    began = time.perf_counter()
    jobs = _jobs(family, kind, budget, seeds)
    if kind == "grid":
        results = batched.train_jobs(jobs) if trainer == "batched" else [sb3.train_grid(j) for j in jobs]
        for job, r in zip(jobs, results, strict=True):
            model = PPO.load(io.BytesIO(r.model), device="cpu")
            r.eval_returns = evaluate_policy_on(model, family_of(family), job.combination, EVAL_EPISODES, EVAL_SEED)
    elif trainer == "batched":
        results = batched.train_runs(jobs)
    else:
        results = [sb3.train_curriculum(j) if n is None else sb3.train_vanilla(j, n, c) for j, n, c in jobs]
    seconds = (time.perf_counter() - began) / len(seeds)
    out = []
    for seed, r in zip(seeds, results, strict=True):
        parts = tenths(r.curve, budget)
        out.append(
            (
                seed,
                {
                    "final": r.eval_reward,
                    "auc": area(parts),
                    "tenths": parts,
                    "eval_returns": [float(x) for x in r.eval_returns],
                    "timesteps": r.timesteps,
                    "phase_starts": list(r.phase_starts),
                    "seconds": round(seconds, 1),
                },
            )
        )
    return out


# --- the record --------------------------------------------------------------------------------


def _key(family: str, stage: str, budget: int, kind: str, trainer: str) -> str:
    return f"{family}/{stage}/{budget}/{kind}/{trainer}"


def load_runs() -> dict[str, dict[str, Any]]:
    return json.loads(RUNS.read_text()) if RUNS.exists() else {}


def train(
    family: str, stage: str, budget: int, wanted: dict[tuple[str, str], Sequence[int]], workers: int
) -> dict[str, dict[str, Any]]:
    """Train every (kind, trainer)'s seeds that are not yet recorded; SB3 one seed per job, batched in
    one batch per worker. Each result is saved as it comes back."""
    runs = load_runs()
    items = []
    for (kind, trainer), seeds in wanted.items():
        done = runs.get(_key(family, stage, budget, kind, trainer), {})
        left = tuple(s for s in seeds if str(s) not in done)
        if not left:
            continue
        if trainer == "sb3":
            items += [(trainer, family, kind, budget, (s,)) for s in left]
        else:
            chunks = [left[i::workers] for i in range(workers)]
            items += [(trainer, family, kind, budget, tuple(c)) for c in chunks if c]
    if not items:
        return runs
    items.sort(key=lambda it: (it[0] != "sb3", it[1]))  # the many SB3 jobs first, so the batches fill in
    print(f"{family} · {stage} · B {budget:,}: {len(items)} job(s)", flush=True)
    context = multiprocessing.get_context("spawn")
    with context.Pool(workers) as pool:
        for item, out in zip(items, pool.imap(_work, items), strict=True):
            trainer, _, kind, _, _ = item
            runs = load_runs()
            slot = runs.setdefault(_key(family, stage, budget, kind, trainer), {})
            for seed, outcome in out:
                slot[str(seed)] = outcome
                print(
                    f"  {kind:<10} {trainer:<7} seed {seed:>4}: final {outcome['final']:9.1f}  "
                    f"auc {outcome['auc']:9.1f}  ({outcome['seconds']:.0f} s)",
                    flush=True,
                )
            part = RUNS.with_suffix(".part")  # whole or not at all: a kill mid-write keeps the last record
            part.write_text(json.dumps(runs, indent=0))
            part.replace(RUNS)
    return load_runs()


# --- statistics --------------------------------------------------------------------------------


def tost(sb3: Sequence[float], batched: Sequence[float], margin: float) -> dict[str, float]:
    """Two one-sided Welch tests of mean(batched) − mean(sb3) against (−margin, +margin).

    Returns the difference, its 90 % and 95 % Welch intervals, the TOST p (the larger one-sided p)
    and the Mann-Whitney U p. Equivalence at α = 0.05 holds when the 90 % interval lies inside the
    margin, which is when the TOST p is under 0.05.
    """
    from scipy import stats

    a, b = np.asarray(sb3, float), np.asarray(batched, float)
    diff = float(b.mean() - a.mean())
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    se = math.sqrt(va + vb)
    out = {"diff": diff, "se": se}
    if se == 0.0:  # both samples constant: the difference is known exactly
        out |= {"p": 0.0 if abs(diff) < margin else 1.0, "df": math.inf}
        for level in (90, 95):
            out[f"low{level}"] = out[f"high{level}"] = diff
    else:
        df = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
        lower = stats.t.sf((diff + margin) / se, df)  # H0: diff ≤ −margin
        upper = stats.t.cdf((diff - margin) / se, df)  # H0: diff ≥ +margin
        out |= {"p": float(max(lower, upper)), "df": float(df)}
        for level in (90, 95):
            q = stats.t.ppf(1 - (1 - level / 100) / 2, df)
            out[f"low{level}"], out[f"high{level}"] = diff - q * se, diff + q * se
    out["mann_whitney_p"] = float(stats.mannwhitneyu(b, a, alternative="two-sided").pvalue)
    return out


def raw_seeds(sd: float, margin: float) -> int:
    """n per trainer before its bounds: ⌈17.13 (1.2 σ / δ)²⌉."""
    return math.ceil(POWER_FACTOR * (SD_INFLATION * sd / margin) ** 2) if sd > 0 else 0


def bounded(n: int) -> int:
    """A seed count within [20, 60] (over 60: run at 60, underpowered)."""
    return min(max(n, MIN_SEEDS), MAX_SEEDS)


def seeds_needed(sd: float, margin: float) -> int:
    """n per trainer, ``bounded``."""
    return bounded(raw_seeds(sd, margin))


def learns(finals: Sequence[float], rand: float, target: float) -> bool:
    """Whether the median final return is at least 25 % of the way from ``rand`` to ``target``."""
    return float(np.median(finals)) >= rand + LEARNS_SHARE * (target - rand)


# --- the two passes ----------------------------------------------------------------------------


def _values(runs: dict, family: str, stage: str, budget: int, kind: str, trainer: str, seeds) -> list[dict]:
    slot = runs[_key(family, stage, budget, kind, trainer)]
    return [slot[str(s)] for s in seeds]


def sd_of(runs: dict, family: str, budget: int, kind: str, trainer: str, outcome: str) -> float:
    """The SD of ``outcome`` over the tuning seeds."""
    values = _values(runs, family, "tuning", budget, kind, trainer, tuning_seeds(family))
    return float(np.std([v[outcome] for v in values], ddof=1))


def vanilla_learns(runs: dict, family: str, budget: int, rand: float, target: float) -> tuple[float, bool]:
    """SB3's vanilla tuning runs at ``budget``: their median final return, and whether that learns (``learns``)."""
    finals = [v["final"] for v in _values(runs, family, "tuning", budget, "vanilla", "sb3", tuning_seeds(family))]
    return float(np.median(finals)), learns(finals, rand, target)


def tuning_pass(family: str, workers: int) -> dict[str, Any]:
    """Fix B, then each row's σ and n, on the tuning seeds; write them to the tuning file."""
    from engine.envs import get_family

    target = get_family(family_of(family)).target_reward
    rand = random_return(family)
    scale = scale_of(family, rand)
    margin = MARGIN_SHARE * scale
    if family in SECOND_PASSES:  # the same test as the first pass: its margin, measured the same way
        first = committed_tuning(family_of(family))["margin"]
        if not math.isclose(margin, first, rel_tol=1e-12):
            raise SystemExit(f"{family}: margin {margin!r} is not its first pass's {first!r}")
    searched = []
    budget = None
    seeds = tuning_seeds(family)
    for b in (x for x in BUDGETS if x >= ladder_from(family)):
        runs = train(family, "tuning", b, {("vanilla", "sb3"): seeds}, workers)
        median, ok = vanilla_learns(runs, family, b, rand, target)
        searched.append({"budget": b, "median_final": median, "learns": ok})
        print(f"{family}: B {b:,}: SB3 vanilla median {median:.1f} ({'learns' if ok else 'does not'})")
        if ok:
            budget = b
            break
    entry: dict[str, Any] = {
        "family": family,
        "protocol": PROTOCOL,
        "target": target,
        "random_return": rand,
        "scale": scale,
        "margin": margin,
        "searched": searched,
        "budget": budget,
    }
    if budget is None:
        entry["verdict"] = "does not learn at a testable budget"
    else:

        def rows_at(b: int) -> tuple[dict[str, dict[str, Any]], float, bool]:
            runs = train(family, "tuning", b, {(k, t): seeds for k in KINDS for t in TRAINERS}, workers)
            return tuning_rows(runs, family, b, margin), *vanilla_learns(runs, family, b, rand, target)

        ladder = family in POWER_LADDER or family in SECOND_PASSES
        entry["budget"], entry["rows"], climbed = climb(budget, rows_at, ladder)
        if ladder:
            entry["powered_search"] = climbed
    tuning = json.loads(TUNING.read_text()) if TUNING.exists() else {}
    tuning[family] = entry
    TUNING.write_text(json.dumps(tuning, indent=1))
    return entry


def tuning_rows(runs: dict, family: str, budget: int, margin: float) -> dict[str, dict[str, Any]]:
    """Each run kind's tuning-seed SDs at ``budget``, and the seed count n they ask for (bounded, and whether the
    bound left it underpowered)."""
    rows = {}
    for kind in KINDS:
        row: dict[str, Any] = {}
        for outcome in OUTCOMES:
            sds = {t: sd_of(runs, family, budget, kind, t, outcome) for t in TRAINERS}
            raw = raw_seeds(max(sds.values()), margin)
            row[outcome] = {"sd": sds, "sigma": SD_INFLATION * max(sds.values()), "n_raw": raw}
        need = max(row[o]["n_raw"] for o in OUTCOMES)
        row["n"] = bounded(need)
        row["underpowered"] = need > MAX_SEEDS
        rows[kind] = row
    return rows


def climb(
    first: int, rows_at: Callable[[int], tuple[dict[str, dict[str, Any]], float, bool]], ladder: bool
) -> tuple[int, dict[str, dict[str, Any]], list[dict[str, Any]]]:
    """The budget B and its tuning rows: ``first`` (the first budget at which SB3 learns), or under amendment 2
    (``ladder``) the first budget of ``BUDGETS`` from ``first`` up at which SB3's vanilla runs still learn and the
    tuning rows leave none underpowered, else the last one tried. Also each budget tried: SB3's vanilla median,
    whether it learns, and its underpowered run kinds. ``rows_at(b)`` gives the rows, that median and that verdict."""
    climbed = []
    for b in (x for x in BUDGETS if x >= first):
        rows, median, learned = rows_at(b)
        weak = [k for k in KINDS if rows[k]["underpowered"]]
        climbed.append({"budget": b, "median_final": median, "learns": learned, "underpowered": weak})
        if not ladder or (learned and not weak):
            break
    return b, rows, climbed


def committed_tuning(family: str) -> dict[str, Any]:
    """The family's tuning entry as committed: the reported pass may not start before it is."""
    rel = TUNING.relative_to(ROOT)
    shown = subprocess.run(["git", "show", f"HEAD:{rel}"], cwd=ROOT, capture_output=True, text=True)
    if shown.returncode != 0 or family not in json.loads(shown.stdout):
        raise SystemExit(f"{family}: its tuning pass is not committed in {rel}; commit it before the reported pass")
    entry = json.loads(shown.stdout)[family]
    on_disk = json.loads(TUNING.read_text()).get(family)
    if on_disk != entry:
        raise SystemExit(f"{family}: {rel} differs from its committed version; commit or restore it first")
    return entry


def reported_pass(family: str, workers: int) -> list[dict[str, Any]]:
    entry = committed_tuning(family)
    if entry["budget"] is None:
        return []
    budget = entry["budget"]
    wanted = {(k, t): tuple(reported_seeds(family, entry["rows"][k]["n"])) for k in KINDS for t in TRAINERS}
    runs = train(family, "reported", budget, wanted, workers)
    return summarise(family, entry, runs)


def summarise(family: str, entry: dict[str, Any], runs: dict) -> list[dict[str, Any]]:
    budget, margin, rand = entry["budget"], entry["margin"], entry["random_return"]
    floor = rand + FLOOR_SHARE * entry["scale"]
    rows = []
    for kind in KINDS:
        seeds = reported_seeds(family, entry["rows"][kind]["n"])
        values = {t: _values(runs, family, "reported", budget, kind, t, seeds) for t in TRAINERS}
        for outcome in OUTCOMES:
            a = [v[outcome] for v in values["sb3"]]
            b = [v[outcome] for v in values["batched"]]
            rows.append(
                {
                    "family": family,
                    "kind": kind,
                    "outcome": outcome,
                    "budget": budget,
                    "margin": margin,
                    "seeds": seeds,
                    "sb3": a,
                    "batched": b,
                    "underpowered": entry["rows"][kind]["underpowered"],
                    "at_floor": {t: sum(v["final"] <= floor for v in values[t]) for t in TRAINERS},
                    **tost(a, b, margin),
                }
            )
    for row, p in zip(rows, holm([r["p"] for r in rows]), strict=True):
        row["p_holm_family"] = p
        row["holds"] = p < alpha_of(family)
    return rows


def verdict(rows: Sequence[dict[str, Any]]) -> str:
    """A family's default: batched only if all 8 of its tests (every run kind × outcome) are there, every one
    holds and none is underpowered. A pass with a test missing (a run kind not yet run, say) stays sb3, and says
    which tests it lacks."""
    if not rows:
        return "sb3 (does not learn at a testable budget)"
    present = {(r["kind"], r["outcome"]) for r in rows}
    missing = [f"{k} {o}" for k in KINDS for o in OUTCOMES if (k, o) not in present]
    if missing:
        return f"sb3 (incomplete: no {', '.join(missing)} test)"
    if all(r["holds"] for r in rows) and not any(r["underpowered"] for r in rows):
        return "batched"
    return "sb3"


def deciding_rows(summary: dict[str, list[dict[str, Any]]], family: str) -> list[dict[str, Any]]:
    """The rows that decide a family's default: its second pass's (amendment 3) where it has any, else its first's."""
    second = [name for name, (fam, _) in SECOND_PASSES.items() if fam == family and summary.get(name)]
    return summary[second[0]] if second else summary.get(family, [])


def table(rows: Sequence[dict[str, Any]]) -> str:
    from engine.method.stats import format_figure

    f = lambda v: format_figure(v, digits=1)  # noqa: E731
    study = holm([r["p"] for r in rows])
    lines = [
        "| family | B | run | outcome | n | SB3 mean | batched mean | batched − SB3 [90 %] | [95 %] | δ "
        "| TOST p | Holm (family) | Holm (study) | Mann-Whitney p | at floor (SB3 / batched) | holds |",
        "|---|---:|---|---|---:|---:|---:|---|---|---:|---:|---:|---:|---:|---|---|",
    ]
    for r, ps in zip(rows, study, strict=True):
        lines.append(
            f"| {r['family']} | {r['budget']:,} | {r['kind']} | {r['outcome']} | {len(r['seeds'])} "
            f"| {f(np.mean(r['sb3']))} | {f(np.mean(r['batched']))} "
            f"| {format_figure(r['diff'], signed=True)} [{f(r['low90'])}, {f(r['high90'])}] "
            f"| [{f(r['low95'])}, {f(r['high95'])}] | {r['margin']:.1f} | {r['p']:.3g} | {r['p_holm_family']:.3g} "
            f"| {ps:.3g} | {r['mann_whitney_p']:.3g} | {r['at_floor']['sb3']} / {r['at_floor']['batched']} "
            f"| {'yes' if r['holds'] else 'no'}{' (underpowered)' if r['underpowered'] else ''} |"
        )
    if any(r["family"] in SECOND_PASSES for r in rows):
        lines += [
            "",
            f"A second pass's rows ({', '.join(n for n in SECOND_PASSES if any(r['family'] == n for r in rows))})"
            f" hold where their Holm (family) p is below α / 2 = {ALPHA / 2:g} (amendment 3), not {ALPHA:g}: their"
            " 95 % interval inside δ. Holm (study) is over every row printed, both passes'.",
        ]
    by_name: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_name.setdefault(r["family"], []).append(r)
    lines += ["", "| family | default for its grid and runs |", "|---|---|"]
    for fam in dict.fromkeys(family_of(name) for name in by_name):
        deciding = deciding_rows(by_name, fam)
        which = f" (by its second pass, {deciding[0]['family']})" if deciding and deciding[0]["family"] != fam else ""
        lines.append(f"| {fam} | {verdict(deciding)}{which} |")
    lines += ["", "Every seed, in order (final return; the area is in the results file):", ""]
    seeds_head = "seeds 0 … n − 1" + (
        f"; a second pass's {SECOND_REPORTED_FROM:,} … {SECOND_REPORTED_FROM:,} + n − 1"
        if len(set(map(family_of, (r["family"] for r in rows)))) < len({r["family"] for r in rows})
        else ""
    )
    lines += [f"| family | run | trainer | {seeds_head} |", "|---|---|---|---|"]
    for r in rows:
        if r["outcome"] == "final":
            for t in TRAINERS:
                lines.append(f"| {r['family']} | {r['kind']} | {t} | {', '.join(f(v) for v in r[t])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    prog, about = "python -m benchmarks.trainer_equivalence", __doc__.split("\n")[0]
    parser = argparse.ArgumentParser(prog=prog, description=about)
    parser.add_argument("--pass", dest="stage", choices=("tuning", "reported"), required=True)
    parser.add_argument("--families", nargs="+", default=list(FAMILIES), choices=NAMES)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--write", type=Path, help=f"record the reported table under '{SECTION}' in this file")
    args = parser.parse_args(argv)
    if args.stage == "tuning":
        for family in args.families:
            print(json.dumps(tuning_pass(family, args.workers), indent=1), flush=True)
        return 0
    rows = []
    for family in args.families:
        rows += reported_pass(family, args.workers)
    done = json.loads(SUMMARY.read_text()) if SUMMARY.exists() else {}
    for family in args.families:
        done[family] = [r for r in rows if r["family"] == family]
    SUMMARY.write_text(json.dumps(done, indent=1))
    order = sorted(NAMES, key=lambda name: (FAMILIES.index(family_of(name)), name))  # a second pass by its first
    everything = [r for name in order for r in done.get(name, [])]
    text = table(everything)
    print(text)
    if args.write:
        from benchmarks.render_bench import write_section

        commit = subprocess.run(
            ["git", "log", "-1", "--format=%h", "--", PROTOCOL], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        protocol = (
            f"The protocol is `{PROTOCOL}` (last changed at {commit}), committed before the tuning pass; "
            "each family's B and seed counts are in `benchmarks/results/trainer_equivalence_tuning.json`, "
            "committed before its reported pass. Every seed's outcomes: "
            "`benchmarks/results/trainer_equivalence_runs.json`."
        )
        write_section(args.write, SECTION, "benchmarks.trainer_equivalence", argv, protocol, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
