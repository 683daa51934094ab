"""Carrying an earlier study report's rows into a new one: whole environments, or parts of one by seed.

A long study runs in parts, and a part's store may be gone (a machine that ended) while its report stays
committed. ``carry`` fills the environments a new report has not run from such a report, where both planned them
the same way; and where both ran one environment on disjoint seeds with the same plan otherwise, it reports their
seeds together (``_merged``), as one run on every seed would have: a per-seed ordering makes each seed's design,
runs and figures its own.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from engine.method.comparison import comparisons, summarize
from engine.reports.study import BASELINE_KINDS, commit_words, path_share, plain, run_id, seeds_text
from engine.reports.study_protocol import date_results, words
from engine.spec.model import whole_rollouts

__all__ = ["Replan", "carry", "rebuilt_baseline_runs"]


@dataclass(frozen=True)
class Replan:
    """What the study plans, for checking a part of it run on other seeds (``carry``)."""

    seeds: tuple[int, ...]
    """The study's seeds, in its order."""
    hashes: Callable[[str, Sequence[int]], dict[str, str]]
    """``hashes(environment, seeds)``: each policy's spec hash, were that environment planned on those seeds."""


def rebuilt_baseline_runs(rows: list[Mapping[str, Any]], rollout: int) -> list[dict[str, Any]]:
    """A policy's baseline runs rebuilt from its seeds' rows, for a report that did not list them (no seconds, no key).

    Each trains as the vanilla stage asks: t (the curriculum run's steps) for vanilla and domain randomization, and
    t + design cost − warm start for vanilla at t + design cost, each rounded up to whole rollouts of ``rollout``.
    """
    out = []
    for r in rows:
        t, warm = r["timesteps"], (r.get("design_cost_parts") or {}).get("warm_start", 0)
        budget = {"vanilla": t, "vanilla_design_cost": t + r["design_cost"] - warm, "domain_randomization": t}
        out += [
            {"seed": r["seed"], "kind": k, "timesteps": whole_rollouts(budget[k], rollout), "reward": r[k]}
            for k in BASELINE_KINDS
            if k in r
        ]
    return out


def _rebuilt_cost(row: Mapping[str, Any], rollout: int) -> dict[str, Any]:
    """The cost of a row whose report counted its first policy's baseline runs only, with every policy's own added.

    The first policy's runs, rebuilt from its seeds, must give the steps that report counted; only then are the
    others' added (``untimed_baseline_runs``: their seconds are not recorded). Else the cost is kept, marked.
    """
    cost = dict(row["cost"])
    done = [q for q in row["policies"] if q.get("status") == "done"]
    rebuilt = [rebuilt_baseline_runs(q["per_seed"], rollout) for q in done]
    first = {run_id(b): b for b in rebuilt[0]} if rebuilt else {}
    every = {run_id(b): b for runs in rebuilt for b in runs}
    if not first or sum(b["timesteps"] for b in first.values()) != cost.get("vanilla_steps"):
        return {**cost, "baselines_counted": "first policy"}
    added = [b for k, b in every.items() if k not in first]
    return {
        **cost,
        "vanilla_steps": cost["vanilla_steps"] + sum(b["timesteps"] for b in added),
        "baseline_runs": len(every),
        "untimed_baseline_runs": len(added),
        "untimed_baseline_steps": sum(b["timesteps"] for b in added),
        "rollout": rollout,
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


def carry(rep: dict, earlier: Mapping[str, Any], label: str, replan: Replan | None = None) -> list[str]:
    """Fill the environments ``rep`` has not run with ``earlier``'s rows, where both planned them the same way.

    A long study runs in parts, and a part's store may be gone (a machine that ended) while its report
    stays committed. Its rows hold every seed's figures, so the report's tables are rebuilt from them as
    from a store's. A row is carried only if its plan is the same: every field of ``_PLAN_FIELDS``, the
    policies and their settings, the study's protocol and evaluation, and, where the row holds them, every
    policy's spec hash (the spec as written), the trainer, the resolved hyperparameters and the evaluation
    settings. What a row written by an older version does not hold is named (``carried["unchecked"]``),
    and the rest is matched alone. Each carried row names the report it came from, the commit that report
    was written at (None: it records none) and, where it counted its first policy's baseline runs only, has
    every policy's own added (``_rebuilt_cost``). Its words (the environment's note, the thesis's figures)
    and which policies are exploratory are today's study's. Returns one line per environment that
    ``earlier`` has results for: carried, or not and why.

    Where this store ran an environment on some seeds and ``earlier`` on others, the two parts are reported
    together (``_merged``), given ``replan`` to check the earlier part's spec hashes on its own seeds.
    """
    said: list[str] = []
    study_wide = [
        k for k in ("protocol", "evaluation", "policies") if plain(_planned(rep, k)) != plain(_planned(earlier, k))
    ]
    old_rows = {
        e["name"]: e
        for e in earlier.get("environments", [])
        if isinstance(e, Mapping) and isinstance(e.get("name"), str)
    }
    for i, row in enumerate(rep["environments"]):
        old = old_rows.get(row["name"])
        if old is None or old.get("status") in (None, "not run", "running", "excluded") or row["status"] == "excluded":
            continue  # nothing to carry: its runs are not there, or the study leaves it out
        if row["status"] != "not run":
            if row.get("carried"):  # an earlier --carry gave it already
                said.append(f"{row['name']}: not carried from {label}: carried from {row['carried']['from']} already")
                continue
            if replan is None:  # no plan to check a part by
                said.append(f"{row['name']}: not carried from {label}: this store holds its runs")
                continue
            shape = _shape_issue(old)
            if shape is not None:
                said.append(f"{row['name']}: not carried from {label}: {shape}")
                continue
            theirs = old["seeds"]
            if set(theirs) & set(row["seeds"]):  # the same seeds: not merged
                if row.get("seed_parts"):
                    where = words([f"{seeds_text(p['seeds'])} from {p['from']}" for p in row["seed_parts"]])
                    said.append(
                        f"{row['name']}: {seeds_text(theirs)} not reported with this store's from {label}: they"
                        f" overlap the seeds reported already ({where})"
                    )
                else:
                    said.append(f"{row['name']}: not carried from {label}: this store holds its runs")
                continue
            try:
                merged, why = _merged(rep, row, earlier, old, label, replan, study_wide)
            except (AttributeError, LookupError, TypeError, ValueError):
                merged, why = None, "its row is not one a study report writes"
            if merged is None:
                said.append(f"{row['name']}: {seeds_text(theirs)} not reported with this store's from {label}: {why}")
                continue
            rep["environments"][i] = merged
            said.append(
                f"{row['name']}: {seeds_text(theirs)} from {label} ({why}) reported with this store's"
                f" {seeds_text(row['seeds'])}"
            )
            continue
        shape = _shape_issue(old) if old.get("seed_parts") is not None else None  # a row run in parts
        if shape:
            said.append(f"{row['name']}: not carried from {label}: {shape}")
            continue
        try:
            differs, matched, unchecked = _plan_differs(row, old)
        except (AttributeError, KeyError, TypeError, ValueError):
            differs, matched, unchecked = ["its row is not one a study report writes"], [], []
        differs = study_wide + differs
        if differs:
            said.append(f"{row['name']}: not carried from {label}: its plan differs ({', '.join(differs)})")
            continue
        # its words, the family's reward floor and which policies are exploratory are today's
        carried = {**old, "note": row["note"], "thesis": row["thesis"], "reward_floor": row.get("reward_floor")}
        flags = {q["policy"]: q.get("exploratory", False) for q in row["policies"]}
        # another store's ids link nowhere
        carried["policies"] = [{**q, "experiment_id": None, "exploratory": flags[q["policy"]]} for q in old["policies"]]
        if old.get("seed_parts") is not None:  # run in parts: the part its report's store ran named by that report
            carried["seed_parts"] = _named_parts(old, label)
        cost = old.get("cost") or {}
        if cost and "baseline_runs" not in cost and "baselines_counted" not in cost:  # its first policy's only
            carried["cost"] = _rebuilt_cost(old, row["training"]["rollout"])
        origin = old.get("carried") or {
            **_source(earlier, label),
            "experiment_ids": [q.get("experiment_id") for q in old["policies"]],
        }
        carried["carried"] = {"commit": None, **origin, "matched": words(matched), "unchecked": unchecked}
        rep["environments"][i] = carried
        how = f"; not recorded there, so not matched: {words(unchecked)}" if unchecked else ""
        said.append(
            f"{row['name']}: carried from {label} (written {carried['carried']['written']},"
            f" {commit_words(carried['carried'])}{how})"
        )
    date_results(rep)  # the rows it compares with the protocol's commit are these
    return said


def _planned(rep: Mapping[str, Any], key: str) -> Any:
    """A report's study-wide ``key``; its policies without ``exploratory``, which changes no run."""
    value = rep.get(key)
    if key == "policies" and isinstance(value, Mapping):
        return {n: {k: v for k, v in q.items() if k != "exploratory"} for n, q in value.items()}
    return value


def _plan_differs(row: Mapping[str, Any], old: Mapping[str, Any]) -> tuple[list[str], list[str], list[str]]:
    """What of ``old``'s plan is not ``row``'s; what was matched; and what ``old`` holds nothing to match on.

    Each is a list of words: the plan fields, spec hashes, trainer, hyperparameters and evaluation settings.
    """
    differs = [k for k in _PLAN_FIELDS if plain(row.get(k)) != plain(old.get(k))]
    matched, unchecked = ["plan fields"], []
    ours = [(q["policy"], plain(q["settings"]), q["spec_hash"]) for q in row["policies"]]
    theirs = [(q["policy"], plain(q.get("settings")), q.get("spec_hash")) for q in old["policies"]]
    if [o[:2] for o in ours] != [o[:2] for o in theirs]:
        differs.append("policies")
    elif not all(o[2] for o in theirs):  # a row written before rows held spec hashes
        unchecked.append("spec hashes")
    elif [o[2] for o in ours] != [o[2] for o in theirs]:
        differs.append("the policies' spec hashes")
    else:
        matched.append("spec hashes")
    training, theirs_training = row["training"], old.get("training")
    if theirs_training is not None:
        trainers = ("trainer", "run_trainer")
        if any(training[k] != theirs_training.get(k) for k in trainers):
            differs.append("trainer")
        keys = ("algorithm", "n_envs", "rollout", "hyperparameters")
        if any(plain(training[k]) != plain(theirs_training.get(k)) for k in keys):
            differs.append("hyperparameters")
        matched += ["trainer", "resolved hyperparameters"]
    else:  # an older row names the trainers of its runs, if anything
        if old.get("run_trainers") is None:
            unchecked.append("trainer")
        elif old["run_trainers"] != [training["run_trainer"]]:
            differs.append("trainer")
        else:
            matched.append("the runs' trainer")
            unchecked.append("the grid's trainer")
        unchecked.append("resolved hyperparameters")
    if "evaluation" not in old:
        unchecked.append("evaluation settings")
    elif plain(old["evaluation"]) != plain(row["evaluation"]):
        differs.append("evaluation settings")
    else:
        matched.append("evaluation settings")
    if not all(isinstance(q.get("per_seed"), list) for q in old["policies"] if q.get("status") == "done"):
        differs.append("its seeds")
    return differs, matched, unchecked


def _merged(
    rep: Mapping[str, Any],
    row: Mapping[str, Any],
    earlier: Mapping[str, Any],
    old: Mapping[str, Any],
    label: str,
    replan: Replan,
    study_wide: list[str],
) -> tuple[dict[str, Any] | None, str]:
    """``row`` (this store's part of an environment) and ``old`` (``earlier``'s part, on other seeds) as one row
    on both parts' seeds, and what was matched; or None and why not.

    They are merged only where each seed's figures are its own, and the parts differ in nothing but their seeds:
    a per-seed ordering (each seed ordered and planned from its own grid and charged its own design cost; any
    other rule reads every seed's grid), both parts done, every seed one of the study's, and ``old``'s plan what
    this study plans on its seeds (``_plan_differs`` with ``replan``'s spec hashes for them). Each policy's
    comparisons are then recomputed from both parts' seeds, as ``comparison.summarize`` computes them for one
    run on all of them; the cost lines add up (the parts' runs are disjoint: every training's key names its
    seed); the paths are counted over every seed. ``seed_parts`` names each part's seeds and source.
    """
    if study_wide:
        return None, f"the study's {words(study_wide)} differ"
    if row.get("ordering_rule") != "per-seed":
        return None, (
            f"its ordering rule is {row.get('ordering_rule')!r}, under which each seed's plan reads every seed's grid;"
            " only 'per-seed' parts can be reported together"
        )
    if row["status"] != "done" or old.get("status") != "done":
        return None, f"both parts must be done (this store's: {row['status']}; {label}'s: {old.get('status')})"
    study_seeds = list(replan.seeds)
    union = [s for s in study_seeds if s in set(row["seeds"]) | set(old["seeds"])]
    if len(union) != len(row["seeds"]) + len(old["seeds"]):
        return None, f"seeds {sorted(set(old['seeds']) - set(study_seeds))} are not this study's"
    if not isinstance(old.get("seed_paths"), Mapping):
        return None, "its row holds no path for each seed (it was written before parts by seed)"
    theirs = replan.hashes(row["name"], old["seeds"])
    planned = {**row, "seeds": old["seeds"]}
    planned["policies"] = [{**q, "spec_hash": theirs[q["policy"]]} for q in row["policies"]]
    differs, matched, unchecked = _plan_differs(planned, old)
    if old.get("target") != row.get("target"):
        differs.append("target")
    if set(old.get("cost") or {}) != set(row.get("cost") or {}):
        differs.append("its cost lines")
    if differs:
        return None, f"its plan differs ({', '.join(differs)})"
    order = {s: i for i, s in enumerate(study_seeds)}
    first, _ = sorted((row, old), key=lambda part: min(order[s] for s in part["seeds"]))
    merged: dict[str, Any] = {k: v for k, v in row.items() if k != "carried"}
    merged["seeds"] = union
    hashes = replan.hashes(row["name"], union)
    plan = {
        "start": row.get("start") if row.get("start") == old.get("start") else None,
        "target": row.get("target"),
        "ordering": first.get("ordering"),
        "ordering_rule": row["ordering_rule"],
    }
    merged["policies"] = [
        _merged_policy(q, o, row, plan, order, hashes) for q, o in zip(row["policies"], old["policies"], strict=True)
    ]
    paths = {**old["seed_paths"], **row["seed_paths"]}  # by seed, as JSON keys: the parts' seeds are disjoint
    merged.update(
        start=plan["start"],
        ordering=first.get("ordering"),
        ordering_matches_intuition=first.get("ordering_matches_intuition"),
        own_orderings_agree=bool(row.get("own_orderings_agree")) and bool(old.get("own_orderings_agree")),
        seed_paths={str(s): paths[str(s)] for s in union if str(s) in paths},
        held_out=bool(row.get("held_out")) and bool(old.get("held_out")),
        scoring=row.get("scoring") if row.get("scoring") == old.get("scoring") else None,
        run_trainers=sorted(set(row.get("run_trainers") or []) | set(old.get("run_trainers") or [])),
        first_result=min((t for t in (row.get("first_result"), old.get("first_result")) if t), default=None),
    )
    merged["paths"] = path_share(list(merged["seed_paths"].values()))
    merged["cost"] = {k: round(row["cost"][k] + old["cost"][k], 1) for k in row["cost"]}
    merged["cost"]["baseline_runs"] = len({run_id(b) for q in merged["policies"] for b in q["baseline_runs"]})
    origin = old.get("carried") or _source(earlier, label)
    earlier_parts = _named_parts(old, label) or [
        {
            "seeds": list(old["seeds"]),
            **{k: origin.get(k) for k in ("from", "commit", "uncommitted_changes", "written")},
        }
    ]
    # this store's part, or the parts an earlier --carry merged with it
    ours = row.get("seed_parts") or [{"seeds": list(row["seeds"]), **_source(rep, "this store")}]
    parts = [*({**p, "matched": words(matched), "unchecked": unchecked} for p in earlier_parts), *ours]
    merged["seed_parts"] = sorted(parts, key=lambda p: min(order[s] for s in p["seeds"]))
    return merged, f"matched on {words(matched)}" + (f"; not recorded there: {words(unchecked)}" if unchecked else "")


def _source(report: Mapping[str, Any], label: str) -> dict[str, Any]:
    """Where rows came from: ``label`` (a report's path, or "this store"), and the commit and date ``report`` was
    written at."""
    return {
        "from": label,
        "commit": report.get("commit"),
        "uncommitted_changes": report.get("uncommitted_changes"),
        "written": report.get("written", ""),
    }


def _shape_issue(old: Mapping[str, Any]) -> str | None:
    """Why ``old``, a row read from a report, cannot be one part of an environment run in parts by seed; or None.

    Its seeds are distinct whole numbers; each done policy holds a row for exactly those seeds, and baseline runs on
    them only; its paths are of those seeds; and its parts, where it lists any, name non-empty, disjoint lists of
    those seeds, covering them, each with its source and date.
    """
    seeds = old.get("seeds")
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(type(s) is int for s in seeds)
        or len(set(seeds)) != len(seeds)
    ):
        return "its seeds are not a list of distinct whole numbers"
    for q in old.get("policies") or []:
        if not isinstance(q, Mapping) or q.get("status") != "done":
            continue
        rows, runs = q.get("per_seed"), q.get("baseline_runs")
        if not isinstance(rows, list) or sorted(r.get("seed") for r in rows if isinstance(r, Mapping)) != sorted(seeds):
            return f"policy {q.get('policy')!r}'s rows are not one for each of its seeds"
        if not isinstance(runs, list) or not all(isinstance(b, Mapping) and b.get("seed") in seeds for b in runs):
            return f"policy {q.get('policy')!r}'s baseline runs are not all on its seeds"
    paths = old.get("seed_paths")
    if paths is not None and (not isinstance(paths, Mapping) or not set(paths) <= {str(s) for s in seeds}):
        return "its paths are not all of its seeds"
    parts = old.get("seed_parts")
    if parts is not None:
        if not isinstance(parts, list) or not all(
            isinstance(p, Mapping)
            and isinstance(p.get("seeds"), list)
            and p["seeds"]
            and all(s in seeds for s in p["seeds"])
            and isinstance(p.get("from"), str)
            and isinstance(p.get("written"), str)
            for p in parts
        ):
            return "its parts are not each a non-empty list of its seeds with a source and a date"
        if sorted(s for p in parts for s in p["seeds"]) != sorted(seeds):
            return "its parts do not cover its seeds once each"
    return None


def _named_parts(old: Mapping[str, Any], label: str) -> list[dict[str, Any]]:
    """A carried row's ``seed_parts``, the part its report's own store ran named by that report (``label``)."""
    return [
        {**p, "from": label if p.get("from") == "this store" else p.get("from")} for p in old.get("seed_parts") or []
    ]


def _merged_policy(
    q: Mapping[str, Any],
    o: Mapping[str, Any],
    row: Mapping[str, Any],
    plan: Mapping[str, Any],
    order: Mapping[int, int],
    hashes: Mapping[str, str],
) -> dict[str, Any]:
    """One policy's entry on both parts' seeds: its comparisons as ``summarize`` makes them from every seed."""
    per_seed = sorted([*o["per_seed"], *q["per_seed"]], key=lambda r: order[r["seed"]])
    summary = summarize(
        per_seed,
        row["target_reward"],
        seed=row["evaluation"]["seed"],
        plan=plan,
        held_out=bool(q.get("held_out")) and bool(o.get("held_out")),
        floor=row.get("reward_floor"),
    )
    entry = {k: v for k, v in q.items() if not k.startswith("vs_")}
    entry.update({a: summary[a] for a in comparisons(summary)})
    entry.update(
        per_seed=per_seed,
        timesteps=summary["timesteps"]["mean"],
        design_cost=summary["design_cost"]["mean"],
        held_out=summary["held_out"],
        scoring=q.get("scoring") if q.get("scoring") == o.get("scoring") else None,
        baseline_runs=sorted([*o["baseline_runs"], *q["baseline_runs"]], key=lambda b: (order[b["seed"]], b["kind"])),
        spec_hash=hashes[q["policy"]],
        experiment_id=None,  # each part's experiment holds its own seeds only
    )
    return entry
