"""Synthetic finished experiments, written through the engine's Store API without any training.

The dashboard's tests and its render benchmark need experiments of 4, 81 or 256
combinations in seconds. ``add_synthetic_experiment`` invents plausible grid curves,
evaluations and curriculum/vanilla runs for a CartPole grid, then plans it with the
engine's own ``make_plan`` and stores everything exactly where the pipeline would, so
``engine.results.experiment_report`` reads it back like a real experiment.

Example
-------
>>> import tempfile
>>> from engine.store import Store
>>> from engine.results import experiment_report
>>> with tempfile.TemporaryDirectory() as root, Store(root) as store:
...     exp = add_synthetic_experiment(store, values_per_parameter=2, n_parameters=2)
...     len(experiment_report(store, exp)["seeds"][0]["train_rewards"])
4
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from engine import planning
from engine.keys import training_key
from engine.pipeline import STAGES, summarize, training_reward
from engine.spec import ExperimentSpec
from engine.store import POOLED_SEED, Store, combo_key

__all__ = ["EFFECTS", "add_synthetic_experiment", "synthetic_spec"]

ENVIRONMENT = "cartpole"
PARAMETERS = {  # name -> (easiest, hardest), inside the family's declared ranges
    "gravity": (9.8, 20.0),
    "masspole": (0.1, 1.0),
    "length": (0.5, 2.0),
    "force_mag": (20.0, 5.0),
}
EFFECTS = (240.0, 120.0, 60.0, 2.0)
"""How much reward each parameter costs from its easiest to its hardest value; the last barely matters."""

GRID_STEPS = 4096
EPISODES = 16
PHASE_STEPS = 2048
MODEL = b"synthetic model: no weights, never loaded"


def synthetic_spec(
    values_per_parameter: int = 3,
    n_parameters: int = 4,
    *,
    seeds: Sequence[int] = (0, 1),
    name: str | None = None,
    mode: str = "independent",
    scope: str = "all",
) -> ExperimentSpec:
    """The spec of a synthetic CartPole grid of ``values_per_parameter ** n_parameters`` combinations.

    Values are given hardest-first for every other parameter, so the ordering has work to do.
    """
    if not 1 <= n_parameters <= len(PARAMETERS):
        raise ValueError(f"n_parameters: {n_parameters} is not allowed; it must be 1 to {len(PARAMETERS)}")
    if values_per_parameter < 1:
        raise ValueError(f"values_per_parameter: {values_per_parameter} is not allowed; it must be at least 1")
    parameters = {}
    for i, (param, (easy, hard)) in enumerate(list(PARAMETERS.items())[:n_parameters]):
        values = [round(float(v), 4) for v in np.linspace(easy, hard, values_per_parameter)]
        parameters[param] = values[::-1] if i % 2 else values
    size = values_per_parameter**n_parameters
    return ExperimentSpec.parse(
        {
            "name": name or f"synthetic {size} combinations",
            "environment": ENVIRONMENT,
            "parameters": parameters,
            "grid": {"timesteps": GRID_STEPS, "last_episodes": 4},
            "evaluation": {"episodes": 4, "seed": 100, "scope": scope},
            "curriculum": {"phase_timesteps": PHASE_STEPS},
            "seeds": list(seeds),
            "mode": mode,
        }
    )


def add_synthetic_experiment(
    store: Store,
    values_per_parameter: int = 3,
    n_parameters: int = 4,
    *,
    seeds: Sequence[int] = (0, 1),
    name: str | None = None,
    mode: str = "independent",
    scope: str = "all",
) -> int:
    """Store a finished synthetic experiment and return its id.

    Parameters
    ----------
    store : Store
        Where to write it.
    values_per_parameter, n_parameters : int
        The grid's shape: 2, 2 gives 4 combinations; 3, 4 gives 81; 4, 4 gives 256.
    seeds : sequence of int
        One set of results per seed; each seed's numbers come from its own generator.
    name : str, optional
        The experiment's name (default "synthetic N combinations").
    mode : {"independent", "pooled"}
        As in the spec: one plan per seed, or one from seed-averaged rewards.
    scope : {"all", "edges"}
        Which evaluations to store: every pair, or only the pairs the graph needs.
    """
    spec = synthetic_spec(values_per_parameter, n_parameters, seeds=seeds, name=name, mode=mode, scope=scope)
    names = spec.names
    combos = planning.combinations(spec.parameters)
    hardness = {c: _hardness(spec, c) for c in combos}
    exp = store.create_experiment(spec.to_dict(), spec.spec_hash, status="running")
    rewards: dict[int, dict[tuple, float]] = {}
    evaluations: dict[int, dict[tuple[tuple, tuple], float]] = {}
    for seed in spec.seeds:
        rng = np.random.default_rng([seed, len(combos)])
        rewards[seed] = {}
        for c in combos:
            key = training_key(spec, planning.as_dict(names, c), seed)
            curve = _curve(rng, _skill(hardness[c]) + rng.normal(0, 4), GRID_STEPS, EPISODES)
            store.put_training(
                key,
                environment=spec.environment,
                combination=planning.as_dict(names, c),
                algorithm=spec.algorithm,
                seed=seed,
                timesteps=GRID_STEPS,
                curve=curve,
                seconds=0.01,
                model=MODEL,
            )
            rewards[seed][c] = training_reward(curve, spec.grid.last_episodes)
        store.set_tasks(exp, "grid", [(seed, combo_key(planning.as_dict(names, c))) for c in combos], "done")
        evaluations[seed] = _evaluations(rng, combos, hardness, rewards[seed])
    plans = _plans(store, exp, spec, rewards, evaluations)
    for seed in spec.seeds:
        if scope == "edges":
            plan = plans[seed]
            needed = planning.required_evaluations([(e.source, e.target) for e in plan.edges], combos)
            evaluations[seed] = {p: r for p, r in evaluations[seed].items() if p in needed}
        rows = []
        for (a, b), r in evaluations[seed].items():
            key = training_key(spec, planning.as_dict(names, a), seed)
            rows.append(
                (
                    key,
                    combo_key(planning.as_dict(names, b)),
                    spec.evaluation.episodes,
                    spec.evaluation.seed,
                    r,
                    [r] * 4,
                    800,
                )
            )
        store.put_evaluations(rows)
    per_seed = [_runs(store, exp, spec, seed, plans[seed], evaluations[seed], len(combos)) for seed in spec.seeds]
    grid_steps = dict.fromkeys(spec.seeds, GRID_STEPS * len(combos))
    store.set_summary(exp, summarize(per_seed, spec.resolved_target_reward(), grid_steps))
    for stage in STAGES:
        store.set_progress(exp, stage, 1, 1, 0, 0)
    store.set_status(exp, "done")
    return exp


def _hardness(spec: ExperimentSpec, combo: tuple) -> np.ndarray:
    """Each parameter's hidden difficulty in [0, 1]: 0 at its easiest value, 1 at its hardest."""
    out = []
    for (param, values), v in zip(spec.parameters.items(), combo, strict=True):
        easy, hard = PARAMETERS[param]
        out.append(0.0 if len(values) == 1 else abs(v - easy) / abs(hard - easy))
    return np.array(out)


def _skill(hardness: np.ndarray) -> float:
    return 480.0 - float(np.dot(EFFECTS[: len(hardness)], hardness))


def _curve(
    rng: np.random.Generator, final: float, steps: int, episodes: int, start: int = 0, first: float = 20.0
) -> list[list[float]]:
    """A training curve of ``episodes`` episodes from about ``first`` that levels off near ``final``."""
    ends = np.linspace(start + steps / episodes, start + steps, episodes).round()
    progress = 1.0 - np.exp(-4.0 * np.linspace(0.1, 1.0, episodes))
    returns = first + (final - first) * progress + rng.normal(0, 6, episodes)
    return [[int(s), round(float(r), 3)] for s, r in zip(ends, returns, strict=True)]


def _evaluations(rng, combos, hardness, rewards) -> dict[tuple[tuple, tuple], float]:
    """Eval(M_a, b): a model does about its training reward at home and loses more the harder b is than a."""
    out = {}
    for a in combos:
        for b in combos:
            harder = np.clip(hardness[b] - hardness[a], 0.0, None)
            easier = np.clip(hardness[a] - hardness[b], 0.0, None)
            n = min(len(easier), 2)  # moving to an easier combination helps a little, along the first two
            loss = float(np.dot(EFFECTS[: len(harder)], harder)) ** 1.3 / 4.0 - 0.1 * float(
                np.dot(EFFECTS[:n], easier[:n])
            )
            out[(a, b)] = round(rewards[a] - loss + float(rng.normal(0, 3)), 3)
    return out


def _plans(store, exp, spec, rewards, evaluations) -> dict[int, planning.Plan]:
    kwargs = {
        "edges": spec.edges,
        "start": spec.combination_tuple("start"),
        "target": spec.combination_tuple("target"),
        "max_phases": spec.max_phases,
    }
    if spec.mode == "pooled":
        pooled = planning.make_plan(
            spec.parameters,
            planning.mean_over_seeds([rewards[s] for s in spec.seeds]),
            planning.mean_over_seeds([evaluations[s] for s in spec.seeds]),
            **kwargs,
        )
        store.put_plan(exp, POOLED_SEED, pooled.to_json())
        return dict.fromkeys(spec.seeds, pooled)
    plans = {}
    for seed in spec.seeds:
        plans[seed] = planning.make_plan(spec.parameters, rewards[seed], evaluations[seed], **kwargs)
        store.put_plan(exp, seed, plans[seed].to_json())
    return plans


def _runs(store, exp, spec, seed, plan, evaluations, n_combos) -> dict:
    """Store one seed's curriculum and vanilla runs; its per-seed comparison figures."""
    rng = np.random.default_rng([seed, n_combos, 7])
    names = spec.names
    target = evaluations[(plan.target, plan.target)]
    curve: list[list[float]] = []
    starts = []
    for i, phase in enumerate(plan.path):
        starts.append(i * PHASE_STEPS)
        final = _skill(_hardness(spec, phase)) + 15.0
        first = curve[-1][1] - 10.0 if curve else 20.0  # a new phase starts where the last one left off, a bit lower
        curve += _curve(rng, final, PHASE_STEPS, 6, start=i * PHASE_STEPS, first=first)
    t = PHASE_STEPS * len(plan.path)
    curriculum = target + 25.0 + float(rng.normal(0, 5))
    vanilla = target - 30.0 + float(rng.normal(0, 5))
    full_cost = target + float(rng.normal(0, 5))
    target_final = _skill(_hardness(spec, plan.target))
    runs = {
        "curriculum": {
            "timesteps": t,
            "eval_reward": curriculum,
            "eval_returns": [curriculum] * 4,
            "curve": curve,
            "seconds": 0.01,
            "phase_starts": starts,
            "phases": [planning.as_dict(names, p) for p in plan.path],
        },
        "vanilla": _vanilla(rng, vanilla, target_final - 40.0, t),
        "vanilla_full_cost": _vanilla(rng, full_cost, target_final, t + GRID_STEPS * n_combos),
    }
    for kind, result in runs.items():
        store.put_run(exp, seed, kind, result)
    target_reward = spec.resolved_target_reward()
    return {
        "seed": seed,
        "curriculum": curriculum,
        "vanilla": vanilla,
        "vanilla_full_cost": full_cost,
        "grid_target": target,
        "timesteps": t,
        "improvement": planning.improvement(target_reward, vanilla, curriculum),
        "improvement_full_cost": planning.improvement(target_reward, full_cost, curriculum),
    }


def _vanilla(rng, eval_reward: float, final: float, steps: int) -> dict:
    episodes = max(4, min(400, steps // 256))
    return {
        "timesteps": steps,
        "eval_reward": eval_reward,
        "eval_returns": [eval_reward] * 4,
        "curve": _curve(rng, final, steps, episodes),
        "seconds": 0.01,
    }
