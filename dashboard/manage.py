"""What the Experiments, Setup and Runs pages share: the setup form's state, cost estimates, launching.

No ``st.*`` calls here, so every function can be tested without a browser. The setup form
is a flat mapping of session keys (``setup.grid.timesteps``, ``setup.values.g``, ...): a
field's key is ``setup.`` plus its path in the spec, so a validation issue of
``ExperimentSpec.parse`` (``grid.timesteps``, ``parameters.g.2``) finds its field by prefix.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from engine import planning
from engine.envs import EnvFamily, Parameter, families, get_family
from engine.errors import SpecError
from engine.launcher import PROJECT_ROOT, ensure_worker, process_alive
from engine.pipeline import STAGES
from engine.spec import CurriculumSpec, EvaluationSpec, ExperimentSpec, GridSpec, read_spec_data
from engine.store import Store

__all__ = [
    "ACTIVE",
    "EVALUATION_SPEEDUP",
    "EXAMPLES",
    "NO_WORKER_ENV",
    "ROUGH_STEPS_PER_SECOND",
    "SCALARS",
    "Estimate",
    "Example",
    "Rate",
    "combination_label",
    "default_spec",
    "elapsed",
    "estimate",
    "experiment_rows",
    "field_issues",
    "form_from_spec",
    "format_compact",
    "format_duration",
    "format_number",
    "launch",
    "measured_rate",
    "overall_progress",
    "parse_numbers",
    "plain",
    "resume",
    "spec_from_form",
    "spec_from_text",
    "stage_rows",
    "start_worker",
    "status_grid",
    "time_left",
    "worker_is_gone",
]

NO_WORKER_ENV = "CURRIGRAPH_NO_WORKER"
"""Set to 1 to queue experiments without starting a worker (the tests do; so can a team that runs its own)."""
ROUGH_STEPS_PER_SECOND = 2000.0
"""Env steps per second of one training process when the store has no measurement yet (PPO, small MLP)."""
EVALUATION_SPEEDUP = 10.0
"""How many evaluation steps (inference only) cost one training step; about 15 measured here, 10 to be safe."""
ACTIVE = ("queued", "running", "cancelling")
"""The statuses of an experiment that is not finished."""
KEY = "setup."
"""The prefix of every setup form key in the session state."""
MAX_UPLOAD_BYTES = 1_000_000

# Form fields that are one scalar of the spec: the path (= key without the prefix) and its kind.
SCALARS: dict[str, str] = {
    "name": "text",
    "edges": "text",
    "max_phases": "int?",
    "algorithm": "text",
    "n_envs": "int?",
    "mode": "text",
    "target_reward": "float?",
    "max_combinations": "int",
    "executor": "text",
    "ray_address": "text?",
    "grid.timesteps": "int",
    "grid.last_episodes": "int",
    "grid.patience": "int?",
    "grid.min_timesteps": "int",
    "grid.min_delta": "float",
    "evaluation.episodes": "int",
    "evaluation.seed": "int",
    "evaluation.scope": "text",
    "curriculum.phase_timesteps": "int",
    "curriculum.reward_threshold": "float?",
    "curriculum.window": "int",
    "curriculum.min_episodes": "int",
    "curriculum.total_timesteps": "int?",
}
_OWN_FIELDS = ("environment", "parameters", "target", "start", "seeds", "hyperparameters")
_NESTED = ("grid", "evaluation", "curriculum")


@dataclass(frozen=True)
class Example:
    """A ready-made experiment a first-time user can run with one click."""

    file: str
    title: str
    blurb: str

    @property
    def path(self) -> Path:
        return PROJECT_ROOT / "examples" / self.file

    def spec(self) -> ExperimentSpec:
        return ExperimentSpec.from_file(self.path)


EXAMPLES = (
    Example(
        "pendulum_g_m.yaml",
        "Pendulum: gravity × mass",
        "Swing a pendulum up under stronger gravity and a heavier bob. PPO, 3 × 2 combinations, 3 seeds.",
    ),
    Example(
        "acrobot_torque_mass.yaml",
        "Acrobot: torque × link mass",
        "Swing a two-link chain above the bar with less torque and heavier links. PPO, 3 × 2 combinations, 2 seeds.",
    ),
)


# --- the setup form ---------------------------------------------------------------------


def format_number(value: float) -> str:
    """A number as a person writes it: ``10`` for 10.0, ``1.3`` for 1.3, full precision otherwise."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 1e15:
        return str(int(value))
    return repr(value) if isinstance(value, float) else str(value)


def parse_numbers(text: str, kind: type = float) -> tuple[list, list[str]]:
    """Comma- or space-separated numbers; the numbers and one problem per token that is not one."""
    values, bad = [], []
    for token in text.replace(",", " ").replace(";", " ").split():
        try:
            number = int(token) if kind is int else float(token)
        except ValueError:
            bad.append(token)
            continue
        if kind is float and not math.isfinite(number):
            bad.append(token)
            continue
        values.append(number)
    noun = "an integer" if kind is int else "a finite number"
    return values, [f"{t!r} is not {noun}" for t in bad]


def suggested_values(p: Parameter) -> list[float]:
    """Two values to start from: the default and one halfway to the upper bound."""
    harder = float(f"{p.default + (p.high - p.default) / 2:.3g}")
    return [p.default, harder] if harder != p.default else [p.default]


def default_spec(family: EnvFamily) -> dict[str, Any]:
    """A small starting spec for an environment: its first two parameters, two values each, three seeds."""
    return {
        "name": f"{family.name} curriculum",
        "environment": family.name,
        "parameters": {p.name: suggested_values(p) for p in family.parameters[:2]},
        "seeds": [0, 1, 2],
    }


def form_from_spec(data: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """The form state (session keys -> widget values) for a spec, and what could not be put in the form.

    Tolerant on purpose: an uploaded spec with problems still fills the form, and the
    problems then show next to their fields.
    """
    family = get_family(data.get("environment"))  # SpecError for an unknown one
    warnings = [f"{k}: not a spec field; ignored" for k in data if k not in ExperimentSpec.model_fields]
    defaults = _defaults()
    state: dict[str, Any] = {KEY + "environment": family.name, KEY + "extra": _extra_fields(data)}
    for path, kind in SCALARS.items():
        value, found = _lookup(data, path)
        if not found or (value is None and not kind.endswith("?")):
            value = defaults[path]
        elif not _fits(value, kind):
            warnings.append(f"{path}: {value!r} is not {_kind_words(kind)}; the form shows the default")
            value = defaults[path]
        if kind.startswith("float") and value is not None:
            value = float(value)
        state[KEY + path] = "" if kind == "text?" and value is None else value
    if state[KEY + "algorithm"] not in family.algorithms:
        warnings.append(f"algorithm: {state[KEY + 'algorithm']} does not fit {family.name}; the form shows PPO")
        state[KEY + "algorithm"] = "PPO"
    params = data.get("parameters") if isinstance(data.get("parameters"), Mapping) else {}
    declared = [p.name for p in family.parameters]
    state[KEY + "parameters"] = [n for n in params if n in declared]
    warnings += [f"parameters.{n}: {family.name} has no such parameter; ignored" for n in params if n not in declared]
    for p in family.parameters:
        values = params.get(p.name)
        if isinstance(values, list):
            state[KEY + f"values.{p.name}"] = ", ".join(format_number(v) for v in values)
    for which in ("target", "start"):
        combo = data.get(which)
        state[KEY + f"{which}_mode"] = "choose" if isinstance(combo, Mapping) else "default"
        for name, value in (combo or {}).items() if isinstance(combo, Mapping) else ():
            if _fits(value, "float?") and value is not None:
                state[KEY + f"{which}.{name}"] = float(value)
    seeds = data.get("seeds", [0])
    state[KEY + "seeds"] = ", ".join(str(s) for s in seeds) if isinstance(seeds, list) else str(seeds)
    hp = data.get("hyperparameters") or {}
    state[KEY + "hyperparameters"] = yaml.safe_dump(hp, sort_keys=False, default_flow_style=None) if hp else ""
    return state, warnings


def spec_from_form(state: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """The spec data a form state describes, and the problems found before ``ExperimentSpec.parse`` sees it.

    Those problems are the ones only the form can have: a value that is not a number, a
    hyperparameter text that is not YAML.
    """
    issues: list[tuple[str, str]] = []
    data: dict[str, Any] = {"environment": state.get(KEY + "environment")}
    for path, _ in SCALARS.items():
        value = state.get(KEY + path)
        head, _, tail = path.partition(".")
        if tail:
            data.setdefault(head, {})
            if value is not None:
                data[head][tail] = value
        else:
            data[head] = value
    if isinstance(data.get("name"), str):
        data["name"] = data["name"].strip()
    for path, kind in SCALARS.items():
        if kind == "text?" and data.get(path) is not None and not str(data[path]).strip():
            data[path] = None  # an empty text field means the default
    for key, value in (state.get(KEY + "extra") or {}).items():
        if isinstance(value, Mapping) and isinstance(data.get(key), dict):
            data[key] = {**value, **data[key]}
        else:
            data.setdefault(key, value)
    names = list(state.get(KEY + "parameters") or [])
    parameters: dict[str, list[float]] = {}
    for name in names:
        values, bad = parse_numbers(str(state.get(KEY + f"values.{name}") or ""))
        issues += [(f"parameters.{name}", reason) for reason in bad]
        parameters[name] = values
    data["parameters"] = parameters
    for which in ("target", "start"):
        if state.get(KEY + f"{which}_mode") == "choose":
            data[which] = {n: state.get(KEY + f"{which}.{n}") for n in names}
    seeds, bad = parse_numbers(str(state.get(KEY + "seeds") or ""), kind=int)
    issues += [("seeds", reason) for reason in bad]
    data["seeds"] = seeds
    text = str(state.get(KEY + "hyperparameters") or "").strip()
    try:
        hp = yaml.safe_load(text) if text else {}
    except yaml.YAMLError as err:
        issues.append(("hyperparameters", f"not valid YAML or JSON: {err}"))
        hp = {}
    if hp is None:
        hp = {}
    if not isinstance(hp, Mapping):
        issues.append(("hyperparameters", "must be a mapping, for example `n_steps: 512`"))
        hp = {}
    data["hyperparameters"] = dict(hp)
    return data, issues


def validate(state: Mapping[str, Any]) -> tuple[ExperimentSpec | None, dict[str, Any], list[tuple[str, str]]]:
    """The spec of a form state, its data, and every problem (the form's and ``ExperimentSpec.parse``'s)."""
    data, issues = spec_from_form(state)
    try:
        spec = ExperimentSpec.parse(data)
    except SpecError as err:
        return None, data, issues + err.issues
    return (None if issues else spec), data, issues


def field_issues(issues: Sequence[tuple[str, str]], path: str) -> list[str]:
    """The reasons of the issues about ``path`` or a field inside it (``parameters.g`` has ``parameters.g.2``)."""
    return [reason for p, reason in issues if p == path or p.startswith(path + ".")]


def spec_from_text(text: str | bytes) -> dict[str, Any]:
    """An uploaded spec as data: YAML or JSON, parsed with ``yaml.safe_load`` (never objects, never code).

    Raises
    ------
    SpecError
        When the text is too large, not YAML or JSON, or not a mapping.
    """
    if len(text) > MAX_UPLOAD_BYTES:
        raise SpecError([("", f"the file has {len(text):,} bytes; a spec is at most {MAX_UPLOAD_BYTES:,}")])
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    return read_spec_data(text)


def _defaults() -> dict[str, Any]:
    top = ExperimentSpec.model_fields
    out = {p: top[p].get_default(call_default_factory=True) for p in SCALARS if "." not in p}
    for prefix, model in (("grid", GridSpec), ("evaluation", EvaluationSpec), ("curriculum", CurriculumSpec)):
        out.update({f"{prefix}.{k}": f.default for k, f in model.model_fields.items()})
    out["name"] = ""
    return out


def _extra_fields(data: Mapping) -> dict[str, Any]:
    """The spec fields the form has no widget for, carried through unchanged (a newer spec loses nothing)."""
    extra: dict[str, Any] = {}
    for key, value in data.items():
        if key not in ExperimentSpec.model_fields or key in _OWN_FIELDS:
            continue
        if key in _NESTED and isinstance(value, Mapping):
            rest = {k: v for k, v in value.items() if f"{key}.{k}" not in SCALARS}
            if rest:
                extra[key] = rest
        elif key not in SCALARS and key not in _NESTED:
            extra[key] = value
    return extra


def _lookup(data: Mapping, path: str) -> tuple[Any, bool]:
    head, _, tail = path.partition(".")
    if head not in data:
        return None, False
    value = data[head]
    if not tail:
        return value, True
    if not isinstance(value, Mapping) or tail not in value:
        return None, False
    return value[tail], True


def _fits(value: object, kind: str) -> bool:
    if value is None:
        return kind.endswith("?")
    if kind.startswith("text"):
        return isinstance(value, str)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return isinstance(value, int) if kind.startswith("int") else math.isfinite(value)


def _kind_words(kind: str) -> str:
    return "text" if kind.startswith("text") else "an integer" if kind.startswith("int") else "a number"


# --- cost estimates -------------------------------------------------------------------


@dataclass(frozen=True)
class Rate:
    """Env steps per second of one training process, and where the figure comes from."""

    steps_per_second: float
    source: str
    measured: bool


def measured_rate(store: Store, environment: str, algorithm: str) -> Rate:
    """The throughput of this machine's stored trainings of the environment; a labelled rough default if none."""
    found = store.throughput(environment, algorithm)
    if found is not None:
        rate, n = found
        return Rate(rate, f"measured on this machine over {n} stored {environment} {algorithm} trainings", True)
    found = store.throughput(environment)
    if found is not None:
        rate, n = found
        return Rate(rate, f"measured over {n} stored {environment} trainings of other algorithms", True)
    return Rate(
        ROUGH_STEPS_PER_SECOND,
        f"a rough default of {ROUGH_STEPS_PER_SECOND:,.0f} steps/s: no {environment} training is stored yet",
        False,
    )


@dataclass(frozen=True)
class Estimate:
    """What a spec implies before anything runs; curriculum figures are upper bounds.

    ``steps`` and ``seconds`` are per pipeline stage (``grid``, ``evaluate``,
    ``curriculum``, ``vanilla``); an evaluation step costs ``1 / EVALUATION_SPEEDUP`` of a training step.
    """

    combinations: int
    trainings: int
    evaluations: int
    evaluation_episodes: int
    steps: dict[str, int]
    seconds: dict[str, float]
    workers: int

    @property
    def total_steps(self) -> int:
        return sum(self.steps.values())

    @property
    def total_seconds(self) -> float:
        return sum(self.seconds.values())


def estimate(spec: ExperimentSpec, steps_per_second: float, workers: int | None = None) -> Estimate:
    """Trainings, evaluations, env steps and seconds a spec implies, with ``workers`` processes side by side.

    >>> spec = ExperimentSpec.parse({"name": "x", "environment": "pendulum", "parameters": {"g": [10.0, 12.0]},
    ...     "seeds": [0, 1], "n_envs": 1, "hyperparameters": {"n_steps": 100}, "grid": {"timesteps": 250}})
    >>> e = estimate(spec, 1000.0, workers=2)
    >>> e.combinations, e.trainings, e.evaluations, e.steps["grid"]
    (2, 4, 8, 1200)
    """
    workers = workers or os.cpu_count() or 1
    family = spec.family
    n_combos, n_seeds = spec.n_combinations, len(spec.seeds)
    sizes = [len(v) for v in spec.parameters.values()]
    rollout = _rollout(spec)
    per_training = math.ceil(spec.grid.timesteps / rollout) * rollout
    if spec.evaluation.scope == "all":
        pairs = n_combos * n_combos
    elif spec.edges == "dominance":
        pairs = math.prod(n * (n + 1) // 2 for n in sizes)
    else:
        pairs = n_combos * (n_combos + 1) // 2
    longest = sum(n - 1 for n in sizes) + 1 if spec.edges == "dominance" else n_combos
    phases = min(longest, spec.max_phases or longest)
    cur = spec.curriculum
    t = max(cur.total_timesteps or 0, phases * math.ceil(cur.phase_timesteps / rollout) * rollout)
    episodes = pairs * n_seeds * spec.evaluation.episodes + 3 * n_seeds * spec.evaluation.episodes
    steps = {
        "grid": n_combos * n_seeds * per_training,
        "evaluate": pairs * n_seeds * spec.evaluation.episodes * family.max_episode_steps,
        "curriculum": n_seeds * t,
        "vanilla": n_seeds * (2 * t + n_combos * per_training),
    }
    parallel = {
        "grid": min(workers, n_combos * n_seeds),
        "evaluate": min(workers, n_combos * n_seeds),
        "curriculum": min(workers, n_seeds),
        "vanilla": min(workers, 2 * n_seeds),
    }
    speed = {"evaluate": steps_per_second * EVALUATION_SPEEDUP}
    seconds = {stage: steps[stage] / (speed.get(stage, steps_per_second) * parallel[stage]) for stage in steps}
    return Estimate(n_combos, n_combos * n_seeds, pairs * n_seeds, episodes, steps, seconds, workers)


def _rollout(spec: ExperimentSpec) -> int:
    """Env steps per rollout: trainings and phases stop at whole rollouts."""
    hp = spec.resolved_hyperparameters()
    if spec.algorithm in ("PPO", "A2C"):
        n_steps = hp.get("n_steps", 2048 if spec.algorithm == "PPO" else 5)
    else:
        n_steps = hp.get("train_freq", 1)
    return int(n_steps) * spec.resolved_n_envs()


def format_duration(seconds: float | None) -> str:
    """``45 s``, ``12 min``, ``3.5 h``; an em dash when unknown."""
    if seconds is None or not math.isfinite(seconds):
        return "—"
    if seconds < 90:
        return f"{max(seconds, 0):.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"


def format_compact(n: int) -> str:
    """``950``, ``4.1k``, ``1.2M``: a count short enough for a metric."""
    for size, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if abs(n) >= size:
            return f"{n / size:.1f}{suffix}"
    return str(n)


_MARKDOWN_SPECIAL = re.compile(r"([\\`*_{}\[\]()#+\-.!|<>~$:])")


def plain(text: object) -> str:
    """Text from a user (an experiment name, a value) made inert for Streamlit markdown: no links, no LaTeX."""
    return _MARKDOWN_SPECIAL.sub(r"\\\1", str(text))


# --- launching and resuming ---------------------------------------------------------------


def start_worker(store: Store) -> bool:
    """Make sure a background worker serves the store (unless ``CURRIGRAPH_NO_WORKER=1``); True if one was started."""
    if os.environ.get(NO_WORKER_ENV) == "1":
        return False
    return ensure_worker(store.root)


def launch(store: Store, spec: ExperimentSpec) -> int:
    """Queue the experiment and start a worker for it; its id."""
    experiment_id = store.create_experiment(spec.to_dict(), spec.spec_hash, status="queued")
    start_worker(store)
    return experiment_id


def worker_is_gone(experiment: Mapping[str, Any]) -> bool:
    """Whether the experiment says it runs but the process that ran it has died."""
    return experiment["status"] in ("running", "cancelling") and not process_alive(experiment.get("worker_pid"))


def resume(store: Store, experiment_id: int) -> bool:
    """Queue a cancelled, failed or orphaned experiment again and start a worker; it resumes from what is stored."""
    exp = store.experiment(experiment_id)
    if exp["status"] == "cancelling" and worker_is_gone(exp):
        store.set_status(experiment_id, "cancelled")
    statuses = ("cancelled", "failed", "running", "cancelling") if worker_is_gone(exp) else ("cancelled", "failed")
    requeued = store.requeue(experiment_id, statuses)
    if requeued or store.experiment(experiment_id)["status"] == "queued":
        start_worker(store)
    return requeued


# --- progress -----------------------------------------------------------------------------


def overall_progress(progress: Sequence[Mapping[str, Any]], status: str) -> float:
    """How far an experiment has come, 0 to 1: finished stages plus the share of the current one."""
    if status == "done":
        return 1.0
    done_share = 0.0
    for row in progress:
        if row["stage"] in STAGES and row["total"]:
            done_share = max(done_share, STAGES.index(row["stage"]) + row["done"] / row["total"])
    return min(done_share / len(STAGES), 1.0)


def experiment_rows(store: Store) -> pd.DataFrame:
    """The experiments table of the home page, newest first."""
    rows = []
    for exp in store.experiments():
        spec = exp["spec"]
        summary = exp["summary"] or {}
        improvement = (summary.get("improvement") or {}).get("mean")
        params = spec.get("parameters") or {}
        n_combos = math.prod(len(v) for v in params.values()) if params else 0
        rows.append(
            {
                "id": exp["id"],
                "name": exp["name"],
                "environment": spec.get("environment"),
                "parameters": " · ".join(f"{n}: {', '.join(format_number(v) for v in vs)}" for n, vs in params.items()),
                "grid": f"{n_combos} × {len(spec.get('seeds') or [])} seeds",
                "status": exp["status"],
                "progress": overall_progress(store.progress(exp["id"]), exp["status"]),
                "created": pd.Timestamp(exp["created"], unit="s", tz="UTC").tz_convert(None),
                "improvement": None if improvement is None or math.isnan(improvement) else 100 * improvement,
            }
        )
    columns = [
        "id",
        "name",
        "environment",
        "parameters",
        "grid",
        "status",
        "progress",
        "created",
        "improvement",
    ]
    return pd.DataFrame(rows, columns=columns)


def stage_rows(progress: Sequence[Mapping[str, Any]], now: float | None = None) -> pd.DataFrame:
    """One row per pipeline stage: jobs done out of total, the share done, env steps, time spent."""
    now = time.time() if now is None else now
    by_stage = {r["stage"]: r for r in progress}
    rows = []
    for stage in STAGES:
        r = by_stage.get(stage)
        if r is None:
            rows.append({"stage": stage, "jobs": "—", "share": 0.0, "steps": "", "time": ""})
            continue
        finished = r["total"] and r["done"] >= r["total"]
        rows.append(
            {
                "stage": stage,
                "jobs": f"{r['done']:,} / {r['total']:,}",
                "share": r["done"] / r["total"] if r["total"] else 0.0,
                "steps": f"{r['steps_done']:,} / {r['steps_total']:,}" if r["steps_total"] else "",
                "time": format_duration((r["updated"] if finished else now) - r["started"]),
            }
        )
    return pd.DataFrame(rows)


def elapsed(progress: Sequence[Mapping[str, Any]]) -> float | None:
    """Seconds from the first stage's start to the last update, or None before any stage."""
    if not progress:
        return None
    return max(r["updated"] for r in progress) - min(r["started"] for r in progress)


def current_stage(progress: Sequence[Mapping[str, Any]]) -> Mapping[str, Any] | None:
    """The latest stage the pipeline has reported."""
    known = [r for r in progress if r["stage"] in STAGES]
    return max(known, key=lambda r: (STAGES.index(r["stage"]), r["started"])) if known else None


def time_left(
    progress: Sequence[Mapping[str, Any]], planned: Estimate | None, now: float | None = None
) -> float | None:
    """Seconds left: the current stage at the pace its progress rows show, later stages as estimated.

    None when nothing is known yet (no stage has reported and there is no estimate).
    """
    now = time.time() if now is None else now
    stage = current_stage(progress)
    if stage is None:
        return planned.total_seconds if planned else None
    index = STAGES.index(stage["stage"])
    later = sum(planned.seconds.get(s, 0.0) for s in STAGES[index + 1 :]) if planned else 0.0
    done, total = stage["done"], stage["total"]
    if total and done >= total:
        return later
    elapsed = now - stage["started"]
    if done > 0 and elapsed > 0:
        current = (total - done) * elapsed / done
    elif planned is not None:
        current = max(planned.seconds.get(stage["stage"], 0.0) - elapsed, 0.0)
    else:
        return None
    return current + later


def combination_label(key: str, names: Sequence[str]) -> str:
    """``g=10, m=1.3`` for a stored combination key, in the spec's parameter order."""
    combo = json.loads(key)
    return ", ".join(f"{n}={format_number(float(combo[n]))}" for n in names if n in combo)


def status_grid(tasks: Sequence[Mapping[str, Any]], spec: ExperimentSpec) -> pd.DataFrame:
    """The state of every (combination, seed) grid training: one row per combination, one column per seed."""
    names = spec.names
    combos = [planning.as_dict(names, c) for c in planning.combinations(spec.parameters)]
    labels = [", ".join(f"{n}={format_number(float(c[n]))}" for n in names) for c in combos]
    grid = pd.DataFrame("—", index=pd.Index(labels, name="combination"), columns=[f"seed {s}" for s in spec.seeds])
    for t in tasks:
        label, column = combination_label(t["combination"], names), f"seed {t['seed']}"
        if label in grid.index and column in grid.columns:
            grid.loc[label, column] = t["state"]
    return grid


def spec_families() -> list[str]:
    """The registered environments, in registry order."""
    return [f.name for f in families()]
