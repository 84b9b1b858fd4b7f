"""Agreement of the daqp and cascade backends on random MPC-size hierarchies, with a diagnosis.

Usage::

    python bench/lexagree.py [--count 200] [--seed 2023] [--problems FILE.npz]
                             [--cascade-option tol=1e-10 ...]

For each of ``--count`` problems ``mpc_like(default_rng(seed))`` (40-70 variables, 18 levels,
100-500 rows), both backends solve; the problem *agrees* when every level's violation norm matches,
``|d - c| <= 1e-6 |c| + 1e-8``. For a disagreement, at its first differing level ``j``, each
backend's cost is compared with ``level_optimum`` (level ``j``'s exact optimum with the upper levels
held at that backend's own point): a backend more than 1e-6 (relative) above it is *suboptimal*
there; if neither is, the two answers are each optimal given upper levels that differ within the
solvers' tolerances (DAQP's primal tolerance is 1e-9 on unit rows), and the hierarchy's
conditioning amplified that difference. Prints one line per disagreement and the counts.
``--problems`` takes recorded problems instead (the npz format of ``bench/lexsolve.py``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from baselines.lexls import LexError, solve
from baselines.lexls.check import level_optimum
from baselines.lexls.generate import mpc_like

RTOL, ATOL, GAP = 1e-6, 1e-8, 1e-6


def _value(text: str) -> object:
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"True": True, "False": False}.get(text, text)


def main() -> None:
    """Run the comparison."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=200)
    ap.add_argument("--seed", type=int, default=2023)
    ap.add_argument("--problems", default=None)
    ap.add_argument("--cascade-option", action="append", default=[], metavar="NAME=VALUE")
    args = ap.parse_args()
    options = {k: _value(v) for k, v in (o.split("=", 1) for o in args.cascade_option)}
    if args.problems:
        from lexsolve import load  # bench/ is on sys.path when this script runs

        problems = load(args.problems)
    else:
        rng = np.random.default_rng(args.seed)
        problems = [mpc_like(rng) for _ in range(args.count)]
    counts = {"agree": 0, "daqp failed": 0, "cascade failed": 0, "daqp suboptimal": 0,
              "cascade suboptimal": 0, "both suboptimal": 0, "amplified": 0}
    t_d, t_c = [], []
    for i, p in enumerate(problems):
        try:
            d = solve(p, "daqp")
        except LexError as exc:
            counts["daqp failed"] += 1
            print(f"{i:3d}: daqp failed: {exc}")
            continue
        try:
            c = solve(p, "cascade", **options)
        except LexError as exc:
            counts["cascade failed"] += 1
            print(f"{i:3d}: cascade failed: {exc}")
            continue
        t_d.append(d.solve_time)
        t_c.append(c.solve_time)
        err = np.abs(d.violation_norms - c.violation_norms) - (RTOL * np.abs(c.violation_norms) + ATOL)
        if err.max() <= 0.0:
            counts["agree"] += 1
            continue
        j = int(np.argmax(err > 0.0))
        gaps = []
        for s in (d, c):
            best = level_optimum(p, np.asarray(s.x), j)
            gaps.append((s.violation_norms[j] - best) / max(abs(best), ATOL))
        sub = [g > GAP for g in gaps]
        kind = ("both suboptimal" if all(sub) else "daqp suboptimal" if sub[0]
                else "cascade suboptimal" if sub[1] else "amplified")
        counts[kind] += 1
        rel = float(np.max(np.abs(d.violation_norms - c.violation_norms)
                           / (np.abs(c.violation_norms) + ATOL)))
        print(f"{i:3d}: level {j}: daqp {d.violation_norms[j]:.9g} (above its own optimum by "
              f"{gaps[0]:.1e}), cascade {c.violation_norms[j]:.9g} ({gaps[1]:.1e}); largest "
              f"relative difference over the levels {rel:.1e}: {kind}", flush=True)
    print(f"cascade options {options or 'defaults'}; {len(problems)} problems, "
          + (args.problems if args.problems else f"mpc_like, seed {args.seed}"))
    for k, v in counts.items():
        print(f"  {k:18s} {v}")
    if t_d:
        print(f"  median solve time: daqp {1e3 * np.median(t_d):.2f} ms, cascade "
              f"{1e3 * np.median(t_c):.1f} ms")


if __name__ == "__main__":
    t0 = time.perf_counter()
    main()
    print(f"  ({time.perf_counter() - t0:.0f} s)")
