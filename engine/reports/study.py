"""The study report: what the store holds for a study, as plain data (``report``).

``report`` reads every planned experiment into one JSON-ready mapping; ``study_markdown.to_markdown``
writes it as ``docs/study.md``, and ``read_report`` reads the JSON written beside it, so the Study page
rebuilds the report without the store.
"""

from __future__ import annotations

import json
import os
import platform
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from engine.errors import SpecError
from engine.inputs import decode_text, read_bounded
from engine.method.comparison import AGAINST, BASELINES, RUN_KINDS, comparisons
from engine.reports.study_protocol import date_results, first_result, git, protocol_record
from engine.running.study import REPORT_FORMAT, PlannedExperiment, StudySpec, repository_root

__all__ = [
    "ALPHA",
    "BASELINE_KINDS",
    "commit_words",
    "path_share",
    "plain",
    "policy_figures",
    "read_report",
    "report",
    "run_id",
    "run_kind",
    "seed_range",
    "seeds_text",
    "study_figures",
]

BASELINE_KINDS = (*RUN_KINDS[1:], *BASELINES)
"""The runs a curriculum run is compared with: vanilla at t, at t + design cost, and domain randomization."""


def report(
    study: StudySpec, store, planned: list[PlannedExperiment], *, source: str = "", root: Path | None = None
) -> dict:
    """The study report from what the store holds: finished experiments in full, the rest as not run.

    Plain data (JSON-ready), so ``docs/study.json`` rebuilds the page without the store. ``root``: the repository
    the study's protocol file is in (``repository_root`` of the current folder where none is given); the report
    records the commit that last changed it (``study_protocol``), and each row the time of its first result.
    """
    from engine.spec.keys import grid_keys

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
            "reward_floor": first.resolved_reward_floor(),
            "thesis": env.thesis.model_dump() if env.thesis else None,
            "ordering_rule": "pooled" if first.mode == "pooled" else first.ordering,
            "training": _training(first),
            "evaluation": first.evaluation.model_dump(),
            "policies": [],
        }
        done_plans: dict[int, dict] | None = None
        cost = Counter()
        trainers: Counter = Counter()  # what trained the curriculum and vanilla runs (older runs: sb3)
        for p in items:
            exp_id = store.find_experiment(p.spec.spec_hash)
            status = store.experiment(exp_id)["status"] if exp_id is not None else "not run"
            entry: dict[str, Any] = {
                "policy": p.policy,
                "spec_hash": p.spec.spec_hash,
                "experiment_id": exp_id,
                "status": status,
            }
            entry["settings"] = study.policies[p.policy].model_dump(exclude_defaults=True, exclude={"exploratory"})
            entry["exploratory"] = study.policies[p.policy].exploratory
            if status == "done":
                summary = store.experiment(exp_id)["summary"]
                runs = store.runs(exp_id)
                entry.update(
                    {a: summary[a] for a in comparisons(summary)},
                    per_seed=summary["per_seed"],
                    timesteps=summary["timesteps"]["mean"],
                    design_cost=summary["design_cost"]["mean"],
                    held_out=summary.get("held_out", False),
                    scoring=_scoring(runs.values()),
                    # every run it is compared with, named by its key: policies that share a run share its key
                    baseline_runs=[
                        {"seed": s, "kind": k, "timesteps": r["timesteps"], "seconds": r["seconds"]}
                        | {"key": r.get("key"), "reward": r["eval_reward"]}
                        for (s, k), r in sorted(runs.items())
                        if k != "curriculum"
                    ],
                )
                trainers.update(r.get("trainer", "sb3") for r in runs.values())
                cost["curriculum_steps"] += sum(r["timesteps"] for (s, k), r in runs.items() if k == "curriculum")
                cost["curriculum_seconds"] += sum(r["seconds"] for (s, k), r in runs.items() if k == "curriculum")
                if done_plans is None:  # the design (ordering, paths) is the same for every policy
                    done_plans = store.plans(exp_id)
                    row.update(start=summary["start"], target=summary["target"], ordering=summary["ordering"])
            row["policies"].append(entry)
        row["status"] = _env_status([e["status"] for e in row["policies"]])
        row["excluded"] = env.excluded or None
        if env.excluded and row["status"] == "not run":
            row["status"] = "excluded"
            for entry in row["policies"]:
                entry["status"] = "excluded"
        done_entries = [e for e in row["policies"] if e["status"] == "done"]
        if done_entries:
            scorings = [e["scoring"] for e in done_entries]
            row["held_out"] = all(e["held_out"] for e in done_entries)
            row["scoring"] = scorings[0] if all(x == scorings[0] for x in scorings) else None
            baselines = {run_id(b): b for e in done_entries for b in e["baseline_runs"]}  # each run once
            cost["vanilla_steps"] = sum(b["timesteps"] for b in baselines.values())
            cost["vanilla_seconds"] = sum(b["seconds"] for b in baselines.values())
            cost["baseline_runs"] = len(baselines)
        if done_plans is not None:
            row["ordering_matches_intuition"] = {
                n: [float(v) for v in row["ordering"][n]] == [float(v) for v in env.parameters[n]]
                for n in env.parameters
            }
            row["own_orderings_agree"] = all(
                pl.get("own_ordering", pl["ordering"]) == pl["ordering"] for pl in done_plans.values()
            )
            row["paths"] = _path_agreement(done_plans)
            # each seed's own path, so a part of the study run on other seeds can be reported with this one
            row["seed_paths"] = {str(s): _path_text(pl["path"]) for s, pl in done_plans.items() if pl.get("path")}
            trainings = store.trainings(grid_keys(first, held=store.training_keys).values())
            cost["grid_steps"] = sum(t["timesteps"] for t in trainings.values())
            cost["grid_seconds"] = sum(t["seconds"] for t in trainings.values())
            done = next(e for e in row["policies"] if e["status"] == "done")
            cost["evaluation_steps"] = _evaluation_steps(done["per_seed"], first.mode, cost["grid_steps"])
            row["cost"] = {k: round(v, 1) for k, v in cost.items()}
            row["run_trainers"] = sorted(trainers)
            # what was known when the report was written: the family's TOST pass holds (EnvFamily.batched_runs)
            row["batched_runs_shown"] = bool(first.family.batched_runs)
            times = [store.first_run_time(e["experiment_id"]) for e in done_entries]
            row["first_result"] = first_result([*times, *(t["created"] for t in trainings.values())])
        envs.append(row)
    rep = {
        "format": REPORT_FORMAT,
        "study": study.name,
        "source": source,
        "command": _command(source, study, planned),
        "note": study.note,
        "protocol": study.protocol.model_dump(),
        "protocol_file": protocol_record(study.protocol_file, root or repository_root(Path.cwd())),
        "evaluation": dict(study.evaluation),
        "policies": {n: p.model_dump(exclude_defaults=True) for n, p in study.policies.items()},
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.machine(),
            "python": platform.python_version(),
        },
        "written": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        **_commit(),
        "environments": envs,
    }
    date_results(rep)
    return rep


def _training(spec) -> dict[str, Any]:
    """What trains an environment's runs: algorithm, trainers, environments, rollout, resolved hyperparameters."""
    return {
        "algorithm": spec.algorithm,
        "trainer": spec.resolved_trainer(),
        "run_trainer": spec.resolved_run_trainer(),
        "n_envs": spec.resolved_n_envs(),
        "rollout": spec.rollout(),
        "hyperparameters": spec.resolved_hyperparameters(),
    }


def _scoring(runs) -> dict[str, int] | None:
    """The episodes every run was scored on (count, first reset seed), or None where they differ or are not recorded."""
    scored = {(r.get("eval_episodes"), r.get("eval_seed")) for r in runs}
    if len(scored) != 1 or None in next(iter(scored)):
        return None
    episodes, seed = scored.pop()
    return {"episodes": episodes, "seed": seed}


def _commit() -> dict[str, Any]:
    """The git commit of the code writing a report, and whether its tracked files differ from it.

    Both None where the code is not a git checkout (or git is missing): the report then says it records no commit.
    """
    root = Path(__file__).resolve().parents[2]
    head = git(root, "rev-parse", "HEAD")
    status = git(root, "status", "--porcelain", "--untracked-files=no")
    if isinstance(head, str) or isinstance(status, str):  # git's answer was no answer: why, in words
        return {"commit": None, "uncommitted_changes": None}
    return {"commit": head.stdout.strip(), "uncommitted_changes": bool(status.stdout.strip())}


def run_id(run: Mapping[str, Any]) -> Any:
    """A baseline run's identity: its key (a run policies share is copied with it), else what it is and scored."""
    return run.get("key") or (run["kind"], run["seed"], run["timesteps"], run["reward"])


def commit_words(source: Mapping[str, Any]) -> str:
    """``at commit <12 digits>`` (with uncommitted changes, where there were), or that no commit is recorded."""
    if not source.get("commit"):
        return "which records no commit"
    return f"at commit {source['commit'][:12]}" + (
        " with uncommitted changes" if source.get("uncommitted_changes") else ""
    )


def plain(value: Any) -> Any:
    """``value`` as JSON reads it back (tuples as lists, keys as strings), so a fresh row compares with a read one."""
    return json.loads(json.dumps(value, default=str))


def _evaluation_steps(rows: list[dict], mode: str, grid_steps: int) -> int:
    """The env steps of the evaluations the design ran, from the seeds' design cost (each counted once)."""
    if rows and rows[0].get("design_cost_parts"):
        parts = [r["design_cost_parts"]["evaluations"] for r in rows]
        return parts[0] if mode == "pooled" else sum(parts)  # pooled: every seed is charged all of them
    # summaries before the split charged each seed its own grid and evaluations (pooled: all of both)
    if mode == "pooled":
        return rows[0]["design_cost"] - grid_steps
    return sum(r["design_cost"] for r in rows) - grid_steps


def _command(source: str, study: StudySpec, planned: list[PlannedExperiment]) -> str:
    """The ``python -m engine study`` command that plans these experiments (scales and seed counts)."""
    scales = {p.environment: p.scale for p in planned}
    chosen = {p.environment: list(p.spec.seeds) for p in planned}
    default = Counter(scales.values()).most_common(1)[0][0]
    words = ["python -m engine study", source or "STUDY.yaml"]
    if default != 1.0:
        words.append(f"--scale {default:g}")
    words += [f"--scale {n}={f:g}" for n, f in scales.items() if f != default]
    for n, seeds in chosen.items():
        if seeds != list(study.seeds):  # its first N, else a part: its seeds A to B
            first = seeds == list(study.seeds[: len(seeds)])
            words.append(f"--seeds {n}={len(seeds)}" if first else f"--seeds {n}={min(seeds)}-{max(seeds)}")
    return " ".join(words)


def seed_range(seeds: Sequence[int]) -> str:
    """``0–4`` where the seeds are a run of whole numbers, else ``0, 2, 5``."""
    seeds = list(seeds)
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ", ".join(map(str, seeds))


def seeds_text(seeds: Sequence[int]) -> str:
    """``seed 2``, ``seeds 0–4``: ``seed_range`` with its word."""
    return f"{'seed' if len(list(seeds)) == 1 else 'seeds'} {seed_range(seeds)}"


def _env_status(statuses: list[str]) -> str:
    if all(s == "done" for s in statuses):
        return "done"
    if any(s == "done" for s in statuses):
        return "partial"
    return "running" if any(s in ("running", "cancelling") for s in statuses) else "not run"


def _path_agreement(plans: Mapping[int, dict]) -> dict[str, Any]:
    """The most common path over seeds and the share of seeds that took it."""
    return path_share([_path_text(pl["path"]) for pl in plans.values() if pl.get("path")])


def path_share(texts: list[str]) -> dict[str, Any]:
    """``_path_agreement`` from the seeds' paths in words (``_path_text``)."""
    paths = Counter(texts)
    if not paths:
        return {"most_common": None, "share": 0.0, "distinct": 0}
    text, n = paths.most_common(1)[0]
    return {"most_common": text, "share": n / sum(paths.values()), "distinct": len(paths)}


def _path_text(path: list[Mapping[str, float]]) -> str:
    return " → ".join("(" + ", ".join(f"{v:g}" for v in c.values()) + ")" for c in path)


ALPHA = 0.05
"""A policy wins a comparison where its Holm-adjusted p is below this and its mean gain is above 0."""


def _run_identity(row: Mapping[str, Any]) -> tuple:
    """What must match, seed for seed, for two policies' curriculum runs to count as the same runs: the
    score, t, and what the design cost charged (a warm start charges its grid model's steps). Score and t
    alone matched where two different policies both sat at a floor on every seed (acrobot's -500)."""
    parts = row.get("design_cost_parts")
    charged = tuple(sorted(parts.items())) if isinstance(parts, Mapping) else row.get("design_cost")
    return row["curriculum"], row["timesteps"], charged


def policy_figures(env: Mapping[str, Any], seed: int = 0) -> list[dict[str, Any]]:
    """Every finished policy of one environment, its comparisons recomputed from its seeds' rewards.

    The per-seed rows are the record: intervals and p-values come from ``engine.method.stats`` as it is
    now, whatever version wrote the report. Each policy is compared with every run its seeds all
    have: vanilla at t and at t + design cost always, domain randomization where the study trained
    it (``comparison.AGAINST``; a key is missing where its runs are). A policy whose curriculum
    runs are the same, seed for seed, as an earlier policy's (``threshold`` with R = T where no run
    reaches T is ``fixed``) is marked ``duplicate_of`` and left out of the family. Within the rest,
    each comparison's p is Holm-adjusted (``p_adjusted``) over the environment's primary policies (the
    family the protocol fixed before the runs); an ``exploratory`` policy's over every policy tried,
    primary and exploratory. ``wins`` says where the adjusted p is below ``ALPHA`` with a positive gain
    (the bar counts primary policies only). The row's ``reward_floor`` (the family's; a report written
    before rows held it has none) tells ``compare`` where the baseline's seeds sit at a floor.
    """
    from engine.method.stats import compare

    done = [p for p in env["policies"] if p["status"] == "done"]
    out: list[dict[str, Any]] = []
    for p in done:
        rows, exploratory = p["per_seed"], bool(p.get("exploratory"))
        runs = [_run_identity(r) for r in rows]
        twins = (
            q for q in out if q["runs"] == runs and not q["duplicate_of"] and (exploratory or not q["exploratory"])
        )
        twin = next((q["policy"] for q in twins), None)
        cur, target, floor = [r["curriculum"] for r in rows], env["target_reward"], env.get("reward_floor")
        figures = {
            against: compare(target, cur, [r[run_kind(against)] for r in rows], seed, floor)
            for against in AGAINST
            if rows and all(run_kind(against) in r for r in rows)
        }
        out.append(
            {"policy": p["policy"], "runs": runs, "duplicate_of": twin, "exploratory": exploratory, **figures}
            | {"p_adjusted": {}, "wins": {}}
        )
    _holm([q for q in out if not q["duplicate_of"]], "p_adjusted")
    for q in out:
        for against, adjusted in q["p_adjusted"].items():
            q["wins"][against] = adjusted < ALPHA and q[against]["gain"]["value"] > 0
    return out


def study_figures(envs: list[Mapping[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """``policy_figures`` of every environment, by name, each with its study-wide Holm-adjusted p (``p_study``).

    The protocol's study-wide correction: a primary policy's p adjusted over every environment's primary
    policies, an exploratory one's over every policy of every environment (duplicates left out, as within one).
    """
    figures = {env["name"]: policy_figures(env) for env in envs}
    every = [q for qs in figures.values() for q in qs if not q["duplicate_of"]]
    for q in every:
        q["p_study"] = {}
    _holm(every, "p_study")
    return figures


def _holm(members: list[dict[str, Any]], field: str) -> None:
    """Set each figure's ``field`` (by comparison) to its Holm-adjusted p: a primary one's over the primary members,
    an exploratory one's over all of them."""
    from engine.method.stats import holm

    for against in AGAINST:
        tried = [q for q in members if against in q]
        primary = [q for q in tried if not q["exploratory"]]
        for q, adjusted in zip(primary, holm([q[against]["p_value"] for q in primary]), strict=True):
            q[field][against] = adjusted
        if len(primary) < len(tried):
            for q, adjusted in zip(tried, holm([q[against]["p_value"] for q in tried]), strict=True):
                if q["exploratory"]:
                    q[field][against] = adjusted


def run_kind(against: str) -> str:
    """The per-seed field of the run a comparison is against: ``vs_vanilla`` is the ``vanilla`` run's reward."""
    return against.removeprefix("vs_")


def read_report(path: str | Path) -> dict | None:
    """A study report JSON written by ``python -m engine study``, or None if the file is not one.

    Read through the spec readers' bounds, so a huge or binary file is refused, not loaded.
    """

    try:
        data = json.loads(decode_text(read_bounded(path, "study report"), str(path)))
    except (SpecError, ValueError, OSError):
        return None
    ok = isinstance(data, dict) and data.get("format") == REPORT_FORMAT and isinstance(data.get("environments"), list)
    return data if ok else None
