"""The command line's options: every command of ``python -m engine``, its arguments and their help.

``engine.cli`` runs them; this module only says what each command takes.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Mapping
from pathlib import Path

__all__ = ["parser"]


def parser(commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> argparse.ArgumentParser:
    """The command line's options; each command runs ``commands[its name]`` (``engine.cli``'s ``cmd_*``)."""
    top = argparse.ArgumentParser(prog="python -m engine", description="Currigraph: automatic curriculum design.")
    sub = top.add_subparsers(dest="command", required=True)

    def store_arg(p: argparse.ArgumentParser) -> None:
        p.add_argument("--store", type=Path, default=None, help="store folder (default $CURRIGRAPH_STORE or ./runs)")

    def executor_args(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--executor", choices=("local", "ray"), default=None, help="where jobs run (default: the spec's executor)"
        )
        p.add_argument(
            "--address", default=None, help="the Ray cluster to join, e.g. 10.0.0.1:6379 (with --executor ray)"
        )
        p.add_argument(
            "--stall-seconds",
            type=float,
            default=None,
            help="stop a job silent this long (default $CURRIGRAPH_STALL_SECONDS or 300; 0: never)",
        )

    p = sub.add_parser("run", help="run (or resume) the whole pipeline of a spec")
    p.add_argument("spec", type=Path, help="a YAML or JSON spec file")
    store_arg(p)
    p.add_argument("--workers", type=int, default=None, help="parallel worker processes (default: one per core)")
    executor_args(p)
    p.add_argument(
        "--dry-run", action="store_true", help="print the plan (trainings, env steps, time, memory); run nothing"
    )
    p.add_argument(
        "--yes", action="store_true", help="start a run even where it is estimated over a week or the machine's memory"
    )
    p.set_defaults(func=commands["run"])

    p = sub.add_parser(
        "probe",
        help="time a few seconds of a spec's training on this machine, so that its first estimate is measured",
        description="Times each trainer the spec's estimate has no measured pace for, and keeps the pace in the "
        "store; stored trainings replace it once there are some.",
    )
    p.add_argument("spec", type=Path, help="a YAML or JSON spec file")
    store_arg(p)
    p.add_argument("--seconds", type=float, default=3.0, help="seconds each timed training lasts (default 3)")
    p.add_argument("--workers", type=int, default=None, help="the workers the run will have (default: one per core)")
    p.set_defaults(func=commands["probe"])

    p = sub.add_parser(
        "study", help="run (or resume) a study: one experiment per environment and policy, then its report"
    )
    p.add_argument("study", type=Path, help="a YAML study file, e.g. studies/thesis.yaml")
    store_arg(p)
    p.add_argument(
        "--scale",
        action="append",
        default=[],
        metavar="F or ENV=F",
        help="multiply every budget by F (default 1); ENV=F sets one environment's scale; repeatable",
    )
    p.add_argument(
        "--seeds",
        action="append",
        default=[],
        metavar="ENV=N or ENV=A-B",
        help="run ENV on the study's first N seeds only, or on its seeds A to B (one part of a study run in parts:"
        " --carry the earlier parts' reports and the parts' seeds are reported together)",
    )
    p.add_argument("--only", action="append", default=[], metavar="ENV", help="run only these environments")
    p.add_argument("--report-only", action="store_true", help="write the report from the store; train nothing")
    p.add_argument(
        "--carry",
        action="append",
        default=[],
        type=Path,
        metavar="REPORT.json",
        help="environments this store has not run are taken from this earlier report, where it planned them"
        " the same way (a part whose store is gone); repeatable, the first that has one wins",
    )
    p.add_argument(
        "--out", type=Path, default=None, help="the report's Markdown (default STUDY.report.md; JSON beside it)"
    )
    p.add_argument("--workers", type=int, default=None, help="parallel worker processes (default: one per core)")
    executor_args(p)
    p.set_defaults(func=commands["study"])

    p = sub.add_parser("password", help="set the editor password of a team dashboard (read from standard input)")
    store_arg(p)
    p.set_defaults(func=commands["password"])

    p = sub.add_parser("list", help="the experiments in the store, newest first")
    store_arg(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands["list"])

    p = sub.add_parser(
        "check",
        help="check the store's pages, rows and model files; --repair drops what a run recomputes",
        description="Exit 0 when nothing is wrong (or everything wrong was repaired), 1 when something is left.",
    )
    store_arg(p)
    p.add_argument("--repair", action="store_true", help="drop damaged rows and model files that a run recomputes")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands["check"])

    p = sub.add_parser("show", help="everything about one experiment")
    p.add_argument("experiment_id", type=int)
    store_arg(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands["show"])

    p = sub.add_parser("export", help="one seed's designed curriculum, to train along in your own code")
    p.add_argument("experiment_id", type=int)
    store_arg(p)
    p.add_argument("--seed", type=int, default=None, help="whose curriculum (default the experiment's first seed)")
    p.add_argument("--format", choices=("yaml", "json"), default="yaml")
    p.add_argument("--out", type=Path, default=None, help="write to this file (default: standard output)")
    p.add_argument(
        "--tensorboard",
        type=Path,
        default=None,
        metavar="DIR",
        help="write every run's curves as TensorBoard event files",
    )
    p.set_defaults(func=commands["export"])

    p = sub.add_parser("plan", help="plan only, from rewards you supply (no training)")
    p.add_argument("input", type=Path, help="JSON with parameters, train_rewards and optional evaluations")
    p.set_defaults(func=commands["plan"])

    p = sub.add_parser("envs", help="the registered environments and their parameters")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=commands["envs"])

    p = sub.add_parser("worker", help="run queued experiments from the store (the dashboard starts this)")
    store_arg(p)
    p.add_argument("--workers", type=int, default=None)
    executor_args(p)
    p.add_argument("--once", action="store_true", help="exit when no experiment is queued")
    p.add_argument("--poll", type=float, default=2.0, help="seconds between looks for queued work")
    p.add_argument("--idle-exit", type=float, default=60.0, help="exit after this many idle seconds (0: never)")
    p.set_defaults(func=commands["worker"])
    return top
