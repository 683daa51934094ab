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
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from engine.errors import SpecError
from engine.inputs import decode_text, read_bounded
from engine.method.comparison import AGAINST, comparisons
from engine.running.study import REPORT_FORMAT, PlannedExperiment, StudySpec

__all__ = ["ALPHA", "carry", "policy_figures", "read_report", "report", "run_kind"]


def report(study: StudySpec, store, planned: list[PlannedExperiment], *, source: str = "") -> dict:
    """The study report from what the store holds: finished experiments in full, the rest as not run.

    Plain data (JSON-ready), so ``docs/study.json`` rebuilds the page without the store.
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
            "reward_floor": first.family.reward_floor,
            "thesis": env.thesis.model_dump() if env.thesis else None,
            "ordering_rule": "pooled" if first.mode == "pooled" else first.ordering,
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
            entry["settings"] = study.policies[p.policy].model_dump(exclude_defaults=True)
            if status == "done":
                summary = store.experiment(exp_id)["summary"]
                entry.update(
                    {a: summary[a] for a in comparisons(summary)},
                    per_seed=summary["per_seed"],
                    timesteps=summary["timesteps"]["mean"],
                    design_cost=summary["design_cost"]["mean"],
                )
                runs = store.runs(exp_id)
                trainers.update(r.get("trainer", "sb3") for r in runs.values())
                cost["curriculum_steps"] += sum(r["timesteps"] for (s, k), r in runs.items() if k == "curriculum")
                cost["curriculum_seconds"] += sum(r["seconds"] for (s, k), r in runs.items() if k == "curriculum")
                if done_plans is None:  # the design (ordering, paths, vanilla) is the same for every policy
                    done_plans = store.plans(exp_id)
                    row.update(start=summary["start"], target=summary["target"], ordering=summary["ordering"])
                    for (_, kind), r in runs.items():
                        if kind != "curriculum":
                            cost["vanilla_steps"] += r["timesteps"]
                            cost["vanilla_seconds"] += r["seconds"]
            row["policies"].append(entry)
        row["status"] = _env_status([e["status"] for e in row["policies"]])
        if done_plans is not None:
            row["ordering_matches_intuition"] = {
                n: [float(v) for v in row["ordering"][n]] == [float(v) for v in env.parameters[n]]
                for n in env.parameters
            }
            row["own_orderings_agree"] = all(
                pl.get("own_ordering", pl["ordering"]) == pl["ordering"] for pl in done_plans.values()
            )
            row["paths"] = _path_agreement(done_plans)
            trainings = store.trainings(grid_keys(first, held=store.training_keys).values())
            cost["grid_steps"] = sum(t["timesteps"] for t in trainings.values())
            cost["grid_seconds"] = sum(t["seconds"] for t in trainings.values())
            done = next(e for e in row["policies"] if e["status"] == "done")
            cost["evaluation_steps"] = _evaluation_steps(done["per_seed"], first.mode, cost["grid_steps"])
            row["cost"] = {k: round(v, 1) for k, v in cost.items()}
            row["run_trainers"] = sorted(trainers)
        envs.append(row)
    return {
        "format": REPORT_FORMAT,
        "study": study.name,
        "source": source,
        "command": _command(source, study, planned),
        "note": study.note,
        "protocol": study.protocol.model_dump(),
        "evaluation": dict(study.evaluation),
        "policies": {n: p.model_dump(exclude_defaults=True) for n, p in study.policies.items()},
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "processor": platform.machine(),
            "python": platform.python_version(),
        },
        "written": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        "environments": envs,
    }


# What an environment's row says about its plan: a row of an earlier report is carried only where all of
# these, the study's protocol, evaluation and policies, and each policy's spec hash (where both hold one) agree.
_PLAN_FIELDS = (
    "environment",
    "parameters",
    "scale",
    "thesis_t",
    "t",
    "k",
    "grid_timesteps",
    "seeds",
    "target_reward",
    "ordering_rule",
)


def carry(rep: dict, earlier: Mapping[str, Any], label: str) -> list[str]:
    """Fill the environments ``rep`` has not run with ``earlier``'s rows, where both planned them the same way.

    A long study runs in parts, and a part's store may be gone (a machine that ended) while its report
    stays committed. Its rows hold every seed's figures, so the report's tables are rebuilt from them as
    from a store's. A row is carried only if its plan is the same: every policy's spec hash (which
    covers the environment's own settings: its algorithm, hyperparameters, trainer, target), every
    field of ``_PLAN_FIELDS``, the policies and their settings, and the study's protocol and
    evaluation. A report written before reports held spec hashes is matched on the rest alone, and
    its rows say so (``carried["matched"]``). Each carried row says where it came from; its words (the
    environment's note, the thesis's figures) are today's study's. Returns one line per environment
    that ``earlier`` has results for: carried, or not and why.
    """
    said: list[str] = []
    study_wide = [k for k in ("protocol", "evaluation", "policies") if _plain(rep.get(k)) != _plain(earlier.get(k))]
    old_rows = {e.get("name"): e for e in earlier.get("environments", []) if isinstance(e, Mapping)}
    hashed = any(
        isinstance(q, Mapping) and q.get("spec_hash") for e in old_rows.values() for q in (e.get("policies") or [])
    )
    for i, row in enumerate(rep["environments"]):
        old = old_rows.get(row["name"])
        if old is None or old.get("status") in (None, "not run", "running"):
            continue
        if row["status"] != "not run":
            said.append(f"{row['name']}: not carried from {label}: this store holds its runs")
            continue
        try:
            differs = _plan_differs(row, old, hashed)
        except (AttributeError, KeyError, TypeError, ValueError):
            differs = ["its row is not one a study report writes"]
        differs = study_wide + differs
        if differs:
            said.append(f"{row['name']}: not carried from {label}: its plan differs ({', '.join(differs)})")
            continue
        # its words, and the family's reward floor, are today's
        carried = {**old, "note": row["note"], "thesis": row["thesis"], "reward_floor": row.get("reward_floor")}
        carried["policies"] = [{**q, "experiment_id": None} for q in old["policies"]]  # ids of another store
        carried["carried"] = old.get("carried") or {
            "from": label,
            "written": earlier.get("written", ""),
            "matched": "spec hashes" if hashed else "plan fields (that report holds no spec hashes)",
            "experiment_ids": [q.get("experiment_id") for q in old["policies"]],
        }
        rep["environments"][i] = carried
        how = "" if hashed else "; matched on its plan fields, as that report holds no spec hashes"
        said.append(f"{row['name']}: carried from {label} (written {carried['carried']['written']}{how})")
    return said


def _plan_differs(row: Mapping[str, Any], old: Mapping[str, Any], hashed: bool) -> list[str]:
    """What of ``old``'s plan is not ``row``'s (``hashed``: its policies must hold spec hashes, and the same)."""
    differs = [k for k in _PLAN_FIELDS if _plain(row.get(k)) != _plain(old.get(k))]
    ours = [(q["policy"], _plain(q["settings"]), q["spec_hash"]) for q in row["policies"]]
    theirs = [(q["policy"], _plain(q.get("settings")), q.get("spec_hash")) for q in old["policies"]]
    if [o[:2] for o in ours] != [o[:2] for o in theirs]:
        differs.append("policies")
    elif hashed and [o[2] for o in ours] != [o[2] for o in theirs]:
        differs.append("the policies' spec hashes")
    if not all(isinstance(q.get("per_seed"), list) for q in old["policies"] if q.get("status") == "done"):
        differs.append("its seeds")
    return differs


def _plain(value: Any) -> Any:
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
    counts = {p.environment: len(p.spec.seeds) for p in planned}
    default = Counter(scales.values()).most_common(1)[0][0]
    words = ["python -m engine study", source or "STUDY.yaml"]
    if default != 1.0:
        words.append(f"--scale {default:g}")
    words += [f"--scale {n}={f:g}" for n, f in scales.items() if f != default]
    words += [f"--seeds {n}={c}" for n, c in counts.items() if c != len(study.seeds)]
    return " ".join(words)


def _env_status(statuses: list[str]) -> str:
    if all(s == "done" for s in statuses):
        return "done"
    if any(s == "done" for s in statuses):
        return "partial"
    return "running" if any(s in ("running", "cancelling") for s in statuses) else "not run"


def _path_agreement(plans: Mapping[int, dict]) -> dict[str, Any]:
    """The most common path over seeds and the share of seeds that took it."""
    paths = Counter(_path_text(pl["path"]) for pl in plans.values() if pl.get("path"))
    if not paths:
        return {"most_common": None, "share": 0.0, "distinct": 0}
    text, n = paths.most_common(1)[0]
    return {"most_common": text, "share": n / sum(paths.values()), "distinct": len(paths)}


def _path_text(path: list[Mapping[str, float]]) -> str:
    return " → ".join("(" + ", ".join(f"{v:g}" for v in c.values()) + ")" for c in path)


ALPHA = 0.05
"""A policy wins a comparison where its Holm-adjusted p is below this and its mean gain is above 0."""


def policy_figures(env: Mapping[str, Any], seed: int = 0) -> list[dict[str, Any]]:
    """Every finished policy of one environment, its comparisons recomputed from its seeds' rewards.

    The per-seed rows are the record: intervals and p-values come from ``engine.method.stats`` as it is
    now, whatever version wrote the report. Each policy is compared with every run its seeds all
    have: vanilla at t and at t + design cost always, domain randomization where the study trained
    it (``comparison.AGAINST``; a key is missing where its runs are). A policy whose curriculum
    runs are the same, seed for seed, as an earlier policy's (``threshold`` with R = T where no run
    reaches T is ``fixed``) is marked ``duplicate_of`` and left out of the family. Within the rest,
    each comparison's p is Holm-adjusted over the environment's policies (``p_adjusted``), and
    ``wins`` says where the adjusted p is below ``ALPHA`` with a positive gain. The row's
    ``reward_floor`` (the family's; a report written before rows held it has none) tells ``compare``
    where the baseline's seeds sit at a floor.
    """
    from engine.method.stats import compare, holm

    done = [p for p in env["policies"] if p["status"] == "done"]
    out: list[dict[str, Any]] = []
    for p in done:
        rows = p["per_seed"]
        runs = [(r["curriculum"], r["timesteps"]) for r in rows]
        twin = next((q["policy"] for q in out if q["runs"] == runs and not q["duplicate_of"]), None)
        cur, target, floor = [r["curriculum"] for r in rows], env["target_reward"], env.get("reward_floor")
        figures = {
            against: compare(target, cur, [r[run_kind(against)] for r in rows], seed, floor)
            for against in AGAINST
            if rows and all(run_kind(against) in r for r in rows)
        }
        out.append({"policy": p["policy"], "runs": runs, "duplicate_of": twin, **figures, "p_adjusted": {}, "wins": {}})
    family = [q for q in out if not q["duplicate_of"]]
    for against in AGAINST:
        members = [q for q in family if against in q]
        for q, adjusted in zip(members, holm([q[against]["p_value"] for q in members]), strict=True):
            q["p_adjusted"][against] = adjusted
            q["wins"][against] = adjusted < ALPHA and q[against]["gain"]["value"] > 0
    return out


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
