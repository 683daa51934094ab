"""The study report: what the store holds for a study, as plain data (``report``) and as Markdown.

``report`` reads every planned experiment into one JSON-ready mapping; ``to_markdown`` writes it
as ``docs/study.md``, and ``read_report`` reads the JSON written beside it, so the Study page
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
from engine.method.comparison import AGAINST, comparisons
from engine.method.stats import FIGURE_NAMES, MIN_SEEDS
from engine.running.study import REPORT_FORMAT, PlannedExperiment, StudySpec

__all__ = ["ALPHA", "carry", "policy_figures", "read_report", "report", "run_kind", "to_markdown"]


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
        carried = {**old, "note": row["note"], "thesis": row["thesis"]}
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


def _est(e: Mapping | None, *, percent: bool = False, signed: bool = False, digits: int = 1) -> str:
    if e is None or e.get("value") is None:
        return "undefined"
    f = (
        (lambda x: f"{100 * x:+.{digits}f} %")
        if percent
        else (lambda x: f"{x:+.{digits}f}" if signed else f"{x:.{digits}f}")
    )
    if e.get("low") is None:
        short = e.get("short", "")
        return f(e["value"]) + (" ‡" if short == "no finite CI" else " †" if short else "")
    return f"{f(e['value'])} [{f(e['low'])}, {f(e['high'])}]"


NO_INTERVAL_KEY = (
    "† no interval: not one whose coverage the benchmark supports at this many seeds ({need}). ‡ no finite"
    " interval: for I, vanilla's shortfall from T is within noise of 0, so I is unstable there (read the gain); for"
    " P(C > V), every curriculum run beats every vanilla run, or none does."
).format(
    need="; ".join(
        f"{FIGURE_NAMES[k]}: {'never, at up to 20 seeds' if n is None else f'from {n} seeds'}"
        for k, n in MIN_SEEDS.items()
    )
)
"""The key to the marks ``_est`` puts where a figure has no interval."""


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
    ``wins`` says where the adjusted p is below ``ALPHA`` with a positive gain.
    """
    from engine.method.stats import compare, holm

    done = [p for p in env["policies"] if p["status"] == "done"]
    out: list[dict[str, Any]] = []
    for p in done:
        rows = p["per_seed"]
        runs = [(r["curriculum"], r["timesteps"]) for r in rows]
        twin = next((q["policy"] for q in out if q["runs"] == runs and not q["duplicate_of"]), None)
        cur, target = [r["curriculum"] for r in rows], env["target_reward"]
        figures = {
            against: compare(target, cur, [r[run_kind(against)] for r in rows], seed)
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


def _charged_and_read(env: Mapping[str, Any]) -> tuple[float, float] | None:
    """Mean design cost charged per seed, and what the plan read, for a run made before the design cost's split.

    Under the experiment's ordering the plan read every seed's grid, but each seed was charged its own.
    """
    done = [p for p in env["policies"] if p["status"] == "done"]
    cost = env.get("cost") or {}
    if env.get("ordering_rule", "experiment") != "experiment":  # per-seed read its own grid; pooled charged all
        return None
    if not done or "grid_steps" not in cost or done[0]["per_seed"][0].get("design_cost_parts"):
        return None
    charged = sum(r["design_cost"] for r in done[0]["per_seed"]) / len(done[0]["per_seed"])
    own_grid = cost["grid_steps"] / len(env["seeds"])
    return charged, charged - own_grid + cost["grid_steps"]


def to_markdown(rep: Mapping[str, Any]) -> str:
    """The study report as Markdown: Table 6.7 side by side, one row per policy, orderings, paths, cost."""
    lines = [f"# Study: {rep['study']}", ""]
    if rep.get("note"):
        lines += [rep["note"].strip(), ""]
    m = rep["machine"]
    carried = [e for e in rep["environments"] if e.get("carried")]
    lines += [
        f"Written {rep['written']} from the store by `{rep['command']}`,"
        f" on {m['cpus']} CPUs ({m['processor']}, {m['platform']}, Python {m['python']}).",
        "",
        *(
            [
                "Carried from an earlier report, whose store is not on this machine, with the same plan: "
                + "; ".join(
                    f"{e['name']} ({e['carried']['from']}, written {e['carried']['written']};"
                    f" matched on {e['carried'].get('matched', 'spec hashes')})"
                    for e in carried
                )
                + ". Their tables are recomputed from the seeds that report holds, with today's rules.",
                "",
            ]
            if carried
            else []
        ),
        "Brackets are 95 % intervals over seeds, printed only where the coverage benchmark (`docs/benchmarks.md`,"
        ' "Interval coverage") shows that they cover at least 93 % at that many seeds: Student-t for the paired'
        " gain, Fieller for I, logit-DeLong for P(C > V), and none for a mean reward alone; elsewhere the value"
        " stands alone, marked. p is the paired sign-flip test of the mean gain (exact up to 16 seeds), and"
        " p (Holm) adjusts it over the environment's policies, since"
        " several were tried. I is computed from the mean rewards with shortfall δ(R) = max(0, T − R); it is"
        " undefined when vanilla reaches T. P(C > V) is the chance that a random curriculum run beats a random"
        ' vanilla run; "seeds won" counts the seeds whose curriculum run beat their own vanilla run.',
        "",
    ]
    envs = rep["environments"]
    figures = {env["name"]: policy_figures(env) for env in envs}
    held = [a for a in AGAINST if any(a in q for qs in figures.values() for q in qs)]
    randomized = "vs_domain_randomization" in held
    if randomized:
        lines += [
            "D is domain randomization, the baseline beside vanilla: the same t and hyperparameters, each episode on"
            " a combination of the grid drawn uniformly, seeded from the run's seed. Each comparison (vanilla at t,"
            " vanilla at t + design cost, D) is Holm-adjusted over the environment's policies on its own.",
            "",
        ]
    if any(_charged_and_read(env) for env in envs):
        lines += [
            "**This run predates honest accounting.** Its design cost charged each seed only its own grid trainings,"
            " though the experiment's ordering read every seed's; each environment below gives both figures, and the"
            " t + design cost comparison was trained at the smaller one. Its runs were scored on the design's own"
            " evaluation episodes, not on held-out ones. The intervals, p-values and the bar are recomputed from its"
            " seeds with today's rules.",
            "",
        ]
    lines += ["## Table 6.7 side by side", ""]
    lines += [
        "| environment | scale | T | t (ours) | seeds | thesis V | thesis C | thesis I "
        "| best policy | our V | our C | our I (same t) | C − V (same t) | p (Holm) "
        "| C − V (t + design cost) | p (Holm) |" + (" our D | C − D (same t) | p (Holm) |" if randomized else ""),
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|"
        + ("---:|---:|---:|" if randomized else ""),
    ]
    for env in envs:
        th = env.get("thesis") or {}
        family = [q for q in figures[env["name"]] if not q["duplicate_of"]]
        thesis_cells = (
            [f"{th['vanilla']}", f"{th['curriculum']}", f"{100 * th['improvement']:+.2f} %"] if th else ["—"] * 3
        )
        if family:
            best = max(family, key=lambda q: q["vs_vanilla"]["gain"]["value"])
            a, b = best["vs_vanilla"], best["vs_vanilla_design_cost"]
            ours = [
                best["policy"],
                _est(a["vanilla"]),
                _est(a["curriculum"]),
                _improvement(a),
                _est(a["gain"], signed=True),
                f"{best['p_adjusted']['vs_vanilla']:.3f}",
                _est(b["gain"], signed=True),
                f"{best['p_adjusted']['vs_vanilla_design_cost']:.3f}",
            ]
            if randomized:
                d = best.get("vs_domain_randomization")
                ours += (
                    [_est(d["vanilla"]), _est(d["gain"], signed=True), f"{best['p_adjusted'][_DR]:.3f}"]
                    if d
                    else ["not trained", "", ""]
                )
        else:
            ours = [f"*{env['status']}*", *[""] * (10 if randomized else 7)]
        lines.append(
            f"| {env['name']} | {env['scale']:g} | {env['target_reward']:g} | {env['t']:,} | {len(env['seeds'])} | "
            + " | ".join(thesis_cells + ours)
            + " |"
        )
    lines += [
        "",
        NO_INTERVAL_KEY,
        "",
        '"Best policy" is the one with the largest mean reward gain at equal t. Choosing the best of several policies'
        " after the fact flatters it: its p (Holm) is adjusted for the policies tried, and every policy is below.",
        "",
    ]
    for against in held:
        lines += _policy_table(envs, figures, against)
    wins: dict[str, set[str]] = {a: set() for a in AGAINST}
    wins_dc, reached, duplicates = set(), set(), []
    for env in envs:
        for q in figures[env["name"]]:
            if q["duplicate_of"]:
                duplicates.append(f"{env['name']} {q['policy']} = {q['duplicate_of']}")
                continue
            if q["vs_vanilla"]["vanilla_reached_target"]:
                reached.add(env["name"])
            for a in held:
                if q["wins"].get(a):
                    wins[a].add(env["name"])
            if q["wins"]["vs_vanilla"] and q["wins"]["vs_vanilla_design_cost"]:
                wins_dc.add(env["name"])
    wins_t = wins["vs_vanilla"]
    ran = [e for e in envs if e["status"] != "not run"]
    # The goals are the thesis rerun's (4 of its 6 environments, and 2); a study of other environments has none.
    thesis = all(e.get("thesis") for e in envs)
    goal_t = f"; the goal is 4 of 6 ({'met' if len(wins_t) >= 4 else 'not met'})" if thesis else ""
    goal_dc = f"; the goal is 2 ({'met' if len(wins_dc) >= 2 else 'not met'})" if thesis else ""
    lines += [
        "",
        "## The bar",
        "",
        f"- Some policy beats vanilla at equal t (Holm-adjusted p < {ALPHA:g} over its environment's policies, gain"
        f" above 0): **{len(wins_t)} of {len(envs)}** environments ({', '.join(sorted(wins_t)) or 'none'}){goal_t}.",
        f"- The same policy also beats vanilla at t + design cost: **{len(wins_dc)} of {len(envs)}**"
        f" ({', '.join(sorted(wins_dc)) or 'none'}){goal_dc}.",
        *(
            [
                f"- Some policy beats domain randomization at equal t (Holm-adjusted, gain above 0):"
                f" **{len(wins[_DR])} of {len(envs)}** ({', '.join(sorted(wins[_DR])) or 'none'})."
            ]
            if randomized
            else []
        ),
        *(
            [
                "- Not counted as policies of their own, since their runs are another's seed for seed: "
                + "; ".join(duplicates)
                + "."
            ]
            if duplicates
            else []
        ),
        *(
            f"- Caution on {name}: vanilla at t already reaches T there, so the target is not hard at this budget,"
            " and a win against vanilla at t + design cost means the longer vanilla run did worse, not that the"
            " curriculum helped (see its seeds below)."
            for name in sorted(reached & wins_dc)
        ),
        f"- Environments with results: {len(ran)} of {len(envs)}.",
        "",
        *_findings(envs, figures),
        "## Per environment",
        "",
    ]
    for env in envs:
        lines += [f"### {env['name']} (`{env['environment']}`)", ""]
        if env.get("note"):
            lines += [env["note"].strip(), ""]
        if env.get("carried"):
            lines += [
                f"*Carried from {env['carried']['from']} (written {env['carried']['written']}): the store this"
                " report was written from does not hold these runs.*",
                "",
            ]
        lines.append(
            f"Scale {env['scale']:g}: t = {env['t']:,} (the thesis's {env['thesis_t']:,} × {env['scale']:g}), "
            f"k = {env['k']:,}, grid trainings of {env['grid_timesteps']:,} steps, {len(env['seeds'])} seeds "
            f"({_seed_range(env['seeds'])}). Values as written (expected easy → hard): "
            + "; ".join(f"`{n}` " + " → ".join(f"{v:g}" for v in vs) for n, vs in env["parameters"].items())
            + "."
        )
        lines.append("")
        if env["status"] in ("not run", "running"):
            lines += ["Running now: no results yet." if env["status"] == "running" else "Not run yet.", ""]
            continue
        if "ordering" in env:
            found = "; ".join(f"`{n}` " + " → ".join(f"{v:g}" for v in vs) for n, vs in env["ordering"].items())
            match = env["ordering_matches_intuition"]
            differs = [n for n, ok in match.items() if not ok]
            lines += [
                f"- Ordering found ({_ORDERING_WORDS[env.get('ordering_rule', 'experiment')]}): {found}. "
                + (
                    "It matches the expected order."
                    if not differs
                    else f"It differs from the expected order for {', '.join(f'`{n}`' for n in differs)}."
                ),
                f"- Start {_combo(env['start']) if env.get('start') else 'each seed its own easiest'},"
                f" target {_combo(env['target'])}."
                + (
                    ""
                    if env["own_orderings_agree"] or env.get("ordering_rule") == "per-seed"
                    else " The seeds' own orderings do not all agree with it."
                ),
                f"- Path taken by most seeds: {env['paths']['most_common']}"
                f" ({100 * env['paths']['share']:.0f} % of seeds;"
                f" {env['paths']['distinct']} distinct paths).",
            ]
            c = env["cost"]
            baseline_runs = "vanilla and domain-randomization runs" if randomized else "vanilla runs"
            accounting = _charged_and_read(env)
            if accounting:
                charged, read = accounting
                lines.append(
                    f"- Design cost per seed (mean): charged {charged:,.0f} env steps (its own grid and evaluations);"
                    f" read by its plan {read:,.0f} (every seed's grid and its own evaluations), {read / charged:.1f}×"
                    " as much. The t + design cost runs had the charged figure."
                )
            if env.get("run_trainers"):
                lines.append(
                    "- Curriculum and baseline runs trained by "
                    + " and ".join(f"the {t} trainer" for t in env["run_trainers"])
                    + (
                        ' (its runs against SB3\'s: `docs/benchmarks.md`, "Batched runs against SB3 runs").'
                        if "batched" in env["run_trainers"]
                        else "."
                    )
                )
            lines += [
                f"- Cost in env steps: grid {c.get('grid_steps', 0):,.0f},"
                f" evaluations {c.get('evaluation_steps', 0):,.0f},"
                f" curriculum runs {c.get('curriculum_steps', 0):,.0f},"
                f" {baseline_runs} {c.get('vanilla_steps', 0):,.0f}."
                f" Worker-seconds (one core each): grid {c.get('grid_seconds', 0):,.0f}, curriculum"
                f" {c.get('curriculum_seconds', 0):,.0f},"
                f" {baseline_runs.removesuffix(' runs')} {c.get('vanilla_seconds', 0):,.0f}.",
                "",
            ]
            done = [p for p in env["policies"] if p["status"] == "done"]
            if done:
                rows = done[0]["per_seed"]
                worse = sum(r["vanilla_design_cost"] < r["vanilla"] for r in rows)
                lines[-1:-1] = [
                    f"- Vanilla given t + design cost scored below vanilla at t on {worse} of {len(rows)} seeds"
                    + (": more training made it worse there." if worse * 2 > len(rows) else ".")
                ]
                seeds = [r["seed"] for r in rows]
                baselines = [("vanilla V (t)", "vanilla"), ("vanilla (t + design cost)", "vanilla_design_cost")]
                if all("domain_randomization" in r for r in rows):
                    baselines.append(("domain randomization D (t)", "domain_randomization"))
                lines += [
                    "| seed | "
                    + " | ".join(label for label, _ in baselines)
                    + " | "
                    + " | ".join(f"C: {p['policy']}" for p in done)
                    + " |",
                    "|---:|" + "---:|" * (len(baselines) + len(done)),
                ]
                for i, s in enumerate(seeds):
                    r0 = done[0]["per_seed"][i]
                    lines.append(
                        f"| {s} | "
                        + " | ".join(f"{r0[kind]:.1f}" for _, kind in baselines)
                        + " | "
                        + " | ".join(f"{p['per_seed'][i]['curriculum']:.1f}" for p in done)
                        + " |"
                    )
                lines.append("")
    return "\n".join(lines).rstrip() + "\n"


_DR = "vs_domain_randomization"

_SYMBOL = {"vs_vanilla": "V", "vs_vanilla_design_cost": "V", _DR: "D"}
"""How the tables name the run a curriculum is compared with."""


def _policy_table(envs: list[Mapping[str, Any]], figures: Mapping[str, list[dict]], against: str) -> list[str]:
    """One comparison's table: every policy of every environment, with its interval, P(C > ·), seeds won and p."""
    b = _SYMBOL[against]
    lines = [
        f"## Every policy {AGAINST[against]}",
        "",
        f"| environment | policy | C − {b} | I | P(C > {b}) | seeds won | p | p (Holm) |",
        "|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for env in envs:
        by_policy = {q["policy"]: q for q in figures[env["name"]]}
        for p in env["policies"]:
            q = by_policy.get(p["policy"])
            if q is None:
                lines.append(f"| {env['name']} | {p['policy']} | *{p['status']}* |" + " |" * 5)
            elif q["duplicate_of"]:
                lines.append(
                    f"| {env['name']} | {p['policy']} | *the same runs as {q['duplicate_of']}, seed for seed:"
                    " not counted as a policy* |" + " |" * 5
                )
            elif against not in q:
                lines.append(f"| {env['name']} | {p['policy']} | *not trained in this run* |" + " |" * 5)
            else:
                c = q[against]
                lines.append(
                    f"| {env['name']} | {p['policy']} | "
                    + " | ".join(
                        [
                            _est(c["gain"], signed=True),
                            _improvement(c),
                            _est(c["probability_of_improvement"], digits=2),
                            f"{c['seeds_won']} of {c['seeds']}",
                            f"{c['p_value']:.3f}",
                            f"{q['p_adjusted'][against]:.3f}",
                        ]
                    )
                    + " |"
                )
    return [*lines, "", NO_INTERVAL_KEY, ""]


_ORDERING_WORDS = {
    "experiment": "experiment ordering, every seed's training rewards",
    "per-seed": "per-seed ordering: the first seed's own; each seed orders on its own",
    "pooled": "pooled, the seed-averaged training rewards",
}


def _findings(envs: Sequence[Mapping[str, Any]], figures: Mapping[str, list[dict[str, Any]]]) -> list[str]:
    """ "What it says": per environment with results, its best policy's figures in words, against the thesis's and T.

    Written from the same figures as the tables, so the words cannot drift from them; empty before any result.
    """
    lines, reached = [], 0
    for env in envs:
        family = [q for q in figures[env["name"]] if not q["duplicate_of"]]
        if not family:
            continue
        best = max(family, key=lambda q: q["vs_vanilla"]["gain"]["value"])
        a, target = best["vs_vanilla"], env["target_reward"]
        beat = sum(bool(q["wins"].get("vs_vanilla")) for q in family)
        cur, van = a["curriculum"]["value"], a["vanilla"]["value"]
        reached += cur >= target
        th = env.get("thesis") or {}
        thesis = f"; the thesis's {100 * th['improvement']:+.2f} %" if th else ""
        reach = (
            f"its mean reward {cur:.1f} reaches T = {target:g}"
            if cur >= target
            else f"its mean reward {cur:.1f} stays {target - cur:.1f} short of T = {target:g} (vanilla's {van:.1f}:"
            f" {max(target - van, 0.0):.1f} short)"
        )
        line = (
            f"- **{env['name']}** (scale {env['scale']:g}): {beat} of {len(family)} policies beat vanilla at equal t"
            f" (Holm). The best, {best['policy']}, gains {_est(a['gain'], signed=True)} (I {_improvement(a)}{thesis});"
            f" {reach}. At t + design cost it gains {_est(best['vs_vanilla_design_cost']['gain'], signed=True)}"
            f" (p (Holm) {best['p_adjusted']['vs_vanilla_design_cost']:.3f})"
        )
        d = best.get(_DR)
        if d:
            gain, adjusted = _est(d["gain"], signed=True), best["p_adjusted"][_DR]
            line += f"; against domain randomization {gain} (p (Holm) {adjusted:.3f})"
        lines.append(line + ".")
    if not lines:
        return []
    lead = (
        f"The best policy's mean reward reaches T in {reached} of the {len(lines)} environments with results."
        " A gain over vanilla that leaves both short of T is a smaller failure, not a solved task."
    )
    return ["## What it says", "", lead, "", *lines, ""]


def _improvement(c: Mapping) -> str:
    return "undefined: vanilla reached T" if c["vanilla_reached_target"] else _est(c["improvement"], percent=True)


def _combo(c: Mapping[str, float]) -> str:
    return "(" + ", ".join(f"{k}={v:g}" for k, v in c.items()) + ")"


def _seed_range(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ", ".join(map(str, seeds))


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
