"""The Setup page: describe an experiment, see what it implies and costs, and launch it in the background.

The form starts from a duplicated experiment (``?from=<id>``), an uploaded spec, or the
chosen environment's defaults (``?environment=<name>``). Every field is checked as you
type by ``ExperimentSpec.parse``, and its problems show under it.
"""

from __future__ import annotations

import re

import pandas as pd
import streamlit as st
import yaml

from dashboard.access import READ_ONLY_HELP, can_edit, refusals_shown, viewer_note
from dashboard.common import carry, get_store, query_value, require_router, set_query
from dashboard.formatting import MISSING, format_compact, format_duration, format_number, plain
from dashboard.launching import LAUNCHED, launch, start_probe
from dashboard.setup_form import (
    KEY,
    SCALARS,
    default_spec,
    field_issues,
    form_from_spec,
    parse_numbers,
    spec_families,
    spec_from_text,
    suggested_values,
    validate,
)
from engine.envs import get_family
from engine.errors import SpecError, StoreError
from engine.method import planning
from engine.running.estimates import (
    machine_estimate,
    machine_memory,
    memory_bytes,
    rounded_budgets,
    stage_parts,
    stored_work,
    too_big,
    unmeasured_trainers,
)
from engine.spec import HYPERPARAMETERS

require_router()

store = get_store()
PERSIST = {"persist_state": "session"}  # the form survives a visit to another page


def load(data: dict) -> None:
    """Fill the form from spec data; what does not fit the form is listed once."""
    try:
        state, notes = form_from_spec(data)
    except SpecError as err:
        st.session_state[KEY + "notes"] = [reason for _, reason in err.issues]
        return
    st.session_state.update(state)
    st.session_state[KEY + "notes"] = notes
    st.session_state.pop(KEY + "launched", None)
    st.session_state.pop(KEY + "upload_note", None)  # the form no longer holds what was uploaded
    st.session_state.pop(KEY + "upload_held", None)


def on_environment() -> None:
    load(default_spec(get_family(st.session_state[KEY + "environment"])))
    forget_source()


def forget_source() -> None:
    """The form no longer shows the experiment named by ?from=."""
    st.session_state.pop(KEY + "loaded_from", None)
    if "from" in st.query_params:
        del st.query_params["from"]


def on_upload() -> None:
    upload = st.session_state.get(KEY + "upload")
    if upload is None:  # removed, or replaced (the browser removes the old file first): the form is unchanged
        st.session_state.pop(KEY + "upload_note", None)
        return
    held = st.session_state.get(KEY + "upload_held")  # the upload the form holds, if it holds one
    try:
        load(spec_from_text(upload.getvalue()))
        forget_source()
        st.session_state[KEY + "upload_held"] = upload.name
        st.session_state[KEY + "upload_note"] = ("success", f"Loaded {upload.name} into the form.")
    except SpecError as err:
        st.session_state[KEY + "notes"] = [f"{upload.name}: {reason}" for _, reason in err.issues]
        if held is not None:  # both files named: the new one failed, the form is unchanged
            note = f"{upload.name} was not loaded (its problems are above); the form still holds {held}."
            st.session_state[KEY + "upload_note"] = ("info", note)


def on_start_over() -> None:
    load(default_spec(get_family(st.session_state[KEY + "environment"])))
    forget_source()


def start_form() -> None:
    """Where the form starts: a draft another page handed over, ?from=<id>, or the environment's defaults."""
    draft = st.session_state.pop(KEY + "draft", None)
    source = query_value("from", None, int)
    if draft is not None:
        load(draft)
        st.session_state[KEY + "loaded_from"] = source
    elif source is not None and st.session_state.get(KEY + "loaded_from") != source:
        st.session_state[KEY + "loaded_from"] = source
        try:
            exp = store.experiment(source)
            load({**exp["spec"], "name": f"{exp['name']} (copy)"})
        except StoreError:
            st.session_state[KEY + "notes"] = [f"Experiment {source} is not in this store; starting from defaults."]
    if KEY + "environment" not in st.session_state:
        wanted = query_value("environment", spec_families()[0], str)
        load(default_spec(get_family(wanted if wanted in spec_families() else spec_families()[0])))


def complete_form() -> None:
    """Fill in what the form's current choices need: values for added parameters, valid target picks."""
    family = get_family(st.session_state[KEY + "environment"])
    chosen = st.session_state.get(KEY + "parameters") or []
    for name in chosen:
        if KEY + f"values.{name}" not in st.session_state:
            values = suggested_values(family.parameter(name))
            st.session_state[KEY + f"values.{name}"] = ", ".join(format_number(v) for v in values)
    for name in chosen:
        options = parse_numbers(str(st.session_state[KEY + f"values.{name}"]))[0]
        for which, pick in (("target", -1), ("start", 0)):
            if options and st.session_state.get(KEY + f"{which}.{name}") not in options:
                st.session_state[KEY + f"{which}.{name}"] = options[pick]
    if st.session_state.get(KEY + "algorithm") not in family.algorithms:
        st.session_state[KEY + "algorithm"] = family.algorithms[0]


start_form()
complete_form()
spec, data, issues = validate(st.session_state)
family = get_family(st.session_state[KEY + "environment"])
set_query(environment=family.name)


def problems(path: str, exact: bool = False) -> None:
    """Show the problems of one field right under it."""
    reasons = [r for p, r in issues if p == path] if exact else field_issues(issues, path)
    for reason in reasons:
        st.error(plain(reason), icon=":material/error:")


def number(label: str, path: str, **kwargs) -> None:
    """A number field of the spec (clearable when the spec allows none), with its problems under it."""
    kind = SCALARS[path]
    value = {"value": None} if kind.endswith("?") else {}
    step = {"step": 10.0 if kind.endswith("?") else 0.1, "format": "%g"} if kind.startswith("float") else {"step": 1}
    st.number_input(label, **value, **step, key=KEY + path, **PERSIST, **kwargs)
    problems(path)


def choose_combination(which: str, default_words: str) -> None:
    """The target (or start): the default, or one value per parameter."""
    st.radio(
        which.capitalize(),
        ["default", "choose"],
        format_func={"default": default_words, "choose": "A combination I choose"}.get,
        horizontal=True,
        key=KEY + f"{which}_mode",
        **PERSIST,
    )
    if st.session_state[KEY + f"{which}_mode"] == "choose":
        names = data["parameters"]
        for name, column in zip(names, st.columns(max(len(names), 1)), strict=False):
            if data["parameters"][name]:
                column.selectbox(name, data["parameters"][name], format_func=format_number, key=KEY + f"{which}.{name}")
    problems(which)


st.title("Setup")
st.caption(
    "Describe a curriculum experiment. Problems show under their field as you type; "
    "**Launch** queues it and trains it in the background."
)
for note in st.session_state.pop(KEY + "notes", []):
    st.warning(plain(note))
# Kept until the form is loaded from elsewhere, not popped: a rerun right after the upload's (a probe that
# ends, say) would otherwise take the note away before anyone read it.
if upload_note := st.session_state.get(KEY + "upload_note"):
    kind, message = upload_note
    (st.success if kind == "success" else st.info)(plain(message))  # file names are the uploader's text

form, side = st.columns([3, 2], gap="large")

with form:
    st.text_input("Name", key=KEY + "name", placeholder="a label for people", **PERSIST)
    problems("name")

    st.subheader("Environment")
    st.selectbox(
        "Environment",
        spec_families(),
        format_func=lambda name: f"{name} — {get_family(name).summary}",
        key=KEY + "environment",
        on_change=on_environment,
        **PERSIST,
    )
    problems("environment")
    # a static table: every name and meaning (with its unit) in full, wrapped, where a grid's cell cuts them short
    st.table(
        pd.DataFrame(
            [
                {
                    "parameter": p.name,
                    "meaning (unit)": p.description,
                    "default": format_number(p.default),
                    "range": f"{format_number(p.low)} … {format_number(p.high)}",
                }
                for p in family.parameters
            ]
        ).set_index("parameter"),
    )
    st.caption(
        f"Solved at a return of {family.target_reward:g} (T); episodes of at most {family.max_episode_steps} steps; "
        f"{family.n_envs} environments side by side by default; algorithms: {', '.join(family.algorithms)}."
    )

    st.subheader("Parameters and values")
    st.multiselect(
        "Parameters to vary",
        [p.name for p in family.parameters],
        key=KEY + "parameters",
        help="Every combination of their values is trained in the grid stage.",
        **PERSIST,
    )
    problems("parameters", exact=True)
    for name in st.session_state[KEY + "parameters"]:
        p = family.parameter(name)
        st.text_input(
            f"Values of {name}",
            key=KEY + f"values.{name}",
            placeholder="numbers separated by commas, e.g. 10, 13, 16",
            help=f"{p.description}. Default {p.default:g}, range [{p.low:g}, {p.high:g}].",
            **PERSIST,
        )
        problems(f"parameters.{name}")

    st.subheader("Curriculum graph")
    choose_combination("target", "The hardest (every index at its maximum)")
    choose_combination("start", "The easiest (every index 0)")
    left, right = st.columns(2)
    with left:
        st.radio(
            "Edge rule",
            ["dominance", "reward-order"],
            key=KEY + "edges",
            help="dominance: a→b when every index of b is at least a's; "
            "reward-order: a→b when b's training reward is lower than a's",
            **PERSIST,
        )
        problems("edges")
    with right:
        number("Most phases (max_phases)", "max_phases", placeholder="no limit")

    st.subheader("Budgets")
    left, middle, right = st.columns(3)
    with left:
        number("Grid steps per training", "grid.timesteps")
        number("Training reward: last episodes", "grid.last_episodes")
    with middle:
        number("Phase steps k", "curriculum.phase_timesteps")
        number("Threshold R", "curriculum.reward_threshold", placeholder="none: phases use k")
        number("Total steps B", "curriculum.total_timesteps", placeholder="none")
    with right:
        number("Window (episodes)", "curriculum.window")
        number("Min episodes per phase", "curriculum.min_episodes")
    left, middle, right = st.columns([1.6, 1.4, 1])
    with left:
        st.radio(
            "Phase policy",
            ["threshold", "fixed", "grid-matched"],
            key=KEY + "curriculum.policy",
            horizontal=True,
            help="threshold: k steps, or until the smoothed reward reaches R (the thesis); fixed: k steps; "
            "grid-matched: k steps, or until it reaches what the grid model reached on that node, Eval(M_a, a), "
            "so the design data set every threshold. With B, the target phase gets the rest of B.",
            **PERSIST,
        )
        problems("curriculum.policy")
    with middle:
        st.selectbox(
            "Start from",
            ["", "grid"],
            format_func=lambda v: "the grid model of the first node" if v else "a fresh agent",
            key=KEY + "curriculum.warm_start",
            help="grid: begin from the stored grid model of the path's first node; its grid steps count in "
            "the curriculum's t, so vanilla gets them too",
            **PERSIST,
        )
        problems("curriculum.warm_start")
    with right:
        number(
            "Target share on the way",
            "curriculum.target_share",
            min_value=0.0,
            max_value=0.99,
            help="the share of each earlier phase's environments that play the target instead (0.25 of 4 is 1); "
            "only the phase's own episodes count towards its threshold. 0: none",
        )
    st.caption("Early stop of grid trainings (off unless patience is set):")
    left, middle, right = st.columns(3)
    with left:
        number("Patience (rollouts)", "grid.patience", placeholder="off")
    with middle:
        number("Never before (steps)", "grid.min_timesteps")
    with right:
        number("Least gain", "grid.min_delta")

    st.subheader("Evaluation")
    left, middle, right = st.columns(3)
    with left:
        number("Episodes per evaluation", "evaluation.episodes")
    with middle:
        number("Evaluation seed", "evaluation.seed")
    with right:
        st.radio(
            "Scope",
            ["all", "edges"],
            key=KEY + "evaluation.scope",
            horizontal=True,
            help="all: every pair (a, b); edges: only the pairs the graph's edges need",
            **PERSIST,
        )
        problems("evaluation.scope")
    left, middle, _ = st.columns(3)
    with left:
        number(
            "Final episodes (held out)",
            "evaluation.final_episodes",
            help="Episodes that score every curriculum and vanilla run on the target: what the headline rests on",
        )
    with middle:
        number(
            "Final seed",
            "evaluation.final_seed",
            help="Final episode i resets with this seed + i: episodes the design's evaluations never saw",
        )

    st.subheader("Training")
    left, middle, right = st.columns(3)
    with left:
        st.text_input("Seeds", key=KEY + "seeds", placeholder="e.g. 0, 1, 2", **PERSIST)
        problems("seeds")
    with middle:
        st.radio(
            "Mode",
            ["independent", "pooled"],
            key=KEY + "mode",
            help="independent: a graph and path per seed, from its own evaluations; "
            "pooled: one from the seed-averaged rewards and evaluations",
            **PERSIST,
        )
        problems("mode")
        st.radio(
            "Ordering",
            ["experiment", "per-seed"],
            key=KEY + "ordering",
            horizontal=True,
            help="per-seed (recommended when you name the target): each seed orders its values from its own "
            "grid, as the thesis did, so the seeds are independent runs and each is charged its own grid; it needs "
            "the target named. experiment: one easy→hard ordering from every seed's grid, so every seed is charged "
            "every seed's grid trainings",
            **PERSIST,
        )
        problems("ordering")
        if st.session_state.get(KEY + "target_mode") == "choose" and st.session_state.get(KEY + "ordering") == (
            "experiment"
        ):
            st.caption(
                "With the target named, per-seed is recommended: each seed is then an independent run, charged only "
                "its own grid. Under experiment ordering every seed is charged every seed's grid."
            )
    with right:
        st.selectbox("Algorithm", list(family.algorithms), key=KEY + "algorithm", **PERSIST)
        problems("algorithm")
        st.selectbox(
            "Trainer",
            ["", "sb3", "batched"],
            format_func=lambda v: v or f"default: {family.trainer}",
            key=KEY + "trainer",
            help="sb3: one stable-baselines3 agent per training. batched: every PPO agent of the grid at once, "
            "6–18× plain SB3 per core here, learning the same (PPO without gSDE; docs/benchmarks.md); set "
            "explicitly, the curriculum, vanilla and baseline runs train batched too. "
            "The default is the environment's, where it can train the spec (batched needs use_sde: false)",
            **PERSIST,
        )
        problems("trainer")
        number("Environments side by side (n_envs)", "n_envs", placeholder=f"default {family.n_envs}")
        st.toggle(
            "Record clips",
            key=KEY + "videos",
            help="When the run is done, record a few seconds of each seed's curriculum and vanilla agents on the "
            "target (videos: true), shown on Curves and in the offline report",
            **PERSIST,
        )
        problems("videos")
    st.toggle(
        "Domain randomization baseline",
        key=KEY + "domain_randomization",
        help="Beside vanilla, train each seed an agent for the curriculum's t whose every episode plays a "
        "combination drawn uniformly from the grid's (domain_randomization: true), and compare with it too",
        **PERSIST,
    )
    problems("domain_randomization")
    algorithm = st.session_state[KEY + "algorithm"]
    st.text_area(
        "Hyperparameters (YAML or JSON; overrides the environment's defaults)",
        key=KEY + "hyperparameters",
        placeholder="n_steps: 512\npolicy_kwargs: {net_arch: [32, 32]}",
        help=f"{algorithm} accepts: {', '.join(sorted(HYPERPARAMETERS[algorithm]))}",
        **PERSIST,
    )
    problems("hyperparameters")
    env_defaults = dict(family.hyperparameters.get(algorithm, {}))
    with st.expander(f"The environment's defaults for {algorithm}"):
        st.code(yaml.safe_dump(env_defaults, sort_keys=False) if env_defaults else "(stable-baselines3's own)", "yaml")
    with st.expander("Advanced"):
        number("Target reward T", "target_reward", placeholder=f"default {family.target_reward:g}")
        number("Largest grid accepted (max_combinations)", "max_combinations")
        st.radio(
            "Executor",
            ["local", "ray"],
            key=KEY + "executor",
            horizontal=True,
            help="local: worker processes on this machine; ray: a local Ray, or the cluster at the address below",
            **PERSIST,
        )
        problems("executor")
        if st.session_state[KEY + "executor"] == "ray":
            st.text_input("Ray address", key=KEY + "ray_address", placeholder="none: start a local Ray", **PERSIST)
            problems("ray_address")

# Per (environment, algorithm, trainers): the probe started for them in this session (``engine probe``).
# A comment, not a docstring: Streamlit's magic writes a page script's bare strings on the page.
PROBES = KEY + "probes"


def timing(spec, workers: int) -> None:
    """Time a few seconds of the spec's training here, once per session, and rerun the page when the pace is in:
    the estimate stays labelled rough until then."""
    trainers = unmeasured_trainers(store, spec)
    if not trainers:
        return
    started = st.session_state.setdefault(PROBES, {})
    key = (spec.environment, spec.algorithm, tuple(trainers))
    if key not in started:
        started[key] = start_probe(store, spec, workers)
    proc = started[key]
    if proc is None:  # a viewer, or CURRIGRAPH_NO_WORKER=1: no process is started from here
        st.caption(f"Run `python -m engine probe SPEC` to time a few seconds of {spec.environment} training here.")
        return

    def watch() -> None:
        if proc.poll() is None:
            st.caption(
                f":material/timer: Timing a few seconds of {spec.environment} training on this machine "
                f"({', '.join(trainers)}), so that this estimate is measured…"
            )
        elif proc.returncode == 0:
            st.rerun()
        else:
            st.warning(
                f"Timing {spec.environment} training here failed (exit {proc.returncode}; the store's worker.log "
                "says why): the estimate stays rough.",
                icon=":material/warning:",
            )

    st.fragment(watch, run_every=1.0 if proc.poll() is None else None)()


over = None  # why the spec is too big to launch without a second yes (engine run --yes), if it is
with side, st.container(border=True):
    st.subheader("What this implies")
    if spec is not None:
        cost, rate, run_pace = machine_estimate(store, spec, reused=stored_work(store, spec))
        first = planning.as_dict(spec.names, planning.combinations(spec.parameters)[0])
        over = too_big(cost, memory_bytes(spec, *spec.family.space_sizes(first), cost.workers), machine_memory())
        a, b = st.columns(2)
        a.metric("Combinations", f"{cost.combinations:,}")
        b.metric(
            "Trainings to run",
            f"{cost.trainings - cost.reused_trainings:,}",
            help=f"{cost.trainings:,} in all; the store holds {cost.reused_trainings:,} already and reuses them",
        )
        a.metric(
            "Evaluations to run",
            f"{cost.evaluations - cost.reused_evaluations:,}",
            help=f"{cost.evaluations:,} in all ({cost.evaluation_episodes:,} episodes still to run); "
            f"the store holds {cost.reused_evaluations:,} already",
        )
        b.metric("Env steps", format_compact(cost.total_steps), help=f"at most {cost.total_steps:,}")
        rough = bool(cost.rough)
        st.metric(
            "Estimated time (rough)" if rough else "Estimated time",
            format_duration(cost.total_seconds),
            help="at a rough default pace for "
            + ", ".join(cost.rough)
            + ": nothing of this environment's is measured on this machine yet"
            if rough
            else "at the pace measured on this machine",
        )
        if rough:
            timing(spec, cost.workers)
        if (rounding := rounded_budgets(spec)) is not None:  # what the store and Runs will count
            st.info(rounding, icon=":material/straighten:")
        st.caption(
            f"Grid at {rate.described()}; "
            + ("" if run_pace is None else f"curriculum and vanilla runs at {run_pace.described()}; ")
            + f"{cost.workers} processes side by side. Curriculum runs are counted at their most phases."
            + (
                f" Reuses {cost.reused_trainings:,} stored trainings and {cost.reused_evaluations:,} evaluations."
                if cost.reused_trainings or cost.reused_evaluations
                else ""
            )
        )
        parts = stage_parts(cost)  # the vanilla stage's runs under it: t + design cost is most of a small run
        st.dataframe(
            pd.DataFrame(
                {
                    "stage": [label for label, _, _ in parts],
                    "env steps": [f"{steps:,}" for _, steps, _ in parts],
                    "time": [format_duration(seconds) for _, _, seconds in parts],
                }
            ),
            hide_index=True,
            width="stretch",
            placeholder=MISSING,
        )
        if over:
            st.error(f"Too big to launch without a second yes: {plain(over)}.", icon=":material/warning:")
    else:
        combos = 1
        for values in data["parameters"].values():
            combos *= len(values)
        st.metric("Combinations", f"{combos:,}")
        st.error(f"{len(issues)} problem{'s' if len(issues) != 1 else ''} to fix before launch:")
        for path, reason in issues:
            st.markdown(f"- **{plain(path or 'spec')}**: {plain(reason)}")

    if spec is not None and (same := store.find_experiment(spec.spec_hash)) is not None:
        st.info(f"Experiment #{same} has this exact spec: Launch opens it (and resumes it if it stopped).")
    confirmed = over is None or st.checkbox("Launch it anyway", key=KEY + "too_big_yes", help="as engine run --yes")
    if st.button(
        "Launch",
        type="primary",
        icon=":material/rocket_launch:",
        disabled=spec is None or not can_edit() or not confirmed,
        help=None if can_edit() else READ_ONLY_HELP,
        width="stretch",
        key="setup.launch",
    ):
        with refusals_shown():
            st.session_state[KEY + "launched"] = launch(store, spec)
            carry(experiment=st.session_state[KEY + "launched"][0], seed=None)  # the sidebar opens it next
    viewer_note("launch this spec")  # the greyed-out button says why beside it, not only on hover
    if (answer := st.session_state.get(KEY + "launched")) is not None:
        launched, how = answer
        st.success(LAUNCHED[how].format(id=launched))
        st.page_link(
            "pages/runs.py",
            label=f"Watch #{launched} on Runs",
            icon=":material/monitoring:",
            query_params={"experiment": str(launched)},
        )
    st.download_button(
        "Download the spec (YAML)" if spec is not None else "Download the draft (YAML, has problems)",
        data=spec.to_yaml() if spec is not None else yaml.safe_dump(data, sort_keys=False),
        file_name=f"{re.sub(r'[^A-Za-z0-9_.-]+', '_', spec.name if spec else 'draft').strip('_.') or 'spec'}.yaml",
        mime="application/x-yaml",
        icon=":material/download:",
        on_click="ignore",
        width="stretch",
    )
    st.file_uploader(
        "Upload a spec (YAML or JSON)",
        type=["yaml", "yml", "json"],
        max_upload_size=1,
        key=KEY + "upload",
        on_change=on_upload,
        help="Read as data only (yaml.safe_load): never unpickled or imported.",
    )
    st.button("Start over with defaults", on_click=on_start_over, icon=":material/restart_alt:")
