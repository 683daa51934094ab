"""Studies: one set of experiments, one per environment and curriculum policy, run as one resumable job.

A study file names environments (each a partial experiment spec plus the thesis's budget
t and, optionally, the thesis's figures) and curriculum policies. ``expand`` turns it into
one ``ExperimentSpec`` per (environment, policy), every budget multiplied by that
environment's scale. The experiments share their grid trainings and evaluations through
the store's content keys, and their vanilla runs through ``keys.vanilla_key``, so a
policy costs its curriculum runs alone. ``engine.reports.study`` reads what the store holds
into the study report.

Planning-side only (no torch): ``run_study`` imports the pipeline when it runs.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Literal

from pydantic import Field, ValidationError

from engine.errors import SpecError
from engine.inputs import FrozenModel, decode_text, read_bounded, read_spec_data, shape_issues, short_repr
from engine.spec.model import ExperimentSpec
from engine.spec.sections import MAX_SEED

__all__ = [
    "REPORT_FORMAT",
    "PlannedExperiment",
    "SeedChoice",
    "StudySpec",
    "chosen_seeds",
    "expand",
    "parse_scales",
    "parse_seed_choices",
    "repository_root",
    "run_study",
]

REPORT_FORMAT = 1
MAX_SCALE = 10.0
"""The largest scale accepted: ten times the thesis's budgets."""


class ThesisFigures(FrozenModel):
    """The thesis's Table 6.7 row: vanilla V, curriculum C and I (a fraction: 0.8596 is +85.96 %)."""

    vanilla: float
    curriculum: float
    improvement: float


class StudyEnvironment(FrozenModel):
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
    excluded: str = Field("", max_length=2000)
    """Why the study's protocol leaves this environment out of its runs (its value rule found no reachable hard
    target, say), or empty. An excluded environment is not trained, not even with ``--only``; its report row
    says it was excluded, and why."""
    spec: dict[str, Any] = Field(default_factory=dict)
    """Further experiment-spec fields (``hyperparameters``, ``n_envs``, ``algorithm``, …)."""


class StudyProtocol(FrozenModel):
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


class StudyPolicy(FrozenModel):
    """One curriculum policy: the ``curriculum`` fields that differ between policies."""

    policy: Literal["threshold", "fixed", "grid-matched"]
    warm_start: Literal["grid"] | None = None
    reward_threshold: float | Literal["target"] | None = None
    """R for ``threshold``; ``target``: the environment's target reward T."""
    target_share: float = Field(0.0, ge=0, lt=1)
    """``curriculum.target_share``: the share of an earlier phase's environments that play the target."""
    exploratory: bool = False
    """Outside the primary family the protocol fixed before the runs (``docs/study-protocol.md``): reported in its
    own rows, marked, outside the primary family's corrections and the bar. It changes no run (not in the spec)."""


class StudySpec(FrozenModel):
    """A study file, validated; ``expand`` builds (and so validates) every experiment it names."""

    name: str = Field(min_length=1, max_length=80)
    seeds: list[int] = Field(min_length=1, max_length=1000)
    evaluation: dict[str, Any] = Field(default_factory=dict)
    protocol: StudyProtocol = StudyProtocol()
    protocol_file: str | None = Field(None, min_length=1, max_length=500)
    """The study's written protocol (``docs/study-protocol.md``): a path from the root of the repository that holds
    the study file. The report names the commit that last changed it and whether that precedes each row's results."""
    policies: dict[str, StudyPolicy] = Field(min_length=1, max_length=20)
    environments: dict[str, StudyEnvironment] = Field(min_length=1, max_length=50)
    note: str = Field("", max_length=4000)

    @classmethod
    def parse(cls, data: object, root: Path | None = None) -> StudySpec:
        """Validate study data; raises ``SpecError`` naming every bad field.

        ``root``: the repository its ``protocol_file`` is found in (``repository_root`` of the current folder where
        none is given)."""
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
        if all(p.exploratory for p in study.policies.values()):
            first = next(iter(study.policies))
            raise SpecError([(f"policies.{first}.exploratory", "every policy is exploratory: none is primary")])
        if study.protocol_file is not None:
            _check_protocol_file(study.protocol_file, root or repository_root(Path.cwd()))
        expand(study, {})  # every experiment must be a valid spec before anything runs
        return study

    @classmethod
    def from_file(cls, path: str | Path) -> StudySpec:
        """A study file, validated; its ``protocol_file`` is found in the repository that holds it."""
        raw = read_bounded(path, "study file")
        data = read_spec_data(decode_text(raw, f"study file {str(path)!r}"))
        return cls.parse(data, repository_root(Path(path).resolve().parent))


def repository_root(start: Path) -> Path:
    """The repository holding ``start``: the nearest folder at or above it with a ``.git`` (a folder, or a
    worktree's file); the current folder where none has one (a copy without git)."""
    start = start.resolve()
    for folder in (start, *start.parents):
        if (folder / ".git").exists():
            return folder
    return Path.cwd().resolve()


def _check_protocol_file(value: str, root: Path) -> None:
    """Refuse a protocol file that is not a relative path, inside ``root``, to an existing file."""
    posix, windows = PurePosixPath(value), PureWindowsPath(value)
    if posix.is_absolute() or windows.is_absolute() or windows.drive:
        why = "an absolute path"
    elif ".." in posix.parts or ".." in windows.parts:
        why = "it climbs out with '..'"
    else:
        try:
            found = (root / value).resolve()
            if not found.is_relative_to(root.resolve()):
                why = "it leads out of the repository through a link"
            else:
                why = "" if found.is_file() else "a folder, not a file" if found.is_dir() else "no such file"
        except (OSError, ValueError) as err:
            why = f"it cannot be read ({type(err).__name__})"
        if not why:
            return
    raise SpecError(
        [
            (
                "protocol_file",
                f"{short_repr(value)} is not allowed ({why}); it must be a relative path inside the repository"
                f" ({root}) to an existing file, such as docs/study-protocol.md",
            )
        ]
    )


@dataclass(frozen=True)
class PlannedExperiment:
    """One experiment of a study: which environment and policy, at which scale, and its spec."""

    environment: str
    policy: str
    scale: float
    spec: ExperimentSpec


SeedChoice = int | list[int]
"""Which of the study's seeds an environment runs on: its first N (``int``), or these of them (a list)."""


def parse_seed_choices(texts: Sequence[str], study: StudySpec) -> dict[str, SeedChoice]:
    """``--seeds ENV=N`` (the study's first N seeds) and ``--seeds ENV=A-B`` (its seeds A to B: a part of a study
    run in parts by seed, whose report a later part carries, ``engine.reports.study_carry.carry``), checked against the
    study's environments and seeds before anything runs. Raises ``SpecError`` naming each bad one."""
    issues: list[tuple[str, str]] = []
    out: dict[str, SeedChoice] = {}
    allowed = f"give ENV=N (its first N of the study's {len(study.seeds)} seeds) or ENV=A-B (its seeds A to B)"
    for text in texts:
        name, _, value = text.partition("=")
        field = (
            f"--seeds {name}" if name in study.environments else f"--seeds {short_repr(name)}" if name else "--seeds"
        )
        first, dash, last = value.partition("-")
        if name not in study.environments:
            issues.append((field, f"is not an environment of this study: {', '.join(study.environments)}"))
        elif name in out:
            issues.append((field, "is given twice; give each environment once"))
        elif not (first.isascii() and first.isdigit() and len(first) <= 12) or (
            dash and not (last.isascii() and last.isdigit() and len(last) <= 12)
        ):
            issues.append((field, f"{short_repr(value)} is not allowed; {allowed}"))
        elif not dash:
            n = int(first)
            if not 1 <= n <= len(study.seeds):
                issues.append((field, f"{n} is not allowed; it must be in 1..{len(study.seeds)} (the study's seeds)"))
            else:
                out[name] = n
        else:
            a, b = int(first), int(last)
            chosen = [s for s in study.seeds if a <= s <= b]
            if a > b:
                issues.append((field, f"{value} is not allowed; A must be at most B"))
            elif len(chosen) != b - a + 1:
                issues.append((field, f"{value} is not allowed: not every seed from {a} to {b} is one of the study's"))
            else:
                out[name] = chosen
    if issues:
        raise SpecError(issues)
    return out


def chosen_seeds(study: StudySpec, choice: SeedChoice | None) -> list[int]:
    """The study's seeds an environment runs on, in the study's order (``SeedChoice``; None: all of them)."""
    if choice is None:
        return list(study.seeds)
    if isinstance(choice, int):
        return list(study.seeds[:choice])
    wanted = set(choice)
    return [s for s in study.seeds if s in wanted]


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
    study: StudySpec, scales: Mapping[str, float], seed_choices: Mapping[str, SeedChoice] | None = None
) -> list[PlannedExperiment]:
    """One experiment spec per (environment, policy), environments in file order; scale 1 where none is given.

    ``seed_choices`` runs an environment on some of the study's seeds only (``chosen_seeds``): its first n (a slow
    one, on a small machine), or its seeds A to B (one part of a study too long for one sitting).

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
                "seeds": chosen_seeds(study, (seed_choices or {}).get(env_name)),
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
    off, and finished experiments are not run again. An environment's policies whose curriculum
    runs can share batches (``pipeline.shares_batches``: batched runs) run together, their
    curriculum runs as one batch per worker; the others one after the other. Check every spec with
    ``pipeline.preflight`` first, as ``python -m engine study`` does before it opens the store.
    """
    from engine.running import lifecycle
    from engine.running.executors import make_executor
    from engine.running.pipeline import run_experiments, shares_batches

    ids: dict[tuple[str, str], int] = {}
    executor = None
    try:
        for env_name in dict.fromkeys(p.environment for p in planned):
            todo = []
            for p in (p for p in planned if p.environment == env_name):
                found = store.find_experiment(p.spec.spec_hash)
                if found is not None and store.experiment(found)["status"] == "done":
                    ids[(p.environment, p.policy)] = found
                    if on_start:
                        on_start(p, found, False)
                else:
                    todo.append(p)
            if not todo:
                continue
            if executor is None:
                first = todo[0].spec
                executor = make_executor(workers, backend or first.executor, address or first.ray_address)
            # an environment's policies with batched runs train their curriculum runs as one batch per worker
            groups = [todo] if shares_batches([p.spec for p in todo]) else [[p] for p in todo]
            for group in groups:
                started = []
                for p in group:
                    exp_id, _, _ = lifecycle.start_run(store, p.spec.to_dict(), p.spec.spec_hash, os.getpid())
                    ids[(p.environment, p.policy)] = exp_id
                    started.append((p.spec, exp_id))
                    if on_start:
                        on_start(p, exp_id, True)
                run_experiments(started, store, executor=executor, on_progress=on_progress)
    finally:
        if executor is not None:
            executor.close()
    return ids
