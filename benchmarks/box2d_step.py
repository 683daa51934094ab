"""Box2D in the batched trainer: how much of a batch's time is the environments' Python loop, and
whether stepping them in two processes (gymnasium's ``AsyncVectorEnv``, or one pipe per half) beats
the loop on this machine's 2 cores.

For lunar_lander and bipedal_walker, with the study's settings (``studies/thesis.yaml``: 4
environments per agent, 256-step rollouts, the zoo's other settings), each row runs in a fresh
process, one after the other, in this one run:

- ``batch, 1 worker``: ``batched.train_batch`` of ``AGENTS`` agents on one core, with the time
  spent in ``LoopBatchEnv.step`` (the environments) measured apart from the rest (the update);
- ``batch, 2 workers``: two such batches at once, one per core, as the pipeline runs them with
  ``--workers 2`` (its run stages make one batch per worker): both cores busy;
- ``loop``: the ``AGENTS × 4`` environments stepped one by one with random actions in one process;
- ``AsyncVectorEnv``: the same environments, one subprocess each (gymnasium's own, shared memory);
- ``2 pipes``: the same environments split in two halves, each stepped by its own subprocess;
- ``loop, 2 at once`` / ``2 pipes, 2 at once``: two of those at the same time, as two workers
  would step them.

Steps/s are environment steps per second, summed over the processes of a row. Each row runs
``--repeat`` times (default 3) in rounds, and the best is shown, since the machine is shared.

Run: ``python -m benchmarks.box2d_step`` (about 5 minutes)
"""

from __future__ import annotations

import argparse
import multiprocessing
import platform
import time
from pathlib import Path

import numpy as np

from engine.envs import get_family

FAMILIES = ("lunar_lander", "bipedal_walker")
AGENTS = 10
N_ENVS = 4
N_STEPS = 256
ROLLOUTS = 3
RANDOM_STEPS = 400  # per environment, for the stepping rows


def _combinations(environment: str, n: int) -> list[dict]:
    """``n`` combinations of the family's first two parameters, around their defaults (as the study's grid)."""
    p0, p1 = get_family(environment).parameters[:2]
    return [{p0.name: p0.default, p1.name: p1.default + 0.1 * i * (p1.high - p1.default)} for i in range(n)]


def _envs(environment: str) -> list:
    family = get_family(environment)
    return [family.make(c) for c in _combinations(environment, AGENTS) for _ in range(N_ENVS)]


def _actions(space, n: int, rng) -> np.ndarray:
    if hasattr(space, "n"):
        return rng.integers(0, space.n, n)
    return rng.uniform(space.low, space.high, (n, *space.shape)).astype(np.float32)


def _train(environment: str) -> dict:
    """One batch of ``AGENTS`` agents; the seconds in the environments' step apart from the rest."""
    import torch

    from engine.training import batched_envs
    from engine.training.batched import train_batch

    torch.set_num_threads(1)
    spent = [0.0]
    step = batched_envs.LoopBatchEnv.step

    def timed(self, actions):
        began = time.perf_counter()
        try:
            return step(self, actions)
        finally:
            spent[0] += time.perf_counter() - began

    batched_envs.LoopBatchEnv.step = timed
    hp = {**get_family(environment).hyperparameters["PPO"], "n_steps": N_STEPS}
    combos = _combinations(environment, AGENTS)
    began = time.perf_counter()
    train_batch(environment, combos, list(range(AGENTS)), hp, N_ENVS, ROLLOUTS * N_STEPS * N_ENVS)
    seconds = time.perf_counter() - began
    return {"steps": AGENTS * ROLLOUTS * N_STEPS * N_ENVS, "seconds": seconds, "env_seconds": spent[0]}


def _loop(environment: str) -> dict:
    envs = _envs(environment)
    for i, e in enumerate(envs):
        e.reset(seed=i)
    rng = np.random.default_rng(0)
    space = envs[0].action_space
    began = time.perf_counter()
    for _ in range(RANDOM_STEPS):
        for e, a in zip(envs, _actions(space, len(envs), rng), strict=True):
            _, _, term, trunc, _ = e.step(a)
            if term or trunc:
                e.reset()
    return {"steps": RANDOM_STEPS * len(envs), "seconds": time.perf_counter() - began}


def _make_one(environment: str, combination: dict):
    return lambda: get_family(environment).make(combination)


def _async(environment: str) -> dict:
    import gymnasium as gym

    combos = [c for c in _combinations(environment, AGENTS) for _ in range(N_ENVS)]
    vec = gym.vector.AsyncVectorEnv([_make_one(environment, c) for c in combos], shared_memory=True)
    vec.reset(seed=0)
    rng = np.random.default_rng(0)
    began = time.perf_counter()
    for _ in range(RANDOM_STEPS):
        vec.step(_actions(vec.single_action_space, len(combos), rng))
    seconds = time.perf_counter() - began
    vec.close()
    return {"steps": RANDOM_STEPS * len(combos), "seconds": seconds}


def _half(conn, environment: str, combinations: list[dict]) -> None:
    """A subprocess that steps its half of the environments on each batch of actions it is sent."""
    family = get_family(environment)
    envs = [family.make(c) for c in combinations]
    for i, e in enumerate(envs):
        e.reset(seed=i)
    while True:
        actions = conn.recv()
        if actions is None:
            return
        out = []
        for e, a in zip(envs, actions, strict=True):
            o, r, term, trunc, _ = e.step(a)
            if term or trunc:
                o, _ = e.reset()
            out.append((o, r, term, trunc))
        conn.send(out)


def _pipes(environment: str) -> dict:
    context = multiprocessing.get_context("fork")
    combos = [c for c in _combinations(environment, AGENTS) for _ in range(N_ENVS)]
    halves = [combos[: len(combos) // 2], combos[len(combos) // 2 :]]
    conns, procs = [], []
    for half in halves:
        mine, theirs = context.Pipe()
        p = context.Process(target=_half, args=(theirs, environment, half), daemon=True)
        p.start()
        conns.append(mine)
        procs.append(p)
    space = get_family(environment).make({}).action_space
    rng = np.random.default_rng(0)
    began = time.perf_counter()
    for _ in range(RANDOM_STEPS):
        actions = _actions(space, len(combos), rng)
        conns[0].send(actions[: len(halves[0])])
        conns[1].send(actions[len(halves[0]) :])
        for c in conns:
            c.recv()
    seconds = time.perf_counter() - began
    for c in conns:
        c.send(None)
    for p in procs:
        p.join()
    return {"steps": RANDOM_STEPS * len(combos), "seconds": seconds}


SECTION = "## Box2D in the batched trainer: the environments' loop"
PROTOCOL = (
    "Each row in fresh processes, one after the other, in one run (see `benchmarks/box2d_step.py`): a batch of "
    f"{AGENTS} agents trained by `batched.train_batch` with the study's settings, alone and two at once (as "
    "`--workers 2` runs them), with the share of its time in `LoopBatchEnv.step`; and the same "
    f"{AGENTS * N_ENVS} environments stepped with random actions by a loop, by gymnasium's `AsyncVectorEnv` (one "
    "subprocess each) and by two subprocesses (one per half), alone and two at once."
)
KINDS = {"batch": _train, "loop": _loop, "AsyncVectorEnv": _async, "2 pipes": _pipes}
ROWS = (
    ("batch, 1 worker", "batch", 1),
    ("batch, 2 workers", "batch", 2),
    ("loop", "loop", 1),
    ("AsyncVectorEnv", "AsyncVectorEnv", 1),
    ("2 pipes", "2 pipes", 1),
    ("loop, 2 at once", "loop", 2),
    ("2 pipes, 2 at once", "2 pipes", 2),
)


def _call(kind: str, environment: str, out) -> None:
    out.put(KINDS[kind](environment))


def measure(kind: str, environment: str, at_once: int) -> dict:
    """``at_once`` fresh processes running ``kind`` together: steps/s summed, and the batch's env share.

    Plain processes, not a pool's (a pool's are daemons, which may not start the subprocesses
    that ``AsyncVectorEnv`` and the pipes need)."""
    context = multiprocessing.get_context("spawn")
    out = context.Queue()
    procs = [context.Process(target=_call, args=(kind, environment, out)) for _ in range(at_once)]
    for p in procs:
        p.start()
    results = [out.get() for _ in procs]
    for p in procs:
        p.join()
    out = {"steps_per_s": sum(r["steps"] / r["seconds"] for r in results)}
    if kind == "batch":
        out["env_share"] = sum(r["env_seconds"] for r in results) / sum(r["seconds"] for r in results)
    return out


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--families", nargs="*", default=list(FAMILIES))
    parser.add_argument("--repeat", type=int, default=3, help="rounds over every row; each row's best is shown")
    parser.add_argument("--write", type=Path, help="replace this benchmark's section of a Markdown file")
    args = parser.parse_args(argv)
    lines = [
        f"Machine: {platform.node() or 'this machine'}, {multiprocessing.cpu_count()} CPUs. "
        f"{AGENTS} agents × {N_ENVS} environments, {N_STEPS}-step rollouts, best of {args.repeat} round(s).",
        "",
        "| environment | row | steps/s | × loop | environments' share of the batch |",
        "|---|---|---:|---:|---:|",
    ]
    for environment in args.families:
        best: dict[str, dict] = {}
        for _ in range(args.repeat):
            for name, kind, at_once in ROWS:
                r = measure(kind, environment, at_once)
                if name not in best or r["steps_per_s"] > best[name]["steps_per_s"]:
                    best[name] = r
        loop = best["loop"]["steps_per_s"]
        for name, _, _ in ROWS:
            r = best[name]
            share = f"{r['env_share']:.0%}" if "env_share" in r else ""
            row = f"| {environment} | {name} | {r['steps_per_s']:,.0f} | {r['steps_per_s'] / loop:.2f}× | {share} |"
            lines.append(row)
            print(row, flush=True)
    if args.write:
        from benchmarks.render_bench import write_section

        write_section(args.write, SECTION, "benchmarks.box2d_step", argv, PROTOCOL, "\n".join(lines))


if __name__ == "__main__":
    main()
