"""The experiment spec: one validated, frozen description of an experiment.

The same object comes from a YAML or JSON file (``python -m engine run SPEC``) and from
the dashboard's form. ``ExperimentSpec.parse`` checks everything before any work starts
and raises one ``SpecError`` that lists every problem with its field path.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import Counter
from collections.abc import Mapping
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import yaml
from pydantic import Field, ValidationError

from engine.errors import ParameterError, SpecError
from engine.inputs import FrozenModel, decode_text, name_issue, read_bounded, read_spec_data, shape_issues, short_repr
from engine.spec.ppo import TRAINERS, PPOSettings, Unsupported

__all__ = [
    "ALGORITHMS",
    "HYPERPARAMETERS",
    "MAX_SEED",
    "CurriculumSpec",
    "EvaluationSpec",
    "ExperimentSpec",
    "GridSpec",
]

ALGORITHMS = ("PPO", "A2C", "SAC", "TD3")
MAX_COMBINATIONS = 100_000
"""The most ``max_combinations`` may allow: grids past this are refused however the spec is written."""
MAX_TRAININGS = 100_000
"""The most grid trainings (combinations × seeds) one spec may ask for."""
MAX_SEED = 2**32 - 1
"""Seeds are 32-bit: numpy and gymnasium take no larger."""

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


class GridSpec(FrozenModel):
    """How each combination is trained in the grid stage."""

    timesteps: int = Field(8192, gt=0, le=10**9)
    """Env steps per grid training (rounded up to whole rollouts)."""
    last_episodes: int = Field(10, gt=0, le=10**6)
    """The training reward is the mean return over this many last finished episodes."""
    patience: int | None = Field(None, gt=0, le=10**6)
    """Early stop: end a training after this many rollouts without a gain in smoothed reward."""
    min_timesteps: int = Field(0, ge=0, le=10**9)
    """Early stop never ends a training before this many steps."""
    min_delta: float = Field(0.0, ge=0)
    """Early stop: the least rise of the smoothed reward that counts as a gain."""


class EvaluationSpec(FrozenModel):
    """How a model is evaluated on a combination."""

    episodes: int = Field(5, gt=0, le=1000)
    """Episodes per evaluation, with deterministic actions (each is an environment of its own while it runs)."""
    seed: int = Field(10_000, ge=0, le=2**32 - 1 - 1000)
    """Episode i of every evaluation resets with seed + i, so all models meet the same episodes."""
    scope: Literal["all", "edges"] = "all"
    """``all``: every pair (a, b); ``edges``: only the pairs the graph's edges need."""
    final_episodes: int = Field(10, gt=0, le=1000)
    """Episodes of the final comparison on the target: each curriculum and vanilla run's score. It is what
    the headline rests on, and cheap against training."""
    final_seed: int = Field(1_000_000, ge=0, le=2**32 - 1 - 1000)
    """Final episode i resets with final_seed + i: held-out episodes that the design (the evaluations
    that chose the path) never saw. Its range must not meet ``seed``'s."""


class CurriculumSpec(FrozenModel):
    """When the curriculum run moves from one phase to the next."""

    phase_timesteps: int = Field(8192, gt=0, le=10**9)
    """k: the most env steps per phase (phases switch at whole rollouts)."""
    reward_threshold: float | None = None
    """R: switch early once the smoothed training reward reaches it."""
    window: int = Field(10, gt=0, le=10**6)
    """Episodes in the smoothed training reward."""
    min_episodes: int = Field(10, ge=0, le=10**6)
    """Episodes a phase must finish before the threshold can end it."""
    total_timesteps: int | None = Field(None, gt=0, le=10**10)
    """B: when set, the target phase trains until the whole run has used B steps (t = B)."""
    policy: Literal["threshold", "fixed", "grid-matched"] = "threshold"
    """How long a phase lasts: ``threshold``, k steps or until the smoothed reward reaches R (the thesis;
    no R: k steps); ``fixed``, k steps; ``grid-matched``, k steps or until the smoothed reward reaches
    what the grid model reached on that node, Eval(M_a, a), so the design data set every threshold.
    With B, the target phase gets the rest of B under any of them."""
    warm_start: Literal["grid"] | None = None
    """``grid``: begin from the stored grid model of the path's first node, not a fresh agent. Its grid
    steps count in the curriculum's t (so vanilla gets them too); the design has paid for it already."""
    target_share: float = Field(0.0, ge=0, lt=1)
    """The share of each earlier phase's ``n_envs`` environments that play the target instead, rounded to
    whole environments (0.25 of 4 is 1): the agent keeps meeting the target on the way. Only the phase's
    own environments' episodes count towards its threshold. 0: every environment plays the phase."""


class ExperimentSpec(FrozenModel):
    """One curriculum experiment: the environment, its parameter grid, budgets and seeds.

    Build it with ``ExperimentSpec.parse(mapping)``, ``from_yaml`` or ``from_file``;
    each checks the spec against the environment registry as well as its types.
    """

    name: str = Field(min_length=1, max_length=120)
    """A label for people; not an identifier."""
    environment: str
    """A registered family (``python -m engine envs``), or a mapping that declares a gymnasium id and which of
    its constructor arguments are parameters (``engine.envs.custom``), kept as its canonical ``gym:…`` name."""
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
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1, max_length=1000)
    """Each seed repeats the experiment; the same seed gives the same numbers."""
    mode: Literal["independent", "pooled"] = "independent"
    """``independent``: a graph and path per seed, from its own evaluations; ``pooled``: one from seed averages."""
    ordering: Literal["experiment", "per-seed"] = "experiment"
    """``experiment``: one easy→hard ordering, from every seed's training rewards, sets every seed's edges,
    start and target, so every seed is charged every seed's grid; ``per-seed``: each seed orders by its
    own rewards (the thesis), so the seeds are independent runs of the method, each charged its own grid.
    ``per-seed`` needs ``target`` named, so that every seed ends there; the recommended setting when it is."""
    trainer: Literal["sb3", "batched"] | None = None
    """How the grid is trained: ``sb3``, one stable-baselines3 agent per job, or ``batched``, every
    agent of the stage at once in one process (PPO without gSDE); default the environment's. Set to
    ``batched``, the curriculum and vanilla runs train as batches too (``resolved_run_trainer``)."""
    domain_randomization: bool = True
    """Train the domain-randomization baseline beside vanilla: per seed, a fresh agent for the curriculum
    run's t whose every episode plays a combination drawn uniformly from the grid's; compared as vanilla is."""
    videos: bool = False
    """At the end of a run, record a few seconds of each run's agent on the target and each grid model on its node."""
    executor: Literal["local", "ray"] = "local"
    """Where jobs run: local worker processes, or Ray (a local one, or the cluster at ``ray_address``)."""
    ray_address: str | None = None
    """The Ray cluster to join (``ray://host:10001`` or ``host:6379``); None starts a local Ray."""
    max_combinations: int = Field(1024, ge=1, le=MAX_COMBINATIONS)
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
        issues = shape_issues(data)
        if issues:
            raise SpecError(issues)
        if isinstance(data, Mapping) and (early := _size_issues(data)):
            raise SpecError(early)  # before pydantic walks a grid of millions of values
        spec = None
        if isinstance(data, Mapping) and isinstance(data.get("environment"), Mapping):
            from engine.envs.custom import declaration, family_key

            try:  # a custom environment goes by its canonical name from here on
                data = {**data, "environment": family_key(declaration(data["environment"]))}
            except SpecError as err:
                raise SpecError(err.issues) from None
        try:
            spec = cls.model_validate(data)
        except ValidationError as err:
            for e in err.errors():
                path = ".".join(str(p) for p in e["loc"])
                issues.append((path, f"{e['msg']} (got {short_repr(e.get('input'))})"))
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
        raw = read_bounded(path, "spec file")
        return cls.parse(read_spec_data(decode_text(raw, f"spec file {str(path)!r}")))

    def to_dict(self) -> dict:
        """The spec as plain data, every field included."""
        return self.model_dump(mode="json")

    def to_yaml(self) -> str:
        """The spec as YAML that ``from_yaml`` reads back to an equal spec."""
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @cached_property
    def spec_hash(self) -> str:
        """A digest of the spec's content; re-running an identical spec resumes its experiment.

        Fields added later (``trainer``, ``videos``, ``domain_randomization``, ``curriculum.policy``,
        ``curriculum.warm_start``, ``curriculum.target_share``, ``evaluation.final_episodes``,
        ``evaluation.final_seed``) are not hashed while at their defaults, so specs stored before they
        existed still resume. (A spec stored
        before held-out scoring resumes with its stored runs; its summary says it was not held out.)
        """
        data = self.to_dict()
        if data.get("trainer") is None:
            data.pop("trainer", None)
        if data.get("videos") is False:
            data.pop("videos", None)
        if data.get("domain_randomization") is True:
            data.pop("domain_randomization", None)
        for name, default in (("policy", "threshold"), ("warm_start", None), ("target_share", 0.0)):
            if data["curriculum"].get(name) == default:
                data["curriculum"].pop(name)
        for name in ("final_episodes", "final_seed"):
            if data["evaluation"].get(name) == EvaluationSpec.model_fields[name].default:
                data["evaluation"].pop(name)
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]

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

    def resolved_trainer(self) -> str:
        """``trainer``, or the environment's default where it can train this spec (``batched``: PPO without gSDE)."""
        if self.trainer is not None:
            return self.trainer
        if self.family.trainer == "batched" and self.algorithm == "PPO" and self.family.policy == "MlpPolicy":
            try:
                PPOSettings.parse(self.resolved_hyperparameters())
            except Unsupported:
                return "sb3"
            return "batched"
        return "sb3"

    def resolved_run_trainer(self) -> str:
        """How the curriculum and vanilla runs train: ``batched`` where ``trainer: batched`` is set, else ``sb3``.

        A default batched grid keeps sb3 runs: batched runs become a family's default only where
        ``benchmarks/trainer_equivalence.py`` shows they learn as sb3's do (issue 19).
        """
        return "batched" if self.trainer == "batched" else "sb3"

    def resolved_n_envs(self) -> int:
        """``n_envs``, or the environment's default."""
        return self.n_envs or self.family.n_envs

    def target_envs(self) -> int:
        """How many of an earlier phase's environments play the target (``curriculum.target_share``)."""
        return target_env_count(self.curriculum.target_share, self.resolved_n_envs())

    def resolved_target_reward(self) -> float:
        """``target_reward``, or the environment's default."""
        return self.family.target_reward if self.target_reward is None else self.target_reward

    def combination_tuple(self, which: Literal["start", "target"]) -> tuple[float, ...] | None:
        """``start`` or ``target`` as a tuple in parameter order, or None for the default."""
        combo = getattr(self, which)
        return None if combo is None else tuple(float(combo[n]) for n in self.names)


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
    from engine.envs.custom import CustomFamily

    custom = isinstance(family, CustomFamily)  # declared or published: parameters may be keys of a dict argument
    if custom and math.isnan(family.target_reward) and data.get("target_reward") is None:
        issues.append(("target_reward", f"required: {family.gym_id} has no default target reward T; give one"))
    if isinstance(params, Mapping):
        for name, values in params.items():
            path = f"parameters.{name}"
            parts = name.split(".") if isinstance(name, str) and custom else [name]
            if not all(isinstance(part, str) and part.isidentifier() for part in parts):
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
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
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


def _size_issues(data: Mapping) -> list[tuple[str, str]]:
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


def _unique(issues: list[tuple[str, str]]) -> list[tuple[str, str]]:
    seen: dict[tuple[str, str], None] = {}
    for issue in issues:
        seen.setdefault(issue, None)
    return list(seen)
