"""Studies: one set of experiments, one per environment and curriculum policy, run as one resumable job.

A study file names environments (each a partial experiment spec plus the thesis's budget
t and, optionally, the thesis's figures) and curriculum policies. ``expand`` turns it into
one ``ExperimentSpec`` per (environment, policy), every budget multiplied by that
environment's scale. The experiments share their grid trainings and evaluations through
the store's content keys, and their vanilla runs through ``keys.vanilla_key``, so a
policy costs its curriculum runs alone. ``report`` reads what the store holds into the
study report; ``to_markdown`` writes it as ``docs/study.md``.

Planning-side only (no torch): ``run_study`` imports the pipeline when it runs.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from engine.errors import SpecError
from engine.inputs import decode_text, read_bounded, read_spec_data, shape_issues, short_repr
from engine.spec import MAX_SEED, ExperimentSpec

__all__ = [
    "REPORT_FORMAT",
    "PlannedExperiment",
    "StudySpec",
    "expand",
    "parse_scales",
    "parse_seed_counts",
    "read_report",
    "report",
    "run_study",
    "to_markdown",
]

REPORT_FORMAT = 1
MAX_SCALE = 10.0
"""The largest scale accepted: ten times the thesis's budgets."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True, allow_inf_nan=False)


class ThesisFigures(_Frozen):
    """The thesis's Table 6.7 row: vanilla V, curriculum C and I (a fraction: 0.8596 is +85.96 %)."""

    vanilla: float
    curriculum: float
    improvement: float


class StudyEnvironment(_Frozen):
    """One environment of a study: the fields of an experiment spec that belong to it, and its budget."""

    environment: str
    parameters: dict[str, list[float]] = Field(min_length=1)
    """Each parameter's values, written in the order one expects from easy to hard (the report
    checks the ordering found against it)."""
    t: int = Field(gt=0, le=10**9)
    """The budget at scale 1 (the thesis's "maximum iterations"): every policy's run and vanilla get t × scale."""
    target_reward: float | None = None
    thesis: ThesisFigures | None = None
    note: str = Field("", max_length=2000)
    """Why the values were chosen as they were; printed in the report."""
    spec: dict[str, Any] = Field(default_factory=dict)
    """Further experiment-spec fields (``hyperparameters``, ``n_envs``, ``algorithm``, …)."""


class StudyProtocol(_Frozen):
    """How the budgets follow from t: the same rule for every environment."""

    grid_fraction: float = Field(0.125, gt=0, le=10)
    """grid.timesteps = t × scale × grid_fraction."""
    phase_fraction: float = Field(0.25, gt=0, le=1)
    """k = t × scale × phase_fraction (the most steps of each phase before the target's)."""
    max_phases: int = Field(3, ge=2, le=100)
    """The most nodes on a path, start and target included."""
    window: int = Field(10, gt=0, le=10**6)
    min_episodes: int = Field(10, ge=0, le=10**6)
    last_episodes: int = Field(10, gt=0, le=10**6)


class StudyPolicy(_Frozen):
    """One curriculum policy: the ``curriculum`` fields that differ between policies."""

    policy: Literal["threshold", "fixed", "grid-matched"]
    warm_start: Literal["grid"] | None = None
    reward_threshold: float | Literal["target"] | None = None
    """R for ``threshold``; ``target``: the environment's target reward T."""
    target_share: float = Field(0.0, ge=0, lt=1)
    """``curriculum.target_share``: the share of an earlier phase's environments that play the target."""


class StudySpec(_Frozen):
    """A study file, validated; ``expand`` builds (and so validates) every experiment it names."""

    name: str = Field(min_length=1, max_length=80)
    seeds: list[int] = Field(min_length=1, max_length=1000)
    evaluation: dict[str, Any] = Field(default_factory=dict)
    protocol: StudyProtocol = StudyProtocol()
    policies: dict[str, StudyPolicy] = Field(min_length=1, max_length=20)
    environments: dict[str, StudyEnvironment] = Field(min_length=1, max_length=50)
    note: str = Field("", max_length=4000)

    @classmethod
    def parse(cls, data: object) -> StudySpec:
        """Validate study data; raises ``SpecError`` naming every bad field."""
        issues = shape_issues(data)
        if issues:
            raise SpecError(issues)
        try:
            study = cls.model_validate(data)
        except ValidationError as err:
            raise SpecError(
                [
                    (".".join(str(p) for p in e["loc"]), f"{e['msg']} (got {short_repr(e.get('input'))})")
                    for e in err.errors()
                ]
            ) from None
        bad = [s for s in study.seeds if not 0 <= s <= MAX_SEED]
        if bad:
            raise SpecError([("seeds", f"{bad[0]} is not allowed; seeds are in 0..{MAX_SEED}")])
        expand(study, {})  # every experiment must be a valid spec before anything runs
        return study

    @classmethod
    def from_file(cls, path: str | Path) -> StudySpec:
        raw = read_bounded(path, "study file")
        return cls.parse(read_spec_data(decode_text(raw, f"study file {str(path)!r}")))


@dataclass(frozen=True)
class PlannedExperiment:
    """One experiment of a study: which environment and policy, at which scale, and its spec."""

    environment: str
    policy: str
    scale: float
    spec: ExperimentSpec


def parse_seed_counts(counts: Mapping[str, int], study: StudySpec) -> dict[str, int]:
    """``--seeds ENV=N``: checked against the study's environments and seeds."""
    issues = [(f"--seeds {n}", "is not an environment of this study") for n in counts if n not in study.environments]
    issues += [
        (f"--seeds {n}", f"{c} is not allowed; it must be in 1..{len(study.seeds)} (the study's seeds)")
        for n, c in counts.items()
        if not 1 <= c <= len(study.seeds)
    ]
    if issues:
        raise SpecError(issues)
    return dict(counts)


def parse_scales(default: float, overrides: Mapping[str, float], study: StudySpec) -> dict[str, float]:
    """Each environment's scale: ``default``, or its override; refuses unknown names and bad values."""
    issues = [(f"--scale {n}", "is not an environment of this study") for n in overrides if n not in study.environments]
    for name, f in {"--scale": default, **{f"--scale {k}": v for k, v in overrides.items()}}.items():
        if not (isinstance(f, float | int) and math.isfinite(f) and 0 < f <= MAX_SCALE):
            issues.append((name, f"{f!r} is not allowed; a scale is a number in (0, {MAX_SCALE:g}]"))
    if issues:
        raise SpecError(issues)
    return {n: float(overrides.get(n, default)) for n in study.environments}


def expand(
    study: StudySpec, scales: Mapping[str, float], seed_counts: Mapping[str, int] | None = None
) -> list[PlannedExperiment]:
    """One experiment spec per (environment, policy), environments in file order; scale 1 where none is given.

    ``seed_counts`` runs an environment on the first n of the study's seeds only (a slow one, on a small machine).

    Raises
    ------
    SpecError
        Naming ``environments.<name>.…`` for a field that makes an invalid experiment.
    """
    p = study.protocol
    out, issues = [], []
    for env_name, env in study.environments.items():
        scale = scales.get(env_name, 1.0)
        budget = max(1, round(env.t * scale))
        for policy_name, pol in study.policies.items():
            curriculum: dict[str, Any] = {
                "policy": pol.policy,
                "phase_timesteps": max(1, round(budget * p.phase_fraction)),
                "total_timesteps": budget,
                "window": p.window,
                "min_episodes": p.min_episodes,
            }
            if pol.warm_start:
                curriculum["warm_start"] = pol.warm_start
            if pol.target_share:
                curriculum["target_share"] = pol.target_share
            if pol.reward_threshold is not None:
                curriculum["reward_threshold"] = (
                    _target_reward(env) if pol.reward_threshold == "target" else pol.reward_threshold
                )
            data = {
                **env.spec,
                "name": f"{study.name} · {env_name} · {policy_name}"[:120],
                "environment": env.environment,
                "parameters": env.parameters,
                "max_phases": p.max_phases,
                "grid": {"timesteps": max(1, round(budget * p.grid_fraction)), "last_episodes": p.last_episodes},
                "evaluation": study.evaluation,
                "curriculum": curriculum,
                "seeds": study.seeds[: (seed_counts or {}).get(env_name, len(study.seeds))],
            }
            if env.target_reward is not None:
                data["target_reward"] = env.target_reward
            try:
                spec = ExperimentSpec.parse(data)
            except SpecError as err:
                issues += [(f"environments.{env_name}.{field}", reason) for field, reason in err.issues]
                break
            out.append(PlannedExperiment(env_name, policy_name, scale, spec))
    if issues:
        raise SpecError(issues)
    return out


def _target_reward(env: StudyEnvironment) -> float:
    if env.target_reward is not None:
        return env.target_reward
    from engine.envs import get_family

    return get_family(env.environment).target_reward


# --- running ------------------------------------------------------------------------------


def run_study(
    study: StudySpec,
    store,
    planned: list[PlannedExperiment],
    *,
    workers: int | None = None,
    backend: str | None = None,
    address: str | None = None,
    on_start: Callable[[PlannedExperiment, int, bool], None] | None = None,
    on_progress: Callable | None = None,
) -> dict[tuple[str, str], int]:
    """Run (or resume) every planned experiment in order, on one executor; return their ids.

    Each experiment is found by its spec hash, so a second call resumes where a kill left
    off, and finished experiments are not run again. Check every spec with
    ``pipeline.preflight`` first, as ``python -m engine study`` does before it opens the store.
    """
    from engine import lifecycle
    from engine.executors import make_executor
    from engine.pipeline import run_experiment

    ids: dict[tuple[str, str], int] = {}
    executor = None
    try:
        for p in planned:
            found = store.find_experiment(p.spec.spec_hash)
            if found is not None and store.experiment(found)["status"] == "done":
                ids[(p.environment, p.policy)] = found
                if on_start:
                    on_start(p, found, False)
                continue
            if executor is None:
                executor = make_executor(workers, backend or p.spec.executor, address or p.spec.ray_address)
            exp_id, _, _ = lifecycle.start_run(store, p.spec.to_dict(), p.spec.spec_hash, os.getpid())
            ids[(p.environment, p.policy)] = exp_id
            if on_start:
                on_start(p, exp_id, True)
            run_experiment(p.spec, store, exp_id, executor=executor, on_progress=on_progress)
    finally:
        if executor is not None:
            executor.close()
    return ids


# --- the report ---------------------------------------------------------------------------


def report(study: StudySpec, store, planned: list[PlannedExperiment], *, source: str = "") -> dict:
    """The study report from what the store holds: finished experiments in full, the rest as not run.

    Plain data (JSON-ready), so ``docs/study.json`` rebuilds the page without the store.
    """
    from engine.keys import grid_keys

    by_env: dict[str, list[PlannedExperiment]] = {}
    for p in planned:
        by_env.setdefault(p.environment, []).append(p)
    envs = []
    for env_name, items in by_env.items():
        env = study.environments[env_name]
        first = items[0].spec
        row: dict[str, Any] = {
            "name": env_name,
            "environment": env.environment,
            "parameters": env.parameters,
            "note": env.note,
            "scale": items[0].scale,
            "thesis_t": env.t,
            "t": first.curriculum.total_timesteps,
            "k": first.curriculum.phase_timesteps,
            "grid_timesteps": first.grid.timesteps,
            "seeds": list(first.seeds),
            "target_reward": first.resolved_target_reward(),
            "thesis": env.thesis.model_dump() if env.thesis else None,
            "policies": [],
        }
        done_plans: dict[int, dict] | None = None
        cost = Counter()
        for p in items:
            exp_id = store.find_experiment(p.spec.spec_hash)
            status = store.experiment(exp_id)["status"] if exp_id is not None else "not run"
            entry: dict[str, Any] = {"policy": p.policy, "experiment_id": exp_id, "status": status}
            entry["settings"] = study.policies[p.policy].model_dump(exclude_defaults=True)
            if status == "done":
                summary = store.experiment(exp_id)["summary"]
                entry.update(
                    vs_vanilla=summary["vs_vanilla"],
                    vs_vanilla_design_cost=summary["vs_vanilla_design_cost"],
                    per_seed=summary["per_seed"],
                    timesteps=summary["timesteps"]["mean"],
                    design_cost=summary["design_cost"]["mean"],
                )
                runs = store.runs(exp_id)
                cost["curriculum_steps"] += sum(r["timesteps"] for (s, k), r in runs.items() if k == "curriculum")
                cost["curriculum_seconds"] += sum(r["seconds"] for (s, k), r in runs.items() if k == "curriculum")
                if done_plans is None:  # the design (ordering, paths, vanilla) is the same for every policy
                    done_plans = store.plans(exp_id)
                    row.update(start=summary["start"], target=summary["target"], ordering=summary["ordering"])
                    for (_, kind), r in runs.items():
                        if kind != "curriculum":
                            cost["vanilla_steps"] += r["timesteps"]
                            cost["vanilla_seconds"] += r["seconds"]
            row["policies"].append(entry)
        row["status"] = _env_status([e["status"] for e in row["policies"]])
        if done_plans is not None:
            row["ordering_matches_intuition"] = {
                n: [float(v) for v in row["ordering"][n]] == [float(v) for v in env.parameters[n]]
                for n in env.parameters
            }
            row["own_orderings_agree"] = all(
                pl.get("own_ordering", pl["ordering"]) == pl["ordering"] for pl in done_plans.values()
            )
            row["paths"] = _path_agreement(done_plans)
            trainings = store.trainings(grid_keys(first).values())
            cost["grid_steps"] = sum(t["timesteps"] for t in trainings.values())
            cost["grid_seconds"] = sum(t["seconds"] for t in trainings.values())
            done = next(e for e in row["policies"] if e["status"] == "done")
            cost["evaluation_steps"] = sum(r["design_cost"] for r in done["per_seed"]) - cost["grid_steps"]
            if first.mode == "pooled":
                cost["evaluation_steps"] = done["per_seed"][0]["design_cost"] - cost["grid_steps"]
            row["cost"] = {k: round(v, 1) for k, v in cost.items()}
        envs.append(row)
    return {
        "format": REPORT_FORMAT,
        "study": study.name,
        "source": source,
        "command": _command(source, study, planned),
        "note": study.note,
        "protocol": study.protocol.model_dump(),
        "evaluation": dict(study.evaluation),
        "policies": {n: p.model_dump(exclude_defaults=True) for n, p in study.policies.items()},
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.machine(),
            "python": platform.python_version(),
        },
        "written": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "environments": envs,
    }


def _command(source: str, study: StudySpec, planned: list[PlannedExperiment]) -> str:
    """The ``python -m engine study`` command that plans these experiments (scales and seed counts)."""
    scales = {p.environment: p.scale for p in planned}
    counts = {p.environment: len(p.spec.seeds) for p in planned}
    default = Counter(scales.values()).most_common(1)[0][0]
    words = ["python -m engine study", source or "STUDY.yaml"]
    if default != 1.0:
        words.append(f"--scale {default:g}")
    words += [f"--scale {n}={f:g}" for n, f in scales.items() if f != default]
    words += [f"--seeds {n}={c}" for n, c in counts.items() if c != len(study.seeds)]
    return " ".join(words)


def _env_status(statuses: list[str]) -> str:
    if all(s == "done" for s in statuses):
        return "done"
    if any(s == "done" for s in statuses):
        return "partial"
    return "running" if any(s in ("running", "cancelling") for s in statuses) else "not run"


def _path_agreement(plans: Mapping[int, dict]) -> dict[str, Any]:
    """The most common path over seeds and the share of seeds that took it."""
    paths = Counter(_path_text(pl["path"]) for pl in plans.values() if pl.get("path"))
    if not paths:
        return {"most_common": None, "share": 0.0, "distinct": 0}
    text, n = paths.most_common(1)[0]
    return {"most_common": text, "share": n / sum(paths.values()), "distinct": len(paths)}


def _path_text(path: list[Mapping[str, float]]) -> str:
    return " → ".join("(" + ", ".join(f"{v:g}" for v in c.values()) + ")" for c in path)


# --- markdown ----------------------------------------------------------------------------


def _est(e: Mapping | None, *, percent: bool = False, signed: bool = False, digits: int = 1) -> str:
    if e is None or e.get("value") is None:
        return "undefined"
    f = (
        (lambda x: f"{100 * x:+.{digits}f} %")
        if percent
        else (lambda x: f"{x:+.{digits}f}" if signed else f"{x:.{digits}f}")
    )
    if e.get("low") is None:
        return f(e["value"])
    return f"{f(e['value'])} [{f(e['low'])}, {f(e['high'])}]"


def _ci_above_zero(e: Mapping | None) -> bool:
    return bool(e and e.get("low") is not None and e["low"] > 0)


def to_markdown(rep: Mapping[str, Any]) -> str:
    """The study report as Markdown: Table 6.7 side by side, one row per policy, orderings, paths, cost."""
    lines = [f"# Study: {rep['study']}", ""]
    if rep.get("note"):
        lines += [rep["note"].strip(), ""]
    m = rep["machine"]
    lines += [
        f"Written {rep['written']} from the store by `{rep['command']}`,"
        f" on {m['cpus']} CPUs ({m['processor']}, {m['platform']}, Python {m['python']}).",
        "",
        "Brackets are 95 % percentile-bootstrap confidence intervals over seeds (10,000 resamples, pairs kept"
        " together). I is computed from the mean rewards with shortfall δ(R) = max(0, T − R); it is undefined when"
        " vanilla reaches T. P(C > V) is the share of seed pairs where the curriculum run beats vanilla.",
        "",
    ]
    envs = rep["environments"]
    lines += ["## Table 6.7 side by side", ""]
    lines += [
        "| environment | scale | T | t (ours) | seeds | thesis V | thesis C | thesis I "
        "| best policy | our V | our C | our I |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|",
    ]
    for env in envs:
        th = env.get("thesis") or {}
        done = [p for p in env["policies"] if p["status"] == "done"]
        thesis_cells = (
            [f"{th['vanilla']}", f"{th['curriculum']}", f"{100 * th['improvement']:+.2f} %"] if th else ["—"] * 3
        )
        if done:
            best = max(done, key=lambda p: p["vs_vanilla"]["gain"]["value"])
            vv = best["vs_vanilla"]
            ours = [best["policy"], _est(vv["vanilla"]), _est(vv["curriculum"]), _improvement(vv)]
        else:
            ours = [f"*{env['status']}*", "", "", ""]
        lines.append(
            f"| {env['name']} | {env['scale']:g} | {env['target_reward']:g} | {env['t']:,} | {len(env['seeds'])} | "
            + " | ".join(thesis_cells + ours)
            + " |"
        )
    lines += [
        "",
        "Our C and I are those of the policy with the largest mean reward gain at equal t; every policy is below."
        " Choosing the best of several policies after the fact flatters it: read the per-policy rows and their CIs.",
        "",
        "## Every policy against vanilla",
        "",
        "| environment | policy | C − V (same t) | I (same t) | P(C > V) "
        "| C − V (t + design cost) | I (t + design cost) | P(C > V) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    wins_t, wins_dc, reached = set(), set(), set()
    for env in envs:
        for p in env["policies"]:
            if p["status"] != "done":
                lines.append(f"| {env['name']} | {p['policy']} | *{p['status']}* | | | | | |")
                continue
            a, b = p["vs_vanilla"], p["vs_vanilla_design_cost"]
            if a["vanilla_reached_target"]:
                reached.add(env["name"])
            if _ci_above_zero(a["gain"]):
                wins_t.add(env["name"])
            if _ci_above_zero(b["gain"]):
                wins_dc.add(env["name"])
            lines.append(
                f"| {env['name']} | {p['policy']} | {_est(a['gain'], signed=True)} | {_improvement(a)} | "
                f"{_est(a['probability_of_improvement'], digits=2)} | {_est(b['gain'], signed=True)} | "
                f"{_improvement(b)} | "
                f"{_est(b['probability_of_improvement'], digits=2)} |"
            )
    ran = [e for e in envs if e["status"] != "not run"]
    lines += [
        "",
        "## The bar",
        "",
        f"- Some policy beats vanilla at equal t with the gain's CI above 0: **{len(wins_t)} of {len(envs)}**"
        f" environments ({', '.join(sorted(wins_t)) or 'none'}); the goal is 4 of 6"
        f" ({'met' if len(wins_t) >= 4 else 'not met'}).",
        f"- Some policy also beats vanilla at t + design cost: **{len(wins_dc)} of {len(envs)}**"
        f" ({', '.join(sorted(wins_dc)) or 'none'}); the goal is 2 ({'met' if len(wins_dc) >= 2 else 'not met'}).",
        *(
            f"- Caution on {name}: vanilla at t already reaches T there, so the target is not hard at this budget,"
            " and a win against vanilla at t + design cost means the longer vanilla run did worse, not that the"
            " curriculum helped (see its seeds below)."
            for name in sorted(reached & wins_dc)
        ),
        f"- Environments with results: {len(ran)} of {len(envs)}.",
        "",
        "## Per environment",
        "",
    ]
    for env in envs:
        lines += [f"### {env['name']} (`{env['environment']}`)", ""]
        if env.get("note"):
            lines += [env["note"].strip(), ""]
        lines.append(
            f"Scale {env['scale']:g}: t = {env['t']:,} (the thesis's {env['thesis_t']:,} × {env['scale']:g}), "
            f"k = {env['k']:,}, grid trainings of {env['grid_timesteps']:,} steps, {len(env['seeds'])} seeds "
            f"({_seed_range(env['seeds'])}). Values as written (expected easy → hard): "
            + "; ".join(f"`{n}` " + " → ".join(f"{v:g}" for v in vs) for n, vs in env["parameters"].items())
            + "."
        )
        lines.append("")
        if env["status"] in ("not run", "running"):
            lines += ["Running now: no results yet." if env["status"] == "running" else "Not run yet.", ""]
            continue
        if "ordering" in env:
            found = "; ".join(f"`{n}` " + " → ".join(f"{v:g}" for v in vs) for n, vs in env["ordering"].items())
            match = env["ordering_matches_intuition"]
            differs = [n for n, ok in match.items() if not ok]
            lines += [
                f"- Ordering found (experiment ordering, every seed's training rewards): {found}. "
                + (
                    "It matches the expected order."
                    if not differs
                    else f"It differs from the expected order for {', '.join(f'`{n}`' for n in differs)}."
                ),
                f"- Start {_combo(env['start'])}, target {_combo(env['target'])}."
                + ("" if env["own_orderings_agree"] else " The seeds' own orderings do not all agree with it."),
                f"- Path taken by most seeds: {env['paths']['most_common']}"
                f" ({100 * env['paths']['share']:.0f} % of seeds;"
                f" {env['paths']['distinct']} distinct paths).",
            ]
            c = env["cost"]
            lines += [
                f"- Cost in env steps: grid {c.get('grid_steps', 0):,.0f},"
                f" evaluations {c.get('evaluation_steps', 0):,.0f},"
                f" curriculum runs {c.get('curriculum_steps', 0):,.0f}, vanilla runs {c.get('vanilla_steps', 0):,.0f}."
                f" Worker-seconds (one core each): grid {c.get('grid_seconds', 0):,.0f}, curriculum"
                f" {c.get('curriculum_seconds', 0):,.0f}, vanilla {c.get('vanilla_seconds', 0):,.0f}.",
                "",
            ]
            done = [p for p in env["policies"] if p["status"] == "done"]
            if done:
                rows = done[0]["per_seed"]
                worse = sum(r["vanilla_design_cost"] < r["vanilla"] for r in rows)
                lines[-1:-1] = [
                    f"- Vanilla given t + design cost scored below vanilla at t on {worse} of {len(rows)} seeds"
                    + (": more training made it worse there." if worse * 2 > len(rows) else ".")
                ]
                seeds = [r["seed"] for r in rows]
                lines += [
                    "| seed | vanilla V (t) | vanilla (t + design cost) | "
                    + " | ".join(f"C: {p['policy']}" for p in done)
                    + " |",
                    "|---:|---:|---:|" + "---:|" * len(done),
                ]
                for i, s in enumerate(seeds):
                    r0 = done[0]["per_seed"][i]
                    lines.append(
                        f"| {s} | {r0['vanilla']:.1f} | {r0['vanilla_design_cost']:.1f} | "
                        + " | ".join(f"{p['per_seed'][i]['curriculum']:.1f}" for p in done)
                        + " |"
                    )
                lines.append("")
    return "\n".join(lines).rstrip() + "\n"


def _improvement(c: Mapping) -> str:
    return "undefined: vanilla reached T" if c["vanilla_reached_target"] else _est(c["improvement"], percent=True)


def _combo(c: Mapping[str, float]) -> str:
    return "(" + ", ".join(f"{k}={v:g}" for k, v in c.items()) + ")"


def _seed_range(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ", ".join(map(str, seeds))


def read_report(path: str | Path) -> dict | None:
    """A study report JSON written by ``python -m engine study``, or None if the file is not one.

    Read through the spec readers' bounds, so a huge or binary file is refused, not loaded.
    """
    import json

    try:
        data = json.loads(decode_text(read_bounded(path, "study report"), str(path)))
    except (SpecError, ValueError, OSError):
        return None
    ok = isinstance(data, dict) and data.get("format") == REPORT_FORMAT and isinstance(data.get("environments"), list)
    return data if ok else None
