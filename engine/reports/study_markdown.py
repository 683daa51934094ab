"""A study report as Markdown (``docs/study.md``): the tables, the bar, the findings in words, every seed.

``to_markdown`` writes what ``study.report`` reads from the store (or ``study.read_report`` from its JSON);
each comparison is recomputed from the seeds' rewards by ``study.policy_figures``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from engine.method.comparison import AGAINST
from engine.method.stats import FIGURE_NAMES, MIN_SEEDS
from engine.reports.study import ALPHA, commit_words, study_figures
from engine.reports.study_environments import charged_and_read, environment_section, parts_words
from engine.reports.study_protocol import protocol_line
from engine.reports.study_protocol import words as _words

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


def to_markdown(rep: Mapping[str, Any]) -> str:
    """The study report as Markdown: Table 6.7 side by side, one row per policy, orderings, paths, cost."""
    lines = [f"# Study: {rep['study']}", ""]
    if rep.get("note"):
        lines += [rep["note"].strip(), ""]
    m = rep["machine"]
    carried = [e for e in rep["environments"] if e.get("carried")]
    parted = [e for e in rep["environments"] if e.get("seed_parts")]
    envs = rep["environments"]
    figures = study_figures(envs)
    exploratory = _exploratory(figures)
    primary = "primary policy" if exploratory else "policy"
    protocol = protocol_line(rep)  # the protocol's commit, and whether it precedes the results below
    lines += [
        f"Written {rep['written']}, {commit_words(rep)}, from the store by `{rep['command']}`,"
        f" on {m['cpus']} CPUs ({m['processor']}, {m['platform']}, Python {m['python']}).",
        "",
        *([protocol, ""] if protocol else []),
        *(
            [
                "Carried from an earlier report, whose store is not on this machine, with the same plan: "
                + "; ".join(
                    f"{e['name']} ({e['carried']['from']}, written {e['carried']['written']},"
                    f" {commit_words(e['carried'])}; matched on {e['carried'].get('matched', 'spec hashes')}"
                    + (
                        f"; not recorded there, so not matched: {_words(e['carried']['unchecked'])})"
                        if e["carried"].get("unchecked")
                        else ")"
                    )
                    for e in carried
                )
                + ". Their tables are recomputed from the seeds that report holds, with today's rules.",
                "",
            ]
            if carried
            else []
        ),
        *(
            [
                "Run in parts by seed, each part from its own store, with the same plan but for its seeds: "
                + "; ".join(f"{e['name']} ({parts_words(e)})" for e in parted)
                + ". Each policy's figures are computed from every part's seeds together.",
                "",
            ]
            if parted
            else []
        ),
        "Brackets are 95 % intervals over seeds, printed only where the coverage benchmark (`docs/benchmarks.md`,"
        ' "Interval coverage") shows that they cover at least 93 % at that many seeds: Student-t for the paired'
        " gain, Fieller for I, logit-DeLong for P(C > V), and none for a mean reward alone; elsewhere the value"
        " stands alone, marked. p is the paired sign-flip test of the mean gain (exact up to 16 seeds), and"
        + (
            " p (Holm) adjusts it over the environment's primary policies, the family `docs/study-protocol.md` fixed"
            " before the runs, since several were tried; p (study) over every environment's primary policies."
            f" Exploratory policies ({', '.join(exploratory)}), added later, are marked: each one's p (Holm) and"
            " p (study) adjust over every policy tried (primary and exploratory), and none counts in the bar."
            if exploratory
            else " p (Holm) adjusts it over the environment's policies, since several were tried; p (study) over"
            " every environment's policies."
        )
        + " I is computed from the mean rewards with shortfall δ(R) = max(0, T − R); it is"
        " undefined when vanilla reaches T. P(C > V) is the chance that a random curriculum run beats a random"
        ' vanilla run; "seeds won" counts the seeds whose curriculum run beat their own vanilla run.',
        "",
    ]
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
    if any(charged_and_read(env) for env in envs):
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
        "| environment | scale | T | t (ours) | seeds | thesis V | thesis C | thesis I | best policy "
        "| our V | our C | our I (same t) | C − V (same t) | p (Holm) | p (study) "
        "| C − V (t + design cost) | p (Holm) |" + (" our D | C − D (same t) | p (Holm) |" if randomized else ""),
        "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|"
        + ("---:|---:|---:|" if randomized else ""),
    ]
    for env in envs:
        th = env.get("thesis") or {}
        family = _primary(figures[env["name"]])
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
                f"{best['p_study']['vs_vanilla']:.3f}",
                _gain(b),
                f"{best['p_adjusted']['vs_vanilla_design_cost']:.3f}",
            ]
            if randomized:
                d = best.get("vs_domain_randomization")
                ours += (
                    [_est(d["vanilla"]), _gain(d), f"{best['p_adjusted'][_DR]:.3f}"] if d else ["not trained", "", ""]
                )
        else:
            ours = [f"*{env['status']}*", *[""] * (11 if randomized else 8)]
        lines.append(
            f"| {env['name']} | {env['scale']:g} | {env['target_reward']:g} | {env['t']:,} | {len(env['seeds'])} | "
            + " | ".join(thesis_cells + ours)
            + " |"
        )
    lines += [
        "",
        NO_INTERVAL_KEY,
        "",
        '"Best policy" is the one with the largest mean reward gain at equal t'
        + (" among the primary family; the exploratory policies are in the tables below." if exploratory else ".")
        + " Choosing the best of several policies after the fact flatters it: its p (Holm) is adjusted for the"
        " policies tried in its environment, its p (study) for every environment's, and every policy is below.",
        "",
    ]
    for against in held:
        lines += _policy_table(envs, figures, against)
    wins: dict[str, set[str]] = {a: set() for a in AGAINST}
    wins_dc, wins_study, reached, duplicates = set(), set(), set(), []
    for env in envs:
        for q in figures[env["name"]]:
            if q["duplicate_of"]:
                duplicates.append(f"{env['name']} {q['policy']} = {q['duplicate_of']}")
                continue
            if q["exploratory"]:
                continue  # outside the bar
            if q["vs_vanilla"]["vanilla_reached_target"]:
                reached.add(env["name"])
            for a in held:
                if q["wins"].get(a):
                    wins[a].add(env["name"])
            if q["wins"]["vs_vanilla"] and q["wins"]["vs_vanilla_design_cost"]:
                wins_dc.add(env["name"])
            if q["p_study"]["vs_vanilla"] < ALPHA and q["vs_vanilla"]["gain"]["value"] > 0:
                wins_study.add(env["name"])
    wins_t = wins["vs_vanilla"]
    ran = [e for e in envs if e["status"] not in ("not run", "excluded")]
    tests = sum(len(_primary(qs)) for qs in figures.values())
    # The goals are the thesis rerun's (4 of its 6 environments, and 2); a study of other environments has none.
    thesis = all(e.get("thesis") for e in envs)
    goal_t = f"; the goal is 4 of 6 ({'met' if len(wins_t) >= 4 else 'not met'})" if thesis else ""
    goal_dc = f"; the goal is 2 ({'met' if len(wins_dc) >= 2 else 'not met'})" if thesis else ""
    lines += [
        "",
        "## The bar",
        "",
        f"- Some {primary} beats vanilla at equal t (Holm-adjusted p < {ALPHA:g} over its environment's"
        f" {primary.removesuffix('policy')}policies, gain above 0): **{len(wins_t)} of {len(envs)}** environments"
        f" ({', '.join(sorted(wins_t)) or 'none'}){goal_t}. Study-wide (Holm over the {tests}"
        f" {'test' if tests == 1 else 'tests'} of {primary.removesuffix('policy')}policies):"
        f" {len(wins_study)} of {len(envs)} ({', '.join(sorted(wins_study)) or 'none'}).",
        f"- The same policy also beats vanilla at t + design cost: **{len(wins_dc)} of {len(envs)}**"
        f" ({', '.join(sorted(wins_dc)) or 'none'}){goal_dc}.",
        *(
            [
                f"- Some {primary} beats domain randomization at equal t (Holm-adjusted, gain above 0):"
                f" **{len(wins[_DR])} of {len(envs)}** ({', '.join(sorted(wins[_DR])) or 'none'})."
            ]
            if randomized
            else []
        ),
        *(
            [
                f"- Not counted: the exploratory policies ({', '.join(exploratory)}), added after the primary family"
                " had run on the same seeds (their rows are marked in the tables above)."
            ]
            if exploratory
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
        *(
            f"- Excluded by the study's protocol, not run: {e['name']} ({e['excluded']})"
            for e in envs
            if e["status"] == "excluded"
        ),
        "",
        *findings(envs, figures),
        "## Per environment",
        "",
    ]
    for env in envs:
        lines += environment_section(env, randomized)
    return "\n".join(lines).rstrip() + "\n"


def _exploratory(figures: Mapping[str, list[dict[str, Any]]]) -> list[str]:
    """The names of the study's exploratory policies, sorted."""
    return sorted({q["policy"] for qs in figures.values() for q in qs if q["exploratory"]})


def _primary(figures: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """An environment's primary family: its policies that are neither a duplicate nor exploratory."""
    return [q for q in figures if not q["duplicate_of"] and not q["exploratory"]]


_DR = "vs_domain_randomization"

_SYMBOL = {"vs_vanilla": "V", "vs_vanilla_design_cost": "V", _DR: "D"}
"""How the tables name the run a curriculum is compared with."""


def _policy_table(envs: list[Mapping[str, Any]], figures: Mapping[str, list[dict]], against: str) -> list[str]:
    """One comparison's table: every policy of every environment, with its interval, P(C > ·), seeds won and p."""
    b = _SYMBOL[against]
    lines = [
        f"## Every policy {AGAINST[against]}",
        "",
        f"| environment | policy | C − {b} | I | P(C > {b}) | seeds won | p | p (Holm) | p (study) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for env in envs:
        by_policy = {q["policy"]: q for q in figures[env["name"]]}
        for p in env["policies"]:
            q = by_policy.get(p["policy"])
            name = p["policy"] + (" *(exploratory)*" if p.get("exploratory") else "")
            if q is None:
                lines.append(f"| {env['name']} | {name} | *{p['status']}* |" + " |" * 6)
            elif q["duplicate_of"]:
                lines.append(
                    f"| {env['name']} | {name} | *the same runs as {q['duplicate_of']}, seed for seed:"
                    " not counted as a policy* |" + " |" * 6
                )
            elif against not in q:
                lines.append(f"| {env['name']} | {name} | *not trained in this run* |" + " |" * 6)
            else:
                c = q[against]
                lines.append(
                    f"| {env['name']} | {name} | "
                    + " | ".join(
                        [
                            _gain(c),
                            _improvement(c),
                            _est(c["probability_of_improvement"], digits=2),
                            f"{c['seeds_won']} of {c['seeds']}",
                            f"{c['p_value']:.3f}",
                            f"{q['p_adjusted'][against]:.3f}",
                            f"{q['p_study'][against]:.3f}",
                        ]
                    )
                    + " |"
                )
    return [*lines, "", NO_INTERVAL_KEY, ""]


def findings(envs: Sequence[Mapping[str, Any]], figures: Mapping[str, list[dict[str, Any]]]) -> list[str]:
    """ "What it says": the primary family first, per environment with results its best primary policy's figures in
    words, each with its corrections, against the thesis's and T; then the exploratory policies, marked.

    Written from the same figures as the tables, so the words cannot drift from them; empty before any result.
    A best-of-several figure (the best policy, a mean reward that reaches T) always comes with its adjusted p.
    """
    lines, reaching, with_results = [], [], 0
    exploratory = _exploratory(figures)
    primary = "primary policy" if exploratory else "policy"
    for env in envs:
        done = [q for q in figures[env["name"]] if not q["duplicate_of"]]
        family = [q for q in done if not q["exploratory"]]
        if not family:
            continue
        with_results += 1
        best = max(family, key=lambda q: q["vs_vanilla"]["gain"]["value"])
        a, target = best["vs_vanilla"], env["target_reward"]
        beat = sum(bool(q["wins"].get("vs_vanilla")) for q in family)
        cur, van = a["curriculum"]["value"], a["vanilla"]["value"]
        th = env.get("thesis") or {}
        thesis = f"; the thesis's {100 * th['improvement']:+.2f} %" if th else ""
        reach = (
            f"its mean reward {cur:.1f} reaches T = {target:g}"
            if cur >= target
            else f"its mean reward {cur:.1f} stays {target - cur:.1f} short of T = {target:g} (vanilla's {van:.1f}:"
            f" {max(target - van, 0.0):.1f} short)"
        )
        line = (
            f"- **{env['name']}** (scale {env['scale']:g}): {beat} of {len(family)} {primary.removesuffix('policy')}"
            f"policies beat vanilla at equal t (Holm). The best {primary}, {best['policy']}, gains {_gain(a)}"
            f" ({_corrected(best, 'vs_vanilla')}; I {_improvement(a)}{thesis}); {reach}. At t + design cost it gains"
            f" {_gain(best['vs_vanilla_design_cost'])} ({_corrected(best, 'vs_vanilla_design_cost')})"
        )
        d = best.get(_DR)
        if d:
            line += f"; against domain randomization {_gain(d)} ({_corrected(best, _DR)})"
        line += "."
        tried = [q for q in done if q["exploratory"]]
        if tried:
            line += " Exploratory, outside the bar: " + "; ".join(
                f"{q['policy']} gains {_gain(q['vs_vanilla'])} ({_corrected(q, 'vs_vanilla', len(done))})"
                for q in tried
            )
            line += "."
        lines.append(line)
        reached = [q for q in family if q["vs_vanilla"]["curriculum"]["value"] >= target]
        if reached:
            reaching.append(_reach_words(env["name"], reached, len(family), target))
    if not lines:
        return []
    lead = [
        *(
            [
                "The primary family, fixed in `docs/study-protocol.md` before the runs, leads; the exploratory"
                f" policies ({', '.join(exploratory)}) were added after it had run on the same seeds and count in no"
                " bar.",
                "",
            ]
            if exploratory
            else []
        ),
        f"Some {primary}'s mean reward reaches T in {len(reaching)} of the {with_results} environments with results"
        + (f": {'; '.join(reaching)}." if reaching else ".")
        + " A gain over vanilla that leaves both short of T is a smaller failure, not a solved task.",
    ]
    return ["## What it says", "", *lead, "", *lines, ""]


def _corrected(q: Mapping[str, Any], against: str, tried: int | None = None) -> str:
    """A figure's corrections: ``p (Holm) 0.123, p (study) 0.456``; an exploratory one's names the policies tried."""
    over = f" over the {tried} policies tried" if tried else ""
    return f"p (Holm{over}) {q['p_adjusted'][against]:.3f}, p (study) {q['p_study'][against]:.3f}"


def _reach_words(name: str, reached: list[Mapping[str, Any]], family: int, target: float) -> str:
    """Which policies' mean reward reaches T in one environment, each with its corrected p, and which baselines too."""
    policies = ", ".join(f"{q['policy']} ({_corrected(q, 'vs_vanilla')})" for q in reached)
    q = reached[0]
    baselines = [
        words
        for words, against in (
            ("vanilla at t", "vs_vanilla"),
            ("vanilla at t + design cost", "vs_vanilla_design_cost"),
            ("domain randomization", _DR),
        )
        if against in q and q[against]["vanilla"]["value"] >= target
    ]
    also = f"; {_words(baselines)} reach T there too" if baselines else ""
    return f"{name}, {policies}, {len(reached)} of its {family} primary policies{also}"


def _improvement(c: Mapping) -> str:
    return "undefined: vanilla reached T" if c["vanilla_reached_target"] else _est(c["improvement"], percent=True)
