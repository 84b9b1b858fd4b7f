"""Time of the MPC's problem building and of its solve, per step, in this checkout and another.

Runs seeded ``ttd_gym/CrowdWalk-v0`` episodes (zero action, ``--preset``, ``--crowd-size``
people, perception errors 0.15 m / 0.05 m/s) and times, at every MPC step, the controller's
``build`` (the lexicographic problem from the state) and the ``solve`` call that follows it (the
default backend, with the solution's violations). Round by round each configuration runs once
in this checkout and once in ``--reference``, each in a fresh process (interleaved, so that both
pay the same machine load, the order alternating), in process CPU time (``time.process_time``: less sensitive than
wall time to other processes on a loaded machine); prints the median and 99th percentile of both times per checkout
and the ratios reference / this.

    python bench/build_solve.py --reference /work/ref [--steps 300] [--rounds 3]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np
from _episodes import run_worker  # (this directory's module)

HERE = os.path.dirname(os.path.abspath(__file__))


def worker(controller: str, preset: str, steps: int, crowd_size: int, seed: int) -> dict:
    """Run ``steps`` env steps; the build and solve CPU time of each MPC step [s]."""
    from _episodes import drive, user_env

    import baselines.mpc.controller as mod

    build_times: list[float] = []
    solve_times: list[float] = []
    build, solve = mod.MPCController.build, mod.solve

    def timed_build(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        t = time.process_time()
        out = build(self, *args, **kwargs)
        build_times.append(time.process_time() - t)
        return out

    def timed_solve(*args, **kwargs):  # type: ignore[no-untyped-def]
        t = time.process_time()
        out = solve(*args, **kwargs)
        solve_times.append(time.process_time() - t)
        return out

    mod.MPCController.build = timed_build  # type: ignore[method-assign]
    mod.solve = timed_solve  # type: ignore[assignment]
    drive(user_env(controller, preset, crowd_size), steps, seed)
    return {"build": build_times, "solve": solve_times,
            "root": os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(mod.__file__))))}


def run_in(root: str, controller: str, args: argparse.Namespace) -> dict:
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", "--controller", controller,
           "--preset", args.preset, "--steps", str(args.steps), "--crowd-size", str(args.crowd_size),
           "--seed", str(args.seed)]
    return run_worker(cmd, root)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", default="/work/ref", help="the checkout compared against")
    parser.add_argument("--steps", type=int, default=300, help="env steps per controller and round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--crowd-size", type=int, default=16)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="fine")
    parser.add_argument("--controllers", default="mpc_ttd,mpc_ps")
    parser.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--controller", default="mpc_ttd", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        print(json.dumps(worker(args.controller, args.preset, args.steps, args.crowd_size, args.seed)))
        return
    here = os.path.dirname(HERE)
    controllers = args.controllers.split(",")
    results: dict = {}
    for round_ in range(args.rounds):
        for controller in controllers:
            # the order alternates round by round: whichever runs first in a round ran 2-6 %
            # slower in CPU time on this host (the same code as both checkouts)
            order = (("this", here), ("reference", args.reference))
            for label, root in order if round_ % 2 == 0 else order[::-1]:
                r = run_in(root, controller, args)
                acc = results.setdefault((controller, label), {"build": [], "solve": []})
                acc["build"] += r["build"]
                acc["solve"] += r["solve"]
    print(f"CrowdWalk-v0 {args.preset}, {args.crowd_size} people, perception errors 0.15 m / 0.05 m/s, "
          f"{args.steps} steps x {args.rounds} rounds, interleaved; CPU time per MPC step [ms]")
    head = (f"{'controller':<8} {'checkout':<10} {'build p50':>9} {'build p99':>9} "
            f"{'solve p50':>9} {'solve p99':>9}")
    print(head)
    print("-" * len(head))
    for controller in controllers:
        stats = {}
        for label in ("this", "reference"):
            r = results[(controller, label)]
            b, s = 1e3 * np.asarray(r["build"]), 1e3 * np.asarray(r["solve"])
            stats[label] = (np.median(b), np.percentile(b, 99), np.median(s), np.percentile(s, 99))
            print(f"{controller:<8} {label:<10} " + " ".join(f"{v:>9.3f}" for v in stats[label]))
        ratio = np.asarray(stats["reference"]) / np.asarray(stats["this"])
        print(f"{controller:<8} {'ref/this':<10} " + " ".join(f"{v:>8.2f}x" for v in ratio))


if __name__ == "__main__":
    main()
