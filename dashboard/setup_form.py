"""Behind the Setup page: the setup form's state, to and from a spec, and its validation.

No ``st.*`` calls. The form is a flat mapping of session keys (``setup.grid.timesteps``,
``setup.values.g``, ...): a field's key is ``setup.`` plus its path in the spec, so a
validation issue of ``ExperimentSpec.parse`` (``grid.timesteps``, ``parameters.g.2``)
finds its field by prefix.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import yaml

from dashboard.formatting import format_number
from engine.envs import EnvFamily, Parameter, families, get_family
from engine.errors import SpecError
from engine.inputs import read_spec_data, short_repr
from engine.spec import CurriculumSpec, EvaluationSpec, ExperimentSpec, GridSpec

__all__ = [
    "KEY",
    "MAX_UPLOAD_BYTES",
    "SCALARS",
    "default_spec",
    "field_issues",
    "form_from_spec",
    "parse_numbers",
    "spec_families",
    "spec_from_form",
    "spec_from_text",
    "suggested_values",
    "validate",
]

KEY = "setup."
"""The prefix of every setup form key in the session state."""


MAX_UPLOAD_BYTES = 1_000_000


# Form fields that are one scalar of the spec: the path (= key without the prefix) and its kind.
SCALARS: dict[str, str] = {
    "name": "text",
    "edges": "text",
    "max_phases": "int?",
    "algorithm": "text",
    "trainer": "text?",
    "n_envs": "int?",
    "mode": "text",
    "ordering": "text",
    "target_reward": "float?",
    "max_combinations": "int",
    "executor": "text",
    "ray_address": "text?",
    "videos": "bool",
    "domain_randomization": "bool",
    "grid.timesteps": "int",
    "grid.last_episodes": "int",
    "grid.patience": "int?",
    "grid.min_timesteps": "int",
    "grid.min_delta": "float",
    "evaluation.episodes": "int",
    "evaluation.seed": "int",
    "evaluation.scope": "text",
    "evaluation.final_episodes": "int",
    "evaluation.final_seed": "int",
    "curriculum.phase_timesteps": "int",
    "curriculum.reward_threshold": "float?",
    "curriculum.window": "int",
    "curriculum.min_episodes": "int",
    "curriculum.total_timesteps": "int?",
    "curriculum.policy": "text",
    "curriculum.warm_start": "text?",
    "curriculum.target_share": "float",
}


_OWN_FIELDS = ("environment", "parameters", "target", "start", "seeds", "hyperparameters")


_NESTED = ("grid", "evaluation", "curriculum")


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
    env = data.get("environment")
    offered = spec_families()
    if not isinstance(env, str) or env not in offered:  # never a module to import, nor a custom declaration
        raise SpecError(
            [
                (
                    "environment",
                    f"{short_repr(env)} is not an environment this dashboard offers (allowed: {', '.join(offered)}). "
                    "A third-party environment is offered once a package publishes it or the server declares it "
                    "(CURRIGRAPH_ENVIRONMENTS); the CLI runs any gymnasium id",
                )
            ]
        )
    family = get_family(env)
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
        head, _, tail = path.partition(".")
        holder, name = (data[head], tail) if tail else (data, head)
        if kind == "text?" and holder.get(name) is not None and not str(holder[name]).strip():
            holder[name] = None  # an empty text field means the default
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
    if not seeds and not bad:  # said as a person would, not as the validator's "at least 1 item"
        issues.append(("seeds", "give at least one seed, e.g. 0, 1, 2 (each seed trains the whole design once)"))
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
        said = {path for path, _ in issues}  # a field the form already explained is not explained twice
        return None, data, issues + [(path, reason) for path, reason in err.issues if path not in said]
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
    if kind == "bool":
        return isinstance(value, bool)
    if kind.startswith("text"):
        return isinstance(value, str)
    if isinstance(value, bool) or not isinstance(value, int | float):
        return False
    return isinstance(value, int) if kind.startswith("int") else math.isfinite(value)


def _kind_words(kind: str) -> str:
    if kind == "bool":
        return "true or false"
    return "text" if kind.startswith("text") else "an integer" if kind.startswith("int") else "a number"


def spec_families() -> list[str]:
    """The registered environments, in registry order."""
    return [f.name for f in families()]
