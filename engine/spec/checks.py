"""What a spec's raw data is checked for beyond its types, before anything is built from it.

Each ``*_issues`` function returns ``(field path, problem)`` pairs; ``ExperimentSpec.parse``
(``model``) gathers them into one ``SpecError`` that lists every problem. The checks read the
environment registry (parameter names and ranges), the algorithms' settings (``sections``),
the batched trainer's limits (``ppo``) and this machine's memory.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping
from typing import Any

from engine.errors import ParameterError, SpecError
from engine.inputs import is_finite_number, name_issue, parameter_name_issue, short_repr
from engine.spec.ppo import TRAINERS, PPOSettings, Unsupported
from engine.spec.sections import (
    ACTIVATIONS,
    ALGORITHMS,
    HYPERPARAMETERS,
    MAX_COMBINATIONS,
    MAX_SEED,
    MAX_TRAININGS,
    EvaluationSpec,
)

__all__ = ["semantic_issues", "size_issues", "target_env_count", "unique_issues"]

_POLICY_SETTINGS = {"log_std_init": "number", "ortho_init": "bool", "squash_output": "bool"}


def semantic_issues(data: Mapping) -> list[tuple[str, str]]:
    """The checks that need the registry, run on the raw data wherever its shape allows."""
    from engine.envs import get_family

    issues: list[tuple[str, str]] = []
    family = None
    env = data.get("environment")
    if isinstance(env, str):
        try:
            family = get_family(env)
        except SpecError as err:
            issues.extend(err.issues)
    params = data.get("parameters")
    from engine.envs.custom import CustomFamily

    custom = isinstance(family, CustomFamily)  # declared or published: parameters may be keys of a dict argument
    if custom and math.isnan(family.target_reward) and data.get("target_reward") is None:
        issues.append(("target_reward", f"required: {family.gym_id} has no default target reward T; give one"))
    issues.extend(_floor_issues(data, family))
    if isinstance(params, Mapping):
        for name, values in params.items():
            path = f"parameters.{name}"
            if (why := parameter_name_issue(name, dotted=custom)) is not None:
                issues.append((path, why))
                continue
            if family is not None:
                try:
                    declared = family.parameter(name)
                except ParameterError as err:
                    issues.append((path, err.allowed))
                    continue
            if not isinstance(values, list):
                continue  # pydantic reports the type
            if not values:
                issues.append((path, "the list of values is empty; give at least one value"))
            numbers = [v for v in values if isinstance(v, int | float) and not isinstance(v, bool)]
            finite = [float(v) for v in numbers if math.isfinite(v)]
            dupes = sorted(v for v, n in Counter(finite).items() if n > 1)
            if dupes:
                shown = ", ".join(map(str, dupes[:10])) + (f", … {len(dupes) - 10} more" if len(dupes) > 10 else "")
                issues.append((path, f"duplicate values [{shown}]; each value must appear once"))
            if family is not None:
                for i, v in enumerate(values):
                    if v in numbers and math.isfinite(v):
                        try:
                            declared.check(v)
                        except ParameterError as err:
                            issues.append((f"{path}.{i}", f"value {v!r} is out of range; {err.allowed}"))
        for which in ("start", "target"):
            combo = data.get(which)
            if isinstance(combo, Mapping):
                issues.extend(_combination_issues(which, combo, params))
    algorithm = data.get("algorithm", "PPO")
    if family is not None and algorithm in ALGORITHMS and algorithm not in family.algorithms:
        issues.append(
            (
                "algorithm",
                f"{algorithm} needs a continuous (Box) action space and {family.name} has a discrete one; "
                f"allowed: {', '.join(family.algorithms)}",
            )
        )
    hparams = data.get("hyperparameters")
    if isinstance(hparams, Mapping) and algorithm in ALGORITHMS:
        issues.extend(_hyperparameter_issues(algorithm, hparams))
        if not issues and family is not None:
            defaults = family.hyperparameters.get(algorithm, {})
            issues.extend(_memory_issues(family, algorithm, {**defaults, **hparams}, data))
    curriculum = data.get("curriculum")
    if (
        isinstance(curriculum, Mapping)
        and curriculum.get("policy") in ("fixed", "grid-matched")
        and curriculum.get("reward_threshold") is not None
    ):
        issues.append(
            (
                "curriculum.reward_threshold",
                f"policy {curriculum['policy']} sets no R (only policy threshold uses it); "
                "leave it out, or use policy: threshold",
            )
        )
    if isinstance(curriculum, Mapping) and family is not None:
        issues.extend(_target_share_issues(curriculum.get("target_share"), data.get("n_envs") or family.n_envs))
    trainer = data.get("trainer")
    if trainer == "batched" and family is not None and not issues:
        issues.extend(_batched_issues(family, algorithm, hparams if isinstance(hparams, Mapping) else {}))
    if data.get("ordering") == "per-seed":
        if data.get("target") is None:
            issues.append(
                (
                    "ordering",
                    "per-seed orderings can give each seed a different target; name target in the spec, "
                    "or use ordering: experiment",
                )
            )
        if data.get("mode") == "pooled":
            issues.append(("ordering", "pooled mode plans once from seed-averaged rewards; use ordering: experiment"))
    issues.extend(_held_out_issues(data.get("evaluation")))
    name = data.get("name")
    if isinstance(name, str) and (problem := name_issue(name)):
        issues.append(("name", f"{short_repr(name)} {problem}"))
    seeds = data.get("seeds")
    if isinstance(seeds, list):
        ints = [s for s in seeds if isinstance(s, int) and not isinstance(s, bool)]
        if any(s < 0 or s > MAX_SEED for s in ints):
            bad = next(s for s in ints if s < 0 or s > MAX_SEED)
            issues.append(("seeds", f"seed {short_repr(bad)} is not allowed; seeds are integers from 0 to {MAX_SEED}"))
        if len(set(ints)) != len(ints):
            issues.append(("seeds", f"duplicate seeds in {seeds}; each seed must appear once"))
    return issues


def _held_out_issues(evaluation: object) -> list[tuple[str, str]]:
    """The final comparison's episodes must be ones that the design's evaluations never reset to."""
    if not isinstance(evaluation, Mapping):
        evaluation = {}
    fields = EvaluationSpec.model_fields
    values = {k: evaluation.get(k, fields[k].default) for k in ("episodes", "seed", "final_episodes", "final_seed")}
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in values.values()):
        return []  # pydantic reports the type
    design = range(values["seed"], values["seed"] + values["episodes"])
    final = range(values["final_seed"], values["final_seed"] + values["final_episodes"])
    if design.start < final.stop and final.start < design.stop:
        return [
            (
                "evaluation.final_seed",
                f"{values['final_seed']} gives final episodes reset seeds {final.start}–{final.stop - 1}, which meet "
                f"the design's evaluation seeds {design.start}–{design.stop - 1}; choose a final_seed of at least "
                f"{design.stop} or one whose {values['final_episodes']} seeds end before {design.start}",
            )
        ]
    return []


def _batched_issues(family, algorithm: str, hparams: Mapping) -> list[tuple[str, str]]:
    """What the batched trainer cannot do with this spec, by field."""
    if algorithm != "PPO":
        return [("trainer", f"'batched' trains PPO only; for {algorithm}, allowed: sb3 (of {', '.join(TRAINERS)})")]
    if family.policy != "MlpPolicy":
        return [("trainer", f"'batched' trains MLP policies; {family.name} needs {family.policy}: use trainer: sb3")]
    try:
        PPOSettings.parse({**family.hyperparameters.get("PPO", {}), **hparams})
    except Unsupported as err:
        return [(err.field, err.reason)]
    return []


def _combination_issues(which: str, combo: Mapping, params: Mapping) -> list[tuple[str, str]]:
    names = [n for n in params if isinstance(n, str)]
    issues = []
    if set(combo) != set(names):
        issues.append((which, f"must give a value for exactly the parameters {names}, got {sorted(map(str, combo))}"))
    for name, value in combo.items():
        values = params.get(name)
        if isinstance(values, list) and value not in values:
            issues.append((f"{which}.{name}", f"{value!r} is not one of the values {values}"))
    return issues


def _hyperparameter_issues(algorithm: str, hparams: Mapping) -> list[tuple[str, str]]:
    allowed = HYPERPARAMETERS[algorithm]
    issues = []
    for key, value in hparams.items():
        path = f"hyperparameters.{key}"
        kind = allowed.get(key)
        if kind is None:
            issues.append((path, f"{algorithm} has no hyperparameter {key!r}; allowed: {', '.join(sorted(allowed))}"))
        elif kind == "policy_kwargs":
            issues.extend(_policy_kwargs_issues(path, value))
        elif not _is_kind(value, kind):
            issues.append((path, f"{value!r} is not allowed; expected {kind.replace('_', ' ')}"))
    return issues


def _is_kind(value: object, kind: str) -> bool:
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "number_or_auto" and value == "auto":
        return True
    if not is_finite_number(value):
        return False
    return isinstance(value, int) and value > 0 if kind == "int" else True


def target_env_count(share: float, n_envs: int) -> int:
    """``share`` of ``n_envs`` environments, rounded half up to whole environments."""
    return math.floor(share * n_envs + 0.5)


def _target_share_issues(share: object, n_envs: object) -> list[tuple[str, str]]:
    if not isinstance(share, int | float) or isinstance(share, bool) or not 0 < share < 1:
        return []  # absent, 0, or refused by the field's own bounds
    if not isinstance(n_envs, int) or isinstance(n_envs, bool):
        return []
    count = target_env_count(share, n_envs)
    if 1 <= count < n_envs:
        return []
    what = "no environment" if count == 0 else "every environment"
    if n_envs < 2:
        allowed = "0: one environment cannot be shared with the target (raise n_envs to mix)"
    else:  # round half up: 1 environment from 0.5 / n, n - 1 below (n - 0.5) / n
        allowed = (
            f"a share from {0.5 / n_envs:.3g} to below {(n_envs - 0.5) / n_envs:.3g}, which puts 1 to "
            f"{n_envs - 1} of the {n_envs} environments on the target, or 0 for none"
        )
    return [("curriculum.target_share", f"{share} of n_envs {n_envs} rounds to {what}; allowed: {allowed}")]


def _policy_kwargs_issues(path: str, value: object) -> list[tuple[str, str]]:
    if not isinstance(value, Mapping):
        return [(path, f"{value!r} must be a mapping of policy settings such as net_arch and activation_fn")]
    issues = []
    for key, v in value.items():
        if key == "net_arch":
            layers = list(v.values()) if isinstance(v, Mapping) else [v]
            ok = all(isinstance(x, list) and all(isinstance(n, int) and n > 0 for n in x) for x in layers)
            if not ok or (isinstance(v, Mapping) and set(v) - {"pi", "vf", "qf"}):
                issues.append((f"{path}.net_arch", f"{v!r} must be a list of layer sizes, or {{pi: [...], vf: [...]}}"))
        elif key == "activation_fn":
            if v not in ACTIVATIONS:
                issues.append((f"{path}.activation_fn", f"{v!r} is not allowed; allowed: {', '.join(ACTIVATIONS)}"))
        elif key in _POLICY_SETTINGS:
            if not _is_kind(v, _POLICY_SETTINGS[key]):
                issues.append((f"{path}.{key}", f"{v!r} is not allowed; expected {_POLICY_SETTINGS[key]}"))
        else:
            allowed = ", ".join(["net_arch", "activation_fn", *_POLICY_SETTINGS])
            issues.append((f"{path}.{key}", f"unknown policy setting; allowed: {allowed}"))
    return issues


MEMORY_SHARE = 0.25
"""The share of this machine's memory one training may plan to use: workers run side by side."""


def _memory_issues(family, algorithm: str, hp: Mapping[str, Any], data: Mapping) -> list[tuple[str, str]]:
    """Refuse networks and buffers that would not fit: what SB3 would allocate, estimated up front.

    Weights count 4 bytes each, four times over (weights, gradients, Adam's two moments);
    a rollout or replay buffer stores each step's observation (twice, off-policy), action,
    reward and value.
    """
    import os

    try:
        memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError):  # not a POSIX machine: no check
        return []
    budget = MEMORY_SHARE * memory
    space = family.make()
    try:
        obs = math.prod(space.observation_space.shape or (1,))
        act = math.prod(space.action_space.shape or (1,))
    finally:
        space.close()
    kwargs = hp.get("policy_kwargs") or {}
    arch = kwargs.get("net_arch", [64, 64]) if isinstance(kwargs, Mapping) else [64, 64]
    layers = arch.get("pi", []) + arch.get("vf", []) if isinstance(arch, Mapping) else list(arch)
    widths = [w for w in layers if isinstance(w, int) and not isinstance(w, bool)]
    weights = sum(a * b for a, b in zip([obs, *widths], [*widths, act], strict=False)) * 2  # actor and critic
    issues = []
    if weights * 4 * 4 > budget:
        issues.append(
            ("hyperparameters.policy_kwargs.net_arch", f"{widths} has about {weights:,} weights, "
             f"{weights * 16 / 1e9:.1f} GB to train; this machine allows {budget / 1e9:.1f} GB per training")
        )  # fmt: skip
    n_envs = data.get("n_envs") or family.n_envs
    n_envs = n_envs if isinstance(n_envs, int) and not isinstance(n_envs, bool) else family.n_envs
    step = (2 * obs + act + 3) * 4
    rows = hp.get("buffer_size", 1_000_000) if algorithm in ("SAC", "TD3") else hp.get("n_steps", 2048) * n_envs
    which = "buffer_size" if algorithm in ("SAC", "TD3") else "n_steps"
    if isinstance(rows, int) and not isinstance(rows, bool) and rows * step > budget:
        issues.append(
            (f"hyperparameters.{which}", f"{rows:,} steps of {step} bytes are {rows * step / 1e9:.1f} GB; "
             f"this machine allows {budget / 1e9:.1f} GB per training")
        )  # fmt: skip
    return issues


def size_issues(data: Mapping) -> list[tuple[str, str]]:
    """The grid's size and the trainings it implies, checked first, before anything walks every value."""
    params = data.get("parameters")
    if not isinstance(params, Mapping):
        return []
    sizes = [len(v) for v in params.values() if isinstance(v, list)]
    grid = math.prod(sizes) if sizes else 0
    limit = data.get("max_combinations", 1024)
    limit = limit if isinstance(limit, int) and not isinstance(limit, bool) and 1 <= limit <= MAX_COMBINATIONS else 1024
    issues = []
    if grid > limit:
        issues.append(
            ("parameters", f"the grid has {grid:,} combinations, over the limit of {limit:,} (max_combinations)")
        )
    seeds = data.get("seeds", [0])
    if isinstance(seeds, list) and grid * len(seeds) > MAX_TRAININGS:
        issues.append(
            ("seeds", f"{grid:,} combinations × {len(seeds):,} seeds are {grid * len(seeds):,} trainings; "
                      f"the most is {MAX_TRAININGS:,}")
        )  # fmt: skip
    return issues


def unique_issues(issues: list[tuple[str, str]]) -> list[tuple[str, str]]:
    seen: dict[tuple[str, str], None] = {}
    for issue in issues:
        seen.setdefault(issue, None)
    return list(seen)


def _floor_issues(data: Mapping, family) -> list[tuple[str, str]]:
    """``reward_floor`` must lie below the target reward T: it is the least return an episode can score."""
    floor, target = data.get("reward_floor"), data.get("target_reward")
    if target is None and family is not None:
        target = family.target_reward
    numeric = [is_finite_number(x) for x in (floor, target)]
    if all(numeric) and floor >= target:
        return [
            (
                "reward_floor",
                f"{short_repr(floor)} is not allowed: a floor is the least return an episode can score, so it "
                f"must be below the target reward T = {target:g}",
            )
        ]
    return []
