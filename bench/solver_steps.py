"""Where the MPC's solve time goes, step class by step class (the ``sequential`` backend).

Runs ``ttd_gym/CrowdWalk-v0`` as a user runs it (16 people, perception errors 0.15 m / 0.05 m/s,
zero action, seeded crowds; the next seed after each episode) and records, for every MPC solve,
its wall time, the number of QPs it solved and the number of levels it had to solve by least
squares (levels that cannot be met). Prints, per configuration, the mean / p50 / p90 / p99 solve
time and a table of step classes: one QP (the merged attempt is feasible: every level met),
a few least-squares levels, many; with their share of steps and of the solve time. Use it to see
which steps a faster solver must make cheaper.

    python bench/solver_steps.py [--steps 500] [--controllers mpc_ttd,mpc_ps] [--presets fine]
                                 [--solver-options '{"prox_iter": 1}']
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

CLASSES = ((0, 0, "1 QP (every level met)"), (1, 2, "1-2 least-squares levels"),
           (3, 8, "3-8 least-squares levels"), (9, 10**6, ">= 9 least-squares levels"))


def record(controller: str, preset: str, steps: int, seed: int, options: dict) -> np.ndarray:
    """``(time [s], QPs, least-squares levels)`` of each MPC solve over ``steps`` env steps."""
    from _episodes import drive, user_env

    import baselines.mpc.controller as mpc_controller
    from baselines.registry import make_controller

    rows: list[tuple[float, int, int]] = []
    solve = mpc_controller.solve

    def timed(problem, **kwargs):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        solution = solve(problem, **kwargs)
        rows.append((time.perf_counter() - t, int(solution.extras.get("qps", solution.iterations)),
                     len(solution.extras.get("ls_levels", ()))))
        return solution

    mpc_controller.solve = timed
    try:
        ctrl = make_controller(controller, solver_options=options) if options else controller
        drive(user_env(ctrl, preset), steps, seed)
    finally:
        mpc_controller.solve = solve
    return np.asarray(rows, dtype=np.float64).reshape(-1, 3)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--seed", type=int, default=20)
    parser.add_argument("--controllers", default="mpc_ttd,mpc_ps")
    parser.add_argument("--presets", default="fine")
    parser.add_argument("--solver-options", default="{}", help="JSON options of the MPC's solver")
    args = parser.parse_args()
    options = json.loads(args.solver_options)
    for controller in args.controllers.split(","):
        for preset in args.presets.split(","):
            r = record(controller, preset, args.steps, args.seed, options)
            t = r[:, 0]
            print(f"{controller} {preset}" + (f" {options}" if options else "")
                  + f": {len(t)} solves, mean {1e3 * t.mean():.2f} ms, p50 {1e3 * np.median(t):.2f}, "
                  f"p90 {1e3 * np.quantile(t, 0.9):.2f}, p99 {1e3 * np.quantile(t, 0.99):.2f} ms")
            print(f"  {'class':<27} {'steps':>6} {'share':>6} {'ms each':>8} {'QPs':>5} {'time share':>10}")
            for lo, hi, label in CLASSES:
                m = (r[:, 2] >= lo) & (r[:, 2] <= hi)
                if not m.any():
                    continue
                print(f"  {label:<27} {int(m.sum()):>6} {m.mean():>6.1%} {1e3 * t[m].mean():>8.2f} "
                      f"{r[m, 1].mean():>5.1f} {t[m].sum() / t.sum():>10.1%}")


if __name__ == "__main__":
    main()
