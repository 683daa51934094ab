"""The bad-input fuzzers at a large budget, then through the real CLI: ``python -m benchmarks.fuzz_bench``.

A benchmark (a script, not a test). ``tests/test_bad_input.py`` runs the same properties
(``tests/fixtures/fuzz.py``) at 300 examples each on every ``make test``; this runs them at
``--examples`` each (default 5,000), with hypothesis seeded from ``--seed``, and keeps going
past a failure so that every failing input is counted and shown. The goal, from issue 22:
every malformed input exits 2 with a reason, no traceback, within 20 s and 4 GB, writing
nothing.

1. **In process**, for each fuzzer (spec mutations, plan mutations, spec files and plan files
   with bytes edited): how many inputs were accepted, refused, or failed (raised anything but
   the product's own errors), and the slowest one.
2. **Through the CLI**, a seeded sample of ``--cli`` of the refused inputs per fuzzer
   (default 100), written to files and run by ``engine run`` (specs, against a store that
   holds an experiment) or ``engine plan``, in one child process with 4 GB of address space
   and 20 s per case. Each must exit 2 with ``error: ...`` on stderr, no traceback, within
   20 s. (Accepted specs are not run: they would train.) The store's files must be
   byte-identical after.

``--write docs/benchmarks.md`` records the table under "## Bad-input fuzzing".
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import seed as hypothesis_seed

from benchmarks.render_bench import write_section
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.fixtures import fuzz
from tests.fixtures.bad_inputs import VALID_PLAN, VALID_SPEC

SECTION = "## Bad-input fuzzing"

FUZZERS: dict[str, tuple[object, Callable[[object], str], str]] = {
    "spec mutations": (fuzz.spec_mutations, lambda m: fuzz.check_spec(fuzz.mutated(VALID_SPEC, m)), "run"),
    "plan mutations": (fuzz.plan_mutations, lambda m: fuzz.check_plan(fuzz.mutated(VALID_PLAN, m)), "plan"),
    "spec files, bytes edited": (fuzz.text_mutations(fuzz.SPEC_TEXT), fuzz.check_spec_text, "run"),
    "plan files, bytes edited": (fuzz.text_mutations(fuzz.PLAN_TEXT), fuzz.check_plan_text, "plan"),
}
"""name: (strategy, in-process property, the CLI command that reads such an input)."""


def as_file_bytes(name: str, example: object) -> bytes | None:
    """An example as the bytes of the file the CLI reads (None where it cannot be written as YAML or JSON)."""
    if isinstance(example, bytes):
        return example
    data = fuzz.mutated(VALID_SPEC if name.startswith("spec") else VALID_PLAN, example)  # type: ignore[arg-type]
    try:
        if name.startswith("spec"):
            return yaml.safe_dump(data, sort_keys=False, allow_unicode=False).encode()
        return json.dumps(data).encode()
    except (yaml.YAMLError, TypeError, ValueError, OverflowError):
        return None


def run_in_process(name: str, examples: int, seed: int) -> dict:
    """Run one fuzzer; counts, failures and the refused examples (the CLI sample is drawn from them)."""
    strategy, check, _ = FUZZERS[name]
    counts = {"accepted": 0, "refused": 0}
    failures: list[str] = []
    seen: list[object] = []
    slowest = 0.0

    @hypothesis_seed(seed)
    @settings(
        max_examples=examples,
        deadline=None,
        database=None,
        derandomize=False,
        suppress_health_check=list(HealthCheck),
    )
    @given(example=strategy)
    def one(example):
        nonlocal slowest
        started = time.perf_counter()
        try:
            outcome = check(example)
            counts[outcome] += 1
        except Exception as err:  # a failure of the product: counted and shown, and the run goes on
            failures.append(f"{type(err).__name__}: {str(err)[:160]} on {str(example)[:200]}")
            outcome = "failed"
        slowest = max(slowest, time.perf_counter() - started)
        if outcome == "refused":
            seen.append(example)

    one()
    return {"counts": counts, "failures": failures, "seen": seen, "slowest": slowest}


def run_cli(name: str, seen: list[object], sample: int, seed: int, folder: Path, store: Path) -> dict:
    """Replay a seeded sample of the refused examples ``seen`` through the real CLI; each must exit 2 cleanly."""
    _, _, command = FUZZERS[name]
    chosen = random.Random(seed).sample(seen, min(sample, len(seen)))
    cases, wrong = [], []
    for i, example in enumerate(chosen):
        raw = as_file_bytes(name, example)
        if raw is None:
            continue
        path = folder / f"{command}-{name.split()[0]}-{i}.{'yaml' if command == 'run' else 'json'}"
        path.write_bytes(raw)
        cases.append([command, str(path), *(["--store", str(store)] if command == "run" else [])])
    results = fuzz.run_corpus(cases)
    for r in results:
        if not isinstance(r["rc"], int) or "Traceback" in r["stderr"]:
            wrong.append(f"{r['args'][1]}: {r['rc']} {r['stderr'][-300:]!r}")
        elif r["rc"] != 2 or not r["stderr"].startswith("error: "):
            wrong.append(f"{r['args'][1]}: exit {r['rc']}, {r['stderr'][:200]!r}")
        elif r["seconds"] > 20:
            wrong.append(f"{r['args'][1]}: {r['seconds']:.1f} s")
    return {
        "cases": len(cases),
        "wrong": wrong,
        "slowest": max((r["seconds"] for r in results), default=0.0),
        "exit 2": sum(r["rc"] == 2 for r in results),
    }


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print its table, and record it with ``--write`` (see ``--help``)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.fuzz_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--examples", type=int, default=5000, help="examples per fuzzer (default 5000)")
    parser.add_argument("--cli", type=int, default=100, help="examples per fuzzer replayed through the CLI")
    parser.add_argument("--seed", type=int, default=0, help="seed of hypothesis and of the CLI sample")
    parser.add_argument("--write", type=Path, help="record the table under '## Bad-input fuzzing' in this file")
    args = parser.parse_args(argv)
    if args.examples < 1 or args.cli < 0:
        parser.error("--examples must be at least 1 and --cli at least 0")
    started = time.perf_counter()
    rows, failures = [], []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        store = folder / "store"
        with Store(store) as s:  # a store that already holds an experiment: no refusal may touch it
            spec = ExperimentSpec.parse(VALID_SPEC)
            s.create_experiment(spec.to_dict(), spec.spec_hash, status="done")
        before = fuzz.files_of(store)
        for name in FUZZERS:
            print(f"{name}: {args.examples} examples…", file=sys.stderr, flush=True)
            got = run_in_process(name, args.examples, args.seed)
            cli = run_cli(name, got["seen"], args.cli, args.seed, folder, store) if args.cli else None
            failures += [f"{name} (in process): {f}" for f in got["failures"]]
            failures += [f"{name} (CLI): {w}" for w in (cli["wrong"] if cli else [])]
            rows.append(
                f"| {name} | {sum(got['counts'].values()) + len(got['failures']):,} | {got['counts']['accepted']:,} "
                f"| {got['counts']['refused']:,} | {len(got['failures'])} | {got['slowest'] * 1000:.0f} ms "
                + (
                    f"| {cli['cases']} | {cli['exit 2']} | {len(cli['wrong'])} | {cli['slowest']:.2f} s |"
                    if cli
                    else "| – | – | – | – |"
                )
            )
        unchanged = fuzz.files_of(store) == before
    elapsed = time.perf_counter() - started
    table = "\n".join(
        [
            "| fuzzer | examples | accepted | refused | failed | slowest | CLI cases | exit 2 | CLI failed "
            "| CLI slowest |",
            "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
            *rows,
        ]
    )
    print(table)
    print(f"\nthe store {'was not touched' if unchanged else 'CHANGED'}; {len(failures)} failure(s); {elapsed:.0f} s")
    for f in failures[:20]:
        print(f"- {f}")
    if args.write:
        protocol = (
            f"{args.examples:,} hypothesis examples per fuzzer (seed {args.seed}) checked in process, then a seeded "
            f"sample of {args.cli} refused inputs per fuzzer replayed through the real CLI (`engine run` for "
            "specs, against a store holding an experiment; `engine plan` for plan inputs) in one child "
            "process with 4 GB of address space and 20 s per case. A failure is any exception other than "
            "the product's own refusals in process, and in the CLI any exit but 2 with `error: …`, a "
            "traceback, or over 20 s. "
            f"The store was {'byte-identical afterwards' if unchanged else 'CHANGED'}; the whole run took "
            f"{elapsed:.0f} s on this machine. CI runs the same properties at 300 examples each."
        )
        failed = f"Failures: {len(failures)}." + "".join(f"\n- {f}" for f in failures[:20])
        write_section(args.write, SECTION, "benchmarks.fuzz_bench", argv, textwrap.fill(protocol, 100), table, failed)
    return 0 if not failures and unchanged else 1


if __name__ == "__main__":
    sys.exit(main())
