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
from pydantic import Field, ValidationError

from engine.errors import SpecError
from engine.inputs import FrozenModel, decode_text, read_bounded, read_spec_data, shape_issues, short_repr
from engine.spec.checks import semantic_issues, size_issues, target_env_count, unique_issues
from engine.spec.ppo import PPOSettings, Unsupported
from engine.spec.sections import MAX_COMBINATIONS, CurriculumSpec, EvaluationSpec, GridSpec

__all__ = ["ExperimentSpec", "whole_rollouts"]


def whole_rollouts(steps: int, rollout: int) -> int:
    """``steps`` as a training takes them: rounded up to whole rollouts of ``rollout`` env steps.

    >>> whole_rollouts(4097, 4096), whole_rollouts(4096, 4096)
    (8192, 4096)
    """
    return -(-int(steps) // rollout) * rollout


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
    reward_floor: float | None = Field(None, allow_inf_nan=False)
    """The least return an episode can score, where a run that learns nothing scores it (acrobot's −500);
    default the environment's (``EnvFamily.reward_floor``; None: it has none). Where half a comparison's
    baseline seeds sit at it, the report prints intervals that keep their word there (``method.floors``)."""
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
    ``batched``, the curriculum and vanilla runs train as batches too; unset, they do where the environment's
    runs are shown to learn as sb3's do (``resolved_run_trainer``)."""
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
        if isinstance(data, Mapping) and (early := size_issues(data)):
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
            issues.extend(semantic_issues(data))
        if issues:
            raise SpecError(unique_issues(issues))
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

        Fields added later (``trainer``, ``videos``, ``domain_randomization``, ``reward_floor``, ``curriculum.policy``,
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
        if data.get("reward_floor") is None:
            data.pop("reward_floor", None)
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
        """How the curriculum and vanilla runs train: ``trainer`` where it is set; else ``batched`` where the grid
        trains batched and the environment's ``batched_runs`` says its runs are shown to learn as sb3's do (the
        TOST pass of ``docs/trainer-equivalence-protocol.md``, issue 32); else ``sb3``.

        The runs' keys name their trainer (``engine.spec.keys``), so a spec whose runs this default moved to
        ``batched`` asks for new runs, and the sb3 runs stored under the old default stay as they were.
        """
        if self.trainer is not None:
            return self.trainer
        return "batched" if self.family.batched_runs and self.resolved_trainer() == "batched" else "sb3"

    def resolved_n_envs(self) -> int:
        """``n_envs``, or the environment's default."""
        return self.n_envs or self.family.n_envs

    def job_settings(self) -> dict[str, Any]:
        """What every training job of this spec trains with: its environment, algorithm, resolved hyperparameters
        and environments per agent (the ``TrainJob`` and ``CurriculumJob`` fields of those names)."""
        return {
            "environment": self.environment,
            "algorithm": self.algorithm,
            "hyperparameters": self.resolved_hyperparameters(),
            "n_envs": self.resolved_n_envs(),
        }

    def rollout(self) -> int:
        """Env steps per rollout, where every training and phase stops: ``n_steps`` × the environments for
        PPO and A2C, ``train_freq`` × the environments for the off-policy algorithms."""
        hp = self.resolved_hyperparameters()
        if self.algorithm in ("PPO", "A2C"):
            n_steps = hp.get("n_steps", 2048 if self.algorithm == "PPO" else 5)
        else:
            n_steps = hp.get("train_freq", 1)
        return int(n_steps) * self.resolved_n_envs()

    def trained_steps(self, steps: int) -> int:
        """``steps`` as a training takes them: rounded up to whole rollouts (``rollout``).

        >>> spec = ExperimentSpec.parse({"name": "x", "environment": "pendulum", "parameters": {"g": [10.0]},
        ...     "n_envs": 4, "hyperparameters": {"n_steps": 1024}, "grid": {"timesteps": 2048}})
        >>> spec.rollout(), spec.trained_steps(spec.grid.timesteps), spec.trained_steps(4096)
        (4096, 4096, 4096)
        """
        return whole_rollouts(steps, self.rollout())

    def target_envs(self) -> int:
        """How many of an earlier phase's environments play the target (``curriculum.target_share``)."""
        return target_env_count(self.curriculum.target_share, self.resolved_n_envs())

    def resolved_target_reward(self) -> float:
        """``target_reward``, or the environment's default."""
        return self.family.target_reward if self.target_reward is None else self.target_reward

    def resolved_reward_floor(self) -> float | None:
        """``reward_floor``, or the environment's (None where it declares none)."""
        return self.family.reward_floor if self.reward_floor is None else self.reward_floor

    def combination_tuple(self, which: Literal["start", "target"]) -> tuple[float, ...] | None:
        """``start`` or ``target`` as a tuple in parameter order, or None for the default."""
        combo = getattr(self, which)
        return None if combo is None else tuple(float(combo[n]) for n in self.names)
