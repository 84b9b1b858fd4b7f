"""Benchmark the lexls backends on the same problems.

Usage::

    python bench/lexsolve.py [--count 50] [--seed 0] [--problems FILE.npz] [--cascade-solver proxqp]
                             [--levels 18] [--ideal-warm]

Problems are random MPC-like hierarchies (``baselines.lexls.generate.mpc_like``) unless
``--problems`` names an npz file of recorded problems, with, for problem ``i`` (``i = 0, 1, ...``):

``A_i`` (m, n) stacked rows of all levels; ``lower_i``, ``upper_i`` (m,) bounds (+-inf allowed);
``weights_i`` (m,) row weights; ``bp_i`` (P,) int cumulative row counts per level (DAQP's
``break_points``: level k is rows ``bp[k-1]:bp[k]``, last entry = m).

Prints, per backend, median and p95 solve time per problem, the speed ratio, the failures, and the
largest difference in per-level violation norm between the backends. ``--levels L`` keeps only the
problems with ``L`` levels. ``--ideal-warm`` also times DAQP started from each problem's *own
optimal* working set (its nonzero multipliers, as ``sense`` flags): the best any active-set warm
start across MPC steps could do.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from baselines.lexls import LexError, LexProblem, solve
from baselines.lexls.generate import mpc_like


def load(path: str) -> list[LexProblem]:
    """Load problems from the npz format described in the module docstring."""
    data = np.load(path)
    out = []
    i = 0
    while f"A_{i}" in data:
        out.append(LexProblem.from_stacked(data[f"A_{i}"], data[f"lower_{i}"], data[f"upper_{i}"],
                                           data[f"weights_{i}"], data[f"bp_{i}"]))
        i += 1
    return out


def save(path: str, problems: list[LexProblem]) -> None:
    """Save problems in the npz format described in the module docstring."""
    arrays = {}
    for i, p in enumerate(problems):
        A, lo, up, w, bp = p.stacked()
        arrays.update({f"A_{i}": A, f"lower_{i}": lo, f"upper_{i}": up, f"weights_{i}": w, f"bp_{i}": bp})
    np.savez(path, **arrays)


def main() -> None:
    """Run the benchmark."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--problems", default=None)
    ap.add_argument("--cascade-solver", default="quadprog")
    ap.add_argument("--levels", type=int, default=None)
    ap.add_argument("--ideal-warm", action="store_true")
    args = ap.parse_args()
    if args.problems:
        problems = load(args.problems)
    else:
        rng = np.random.default_rng(args.seed)
        problems = [mpc_like(rng) for _ in range(args.count)]
    if args.levels is not None:
        problems = [p for p in problems if len(p) == args.levels]
        if not problems:
            raise SystemExit(f"no problem has {args.levels} levels")
    times: dict[str, list[float]] = {"daqp": [], "cascade": []}
    c_times: list[float] = []
    warm: list[tuple[float, float, float]] = []  # (cold, warm) best-of-5 C-call s, level diff
    fails = {"daqp": 0, "cascade": 0}
    worst = 0.0
    for p in problems:
        sols = {}
        for b in times:
            opts = {"qp_solver": args.cascade_solver} if b == "cascade" else {}
            t0 = time.perf_counter()
            try:
                sols[b] = solve(p, b, **opts)
            except LexError:
                fails[b] += 1
                continue
            times[b].append(time.perf_counter() - t0)
            if b == "daqp":
                c_times.append(sols[b].extras["daqp_solve_time"])
        if args.ideal_warm and "daqp" in sols:
            warm.append(_ideal_warm(p))
        if len(sols) == 2:
            d, c = sols["daqp"].violation_norms, sols["cascade"].violation_norms
            worst = max(worst, float(np.max(np.abs(d - c) / (1e-8 + np.abs(c)))))
    print(f"{len(problems)} problems, n {min(p.n for p in problems)}-{max(p.n for p in problems)}, "
          f"rows {min(p.m for p in problems)}-{max(p.m for p in problems)}, {len(problems[0])} levels")
    med = {}
    for b, t in times.items():
        if t:
            med[b] = float(np.median(t))
            print(f"{b:8s} median {1e3 * med[b]:9.3f} ms  p95 {1e3 * np.percentile(t, 95):9.3f} ms  "
                  f"failures {fails[b]}")
        else:
            print(f"{b:8s} all {fails[b]} failed")
    if len(med) == 2:
        print(f"speed ratio cascade/daqp (medians): {med['cascade'] / med['daqp']:.1f}x")
    print(f"largest relative difference of a level's violation norm: {worst:.3g}")
    if c_times:
        print(f"daqp: median {1e3 * np.median(c_times):.3f} ms inside DAQP's C call")
    if warm:
        w = np.array(warm)
        print(f"daqp C call, best of 5: cold {1e3 * np.median(w[:, 0]):.3f} ms, from its own optimal "
              f"working set {1e3 * np.median(w[:, 1]):.3f} ms (medians); largest relative level "
              f"difference warm vs cold {np.max(w[:, 2]):.2g}")


def _ideal_warm(p: LexProblem) -> tuple[float, float, float]:
    """DAQP's C-call time cold and from the problem's own optimal working set (best of 5 each)."""
    import daqp

    from baselines.lexls.daqp_ import build

    A, up, lo, bp = build(p)
    best_cold = best_warm = np.inf
    for _ in range(5):
        x, _f, flag, info = daqp.solve(None, None, A, up, lo, None, bp)
        best_cold = min(best_cold, info["solve_time"])
    lam = np.asarray(info["lam"])
    sense = np.zeros(len(up), dtype=np.intc)
    sense[lam != 0] = 1  # ACTIVE
    sense[lam < 0] |= 2  # at the lower bound
    for _ in range(5):
        xw, _f, flag_w, info_w = daqp.solve(None, None, A, up, lo, sense, bp)
        best_warm = min(best_warm, info_w["solve_time"])
    if flag_w not in (1, 2):
        return best_cold, best_warm, np.inf
    n = p.n
    a = np.array([lev.cost(x[:n]) for lev in p.levels])
    b = np.array([lev.cost(xw[:n]) for lev in p.levels])
    return best_cold, best_warm, float(np.max(np.abs(a - b) / (1e-8 + np.abs(a))))


if __name__ == "__main__":
    main()
