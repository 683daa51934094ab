"""The experiment spec: one validated, frozen description of an experiment.

The same object comes from a YAML or JSON file (``python -m engine run SPEC``) and from
the dashboard's form. ``ExperimentSpec.parse`` checks everything before any work starts
and raises one ``SpecError`` that lists every problem with its field path.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from engine.errors import ParameterError, SpecError

__all__ = [
    "ALGORITHMS",
    "HYPERPARAMETERS",
    "CurriculumSpec",
    "EvaluationSpec",
    "ExperimentSpec",
    "GridSpec",
    "read_spec_data",
]

ALGORITHMS = ("PPO", "A2C", "SAC", "TD3")

# What each algorithm's constructor accepts from a spec, and of what kind. Checked against
# stable-baselines3's signatures by tests/test_spec.py, so a drift fails a test.
_COMMON = {"learning_rate": "number", "gamma": "number", "policy_kwargs": "policy_kwargs"}
_ON_POLICY = {
    **_COMMON,
    "n_steps": "int",
    "gae_lambda": "number",
    "ent_coef": "number",
    "vf_coef": "number",
    "max_grad_norm": "number",
    "use_sde": "bool",
    "sde_sample_freq": "int",
    "normalize_advantage": "bool",
    "stats_window_size": "int",
}
_OFF_POLICY = {
    **_COMMON,
    "buffer_size": "int",
    "learning_starts": "int",
    "batch_size": "int",
    "tau": "number",
    "train_freq": "int",
    "gradient_steps": "int",
    "stats_window_size": "int",
}
HYPERPARAMETERS: dict[str, dict[str, str]] = {
    "PPO": {
        **_ON_POLICY,
        "batch_size": "int",
        "n_epochs": "int",
        "clip_range": "number",
        "clip_range_vf": "number",
        "target_kl": "number",
    },
    "A2C": {**_ON_POLICY, "rms_prop_eps": "number", "use_rms_prop": "bool"},
    "SAC": {
        **_OFF_POLICY,
        "ent_coef": "number_or_auto",
        "target_update_interval": "int",
        "target_entropy": "number_or_auto",
        "use_sde": "bool",
        "sde_sample_freq": "int",
        "use_sde_at_warmup": "bool",
    },
    "TD3": {**_OFF_POLICY, "policy_delay": "int", "target_policy_noise": "number", "target_noise_clip": "number"},
}
ACTIVATIONS = ("tanh", "relu", "elu", "leaky_relu")
_POLICY_SETTINGS = {"log_std_init": "number", "ortho_init": "bool", "squash_output": "bool"}


class _Frozen(BaseModel):
    model_config = ConfigDict(
        frozen=True, extra="forbid", strict=True, allow_inf_nan=False, use_attribute_docstrings=True
    )


class GridSpec(_Frozen):
    """How each combination is trained in the grid stage."""

    timesteps: int = Field(8192, gt=0)
    """Env steps per grid training (rounded up to whole rollouts)."""
    last_episodes: int = Field(10, gt=0)
    """The training reward is the mean return over this many last finished episodes."""
    patience: int | None = Field(None, gt=0)
    """Early stop: end a training after this many rollouts without a gain in smoothed reward."""
    min_timesteps: int = Field(0, ge=0)
    """Early stop never ends a training before this many steps."""
    min_delta: float = Field(0.0, ge=0)
    """Early stop: the least rise of the smoothed reward that counts as a gain."""


class EvaluationSpec(_Frozen):
    """How a model is evaluated on a combination."""

    episodes: int = Field(5, gt=0)
    """Episodes per evaluation, with deterministic actions."""
    seed: int = Field(10_000, ge=0)
    """Episode i of every evaluation resets with seed + i, so all models meet the same episodes."""
    scope: Literal["all", "edges"] = "all"
    """``all``: every pair (a, b); ``edges``: only the pairs the graph's edges need."""


class CurriculumSpec(_Frozen):
    """When the curriculum run moves from one phase to the next."""

    phase_timesteps: int = Field(8192, gt=0)
    """k: the most env steps per phase (phases switch at whole rollouts)."""
    reward_threshold: float | None = None
    """R: switch early once the smoothed training reward reaches it."""
    window: int = Field(10, gt=0)
    """Episodes in the smoothed training reward."""
    min_episodes: int = Field(10, ge=0)
    """Episodes a phase must finish before the threshold can end it."""
    total_timesteps: int | None = Field(None, gt=0)
    """B: when set, the target phase trains until the whole run has used B steps (t = B)."""


class ExperimentSpec(_Frozen):
    """One curriculum experiment: the environment, its parameter grid, budgets and seeds.

    Build it with ``ExperimentSpec.parse(mapping)``, ``from_yaml`` or ``from_file``;
    each checks the spec against the environment registry as well as its types.
    """

    name: str = Field(min_length=1, max_length=120)
    """A label for people; not an identifier."""
    environment: str
    """A registered family (``python -m engine envs``)."""
    parameters: dict[str, list[float]] = Field(min_length=1)
    """Parameter name -> the values to try, in any order."""
    target: dict[str, float] | None = None
    """The combination to master; default the hardest (every index at its maximum)."""
    start: dict[str, float] | None = None
    """The first phase; default the easiest (every index 0)."""
    edges: Literal["dominance", "reward-order"] = "dominance"
    """The edge rule of the curriculum graph."""
    max_phases: int | None = Field(None, ge=1)
    """The most nodes the curriculum path may have, start and target included."""
    algorithm: Literal["PPO", "A2C", "SAC", "TD3"] = "PPO"
    """The stable-baselines3 algorithm."""
    hyperparameters: dict[str, Any] = Field(default_factory=dict)
    """Overrides of the environment's default hyperparameters for the algorithm."""
    n_envs: int | None = Field(None, ge=1, le=256)
    """Environments per training, side by side; default the environment's."""
    grid: GridSpec = GridSpec()
    evaluation: EvaluationSpec = EvaluationSpec()
    curriculum: CurriculumSpec = CurriculumSpec()
    target_reward: float | None = None
    """T in the improvement; default the environment's."""
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    """Each seed repeats the experiment; the same seed gives the same numbers."""
    mode: Literal["independent", "pooled"] = "independent"
    """``independent``: a graph and path per seed, from its own evaluations; ``pooled``: one from seed averages."""
    ordering: Literal["experiment", "per-seed"] = "experiment"
    """``experiment``: one easy→hard ordering, from every seed's training rewards, sets every seed's edges,
    start and target; ``per-seed``: each seed orders by its own rewards (the thesis), which needs ``start``
    and ``target`` named so that every seed ends at the same target."""
    executor: Literal["local", "ray"] = "local"
    """Where jobs run: local worker processes, or Ray (a local one, or the cluster at ``ray_address``)."""
    ray_address: str | None = None
    """The Ray cluster to join (``ray://host:10001`` or ``host:6379``); None starts a local Ray."""
    max_combinations: int = Field(1024, ge=1)
    """The largest grid accepted, as a guard against a typo that asks for days of training."""

    # --- construction -----------------------------------------------------------------

    @classmethod
    def parse(cls, data: object) -> ExperimentSpec:
        """Validate ``data`` (a mapping from YAML/JSON) into a spec.

        Raises
        ------
        SpecError
            Listing every problem found, each with its field path.
        """
        issues: list[tuple[str, str]] = []
        spec = None
        try:
            spec = cls.model_validate(data)
        except ValidationError as err:
            for e in err.errors():
                path = ".".join(str(p) for p in e["loc"])
                issues.append((path, f"{e['msg']} (got {_short(e.get('input'))})"))
        if isinstance(data, Mapping):
            issues.extend(_semantic_issues(data))
        if issues:
            raise SpecError(_unique(issues))
        assert spec is not None  # no issues means pydantic accepted it
        return spec

    @classmethod
    def from_yaml(cls, text: str) -> ExperimentSpec:
        """Parse YAML (or JSON, a subset) text as data only; never constructs Python objects."""
        return cls.parse(read_spec_data(text))

    @classmethod
    def from_file(cls, path: str | Path) -> ExperimentSpec:
        """Read a ``.yaml``, ``.yml`` or ``.json`` spec file."""
        try:
            text = Path(path).read_text()
        except OSError as err:
            raise SpecError([("", f"cannot read spec file {str(path)!r}: {err.strerror}")]) from err
        return cls.from_yaml(text)

    def to_dict(self) -> dict:
        """The spec as plain data, every field included."""
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        """The spec as YAML that ``from_yaml`` reads back to an equal spec."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @cached_property
    def spec_hash(self) -> str:
        """A digest of the spec's content; re-running an identical spec resumes its experiment."""
        return hashlib.sha256(json.dumps(self.to_dict(), sort_keys=True).encode()).hexdigest()[:16]

    # --- derived values ---------------------------------------------------------------

    @property
    def family(self):  # -> EnvFamily; typed loosely to keep gymnasium out of type checks here
        """The registered environment family."""
        from engine.envs import get_family

        return get_family(self.environment)

    @property
    def names(self) -> tuple[str, ...]:
        """The parameter names, in the order given."""
        return tuple(self.parameters)

    @property
    def n_combinations(self) -> int:
        """How many combinations the grid has."""
        return math.prod(len(v) for v in self.parameters.values())

    def resolved_hyperparameters(self) -> dict[str, Any]:
        """The environment's defaults for the algorithm, overridden by the spec's."""
        return {**self.family.hyperparameters.get(self.algorithm, {}), **self.hyperparameters}

    def resolved_n_envs(self) -> int:
        """``n_envs``, or the environment's default."""
        return self.n_envs or self.family.n_envs

    def resolved_target_reward(self) -> float:
        """``target_reward``, or the environment's default."""
        return self.family.target_reward if self.target_reward is None else self.target_reward

    def combination_tuple(self, which: Literal["start", "target"]) -> tuple[float, ...] | None:
        """``start`` or ``target`` as a tuple in parameter order, or None for the default."""
        combo = getattr(self, which)
        return None if combo is None else tuple(float(combo[n]) for n in self.names)


def read_spec_data(text: str) -> dict[str, Any]:
    """YAML or JSON text as plain data (``yaml.safe_load``: never objects, never code).

    Raises
    ------
    SpecError
        When the text is not YAML or JSON, or not a mapping of fields.
    """
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise SpecError([("", f"not valid YAML or JSON: {err}")]) from err
    if not isinstance(data, Mapping):
        raise SpecError([("", f"the spec must be a mapping of fields, got {type(data).__name__}")])
    return dict(data)


def _semantic_issues(data: Mapping) -> list[tuple[str, str]]:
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
    if isinstance(params, Mapping):
        for name, values in params.items():
            path = f"parameters.{name}"
            if not isinstance(name, str) or not name.isidentifier():
                issues.append((path, f"parameter name {name!r} must be an identifier (letters, digits, _)"))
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
            dupes = sorted({v for v in finite if finite.count(v) > 1})
            if dupes:
                issues.append((path, f"duplicate values {dupes}; each value must appear once"))
            if family is not None:
                for i, v in enumerate(values):
                    if v in numbers and math.isfinite(v):
                        try:
                            declared.check(v)
                        except ParameterError as err:
                            issues.append((f"{path}.{i}", f"value {v!r} is out of range; {err.allowed}"))
        grid_size = math.prod(len(v) for v in params.values() if isinstance(v, list))
        limit = data.get("max_combinations", 1024)
        if isinstance(limit, int) and grid_size > limit:
            issues.append(
                ("parameters", f"the grid has {grid_size} combinations, over the limit of {limit} (max_combinations)")
            )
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
    if data.get("ordering") == "per-seed":
        missing = [which for which in ("start", "target") if data.get(which) is None]
        if missing:
            issues.append(
                (
                    "ordering",
                    f"per-seed orderings can give each seed a different {' and '.join(missing)}; name "
                    f"{' and '.join(missing)} in the spec, or use ordering: experiment",
                )
            )
        if data.get("mode") == "pooled":
            issues.append(("ordering", "pooled mode plans once from seed-averaged rewards; use ordering: experiment"))
    seeds = data.get("seeds")
    if isinstance(seeds, list):
        ints = [s for s in seeds if isinstance(s, int) and not isinstance(s, bool)]
        if any(s < 0 for s in ints):
            issues.append(("seeds", f"seeds must be non-negative integers, got {seeds}"))
        if len(set(ints)) != len(ints):
            issues.append(("seeds", f"duplicate seeds in {seeds}; each seed must appear once"))
    return issues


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
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        return False
    return isinstance(value, int) and value > 0 if kind == "int" else True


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


def _short(value: object) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _unique(issues: list[tuple[str, str]]) -> list[tuple[str, str]]:
    seen: dict[tuple[str, str], None] = {}
    for issue in issues:
        seen.setdefault(issue, None)
    return list(seen)
