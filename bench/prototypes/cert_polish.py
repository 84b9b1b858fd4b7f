"""Prototype: polish an answer level by level with the certificate's own held QP.

For each corpus problem: the MPC's backend answer, then for each level k from the top whose
certificate fails, x is replaced by ``check.level_minimiser``'s point (level k minimised over
the certificate's held set: the upper levels held at x to ``band`` (1 + |a x|), equalities
pinned), and the walk goes on down; finally ``certify`` on the polished x. Prints certified counts before and after.

    python bench/prototypes/cert_polish.py [--preset paper] [--rounds 1]
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))
from lexcorpus import load  # noqa: E402

from baselines.lexls import LexError, solve  # noqa: E402
from baselines.lexls.check import certify, level_minimiser  # noqa: E402


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--rounds", type=int, default=1)
    ap.add_argument("--band", type=float, default=1e-14)
    ap.add_argument("--all-levels", action="store_true", help="polish every level, not only uncertified")
    args = ap.parse_args()
    corpus = [(p, m) for p, m in load("tests/data/lexcorpus.npz") if m["preset"] == args.preset]
    before = after = 0
    spent = []
    for i, (problem, meta) in enumerate(corpus):
        x = solve(problem, backend="activeset").x
        c0 = certify(problem, x)
        ok0 = all(c.ok for c in c0)
        before += ok0
        t = time.perf_counter()
        for _ in range(args.rounds):
            for k, lev in enumerate(problem.levels):
                cost = lev.cost(x)
                if cost <= 1e-8:
                    continue
                try:
                    xk = level_minimiser(problem, x, k, band=args.band)
                except LexError:
                    continue
                if args.all_levels or lev.cost(xk) < cost * (1 - 1e-7):
                    x = xk
        spent.append(time.perf_counter() - t)
        c1 = certify(problem, x)
        ok1 = all(c.ok for c in c1)
        after += ok1
        bad = [c for c in c1 if not c.ok]
        print(f"{i:3d} {meta['strategy']:8s} before {ok0} after {ok1}"
              + (f"  first bad {bad[0].name} {bad[0].reason[:90]}" if bad else ""), flush=True)
    print(f"certified before {before}/{len(corpus)}, after {after}/{len(corpus)}; polish median "
          f"{np.median(spent)*1e3:.1f} ms")


if __name__ == "__main__":
    main()
