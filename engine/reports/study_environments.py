"""A study report's per-environment sections (``docs/study.md``, "Per environment"): where each row came from, its
ordering and paths, how its runs were trained and scored, what every policy's runs cost, and every seed.

``study_markdown.to_markdown`` writes the rest of the report and calls ``environment_section`` for each row.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from engine.reports.study import commit_words, seed_range, seeds_text
from engine.spec.keys import combination_label

__all__ = ["charged_and_read", "environment_section", "parts_words"]

_ORDERING_WORDS = {
    "experiment": "experiment ordering, every seed's training rewards",
    "per-seed": "per-seed ordering: the first seed's own; each seed orders on its own",
    "pooled": "pooled, the seed-averaged training rewards",
}

_BASELINES = (
    ("vanilla V (t)", "vanilla"),
    ("vanilla (t + design cost)", "vanilla_design_cost"),
    ("domain randomization D (t)", "domain_randomization"),
)
"""Each baseline's column in the per-seed table, and its field in a seed's row."""


def charged_and_read(env: Mapping[str, Any]) -> tuple[float, float] | None:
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


def environment_section(env: Mapping[str, Any], randomized: bool) -> list[str]:
    """One environment's section: its note, where its rows came from, its plan, runs, cost and every seed."""
    lines = [f"### {env['name']} (`{env['environment']}`)", ""]
    if env.get("note"):
        lines += [env["note"].strip(), ""]
    if env.get("carried"):
        c = env["carried"]
        lines += [
            f"*Carried from {c['from']} (written {c['written']}, {commit_words(c)}): the store this report was"
            " written from does not hold these runs.*",
            "",
        ]
    if env.get("seed_parts"):
        lines += [
            "*Run in parts by seed, each part from its own store, with the same plan but for its seeds:"
            f" {parts_words(env)}. Each policy's figures are computed from every part's seeds together.*",
            "",
        ]
    lines.append(
        f"Scale {env['scale']:g}: t = {env['t']:,} (the thesis's {env['thesis_t']:,} × {env['scale']:g}), "
        f"k = {env['k']:,}, grid trainings of {env['grid_timesteps']:,} steps, {len(env['seeds'])} seeds "
        f"({seed_range(env['seeds'])}). Values as written (expected easy → hard): "
        + "; ".join(f"`{n}` " + " → ".join(f"{v:g}" for v in vs) for n, vs in env["parameters"].items())
        + "."
    )
    lines.append("")
    if env["status"] == "excluded":
        return [*lines, f"Excluded by the study's protocol, not run: {env['excluded']}", ""]
    if env["status"] in ("not run", "running"):
        return [*lines, "Running now: no results yet." if env["status"] == "running" else "Not run yet.", ""]
    if "ordering" not in env:
        return lines
    found = "; ".join(f"`{n}` " + " → ".join(f"{v:g}" for v in vs) for n, vs in env["ordering"].items())
    differs = [n for n, ok in env["ordering_matches_intuition"].items() if not ok]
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
    accounting = charged_and_read(env)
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
                "."
                if "batched" not in env["run_trainers"]
                else ". Batched runs are shown to learn as SB3's do on this family: the TOST pass of"
                " `docs/trainer-equivalence-protocol.md` holds for every run kind and outcome"
                ' (`docs/benchmarks.md`, "Trainer equivalence (TOST)"), and its runs train batched by default'
                " wherever its grid does."
                if env.get("batched_runs_shown")
                else ". Batched runs are not shown to learn as SB3's do on this family: the equivalence test of"
                " `docs/trainer-equivalence-protocol.md` (issue 32) has not switched its runs to them, and SB3"
                " trains them by default; these figures rest on the trainer the spec asked for"
                ' (its runs against SB3\'s so far: `docs/benchmarks.md`, "Batched runs against SB3 runs").'
            )
        )
    lines += [*_settings(env), *_cost(env, randomized)]
    done = [p for p in env["policies"] if p["status"] == "done"]
    if done:
        lines[-1:-1] = _worse_with_more(done)
        lines += _seed_table(done)
    return lines


def _settings(env: Mapping[str, Any]) -> list[str]:
    """How the runs were trained (where the row says) and scored: held out or not, on which episodes."""
    lines = []
    t = env.get("training")
    if t:
        hp = ", ".join(f"`{k}` {v}" for k, v in sorted(t["hyperparameters"].items()))
        lines.append(
            f"- {t['algorithm']}, {t['n_envs']} environments, rollouts of {t['rollout']:,} steps; grid trained by the"
            f" {t['trainer']} trainer, runs by the {t['run_trainer']}; hyperparameters as resolved: {hp}."
        )
    scoring, ev = env.get("scoring"), env.get("evaluation") or {}
    design = f"; the design's evaluations used {ev['episodes']} from reset seed {ev['seed']:,}" if ev else ""
    if env.get("held_out") is None:
        lines.append("- Held-out scoring and the scoring episodes: not recorded (the row predates reports that did).")
    elif not env["held_out"]:
        lines.append("- Scored on the design's own evaluation episodes, not on held-out ones.")
    elif scoring:
        lines.append(
            f"- Every curriculum and baseline run scored on held-out episodes: {scoring['episodes']} per run from reset"
            f" seed {scoring['seed']:,} (`evaluation.final_episodes`, `final_seed`){design}."
        )
    else:
        lines.append("- Scored on held-out episodes, but not all runs on the same ones (or not recorded for all).")
    return lines


def _cost(env: Mapping[str, Any], randomized: bool) -> list[str]:
    """The cost line: every grid training and evaluation once, and every run every policy trained."""
    c = env["cost"]
    baseline_runs = "vanilla and domain-randomization runs" if randomized else "vanilla runs"
    done = [p for p in env["policies"] if p["status"] == "done"]
    curricula = sum(len(p["per_seed"]) for p in done)
    total = sum(c.get(k, 0) for k in ("grid_steps", "evaluation_steps", "curriculum_steps", "vanilla_steps"))
    if "baseline_runs" in c:
        counted = (
            f" ({c['baseline_runs']:,.0f} runs: every policy's own, a run policies share counted once;"
            " a warm-started policy's vanilla at t + design cost is its own, its grid model's steps shorter)"
        )
    else:
        counted = " (its first policy's alone: the row predates reports that counted every policy's)"
    words = [
        f"- Cost in env steps: grid {c.get('grid_steps', 0):,.0f},"
        f" evaluations {c.get('evaluation_steps', 0):,.0f},"
        f" curriculum runs {c.get('curriculum_steps', 0):,.0f} ({curricula} runs, every policy's),"
        f" {baseline_runs} {c.get('vanilla_steps', 0):,.0f}{counted}; {total:,.0f} in all."
    ]
    untimed = c.get("untimed_baseline_runs")
    if untimed:
        words.append(
            f"Of the {baseline_runs}, {untimed:,.0f} ({c['untimed_baseline_steps']:,.0f} env steps) are rebuilt here"
            f" from their seeds' design cost, at whole rollouts of {c['rollout']:,.0f} steps: the report this row is"
            " carried from counted its first policy's alone, and holds no seconds for the others'."
        )
    words.append(
        f"Worker-seconds (one core each): grid {c.get('grid_seconds', 0):,.0f}, curriculum"
        f" {c.get('curriculum_seconds', 0):,.0f}, {baseline_runs.removesuffix(' runs')}"
        f" {c.get('vanilla_seconds', 0):,.0f}" + (f" (without the {untimed:,.0f} rebuilt runs)." if untimed else ".")
    )
    return [" ".join(words), ""]


def _columns(done: list[Mapping[str, Any]]) -> list[tuple[str, list[float]]]:
    """The per-seed table's baseline columns: each distinct run of each kind, named by the policies it is theirs."""
    out = []
    for label, kind in _BASELINES:
        if not all(kind in r for p in done for r in p["per_seed"]):
            continue
        groups: dict[tuple[float, ...], list[str]] = {}
        for p in done:
            groups.setdefault(tuple(r[kind] for r in p["per_seed"]), []).append(p["policy"])
        for values, names in groups.items():
            out.append((label if len(groups) == 1 else f"{label}: {', '.join(names)}", list(values)))
    return out


def _worse_with_more(done: list[Mapping[str, Any]]) -> list[str]:
    """How often vanilla given t + design cost scored below vanilla at t: for each policy's own such run."""
    groups: dict[tuple[float, ...], list[Mapping[str, Any]]] = {}
    for p in done:
        groups.setdefault(tuple(r["vanilla_design_cost"] for r in p["per_seed"]), []).append(p)
    parts = []
    for ps in groups.values():
        rows = ps[0]["per_seed"]
        worse = sum(r["vanilla_design_cost"] < r["vanilla"] for r in rows)
        whose = f" (the runs of {', '.join(p['policy'] for p in ps)})" if len(groups) > 1 else ""
        parts.append((f"{worse} of {len(rows)} seeds{whose}", worse * 2 > len(rows)))
    most = all(flag for _, flag in parts)
    return [
        "- Vanilla given t + design cost scored below vanilla at t on "
        + "; on ".join(text for text, _ in parts)
        + (": more training made it worse there." if most else ".")
    ]


def _seed_table(done: list[Mapping[str, Any]]) -> list[str]:
    """Every seed: each policy's own baselines (a run that policies share in one column) and its curriculum run."""
    columns = _columns(done)
    lines = [
        "| seed | "
        + " | ".join(label for label, _ in columns)
        + " | "
        + " | ".join(f"C: {p['policy']}" for p in done)
        + " |",
        "|---:|" + "---:|" * (len(columns) + len(done)),
    ]
    for i, r0 in enumerate(done[0]["per_seed"]):
        lines.append(
            f"| {r0['seed']} | "
            + " | ".join(f"{values[i]:.1f}" for _, values in columns)
            + " | "
            + " | ".join(f"{p['per_seed'][i]['curriculum']:.1f}" for p in done)
            + " |"
        )
    return [*lines, ""]


def _combo(c: Mapping[str, float]) -> str:
    return f"({combination_label(c)})"


def parts_words(env: Mapping[str, Any]) -> str:
    """Where each part of an environment run in parts by seed (``study_carry``) came from, in words."""
    return "; ".join(
        f"{seeds_text(p['seeds'])} from {p['from']} (written {p['written']}, {commit_words(p)})"
        for p in env["seed_parts"]
    )
