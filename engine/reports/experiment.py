"""Reading an experiment back from the store, in the shape of ``python -m engine show --json``.

No torch and no training here: the dashboard reads experiments through this module. The
TypedDicts describe the report's shape once; they are evaluated at run time (no postponed
annotations), so ``NotRequired`` keys are known to ``__optional_keys__``.
"""

from typing import Any, NotRequired, TypedDict

from engine.method import planning
from engine.method.comparison import BASELINES, RUN_KINDS, current_summary
from engine.method.stats import Comparison
from engine.running.lifecycle import shown_status
from engine.running.pipeline import training_reward
from engine.spec.keys import grid_keys
from engine.spec.model import ExperimentSpec
from engine.store.database import Store
from engine.store.rows import POOLED_SEED, combo_key

__all__ = [
    "Alternative",
    "Combination",
    "EdgeRow",
    "Evaluation",
    "ExperimentOverview",
    "ExperimentReport",
    "GridCurve",
    "Run",
    "RunsEntry",
    "SeedEntry",
    "SeedFigures",
    "Stat",
    "Summary",
    "TrainReward",
    "experiment_overview",
    "experiment_report",
    "seed_rewards",
]

Combination = dict[str, float]
"""A combination as JSON holds it: parameter name -> value."""
Curve = list[list[float]]
"""A training curve: ``[env steps at the episode's end, episode return]`` per finished episode."""


class TrainReward(TypedDict):
    combination: Combination
    reward: float
    """The training reward: the mean return of the grid training's last ``grid.last_episodes`` episodes."""


class Evaluation(TypedDict):
    trained_on: Combination
    evaluated_on: Combination
    reward: float
    """Eval(M_a, b): the mean return of the model trained on a over the evaluation episodes on b."""


class GridCurve(TypedDict):
    combination: Combination
    curve: Curve
    metrics: list[dict[str, float]]
    """One row per update: ``step`` and SB3's training metrics by logger tag (none for older trainings)."""


class EdgeRow(TypedDict):
    source: Combination
    target: Combination
    weight: float
    """W(a→b) = Eval(M_a, a) − Eval(M_a, b)."""


class Alternative(TypedDict):
    path: list[Combination]
    cost: float


class Run(TypedDict):
    """A curriculum or vanilla run, as the store holds it."""

    timesteps: int
    eval_reward: float
    """The mean return over the evaluation episodes on the target."""
    eval_returns: list[float]
    curve: Curve
    seconds: float
    phase_starts: NotRequired[list[int]]
    """Curriculum runs only: the env step at which each phase began."""
    phases: NotRequired[list[Combination]]
    """Curriculum runs only: the path's combinations, one phase each."""
    eval_episodes: NotRequired[int]
    """The episodes that scored it, and the first one's reset seed: ``evaluation.final_episodes`` and
    ``final_seed`` (runs made before held-out scoring record neither)."""
    eval_seed: NotRequired[int]
    key: NotRequired[str]
    """Vanilla and domain-randomization runs only: ``keys.vanilla_key`` / ``keys.randomized_key``, which
    experiments asking for the same run share it by."""
    trainer: NotRequired[str]
    """``sb3`` or ``batched``: what trained the run (runs made before record none: sb3)."""
    model: NotRequired[str]
    """The run's final model, ``models/<model>.zip`` (runs made before runs kept their models have none)."""
    model_sha256: NotRequired[str]
    """That file's SHA-256, checked before the model is offered."""
    metrics: NotRequired[list[dict[str, float]]]
    """One row per update: ``step`` and SB3's training metrics by logger tag (runs made before keep none)."""


class SeedFigures(TypedDict):
    """One seed's row of the comparison (``pipeline.compare_seed``)."""

    seed: int
    curriculum: float
    vanilla: float
    vanilla_design_cost: float
    grid_target: float
    """Eval(M_target, target): the grid model trained on the target, on the target."""
    timesteps: int
    """t: the env steps the curriculum run used."""
    design_cost: int
    """Every env step whose result this seed's plan read (``comparison.design_cost_parts``)."""
    design_cost_parts: NotRequired[dict[str, int]]
    """``own_grid``, ``other_grids``, ``evaluations``, ``warm_start`` (in t, not added) and ``total``."""
    gain: float
    """C − V against vanilla with the same t."""
    gain_design_cost: float
    """C − V against vanilla with t + the design cost."""
    improvement: float | None
    """I against vanilla with the same t; None when vanilla reached the target."""
    improvement_design_cost: float | None
    """I against vanilla with t + the design cost."""
    domain_randomization: NotRequired[float]
    """The domain-randomization run's reward on the target (experiments that trained the baseline)."""
    gain_domain_randomization: NotRequired[float]
    """C − its reward."""
    improvement_domain_randomization: NotRequired[float | None]
    """I against it; None when it reached the target."""


class Stat(TypedDict):
    mean: float


class Summary(TypedDict):
    """The experiment's comparison (``pipeline.summarize``): every seed's row and the paired comparisons."""

    format: int
    """``pipeline.SUMMARY_FORMAT``; an older summary has none of the fields below but ``per_seed``."""
    target_reward: float
    reward_floor: NotRequired[float | None]
    """The family's reward floor (``EnvFamily.reward_floor``) the comparisons were judged at; summaries stored
    before it have none."""
    start: Combination | None
    """None under per-seed ordering with no start named: each seed starts at its own easiest."""
    target: Combination
    """Every seed's curriculum ends here, and every comparison is made here."""
    ordering: dict[str, list[float]]
    """The ordering the graphs followed."""
    ordering_rule: str
    """``experiment``, ``per-seed`` or ``pooled``."""
    seeds: int
    per_seed: list[SeedFigures]
    vs_vanilla: Comparison
    vs_vanilla_design_cost: Comparison
    vs_domain_randomization: NotRequired[Comparison]
    """Against the domain-randomization runs, where every seed has one."""
    timesteps: Stat
    design_cost: dict[str, Any]
    """The design cost, mean over seeds, and the mean of each part (``parts``) where they were stored."""
    held_out: bool
    """Whether the runs were scored on held-out episodes (False: summaries stored before held-out scoring)."""


class SeedEntry(TypedDict):
    """Everything about one seed. Plan fields are None before the plan stage; runs None before they ran."""

    seed: int
    train_rewards: list[TrainReward]
    evaluations: list[Evaluation]
    grid_curves: list[GridCurve]
    ordering: dict[str, list[float]] | None
    """The ordering this seed's graph followed: the experiment's, unless each seed orders on its own."""
    own_ordering: dict[str, list[float]] | None
    """The ordering this seed's own training rewards give (a diagnostic)."""
    marginal_means: dict[str, dict[str, float]] | None
    """Parameter -> value (as text, since JSON keys are strings) -> marginal mean."""
    edges: list[EdgeRow] | None
    path: list[Combination] | None
    path_cost: float | None
    alternatives: list[Alternative] | None
    curriculum: Run | None
    vanilla: Run | None
    vanilla_design_cost: Run | None
    domain_randomization: NotRequired[Run | None]
    grid_target: float | None
    improvement: float | None
    improvement_design_cost: float | None


class ExperimentReport(TypedDict):
    """The read model of one experiment: what ``python -m engine show --json`` prints and the pages draw."""

    id: int
    name: str
    spec: dict[str, Any]
    status: str
    error: str | None
    created: float
    progress: list[dict[str, Any]]
    seeds: list[SeedEntry]
    summary: Summary | dict[str, Any]
    """Empty until the compare stage has run."""
    pooled: NotRequired[dict[str, Any] | None]
    """Pooled mode only: the one plan every seed follows."""


def seed_rewards(
    store: Store, spec: ExperimentSpec, seed: int
) -> tuple[dict[tuple, float], dict[tuple[tuple, tuple], float], dict[tuple, dict]]:
    """One seed's stored training rewards, evaluations and training rows, by combination tuple.

    Combinations whose training is not stored yet are left out.
    """
    combos = planning.combinations(spec.parameters)
    keys = {k: c for (_, c), k in grid_keys(spec, [seed], held=store.training_keys).items()}
    rows = store.trainings(keys)
    rewards = {}
    for k, row in rows.items():
        if row["curve"]:
            rewards[keys[k]] = training_reward(row["curve"], spec.grid.last_episodes)
    by_combo = {combo_key(planning.as_dict(spec.names, c)): c for c in combos}
    ev = spec.evaluation
    stored = store.evaluations(keys, ev.episodes, ev.seed)
    evaluations = {(keys[k], by_combo[on]): r for (k, on), r in stored.items() if on in by_combo}
    return rewards, evaluations, {keys[k]: row for k, row in rows.items()}


def experiment_report(store: Store, experiment_id: int) -> ExperimentReport:
    """Everything about one experiment: spec, status, per-seed results and the summary."""
    exp = store.experiment(experiment_id)
    spec = ExperimentSpec.parse(exp["spec"])
    names = spec.names
    as_dict = lambda c: planning.as_dict(names, c)  # noqa: E731
    plans = store.plans(experiment_id)
    runs = store.runs(experiment_id)
    summary = current_summary(exp["summary"], exp["spec"])
    per_seed = {r["seed"]: r for r in summary.get("per_seed", [])}
    seeds = []
    for seed in spec.seeds:
        rewards, evaluations, rows = seed_rewards(store, spec, seed)
        plan = plans.get(POOLED_SEED if spec.mode == "pooled" else seed, {})
        entry: SeedEntry = {  # type: ignore[typeddict-item]  # the runs and figures follow
            "seed": seed,
            "train_rewards": [{"combination": as_dict(c), "reward": r} for c, r in rewards.items()],
            "evaluations": [
                {"trained_on": as_dict(a), "evaluated_on": as_dict(b), "reward": r}
                for (a, b), r in sorted(evaluations.items())
            ],
            "grid_curves": [
                {"combination": as_dict(c), "curve": row["curve"], "metrics": row.get("metrics") or []}
                for c, row in rows.items()
            ],
            "ordering": plan.get("ordering"),
            "own_ordering": plan.get("own_ordering", plan.get("ordering")),
            "marginal_means": plan.get("marginal_means"),
            "edges": plan.get("edges"),
            "path": plan.get("path"),
            "path_cost": plan.get("path_cost"),
            "alternatives": plan.get("alternatives"),
        }
        for kind in (*RUN_KINDS, *BASELINES):
            entry[kind] = runs.get((seed, kind))
        figures = per_seed.get(seed, {})
        entry["grid_target"] = figures.get("grid_target")
        entry["improvement"] = figures.get("improvement")
        entry["improvement_design_cost"] = figures.get("improvement_design_cost")
        seeds.append(entry)
    out: ExperimentReport = {
        "id": exp["id"],
        "name": exp["name"],
        "spec": exp["spec"],
        "status": shown_status(exp),
        "error": exp["error"],
        "created": exp["created"],
        "progress": store.progress(experiment_id),
        "seeds": seeds,
        "summary": summary,
    }
    if spec.mode == "pooled":
        out["pooled"] = plans.get(POOLED_SEED)
    return out


class RunsEntry(TypedDict):
    seed: int
    curriculum: Run | None
    vanilla: Run | None
    vanilla_design_cost: Run | None
    domain_randomization: NotRequired[Run | None]


class ExperimentOverview(TypedDict):
    """What comparing experiments needs of each: no grid, no evaluations, so it reads fast at any grid size."""

    id: int
    name: str
    spec: dict[str, Any]
    status: str
    summary: Summary | dict[str, Any]
    seeds: list[RunsEntry]


def experiment_overview(store: Store, experiment_id: int) -> ExperimentOverview:
    """An experiment's summary and its curriculum and vanilla runs, in the shape of ``experiment_report``."""
    exp = store.experiment(experiment_id)
    runs = store.runs(experiment_id)
    seeds = exp["spec"].get("seeds") or []
    return {
        "id": exp["id"],
        "name": exp["name"],
        "spec": exp["spec"],
        "status": shown_status(exp),
        "summary": current_summary(exp["summary"], exp["spec"]),
        "seeds": [{"seed": s, **{kind: runs.get((s, kind)) for kind in (*RUN_KINDS, *BASELINES)}} for s in seeds],  # type: ignore[typeddict-item]
    }
