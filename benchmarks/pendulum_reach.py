"""Can the study's pendulum target be swung up at all? ``python -m benchmarks.pendulum_reach``.

A check of the study's design, not of a learner. Pendulum-v1 clips the angular velocity at
``max_speed`` = 8 rad/s and the torque at 2 N·m. With θ from upright, θ̈ = (3g / 2l) sin θ +
(3 / m l²) u, so the energy E = ½θ̇² + (3g / 2l)(cos θ − 1) is 0 at rest upright and −3g/l at
rest below. After the clip at the bottom E is at most 32 − 3g/l, and the torque adds at most
(6 / m l²)·π on the way up, so from below the top is out of reach of any controller where

    32 − 3g/l + 6π / (m l²) < 0        (the bound; l = 1 in the study)

To check the bound with a real controller rather than trust it, each combination is played by an
energy-pumping controller (full torque along θ̇ while E < 0, the textbook swing-up) that hands over to
a PD hold within 0.35 rad of upright, from ``EPISODES`` seeded random starts of the product's own
environment (``engine.envs``); it reports the mean return and the share of episodes above the
target reward T (−200). Where the bound is negative, only the starts already near upright can do it.
``--write docs/benchmarks.md`` records the table.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import yaml

from benchmarks.render_bench import write_section
from engine.envs import get_family
from engine.method import planning

ROOT = Path(__file__).resolve().parent.parent
SECTION = "## Can the study's pendulum target be reached at all?"
EPISODES = 100
MAX_SPEED, MAX_TORQUE = 8.0, 2.0


def bound(g: float, m: float, length: float = 1.0) -> float:
    """The most energy a swing from below can end the ascent with (``32 − 3g/l + 6π/(m l²)``): < 0, out of reach.

    >>> round(bound(10.0, 1.0), 1), round(bound(18.0, 1.8), 1)
    (20.8, -11.5)
    """
    return MAX_SPEED**2 / 2 - 3 * g / length + 2 * math.pi * 3 * MAX_TORQUE / (2 * m * length**2)


def swing_up(values: Mapping[str, float], seed: int) -> float:
    """One episode's return under the energy-pumping controller with a PD hold near upright."""
    env = get_family("pendulum").make(dict(values))
    raw = env.unwrapped
    env.reset(seed=seed)
    a = 3 * raw.g / (2 * raw.l)
    b = 3 / (raw.m * raw.l**2)
    total, done = 0.0, False
    while not done:
        th, thdot = raw.state
        th = (th + math.pi) % (2 * math.pi) - math.pi
        energy = 0.5 * thdot**2 + a * (math.cos(th) - 1)
        if abs(th) < 0.35 and abs(thdot) < 3.0:  # near upright: hold it
            u = -((a + 10) * th + 4 * thdot) / b
        else:  # pump: full torque along the motion while short of the top's energy
            u = MAX_TORQUE * (np.sign(thdot * -energy) or 1.0)
        _, reward, terminated, truncated, _ = env.step(np.array([np.clip(u, -MAX_TORQUE, MAX_TORQUE)], np.float32))
        total += float(reward)
        done = terminated or truncated
    env.close()
    return total


def measure(parameters: Mapping[str, list[float]], target_reward: float, episodes: int = EPISODES) -> list[dict]:
    """Every combination of ``parameters``: its bound, the controller's mean return and its share above T."""
    names = list(parameters)
    rows = []
    for combo in planning.combinations(parameters):
        values = planning.as_dict(names, combo)
        returns = np.array([swing_up(values, seed) for seed in range(episodes)])
        rows.append(
            {
                "values": values,
                "bound": bound(values["g"], values["m"], values.get("l", 1.0)),
                "mean": float(returns.mean()),
                "above_target": float((returns > target_reward).mean()),
            }
        )
    return rows


def table(rows: list[dict], target_reward: float) -> str:
    lines = [
        f"| g | m | bound 32 − 3g + 6π/m | controller's mean return | episodes above T = {target_reward:g} |",
        "|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        v = r["values"]
        lines.append(
            f"| {v['g']:g} | {v['m']:g} | {r['bound']:+.1f} | {r['mean']:.1f} | {100 * r['above_target']:.0f} % |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.pendulum_reach", description=__doc__.split("\n")[0])
    parser.add_argument("--study", type=Path, default=ROOT / "studies" / "thesis.yaml", help="the study file")
    parser.add_argument("--write", type=Path, help=f"record the table under {SECTION!r} in this file")
    args = parser.parse_args(argv)
    env = yaml.safe_load(args.study.read_text())["environments"]["pendulum"]
    target = get_family("pendulum").target_reward
    text = table(measure(env["parameters"], target), target)
    print(text)
    if args.write:
        protocol = (
            f"Every combination of the pendulum values in `{args.study.relative_to(ROOT)}`, played by a hand-made "
            f"swing-up controller (energy pumping at full torque, a PD hold near upright) from {EPISODES} seeded "
            "random starts of the product's environment. The bound is the most energy a swing from below can "
            "have at the top (Pendulum-v1 clips the speed at 8 rad/s and the torque at 2 N·m): below 0, no "
            "controller swings up from below, and only starts already near upright reach T."
        )
        write_section(args.write, SECTION, "benchmarks.pendulum_reach", argv, protocol, text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
