"""The command line: ``python -m engine run / probe / study / list / show / export / plan / envs / worker``.

Exit status: 0 on success, 2 for bad input (nothing is written), 1 when a run fails,
130 when it is cancelled.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import sqlite3
import sys
from collections.abc import Sequence
from pathlib import Path

from engine.arguments import parser
from engine.console import ProgressBars, dry_run, iso, json_default, ordering_text, print_summary, strict_json
from engine.errors import CurrigraphError, JobFailed, PlanningError, SpecError, StoreError
from engine.inputs import printable
from engine.running import lifecycle

__all__ = ["main"]


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; return the exit status (2 for bad input, 130 when interrupted or terminated)."""
    args = parser(COMMANDS).parse_args(argv)
    try:
        with _sigterm_as_interrupt(), contextlib.ExitStack() as opened:
            args.opened = opened  # the stores a command opens, closed when it returns (``_opened``)
            return args.func(args)
    except KeyboardInterrupt:
        if getattr(args, "started_experiment", None) is not None:
            print("interrupted: the experiment is marked cancelled; run it again to resume", file=sys.stderr)
        elif args.command in ("run", "study"):
            print("interrupted before any experiment was stored: nothing to resume", file=sys.stderr)
        else:
            print("interrupted", file=sys.stderr)
        return 130
    except SpecError as err:
        if err.subject is not None and all(path.startswith("--") for path, _ in err.issues):
            err = SpecError(err.issues, "the command line")  # an option, not a field of what was read
        elif err.subject == "the spec" and args.command == "plan":
            err = SpecError(err.issues, "the plan input")  # refused while reading it, before it was parsed
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (PlanningError, StoreError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except (sqlite3.DatabaseError, OSError) as err:
        from engine.store.database import default_store_dir, disk_full, is_disk_full, is_locked, locked

        where = getattr(args, "store", None) or default_store_dir()
        if is_locked(err):  # another process's write lock, held too long: busy, not damaged
            print(f"error: {locked(where)}", file=sys.stderr)
            return 2
        if isinstance(err, sqlite3.OperationalError) and "readonly" in str(err):
            print(f"error: the store {str(where)!r} is read-only, and this command writes to it", file=sys.stderr)
            return 2
        if not is_disk_full(err):
            if isinstance(err, OSError):
                raise
            print(  # pages of the file itself are damaged
                f"error: the store's database is damaged ({err}); copy what you need, or start a new store",
                file=sys.stderr,
            )
            return 2
        print(f"error: {disk_full(getattr(args, 'store', None) or default_store_dir())}", file=sys.stderr)
        return 2


@contextlib.contextmanager
def _sigterm_as_interrupt():
    """SIGTERM (``kill PID``, a service stop) stops a run like Ctrl-C: cancelled, its pool ended, exit 130.

    Both go through ``executors.interrupt``, which holds an interrupt back while a pool process starts.
    """
    import signal

    from engine.running.executors import arm_interrupts, interrupt

    try:
        previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGINT)}
    except ValueError:  # not the main thread (the CLI called from a thread): leave signals alone
        yield
        return
    arm_interrupts(main.__code__)  # while it stops, a second signal is ignored (executors.interrupt)
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _opened(args: argparse.Namespace, store):
    """``store``, closed when the command returns: ``main`` is also called in a process that lives on
    (a test, a notebook), where a connection left open would be closed, and its write-ahead log folded
    into the store file, at some later moment."""
    return args.opened.enter_context(store)


# --- run --------------------------------------------------------------------------------


def cmd_run(args: argparse.Namespace) -> int:
    from engine.running.executors import make_executor
    from engine.spec.model import ExperimentSpec

    if args.workers is not None and args.workers < 1:
        raise SpecError([("--workers", f"{args.workers} is not allowed; it must be at least 1")])
    spec = ExperimentSpec.from_file(args.spec)
    plan, refusal = dry_run(spec, args.store, args.workers)  # before anything is stored or started
    if args.dry_run:
        print(plan)
        return 0
    if refusal is not None and not args.yes:
        raise refusal
    executor = make_executor(
        args.workers, args.executor or spec.executor, args.address or spec.ray_address, args.stall_seconds
    )
    try:
        return _run(args, spec, executor)
    except KeyboardInterrupt:  # Ctrl-C or SIGTERM: its pool stops now, mid-job
        executor.abort()
        raise
    finally:
        executor.close()


def _finished_already(store_dir, spec_hash: str) -> bool:
    """Whether the store holds this spec's newest experiment, done. Its check ran before its first run,
    and a rerun trains nothing (a damaged row is recomputed by the run's own jobs, which fail with a
    line of their own), so the check is skipped: a local pool then starts only if a job needs it, and a
    rerun answers in about a second instead of the pool's five of loading torch."""
    from engine.store.database import Store

    try:
        with Store(store_dir, create=False) as store:
            found = store.find_experiment(spec_hash)
            return found is not None and store.experiment(found)["status"] == "done"
    except (StoreError, sqlite3.Error, OSError):
        return False  # no store yet, or one the run itself will report on


def _run(args: argparse.Namespace, spec, executor) -> int:
    """``cmd_run`` on its executor: the check, then the stored experiment's run."""
    from engine.running.executors import Cancelled
    from engine.running.pipeline import preflight, run_experiment
    from engine.store.database import Store

    if not _finished_already(args.store, spec.spec_hash):
        preflight(spec, executor)
    store = _opened(args, Store(args.store))
    experiment_id, created, was = lifecycle.start_run(store, spec.to_dict(), spec.spec_hash, os.getpid())
    args.started_experiment = experiment_id  # from here an interrupt leaves a cancelled experiment to resume
    if created:
        print(f"experiment {experiment_id}: {spec.name} ({spec.n_combinations} combinations, {len(spec.seeds)} seeds)")
    else:
        print(f"experiment {experiment_id}: resuming {spec.name} (was {was})")
    with ProgressBars() as bars:
        try:
            summary = run_experiment(spec, store, experiment_id, executor=executor, on_progress=bars.update)
        except Cancelled:
            print(f"experiment {experiment_id} was cancelled", file=sys.stderr)
            return 130
        except StoreError as err:  # the store (its disk, a damaged file), not the method: exit 2, as bad input
            print(f"experiment {experiment_id} failed: {err}", file=sys.stderr)
            return 2
        except JobFailed as err:  # one line; its traceback went to the store's worker log
            print(f"experiment {experiment_id} failed: {err}", file=sys.stderr)
            from engine.running.launcher import LOG_NAME

            print(f"(its traceback is in {store.root / LOG_NAME})", file=sys.stderr)
            return 1
        except CurrigraphError as err:
            print(f"experiment {experiment_id} failed: {err}", file=sys.stderr)
            return 1
    print_summary(experiment_id, spec, summary)
    return 0


def cmd_probe(args: argparse.Namespace) -> int:
    """Time each trainer whose pace the spec's estimate lacks (``engine.training.probe``); keep it in the store."""
    from engine.running.estimates import unmeasured_trainers
    from engine.spec.model import ExperimentSpec
    from engine.store.database import Store

    if not (math.isfinite(args.seconds) and 0.1 <= args.seconds <= 60):
        raise SpecError([("--seconds", f"{args.seconds:g} is not allowed; it must be a number from 0.1 to 60")])
    if args.workers is not None and args.workers < 1:
        raise SpecError([("--workers", f"{args.workers} is not allowed; it must be at least 1")])
    spec = ExperimentSpec.from_file(args.spec)
    with Store(args.store) as store:
        trainers = unmeasured_trainers(store, spec)
        if not trainers:
            print(f"nothing to time: the store measures {spec.environment} {spec.algorithm} training already")
            return 0
        from engine.training.probe import time_training

        for trainer in trainers:
            timed = time_training(spec, trainer, args.seconds, args.workers or os.cpu_count() or 1)
            store.put_probe(spec.environment, spec.algorithm, trainer, timed.steps, timed.seconds)
            agents = f", {timed.agents} agents at once" if timed.agents > 1 else ""
            print(
                f"{spec.environment} {spec.algorithm} ({trainer}): {timed.steps_per_second:,.0f} env steps/s per "
                f"training process, timed over {timed.steps:,} steps in {timed.seconds:.1f} s{agents}"
            )
    return 0


def cmd_study(args: argparse.Namespace) -> int:
    from engine.reports import study as study_report
    from engine.reports import study_carry, study_markdown
    from engine.running import study as studies
    from engine.running.executors import Cancelled
    from engine.store.database import Store

    if args.workers is not None and args.workers < 1:
        raise SpecError([("--workers", f"{args.workers} is not allowed; it must be at least 1")])
    if args.stall_seconds is not None:  # the study's executors read it from there
        from engine.running.executors import STALL_ENV, stall_seconds

        os.environ[STALL_ENV] = repr(stall_seconds(args.stall_seconds))
    spec = studies.StudySpec.from_file(args.study)
    scales = studies.parse_scales(*_scale_args(args.scale), spec)
    unknown = [n for n in args.only if n not in spec.environments]
    if unknown:
        raise SpecError(
            [("--only", f"{unknown[0]!r} is not an environment of this study: {', '.join(spec.environments)}")]
        )
    planned = studies.expand(spec, scales, studies.parse_seed_choices(args.seeds, spec))
    todo = [p for p in planned if not args.only or p.environment in args.only]
    excluded = {name: env.excluded for name, env in spec.environments.items() if env.excluded}
    for name in dict.fromkeys(p.environment for p in todo if p.environment in excluded):
        print(f"{name}: excluded by the study, not run: {excluded[name]}", flush=True)
    todo = [p for p in todo if p.environment not in excluded]
    earlier = []
    for path in args.carry:
        carried = study_report.read_report(path)
        problem = "is not a study report (the JSON that `engine study` writes)"
        if carried is not None:
            try:  # a report whose rows this version cannot read is refused now, not after the study has run
                study_markdown.to_markdown(carried)
            except (AttributeError, KeyError, TypeError, ValueError, IndexError) as err:
                carried, problem = None, f"is a study report this version cannot read ({type(err).__name__}: {err})"
        if carried is None:
            raise SpecError([("--carry", f"{printable(str(path))!r} {problem}")])
        earlier.append((carried, str(path)))
    if not args.report_only:
        from engine.running.pipeline import preflight

        for p in todo:
            if not _finished_already(args.store, p.spec.spec_hash):
                preflight(p.spec)
    store = _opened(args, Store(args.store, create=not args.report_only))
    out = args.out or args.study.with_suffix(".report.md")
    rc = 0
    if not args.report_only:

        def started(p, experiment_id: int, runs: bool) -> None:
            if runs:
                args.started_experiment = experiment_id  # an interrupt now leaves it cancelled, to resume
            verb = "running" if runs else "done already:"
            print(f"{p.environment} · {p.policy} (scale {p.scale:g}): experiment {experiment_id} {verb}", flush=True)

        with ProgressBars() as bars:
            try:
                studies.run_study(
                    spec,
                    store,
                    todo,
                    workers=args.workers,
                    backend=args.executor,
                    address=args.address,
                    on_start=started,
                    on_progress=bars.update,
                )
            except Cancelled:
                print("the study was cancelled; run it again to resume", file=sys.stderr)
                rc = 130
            except CurrigraphError as err:
                print(f"the study failed: {err}", file=sys.stderr)
                rc = 1
    root = studies.repository_root(args.study.resolve().parent)  # where the study's protocol file was found
    rep = study_report.report(spec, store, planned, source=str(args.study), root=root)
    replan = study_carry.Replan(
        tuple(spec.seeds),
        lambda env, seeds: {
            p.policy: p.spec.spec_hash for p in studies.expand(spec, scales, {env: list(seeds)}) if p.environment == env
        },
    )
    for carried, label in earlier:
        for line in study_carry.carry(rep, carried, label, replan):
            print(line)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(study_markdown.to_markdown(rep))
    out.with_suffix(".json").write_text(json.dumps(strict_json(rep), indent=1, allow_nan=False) + "\n")
    done = sum(e["status"] == "done" for e in rep["environments"])
    print(f"report: {out} and {out.with_suffix('.json')} ({done} of {len(rep['environments'])} environments done)")
    return rc


def _scale_args(values: list[str]) -> tuple[float, dict[str, float]]:
    """``--scale 0.1 --scale breakout=0.01`` as (0.1, {"breakout": 0.01}); refuses what is not a number."""
    default, overrides = 1.0, {}
    for text in values:
        name, _, number = text.rpartition("=")
        try:
            value = float(number)
        except ValueError:
            raise SpecError([("--scale", f"{text!r} is not allowed; give F or ENV=F, with F a number")]) from None
        if name:
            overrides[name] = value
        else:
            default = value
    return default, overrides


def cmd_password(args: argparse.Namespace) -> int:
    """Set the store's editor password: asked twice on a terminal, else the first line of standard input."""
    import getpass

    from engine.store.access import set_password
    from engine.store.database import Store

    store = _opened(args, Store(args.store))
    if sys.stdin.isatty():
        password = getpass.getpass("editor password: ")
        if getpass.getpass("again: ") != password:
            print("error: the two entries differ; nothing was changed", file=sys.stderr)
            return 2
    else:
        password = sys.stdin.readline().rstrip("\n")
    try:
        path = set_password(store.root, password)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"editor password set in {path} (scrypt hash, owner-only file)")
    return 0


def cmd_list(args: argparse.Namespace) -> int:
    from engine.store.database import Store

    rows = [
        {"id": e["id"], "name": e["name"], "status": lifecycle.shown_status(e), "created": iso(e["created"])}
        | ({"damaged": e["damaged"]} if e.get("damaged") else {})
        for e in _opened(args, Store(args.store, create=False)).experiments()
    ]
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            damaged = f"  [damaged: {r['damaged']}]" if r.get("damaged") else ""
            print(f"{r['id']:>4}  {r['status']:<10}  {r['created']}  {printable(r['name'])}{damaged}")
    return 0


def cmd_check(args: argparse.Namespace) -> int:
    from engine.store.check import check_store
    from engine.store.database import Store

    report = check_store(_opened(args, Store(args.store, create=False)), repair=args.repair)
    repaired = set(report.repaired)
    if args.json:
        rows = [
            {"where": p.where, "problem": p.what, "repairable": p.repairable, "repaired": p in repaired}
            for p in report.problems
        ]
        print(json.dumps({"clean": report.clean, "problems": rows}, indent=2))
        return 0 if report.clean else 1
    for p in report.problems:
        print(printable(("repaired: " if p in repaired else "") + str(p)))
    left = len(report.problems) - len(repaired)
    if not report.problems:
        print("the store is sound: pages, rows and model files all check out")
    elif not left:
        print(f"{len(repaired)} damaged row(s) dropped; resume the experiments marked failed to recompute them")
    else:
        fixable = sum(p.repairable for p in report.problems) - len(repaired)
        hint = f"; --repair drops the {fixable} that a run recomputes" if fixable else ""
        print(f"{left} problem(s) left{hint}")
    return 0 if report.clean else 1


def cmd_show(args: argparse.Namespace) -> int:
    from engine.reports.experiment import experiment_report
    from engine.store.database import Store

    report = experiment_report(_opened(args, Store(args.store, create=False)), args.experiment_id)
    if args.json:
        print(json.dumps(strict_json(report), indent=2, default=json_default, allow_nan=False))
        return 0
    print(f"experiment {report['id']}: {printable(report['name'])}  [{report['status']}]")
    params = {n: [float(v) for v in vs] for n, vs in (report["spec"].get("parameters") or {}).items()}
    if report["summary"].get("ordering"):
        rule = report["summary"].get("ordering_rule") or report["spec"].get("ordering", "experiment")
        print(f"  ordering ({rule}, the one the edges use): {ordering_text(report['summary']['ordering'])}")
    for seed in report["seeds"]:
        path = " -> ".join(str(tuple(c.values())) for c in seed["path"] or [])
        own = ""
        if seed.get("marginal_means") and params:  # the seed's own, from its marginal means, as Ordering shows
            from engine.method import planning

            means = {n: {float(v): m for v, m in seed["marginal_means"][n].items()} for n in params}
            own = f"own ordering {ordering_text(planning.order_by_means(params, means))}"
            if seed.get("ordering") and planning.order_by_means(params, means) != {
                n: [float(v) for v in vs] for n, vs in seed["ordering"].items()
            }:
                own += " (differs from the one its plan used)"
        print(f"  seed {seed['seed']}: {own or 'no ordering yet'}  path {path or '(not yet)'}")
    from engine.method.comparison import SUMMARY_FORMAT

    summary = report["summary"]
    if summary.get("format") == SUMMARY_FORMAT:
        from engine.method.comparison import design_cost_line, headlines

        for line in headlines(summary):
            print(f"  {line}")
        print(f"  {design_cost_line(summary)}")
    if report["error"]:
        print("  error:\n" + report["error"])
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from engine.running.pipeline import exported_curriculum
    from engine.store.database import Store

    store = _opened(args, Store(args.store, create=False))
    if args.tensorboard is not None:
        from engine.reports.event_files import write_event_files

        store.experiment(args.experiment_id)  # an unknown id is an error before any folder is made
        if args.tensorboard.exists() and (not args.tensorboard.is_dir() or any(args.tensorboard.iterdir())):
            raise SpecError([("--tensorboard", f"{str(args.tensorboard)!r} is not an empty folder; give a new one")])
        with _written("--tensorboard", args.tensorboard):
            written = write_event_files(store, args.experiment_id, args.tensorboard)
        print(f"{len(written)} runs written under {args.tensorboard}: tensorboard --logdir {args.tensorboard}")
        return 0
    text = exported_curriculum(store, args.experiment_id, args.seed).dumps(args.format)
    if args.out is None:
        sys.stdout.write(text)
    else:
        with _written("--out", args.out):
            args.out.write_text(text)
        print(f"curriculum written to {args.out}", file=sys.stderr)
    return 0


@contextlib.contextmanager
def _written(option: str, path: Path):
    """A file or folder the command writes at ``path``: one it cannot write is bad input naming ``option``."""
    from engine.store.database import is_disk_full

    try:
        yield
    except OSError as err:
        if is_disk_full(err):
            raise  # main says the disk is full
        reason = err.strerror or type(err).__name__
        raise SpecError(
            [(option, f"{printable(str(path))!r} cannot be written ({reason}); give a path you can write to")]
        ) from err


# --- plan -------------------------------------------------------------------------------


def cmd_plan(args: argparse.Namespace) -> int:
    from engine.inputs import decode_text, read_bounded, read_json_data
    from engine.method.plan_input import plan_from_input

    source = f"plan input {str(args.input)!r}"
    data = read_json_data(decode_text(read_bounded(args.input, "plan input"), source), source)
    print(json.dumps(plan_from_input(data), indent=2))
    return 0


# --- envs -------------------------------------------------------------------------------


def cmd_envs(args: argparse.Namespace) -> int:
    from engine.envs import families

    rows = [
        {
            "name": f.name,
            "gym_id": f.gym_id,
            "summary": f.summary,
            "target_reward": f.target_reward,
            "reward_floor": f.reward_floor,
            "algorithms": list(f.algorithms),
            "parameters": [
                {"name": p.name, "description": p.description, "default": p.default, "low": p.low, "high": p.high}
                for p in f.parameters
            ],
        }
        for f in families()
    ]
    from engine.envs.custom import PUBLISH_ERRORS

    if args.json:
        print(json.dumps(strict_json(rows), indent=2))
        return 0
    for reason in PUBLISH_ERRORS:
        print(f"warning: left out {reason}", file=sys.stderr)
    for r in rows:
        target = (
            "no default target reward" if math.isnan(r["target_reward"]) else f"target reward {r['target_reward']:g}"
        )
        print(f"{r['name']}  ({r['gym_id']}, {target}): {r['summary']}")
        for p in r["parameters"]:
            bounds = f"[{p['low']:g}, {p['high']:g}]"
            print(f"    {p['name']:<18} default {p['default']:<8g} range {bounds:<14} {p['description']}")
    return 0


# --- worker -----------------------------------------------------------------------------


def cmd_worker(args: argparse.Namespace) -> int:
    from engine.running.executors import Cancelled, make_executor
    from engine.running.launcher import acquire_worker_lock
    from engine.running.pipeline import preflight, run_experiment
    from engine.spec.model import ExperimentSpec
    from engine.store.database import Store

    store = _opened(args, Store(args.store))
    lock = acquire_worker_lock(store.root)  # held until this process ends; at most one worker per store
    if lock is None:
        print(f"another worker already serves {store.root}; exiting", file=sys.stderr)
        return 0
    print(f"worker {os.getpid()} serves {store.root}", file=sys.stderr, flush=True)

    def run_one(experiment_id: int) -> None:
        spec = ExperimentSpec.parse(store.experiment(experiment_id)["spec"])
        executor = make_executor(
            args.workers, args.executor or spec.executor, args.address or spec.ray_address, args.stall_seconds
        )
        try:
            preflight(spec, executor)
            run_experiment(spec, store, experiment_id, executor=executor)
        finally:
            executor.close()

    return lifecycle.serve(
        store, run_one, once=args.once, idle_exit=args.idle_exit, poll=args.poll, cancelled=Cancelled
    )


COMMANDS = {
    "run": cmd_run,
    "probe": cmd_probe,
    "study": cmd_study,
    "password": cmd_password,
    "list": cmd_list,
    "check": cmd_check,
    "show": cmd_show,
    "export": cmd_export,
    "plan": cmd_plan,
    "envs": cmd_envs,
    "worker": cmd_worker,
}
"""Each command's function, by the name ``engine.arguments.parser`` gives it."""
