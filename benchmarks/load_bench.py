"""Ten viewers at once: ``python -m benchmarks.load_bench [--users 10] [--seconds 60] [--client protocol|browser]``.

A bounded load test on loopback only. It fills a temporary store with a synthetic
finished 256-combination experiment and queues a real one for a worker to train, starts
the dashboard, then measures side by side in one run:

1. one user alone browsing every page of the 256-combination experiment, in turn;
2. the worker training alone, in env steps per second of wall time;
3. ``--users`` users browsing every page for ``--seconds`` while the worker trains.

Two kinds of user. ``protocol`` (the default) speaks Streamlit's own websocket protocol, as
a load generator such as locust would: each page load fetches the page's HTML, opens a new
session, asks for the page's script run and reads every message until the run has finished,
so it times the server's side of a page load; all users share one client process. A page
whose script raised is an error. ``browser`` runs a headless chromium per user (in
processes of their own) and times the page as drawn, as the render benchmark does; on a
small machine those browsers take the server's cores.

It prints p50 and p95 page-ready times and errors for 1 and 3, and the worker's throughput
in 2 and 3 with their ratio. Every loop is bounded in count and time, and stops by itself.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing
import os
import statistics
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

from benchmarks import render_bench as rb
from engine.spec import ExperimentSpec
from engine.store import Store
from tests.conftest import TINY_SPEC
from tests.fixtures.browser import CHROMIUM, CHROMIUM_ARGS
from tests.fixtures.server import streamlit_server
from tests.fixtures.synthetic import add_synthetic_experiment

PAGES = ("experiments", "setup", "runs", "ordering", "graph", "curves", "report", "compare")
TRAIN = {**TINY_SPEC, "name": "trained while viewers browse", "parameters": {"g": [10.0, 12.0, 14.0, 16.0]}}
TRAIN = {**TRAIN, "grid": {"timesteps": 4096, "last_episodes": 2}, "seeds": list(range(40)), "trainer": "sb3"}
"""160 SB3 trainings of 4,096 steps, one at a time (the batched trainer would finish them all at once): enough
that the queue outlasts both windows, short enough that dozens finish in each."""


def urls(app: str, exp: int) -> list[tuple[str, str]]:
    """(page kind, URL) for every page of experiment ``exp``."""
    out = []
    for page in PAGES:
        path = "" if page == "experiments" else page
        query = f"experiments={exp}" if page == "compare" else f"experiment={exp}"
        out.append((page, f"{app}/{path}?{query}"))
    return out


def ready_time(context, url: str, kind: str, timeout: float) -> float:
    """Seconds until the page is ready (script done, main content drawn), timed as the render benchmark does."""
    page = context.new_page()
    try:
        page.add_init_script(rb.PROBE.replace("WANT", json.dumps({"kind": kind, "nodes": 256, **rb.PAGES[kind]})))
        page.goto(url, wait_until="commit", timeout=timeout * 1000)
        page.wait_for_function("() => window.__bench && window.__bench.ready !== undefined", timeout=timeout * 1000)
        return page.evaluate("window.__bench.ready") / 1000
    finally:
        page.close()


def browse(app: str, exp: int, seconds: float, max_loads: int, out: multiprocessing.Queue) -> None:
    """One user: load every page in turn, in one chromium of its own, until ``seconds`` or ``max_loads`` pass."""
    from playwright.sync_api import sync_playwright

    results = []
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        context = browser.new_context(viewport={"width": 1400, "height": 900})
        deadline = time.monotonic() + seconds
        loads = 0
        while time.monotonic() < deadline and loads < max_loads:
            for kind, url in urls(app, exp):
                if time.monotonic() >= deadline:
                    break
                try:
                    ready = ready_time(context, url, kind, timeout=30.0)
                    results.append((kind, ready, None))
                except Exception as err:  # a page that does not get ready in 30 s is an error of the test
                    results.append((kind, None, f"{type(err).__name__}: {str(err)[:120]}"))
                loads += 1
        browser.close()
    out.put(results)


async def protocol_load(app: str, page: str, query: str, timeout: float) -> float:
    """Seconds to load one page as Streamlit's frontend does: its HTML, a new session, the script run to its end.

    Raises ``RuntimeError`` if the page's script raised (an exception element) or the page was not found.
    """
    import websockets
    from streamlit.proto.BackMsg_pb2 import BackMsg
    from streamlit.proto.ForwardMsg_pb2 import ForwardMsg

    began = time.perf_counter()
    path = "" if page == "experiments" else page

    def fetch_html() -> None:
        with urllib.request.urlopen(f"{app}/{path}?{query}", timeout=timeout) as response:
            response.read()

    await asyncio.to_thread(fetch_html)
    stream = app.replace("http://", "ws://") + "/_stcore/stream"
    rerun = ForwardMsg.ScriptFinishedStatus.Value("FINISHED_EARLY_FOR_RERUN")
    async with (
        asyncio.timeout(max(0.0, timeout - (time.perf_counter() - began))),  # the whole load, HTML included
        websockets.connect(stream, subprotocols=["streamlit"], max_size=None) as ws,
    ):
        ask = BackMsg()
        ask.rerun_script.query_string = query
        ask.rerun_script.page_name = path
        await ws.send(ask.SerializeToString())
        while True:
            msg = ForwardMsg()
            msg.ParseFromString(await ws.recv())
            kind = msg.WhichOneof("type")
            if kind == "page_not_found":
                raise RuntimeError(f"page {page!r} not found")
            if kind == "delta" and msg.delta.new_element.WhichOneof("type") == "exception":
                raise RuntimeError(f"the page raised: {msg.delta.new_element.exception.message[:120]}")
            if kind == "script_finished" and msg.script_finished != rerun:  # st.rerun: the page goes on
                return time.perf_counter() - began


def protocol_users(app: str, exp: int, n: int, seconds: float, max_loads: int = 1000, think: float = 0.0) -> list:
    """``n`` protocol users, each loading every page in turn until ``seconds`` or ``max_loads`` pass.

    ``think``: seconds a user reads each page before loading the next (0: at once).
    """

    async def one() -> list:
        results, loads = [], 0
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline and loads < max_loads:
            for kind, url in urls(app, exp):
                if time.monotonic() >= deadline:
                    break
                query = url.split("?", 1)[1]
                try:
                    results.append((kind, await protocol_load(app, kind, query, timeout=30.0), None))
                except Exception as err:  # a page that raised or took over 30 s is an error
                    results.append((kind, None, f"{type(err).__name__}: {str(err)[:120]}"))
                loads += 1
                await asyncio.sleep(think)
        return results

    async def everyone() -> list:
        return [r for rs in await asyncio.gather(*(one() for _ in range(n))) for r in rs]

    return asyncio.run(everyone())


def protocol_crowd(app: str, exp: int, n: int, seconds: float, think: float, out: multiprocessing.Queue) -> None:
    """``protocol_users`` in a process of its own, results into ``out``."""
    out.put(protocol_users(app, exp, n, seconds, think=think))


def browser_crowd(app: str, exp: int, n: int, seconds: float, think: float, out: multiprocessing.Queue) -> None:
    """``n`` chromium users, each in a process of its own, results into ``out``."""
    out.put(users(app, exp, n, seconds))


def users(app: str, exp: int, n: int, seconds: float) -> list[tuple[str, float | None, str | None]]:
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=browse, args=(app, exp, seconds, 1000, queue)) for _ in range(n)]
    for p in procs:
        p.start()
    results = []
    for _ in procs:
        results += queue.get(timeout=seconds + 120)
    for p in procs:
        p.join(timeout=30)
        if p.is_alive():
            p.kill()
    return results


def throughput(store_root: Path, seconds: float) -> float:
    """Env steps per second of wall time that the worker's finished trainings add over ``seconds``."""

    def steps() -> int:
        with Store(store_root) as s:
            return int(
                s._db.execute("SELECT COALESCE(SUM(timesteps), 0) FROM trainings WHERE seconds > 0").fetchone()[0]
            )

    start_steps, start = steps(), time.monotonic()
    time.sleep(seconds)
    return (steps() - start_steps) / (time.monotonic() - start)


def summary(results) -> dict:
    ready = sorted(r for _, r, e in results if e is None)
    q = statistics.quantiles(ready, n=20) if len(ready) >= 2 else [float("nan")] * 19
    return {
        "loads": len(results),
        "errors": sum(e is not None for _, _, e in results),
        "p50": statistics.median(ready) if ready else float("nan"),
        "p95": q[18],
        "first errors": [f"{kind}: {e}" for kind, _, e in results if e][:3],
        "by page": {
            k: statistics.median(r for kk, r, e in results if kk == k and e is None)
            for k in PAGES
            if any(kk == k and e is None for kk, _, e in results)
        },
    }


def main() -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.load_bench", description=__doc__.split("\n")[0])
    parser.add_argument("--users", type=int, default=10)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--window", type=float, default=60.0, help="seconds over which the worker's rate is taken")
    parser.add_argument("--client", choices=("protocol", "browser"), default="protocol")
    parser.add_argument("--think", type=float, default=0.0, help="protocol users: seconds spent on each page")
    args = parser.parse_args()
    crowd_of = protocol_crowd if args.client == "protocol" else browser_crowd
    with tempfile.TemporaryDirectory(prefix="load_bench_") as tmp:
        root = Path(tmp) / "store"
        with Store(root) as store:
            big = add_synthetic_experiment(store, 4, 4, scope="edges")
            spec = ExperimentSpec.parse(TRAIN)
            store.create_experiment(spec.to_dict(), spec.spec_hash, status="queued")
        with streamlit_server(rb.ROOT / "app.py", root, Path(tmp) / "app.log") as app:
            for kind, url in urls(app, big):  # warm the server's imports and caches
                asyncio.run(protocol_load(app, kind, url.split("?", 1)[1], timeout=60.0))
            if args.client == "browser":
                from playwright.sync_api import sync_playwright

                with sync_playwright() as p:
                    browser = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
                    context = browser.new_context()
                    for kind, url in urls(app, big):
                        rb.load(context, url, kind, 256, timeout=60.0)
                    browser.close()
            alone = (
                protocol_users(app, big, 1, args.seconds, think=args.think)
                if args.client == "protocol"
                else users(app, big, 1, args.seconds)
            )
            env = {**os.environ, "PYTHONPATH": str(rb.ROOT), "CURRIGRAPH_STORE": str(root)}
            worker = subprocess.Popen(
                [sys.executable, "-m", "engine", "worker", "--store", str(root), "--workers", "1", "--idle-exit", "5"],
                cwd=rb.ROOT,
                env=env,
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            try:
                time.sleep(15)  # the worker's start-up and its first training
                rate_alone = throughput(root, args.window)
                ctx = multiprocessing.get_context("spawn")
                queue = ctx.Queue()
                crowd_proc = ctx.Process(target=crowd_of, args=(app, big, args.users, args.seconds, args.think, queue))
                crowd_proc.start()
                rate_busy = throughput(root, min(args.window, args.seconds))
                crowd = queue.get(timeout=args.seconds + 180)
                crowd_proc.join(timeout=30)
            finally:
                worker.terminate()
                worker.wait(timeout=30)
    one, many = summary(alone), summary(crowd)
    think = f", {args.think:g} s on each page" if args.client == "protocol" else ""
    print(f"client: {args.client}{think}; {os.cpu_count()} CPUs")
    print(f"{'':<28} {'loads':>6} {'errors':>7} {'p50 s':>7} {'p95 s':>7}")
    print(f"{'one user alone':<28} {one['loads']:>6} {one['errors']:>7} {one['p50']:>7.2f} {one['p95']:>7.2f}")
    label = f"{args.users} users at once"
    print(f"{label:<28} {many['loads']:>6} {many['errors']:>7} {many['p50']:>7.2f} {many['p95']:>7.2f}")
    print(
        f"worker alone {rate_alone:,.0f} env steps/s; with {args.users} viewers {rate_busy:,.0f} "
        f"({rate_busy / rate_alone:.2f} of alone)"
        if rate_alone
        else "worker: no training finished in the window"
    )
    for label, result in (("alone", one), ("crowd", many)):
        print(f"{label}: median ready by page:", ", ".join(f"{k} {v:.2f} s" for k, v in result["by page"].items()))
        for e in result["first errors"]:
            print(f"{label} error:", e)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
