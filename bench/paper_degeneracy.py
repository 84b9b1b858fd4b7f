"""Why `paper` corpus answers are not certified: the near-null directions of the upper levels.

For each problem of the corpus (``tests/data/lexcorpus.npz``) of one preset and strategy, solve
it with a backend and certify the answer (``baselines.lexls.check.certify``: each level within
1e-6 relative + 1e-8 absolute of its optimum given the upper levels). For an uncertified answer,
take the first uncertified level ``k`` and the rows of levels ``0..k-1`` that are active at the
answer (at a band edge within 1e-9 relative, or violated; weighted), and print the singular
values of that matrix between 1e-12 and 1e-5 of its largest, each with the two variables that
carry its right singular vector (``p7x``: the CoP at instant 7 on x; ``s3y``: footstep 3 on y).
Such a direction is one the upper levels fix only to ~1e-10 of their cost, while the level below
depends on it at order 1: its optimum given "the upper levels held" then depends on how tightly
they are held (docs/solver.md, "Which variables span the valley").

    python bench/paper_degeneracy.py [--strategy mpc_ttd] [--preset paper] [--backend activeset]
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import Counter

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from lexcorpus import load  # noqa: E402

from baselines.lexls import LexError, solve  # noqa: E402
from baselines.lexls.check import active_rows, certify, near_null  # noqa: E402


def variable_names(n: int, horizon: int = 16) -> list[str]:
    """Names of the MPC's variables (``baselines.mpc.model.Layout``: CoPs, then footsteps)."""
    steps = (n - 2 * horizon) // 2
    return ([f"p{k + 1}{'xy'[a]}" for a in (0, 1) for k in range(horizon)]
            + [f"s{m + 1}{'xy'[a]}" for a in (0, 1) for m in range(steps)])


def describe(problem, x: np.ndarray, k: int) -> tuple[int, list[tuple[float, str, str]]]:
    """(active rows of levels ``0..k-1`` at ``x``, [(relative singular value, variable,
    variable)]) from :func:`baselines.lexls.check.near_null`, the variables by name."""
    names = variable_names(problem.n)
    active = active_rows(problem, x, k).shape[0]
    return active, [(d.sigma, names[d.variables[0]], names[d.variables[1]])
                    for d in near_null(problem, x, k)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--corpus", default="tests/data/lexcorpus.npz")
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--strategy", default="mpc_ttd")
    parser.add_argument("--backend", default="activeset")
    args = parser.parse_args()
    certified = failed = 0
    first_level: Counter = Counter()
    carriers: Counter = Counter()
    with_small = no_optimum = uncertified = 0
    for i, (problem, meta) in enumerate(load(args.corpus)):
        if meta["preset"] != args.preset or meta["strategy"] != args.strategy:
            continue
        try:
            x = solve(problem, backend=args.backend).x
        except LexError as error:
            failed += 1
            print(f"{i:4d} failed: {error}")
            continue
        bad = [c for c in certify(problem, x) if not c.ok]
        if not bad:
            certified += 1
            continue
        uncertified += 1
        c = bad[0]
        nrows, small = describe(problem, x, c.level)
        first_level[c.name.split("@")[0]] += 1
        no_optimum += c.optimum is None
        with_small += bool(small)
        if small:
            carriers[small[0][1]] += 1
        rel = "certificate QP failed" if c.optimum is None else f"{(c.cost - c.optimum) / c.optimum:.1e} above"
        dirs = ", ".join(f"{s:.1e} ({a}, {b})" for s, a, b in small[:3]) or "none"
        print(f"{i:4d} level {c.level} {c.name}: {rel}; active rows {nrows}; "
              f"small singular values: {dirs}")
    print(f"{args.preset} {args.strategy} ({args.backend}): {certified} certified, {uncertified} not, {failed} failed")
    print(f"first uncertified level: {dict(first_level)}; certificate QP failed on {no_optimum}")
    print(f"with a singular value in (1e-12, 1e-5) of the largest: {with_small} of {uncertified}; "
          f"the smallest's main variable: {dict(carriers.most_common())}")


if __name__ == "__main__":
    main()
