"""A study report as Markdown (``docs/study.md``): the tables, the bar, the findings in words, every seed.

``to_markdown`` writes what ``study.report`` reads from the store (or ``study.read_report`` from its JSON);
each comparison is recomputed from the seeds' rewards by ``study.policy_figures``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from engine.method.comparison import AGAINST
from engine.method.stats import FIGURE_NAMES, MIN_SEEDS
from engine.reports.study import ALPHA, policy_figures
from engine.spec.keys import combination_label

__all__ = ["FLOOR_KEY", "NO_INTERVAL_KEY", "to_markdown"]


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
    label = f" ({e['label']})" if e.get("label") else ""  # at a floor: the coverage measured there, not 95 %
    return f"{f(e['value'])} [{f(e['low'])}, {f(e['high'])}]{label}"


def _gain(c: Mapping) -> str:
    """A comparison's mean gain and, at a floor, its median gain with the sign-test interval."""
    median = c.get("median_gain")
    if median is None:
        return _est(c["gain"], signed=True)
    shown = _est({k: v for k, v in median.items() if k != "label"}, signed=True)
    return f"{_est(c['gain'], signed=True)}; median {shown}" + (" (sign test)" if median.get("low") is not None else "")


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
FLOOR_KEY = (
    "At a floor: where at least half of a comparison's vanilla seeds sit within 1 % of the environment's reward floor"
    " (acrobot's −500), an interval that the coverage benchmark's floor rows saw cover under 93 % gives, in"
    " parentheses, the coverage measured there in place of 95 %; the gain also gives the median paired gain with its"
    " sign-test interval, which covers at least 95 % whatever the seeds' shape (`docs/study-protocol.md`,"
    ' "Intervals at a floor").'
)
"""Said under the report's first lines where some comparison is at a floor (``stats.compare``'s ``at_floor``)."""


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
    if any(q[a].get("at_floor") for qs in figures.values() for q in qs for a in AGAINST if a in q):
        lines += [FLOOR_KEY, ""]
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
                _gain(a),
                f"{best['p_adjusted']['vs_vanilla']:.3f}",
                _gain(b),
                f"{best['p_adjusted']['vs_vanilla_design_cost']:.3f}",
            ]
            if randomized:
                d = best.get("vs_domain_randomization")
                ours += (
                    [_est(d["vanilla"]), _gain(d), f"{best['p_adjusted'][_DR]:.3f}"] if d else ["not trained", "", ""]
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
                            _gain(c),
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
            f" (Holm). The best, {best['policy']}, gains {_gain(a)} (I {_improvement(a)}{thesis});"
            f" {reach}. At t + design cost it gains {_gain(best['vs_vanilla_design_cost'])}"
            f" (p (Holm) {best['p_adjusted']['vs_vanilla_design_cost']:.3f})"
        )
        d = best.get(_DR)
        if d:
            gain, adjusted = _gain(d), best["p_adjusted"][_DR]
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
    return f"({combination_label(c)})"


def _seed_range(seeds: list[int]) -> str:
    if seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])
    return ", ".join(map(str, seeds))
