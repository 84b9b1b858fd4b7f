"""Compare two result directories episode by episode (the same scenarios, e.g. two solvers).

For every (policy, scenario) present in both ``episodes.csv``: does the collision outcome agree,
how much did the collision time move, and are the other deterministic columns identical. Prints
one markdown table per policy: both collide / neither / only the old / only the new, the
collision-time shift among episodes where both collide (median, 95th percentile of |shift|, how
many within 1 ms), and how many episodes are identical in every deterministic column.

    python bench/compare_results.py OLD_DIR NEW_DIR
"""

from __future__ import annotations

import argparse
import math

import numpy as np
import pandas as pd

SKIP = {"wall_time", "settings", "solver_retries", "solver_failures"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old")
    parser.add_argument("new")
    args = parser.parse_args()
    old = pd.read_csv(f"{args.old}/episodes.csv")
    new = pd.read_csv(f"{args.new}/episodes.csv")
    keys = ["policy", "scenario"]
    both = old.merge(new, on=keys, suffixes=("_old", "_new"))
    if both.empty:
        raise SystemExit(f"no (policy, scenario) in both {args.old} and {args.new}")
    columns = [c for c in old.columns if c in new.columns and c not in SKIP and c not in keys]
    print(f"{args.old} vs {args.new}: {len(both)} paired episodes\n")
    print("| policy | episodes | both collide | neither | only old | only new | "
          "time shift median / p95 abs [s] | within 1 ms | identical rows |")
    print("|---|---|---|---|---|---|---|---|---|")
    for policy, g in both.groupby("policy"):
        co, cn = g["collided_old"].astype(bool), g["collided_new"].astype(bool)
        bc = g[co & cn]
        shift = (bc["collision_time_new"] - bc["collision_time_old"]).to_numpy()
        same = 0
        for _, row in g.iterrows():
            same += all(_same(row[f"{c}_old"], row[f"{c}_new"]) for c in columns)
        med = f"{np.median(shift):+.3f} / {np.percentile(np.abs(shift), 95):.3f}" if shift.size else "-"
        within = int(np.sum(np.abs(shift) <= 1e-3))
        print(f"| {policy} | {len(g)} | {int((co & cn).sum())} | {int((~co & ~cn).sum())} | "
              f"{int((co & ~cn).sum())} | {int((~co & cn).sum())} | {med} | {within} / {shift.size} | "
              f"{same} |")
    for policy, g in both.groupby("policy"):
        co, cn = g["collided_old"].astype(bool), g["collided_new"].astype(bool)
        print(f"\n{policy}: collision rate {co.mean():.4f} (old) -> {cn.mean():.4f} (new) on the "
              f"same {len(g)} scenarios; mean speed {g['mean_speed_old'].mean():.4f} -> "
              f"{g['mean_speed_new'].mean():.4f} m/s; fallbacks per episode "
              f"{g['fallbacks_old'].mean():.2f} -> {g['fallbacks_new'].mean():.2f}")


def _same(a: object, b: object) -> bool:
    if isinstance(a, float) or isinstance(b, float):
        try:
            fa, fb = float(a), float(b)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return str(a) == str(b)
        return (math.isnan(fa) and math.isnan(fb)) or fa == fb
    return str(a) == str(b)


if __name__ == "__main__":
    main()
