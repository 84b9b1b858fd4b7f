"""Record the lexicographic problems that MPC_PS and MPC_TTD solve in real episodes.

Runs zero-action ``CrowdWalk-v0`` episodes (the plain baselines) and keeps, for each strategy, the
problems of the steps that perceive at least ``--min-people`` people, in the npz format of
``bench/lexsolve.py``; then ``python bench/lexsolve.py --compare-backends --problems FILE`` times both backends on
exactly those problems.

    python bench/record_mpc_problems.py [--out bench/mpc_problems.npz] [--per-strategy 40]
"""

from __future__ import annotations

import argparse
import os
import sys

import gymnasium as gym
import numpy as np

import ttd_gym  # noqa: F401  (registers the environment)

sys.path.insert(0, os.path.dirname(__file__))
from lexsolve import save  # noqa: E402


def record(controller: str, preset: str, count: int, min_people: int, seed: int) -> list:
    problems: list = []
    env = gym.make("ttd_gym/CrowdWalk-v0", controller=controller, preset=preset, crowd_size=24,
                   position_error=0.15, velocity_error=0.05)
    inner = env.unwrapped.controller
    original = inner.build

    def build(state, zones, reference_velocity):  # type: ignore[no-untyped-def]
        out = original(state, zones, reference_velocity)
        if len(zones) >= min_people and len(problems) < count:
            problems.append(out[0])
        return out

    inner.build = build
    episode = 0
    while len(problems) < count and episode < 200:
        env.reset(seed=seed + episode)
        done = False
        while not done and len(problems) < count:
            _, _, terminated, truncated, _ = env.step(np.zeros(2, np.float32))
            done = terminated or truncated
        episode += 1
    return problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="bench/mpc_problems.npz")
    parser.add_argument("--per-strategy", type=int, default=40)
    parser.add_argument("--min-people", type=int, default=8)
    parser.add_argument("--preset", default="fine")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    problems = []
    for controller in ("mpc_ps", "mpc_ttd"):
        got = record(controller, args.preset, args.per_strategy, args.min_people, args.seed)
        sizes = [(p.n, sum(lev.m for lev in p.levels), len(p.levels)) for p in got]
        print(f"{controller}: {len(got)} problems, n = {min(s[0] for s in sizes)}-{max(s[0] for s in sizes)}, "
              f"rows = {min(s[1] for s in sizes)}-{max(s[1] for s in sizes)}, levels = "
              f"{min(s[2] for s in sizes)}-{max(s[2] for s in sizes)}")
        problems.extend(got)
    save(args.out, problems)
    print(f"saved {len(problems)} problems to {args.out}")


if __name__ == "__main__":
    main()
