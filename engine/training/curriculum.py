"""A designed curriculum, outside the engine: its phases, its switching rule and its budgets.

``python -m engine export EXP_ID --seed S`` writes one seed's curriculum as YAML or JSON;
``Curriculum.load`` reads it back. Three ways to train along it in your own code:

- ``engine.CurriculumCallback(curriculum, make_env)``: a stable-baselines3 callback that moves
  the model to the next phase's environments at a rollout's end, by the same rule as the
  engine's curriculum runs (``phase_over``). With the engine's seeding it reproduces the
  engine's run step for step (``tests/test_curriculum.py``).
- ``CurriculumEnv(curriculum, make_env)``: a gymnasium environment that plays the current
  phase's environment, for loops outside SB3 (CleanRL-style). It switches at episode ends, by
  the same rule, or when you call ``set_phase``.
- ``Curriculum.phase_over``: the rule itself, for any other loop.

Torch-free: the callback lives in ``engine.training.callbacks`` and is imported on use.

Example (a plain SB3 script; ``make_env(phase, parameters)`` builds a phase's VecEnv)::

    cur = Curriculum.load("curriculum.yaml")
    env = lambda phase, params: make_vec_env(lambda: MyEnv(**params), n_envs=cur.n_envs, seed=cur.seed + 1000 * phase)
    model = PPO("MlpPolicy", env(0, cur.phases[0]), seed=cur.seed, **cur.hyperparameters)
    callback = CurriculumCallback(cur, env)
    model.learn(callback.total_timesteps(model), callback=callback)
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import yaml

from engine.errors import SpecError
from engine.inputs import decode_text, is_finite_number, read_bounded, read_spec_data
from engine.method.phases import PHASE_SEED_STRIDE, phase_env_combinations, phase_over

__all__ = [
    "CURRICULUM_FORMAT",
    "Curriculum",
    "CurriculumEnv",
]

CURRICULUM_FORMAT = 1


@dataclass(frozen=True)
class Curriculum:
    """One seed's designed curriculum: what to train on, in which order, and when to move on.

    ``thresholds[i]`` is the smoothed reward at which phase i may end early (None: only after
    ``phase_timesteps``). With ``total_timesteps`` (B) the last phase trains until the run
    has used B steps, a warm start's ``initial_timesteps`` included.
    """

    environment: str
    phases: tuple[dict[str, float], ...]
    thresholds: tuple[float | None, ...]
    phase_timesteps: int
    window: int
    min_episodes: int
    total_timesteps: int | None
    seed: int
    n_envs: int
    algorithm: str
    hyperparameters: dict[str, Any]
    rule: str = "threshold"
    """The spec's ``curriculum.policy`` that set the thresholds (``fixed``, ``threshold``, ``grid-matched``)."""
    initial_timesteps: int = 0
    """A warm start's grid steps: the run began from a trained model and counts its steps in B."""
    source: dict[str, Any] = field(default_factory=dict)
    """Where it came from: the experiment's id and name, the seed, the target reward, a warm start's model key."""
    target_envs: int = 0
    """How many of each earlier phase's ``n_envs`` environments play the target instead: the last ones
    (``env_combinations``). Their episodes do not count towards the phase's threshold."""

    def __post_init__(self) -> None:
        if not self.phases or len(self.thresholds) != len(self.phases):
            raise SpecError([("phases", "a curriculum needs at least one phase and one threshold per phase")])
        if not 0 <= self.target_envs < max(self.n_envs, 1):
            raise SpecError(
                [("target_envs", f"{self.target_envs} is not allowed; it must be 0 to n_envs - 1 ({self.n_envs - 1})")]
            )

    def env_combinations(self, phase: int) -> list[dict[str, float]]:
        """The parameters of each of ``phase``'s ``n_envs`` environments, in order: what ``make_env`` builds.

        Without ``target_envs`` every one plays ``phases[phase]``; with it, the last ``target_envs``
        of an earlier phase play the target (``phase_env_combinations``).
        """
        return [dict(c) for c in phase_env_combinations(self.phases, phase, self.n_envs, self.target_envs)]

    def threshold(self, phase: int) -> float | None:
        """The reward at which ``phase`` may end early."""
        return self.thresholds[phase]

    def phase_over(self, phase: int, used: int, run_steps: int, returns: Sequence[float]) -> bool:
        """Whether ``phase`` ends now, after ``used`` steps of it and ``run_steps`` of the run (``phase_over``)."""
        return phase_over(
            used=used,
            run_steps=self.initial_timesteps + run_steps,
            last=phase == len(self.phases) - 1,
            returns=returns,
            phase_timesteps=self.phase_timesteps,
            threshold=self.thresholds[phase],
            window=self.window,
            min_episodes=self.min_episodes,
            total_timesteps=self.total_timesteps,
        )

    def model_kwargs(self) -> dict[str, Any]:
        """The hyperparameters as SB3's constructor takes them (an activation's name becomes its torch class)."""
        from engine.training.hyperparameters import sb3_kwargs

        return sb3_kwargs(self.hyperparameters)

    def phase_seed(self, phase: int) -> int:
        """The seed the engine gives phase ``phase``'s environments."""
        return self.seed + PHASE_SEED_STRIDE * phase

    # --- files -----------------------------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """Plain data: the shape of the exported file."""
        out = {"format": CURRICULUM_FORMAT, **asdict(self)}
        out["phases"] = [dict(p) for p in self.phases]
        out["thresholds"] = list(self.thresholds)
        return out

    def dumps(self, fmt: str = "yaml") -> str:
        """The curriculum as ``yaml`` or ``json`` text."""
        if fmt == "json":
            return json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n"
        return yaml.safe_dump(self.to_dict(), sort_keys=False, allow_unicode=True)

    @classmethod
    def from_dict(cls, data: object) -> Curriculum:
        """Validate exported data; raises ``SpecError`` naming the bad field."""
        if not isinstance(data, Mapping):
            raise SpecError([("", "a curriculum file holds a mapping (what python -m engine export writes)")])
        if data.get("format") != CURRICULUM_FORMAT:
            raise SpecError([("format", f"{data.get('format')!r} is not allowed; this Currigraph reads format 1")])
        fields = {k: v for k, v in data.items() if k != "format"}
        issues = []
        phases = fields.get("phases")
        if not isinstance(phases, list) or not phases or not all(_is_combination(p) for p in phases):
            issues.append(("phases", "must be a list of {parameter: number} mappings"))
        for name in ("phase_timesteps", "window", "min_episodes", "seed", "n_envs", "initial_timesteps", "target_envs"):
            if name in fields and not (isinstance(fields[name], int) and fields[name] >= 0):
                issues.append((name, f"{fields[name]!r} is not allowed; it must be a whole number ≥ 0"))
        thresholds = fields.get("thresholds")
        if not isinstance(thresholds, list) or not all(t is None or is_finite_number(t) for t in thresholds):
            issues.append(("thresholds", "must be a list of numbers or nulls, one per phase"))
        unknown = set(fields) - set(cls.__dataclass_fields__)
        issues += [(k, "is not a curriculum field") for k in sorted(unknown)]
        if issues:
            raise SpecError(issues)
        try:
            return cls(
                **{
                    **fields,
                    "phases": tuple({k: float(v) for k, v in p.items()} for p in phases),
                    "thresholds": tuple(None if t is None else float(t) for t in thresholds),
                }
            )
        except TypeError as err:  # a missing field
            raise SpecError([("", f"not a complete curriculum: {err}")]) from None

    @classmethod
    def load(cls, path: str | Path) -> Curriculum:
        """Read a file that ``python -m engine export`` wrote (YAML or JSON)."""
        raw = read_bounded(path, "curriculum file")
        return cls.from_dict(read_spec_data(decode_text(raw, f"curriculum file {str(path)!r}")))


def _is_combination(p: object) -> bool:
    return isinstance(p, Mapping) and bool(p) and all(isinstance(k, str) and is_finite_number(v) for k, v in p.items())


class CurriculumEnv(gym.Env):
    """A gymnasium environment that plays the curriculum's current phase, for loops outside SB3.

    ``make_env(phase, parameters)`` builds one phase's environment; every phase must share
    the first one's spaces. With ``auto`` the environment moves to the next phase at the
    end of an episode once ``Curriculum.phase_over`` says so (the engine's runs decide at
    rollout ends, so a loop of your own may switch a few steps apart from them); the next
    ``reset`` then plays the new phase. ``set_phase`` moves by hand. ``finished`` turns True
    when the last phase is over (with a budget B: once the run has used B steps); the
    ``info`` of every step carries ``phase``, ``curriculum_finished`` and ``target_episode``.

    With ``target_envs`` m of ``n_envs`` n, an earlier phase's episodes play the target in the
    same share as the engine's environments do: of every n episodes, the last m (built with
    ``make_env(last phase, target)``). They do not count towards the phase's threshold.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, curriculum: Curriculum, make_env: Callable[[int, dict[str, float]], gym.Env], auto: bool = True):
        self.curriculum = curriculum
        self.make_env = make_env
        self.auto = auto
        self.phase = 0
        self.env = make_env(0, dict(curriculum.phases[0]))
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        self.steps = 0
        self.phase_steps = 0
        self.phase_returns: list[float] = []
        self.finished = False
        self._pending: int | None = None
        self._episode_return = 0.0
        self._episode = 0  # the phase's episodes begun so far
        self._target_env: gym.Env | None = None
        self._playing = self.env

    def set_phase(self, phase: int) -> None:
        """Play ``phase`` from the next ``reset`` on."""
        if not 0 <= phase < len(self.curriculum.phases):
            raise ValueError(
                f"phase {phase} is not allowed; the curriculum has phases 0..{len(self.curriculum.phases) - 1}"
            )
        self._pending = phase

    @property
    def target_episode(self) -> bool:
        """Whether the episode under way plays the target in place of an earlier phase."""
        return self._playing is not self.env

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        cur = self.curriculum
        if self._pending is not None and self._pending != self.phase:
            self.env.close()
            self.phase = self._pending
            self.env = self.make_env(self.phase, dict(cur.phases[self.phase]))
            self.phase_steps, self.phase_returns, self._episode = 0, [], 0
            if self.phase == len(cur.phases) - 1 and self._target_env is not None:
                self._target_env.close()  # the target phase plays the target in its own environment
                self._target_env = None
        self._pending = None
        self._episode_return = 0.0
        last = len(cur.phases) - 1
        self._playing = self.env
        if self.phase < last and self._episode % cur.n_envs >= cur.n_envs - cur.target_envs:
            if self._target_env is None:
                self._target_env = self.make_env(last, dict(cur.phases[last]))
            self._playing = self._target_env
        self._episode += 1
        obs, info = self._playing.reset(seed=seed, options=options)
        return obs, self._info(info)

    def _info(self, info: dict) -> dict:
        return {
            **info,
            "phase": self.phase,
            "curriculum_finished": self.finished,
            "target_episode": self.target_episode,
        }

    def step(self, action):
        obs, reward, terminated, truncated, info = self._playing.step(action)
        self.steps += 1
        self.phase_steps += 1
        self._episode_return += float(reward)
        if (terminated or truncated) and not self.target_episode:
            self.phase_returns.append(self._episode_return)
        if (
            (terminated or truncated)
            and self.auto
            and not self.finished
            and self.curriculum.phase_over(self.phase, self.phase_steps, self.steps, self.phase_returns)
        ):
            if self.phase == len(self.curriculum.phases) - 1:
                self.finished = True
            else:
                self._pending = self.phase + 1
        return obs, reward, terminated, truncated, self._info(info)

    def close(self) -> None:
        self.env.close()
        if self._target_env is not None:
            self._target_env.close()
