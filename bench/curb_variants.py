"""Screen variants of MPC_TTD_CURB on crowds disjoint from the evaluation grid.

The curb's design choices (what it bounds, how fast, and which instants count as "a collision
cannot be met") are tuned here, on a grid of another base seed (default 1: no crowd of the
committed results, which use seed 0), and only the chosen variant runs on the evaluation grid.
Each variant is registered as a strategy ``curb_<mode>_<speed>_m<margin>`` (in this process:
the run is serial) and run with the harness next to MPC_TTD (and MPC_PS unless
``--no-ps``). Prints, per policy: collisions, fast collisions (relative velocity >= 0.55 m/s),
the median robot speed at contact, the mean progress speed, and McNemar tests against MPC_TTD
and MPC_PS. Rows go to ``--out`` (resumable), so variants can be added run by run.

    python bench/curb_variants.py --out /tmp/curb --margins 0,0.15,0.3 [--k 15] [--seed 1]
                                  [--modes speed] [--speeds 0.1] [--placements below,last]
                                  [--no-ps] [--no-ttd]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

FAST = 0.55


def register(mode: str, speed: float, margin: float, placement: str, window: float = float("inf")) -> str:
    """Register the variant; ``placement`` "below": each ``curb@k`` right below ``collision@k``
    (the registered hierarchy), "above": each ``curb@k`` right above ``collision@k`` (a slow
    contact preferred to a fast avoidance at that instant), "first": all curbs in one level right
    below the walking constraints, above every collision level (MPC_TTD_GENTLE's hierarchy),
    "last": all curbs in one level below every collision level, right above the objectives (the
    curb then never trades any collision avoidance)."""
    from baselines.mpc.hierarchy import Hierarchy, time_to_danger_curb, time_to_danger_gentle
    from baselines.registry import Strategy, register_strategy, strategy_names

    name = (f"curb_{mode}_{speed:g}_m{margin:g}".replace(".", "p") + ("" if placement == "below" else f"_{placement}")
            + ("" if window == float("inf") else f"_w{window:g}".replace(".", "p")))
    if name in strategy_names():
        return name

    def hierarchy(horizon: int) -> Hierarchy:
        if placement == "below":
            return Hierarchy(name, time_to_danger_curb(horizon).levels)
        if placement == "above":  # slow first, avoid second: curb@k right above collision@k
            levels = (("walking", "stop"),)
            for k in range(1, horizon + 1):
                levels += ((f"curb@{k}",), (f"collision@{k}",))
            return Hierarchy(name, levels + (("objectives",),))
        if placement == "first":  # all curbs in one level above every collision level (MPC_TTD_GENTLE's)
            return Hierarchy(name, time_to_danger_gentle(horizon).levels)
        collisions = tuple((f"collision@{k}",) for k in range(1, horizon + 1))
        return Hierarchy(name, (("walking", "stop"),) + collisions + (("curb",), ("objectives",)))

    register_strategy(Strategy(name, hierarchy, f"MPC_TTD_CURB variant: {mode}, {speed:g} m/s, margin {margin:g} m",
                               {"curb_mode": mode, "curb_speed": speed, "curb_margin": margin,
                                "curb_window": window}))
    return name


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--k", type=int, default=15, help="crowds per condition")
    parser.add_argument("--seed", type=int, default=1, help="base seed of the screening grid (not 0)")
    parser.add_argument("--crowd-sizes", default="16,24,32")
    parser.add_argument("--position-errors", default="0.15,0.3")
    parser.add_argument("--velocity-errors", default="0.05,0.1")
    parser.add_argument("--modes", default="speed")
    parser.add_argument("--speeds", default="0.1")
    parser.add_argument("--margins", default="0")
    parser.add_argument("--placements", default="below", help="below (registered), above, first, last")
    parser.add_argument("--windows", default="inf", help="[s] curb only the instants this far ahead (inf: all)")
    parser.add_argument("--no-ps", action="store_true")
    parser.add_argument("--no-ttd", action="store_true")
    parser.add_argument("--report-only", action="store_true", help="only summarise the rows in --out")
    args = parser.parse_args()
    if args.seed == 0:
        raise SystemExit("--seed 0 is the evaluation grid's seed: screen on another one")

    from evaluation.harness import evaluate
    from evaluation.metrics import mcnemar
    from evaluation.results import load_results
    from evaluation.scenarios import paper_grid

    names = [] if args.no_ttd else ["mpc_ttd"]
    if not args.no_ps:
        names.append("mpc_ps")
    for mode in args.modes.split(","):
        for speed in (float(v) for v in args.speeds.split(",")):
            for margin in (float(v) for v in args.margins.split(",")):
                for placement in args.placements.split(","):
                    for window in (float(v) for v in args.windows.split(",")):
                        names.append(register(mode, speed, margin, placement, window))
    scenarios = paper_grid(args.k, args.seed, [int(v) for v in args.crowd_sizes.split(",")],
                           [float(v) for v in args.position_errors.split(",")],
                           [float(v) for v in args.velocity_errors.split(",")])
    if not args.report_only:
        evaluate(names, scenarios, preset="fine", out=args.out, executor="serial",
                 metadata={"base_seed": args.seed, "crowds_per_condition": args.k})
    df = load_results(Path(args.out) / "episodes.csv")
    ids = {s.id for s in scenarios}
    df = df[df["scenario"].isin(ids)]
    policies = list(dict.fromkeys(df["policy"]))
    print(f"{len(ids)} crowds (seed {args.seed}), fine preset")
    print(f"{'policy':<28} {'n':>4} {'coll':>5} {'fast':>5} {'v_robot@c':>9} {'progress':>8}  vs mpc_ttd      vs mpc_ps")
    for p in policies:
        d = df[df["policy"] == p]
        hit = d[d["collided"]]
        fast = int((hit["relative_velocity"] >= FAST).sum())
        cells = []
        for ref in ("mpc_ttd", "mpc_ps"):
            if ref in policies and ref != p:
                t = mcnemar(df, ref, p)
                cells.append(f"{t.only_a:>3}/{t.only_b:<3} p={t.p_value:<6.2g}")
            else:
                cells.append(" " * 16)
        print(f"{p:<28} {len(d):>4} {len(hit):>5} {fast:>5} {np.median(hit['robot_speed']) if len(hit) else np.nan:>9.3f} "
              f"{d['progress_speed'].mean():>8.3f}  {cells[0]} {cells[1]}")


if __name__ == "__main__":
    main()
