"""Prototype (not the solver): the best starting set level 0 could be given, on recorded calls.

MPC_PS's level 0 (walking, collision, settling tail, stop) takes ~30 iterations an ``activeset``
kernel call, one row joining or leaving the model at a time. A starting set closer to the
optimum's (for example the previous step's rows at a bound, mapped through the shift) would cut
that only as far as the *best* starting set does. This measures that bound: each recorded call
is solved for its level 0 alone, and the rows violated or within ``--tol`` (relative) of a bound
at that optimum are put into level 0's first model (a *hot* first step from the call's own
``x0``; where that step cannot move, the plain classification takes over). No set carried from
another step can be closer to the optimum's than this one.

The variant is made from this checkout's kernel source by replacing fixed anchors (refused with
the missing anchor where the kernel moved). Calls are recorded as ``bench/kernel_profile.py``
records them (16 people, the paper's perception errors, zero action, seeded crowds), with every
level solved (the controller's ``stop_above`` off). It prints level 0's iterations and ms a call
with the plain and the hot start (best of ``--rounds``), whether the optima agree, and how much
of the gap to the optimum one hot step leaves.

    python bench/prototypes/level0_hot.py [--steps 600] [--tol 1e-9] [--controller mpc_ps]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
KERNEL = os.path.join(ROOT, "baselines", "lexls", "_activeset_kernel.py")


def variant(source: str) -> str:
    """The kernel's source whose ``solve`` takes ``hot`` (per row: 0, -1 or +1, the rows put into
    level 0's first model at that side), ``nlev`` (the levels to solve) and ``cap0`` (level 0's
    iteration cap; 0: the kernel's own)."""
    from kernel_profile import replace_anchors

    return replace_anchors(source.replace("cache=True", "cache=False"), [
        ("          max_iter: int, gram_tol: float, stop_above: float) -> tuple:",
            "          max_iter: int, gram_tol: float, stop_above: float, hot, nlev, cap0) -> tuple:"),
        ("    for lev in range(L):\n        s0 = starts[lev]\n",
            "    for lev in range(L):\n        if lev >= nlev:\n            break\n        s0 = starts[lev]\n"),
        ("        cap = max_iter * (mk + n) + 50\n        it = 0\n",
            "        hot_on = False\n"
            "        if lev == 0 and hot.size == m:\n"
            "            for i in range(mk):\n"
            "                if vst[i] == 0 and hot[s0 + i] != 0:\n"
            "                    vst[i] = hot[s0 + i]\n"
            "                    hot_on = True\n"
            "        cap = max_iter * (mk + n) + 50\n"
            "        if lev == 0 and cap0 > 0:\n"
            "            cap = cap0\n"
            "        it = 0\n"),
        ("                moved = alpha * pn > 1e-15 * (1.0 + xn)\n",
            "                moved = alpha * pn > 1e-15 * (1.0 + xn)\n"
            "                if hot_on and not moved:  # the hot step cannot move: the plain classification\n"
            "                    hot_on = False\n"
            "                    for i in range(mk):\n"
            "                        vst[i] = -1 if axl[i] < lol[i] else (1 if axl[i] > upl[i] else 0)\n"
            "                    continue\n"
            "                hot_on = False\n"),
    ], "level0_hot")


def cost0(call: tuple, x: np.ndarray) -> float:
    """Level 0's cost ``sum (w v)^2`` at ``x``."""
    A, lo, up, w, starts = call[:5]
    a, b = starts[0], starts[1]
    ax = A[a:b] @ x
    v = ax - np.clip(ax, lo[a:b], up[a:b])
    return float(np.sum((w[a:b] * v) ** 2))


def hot_set(call: tuple, x: np.ndarray, tol: float) -> np.ndarray:
    """The rows of level 0 violated or within ``tol (|a| |x| + 1)`` of a bound at ``x``."""
    A, lo, up, _w, starts = call[:5]
    h = np.zeros(A.shape[0], np.int64)
    ax = A @ x
    eps = tol * (np.linalg.norm(A, axis=1) * np.linalg.norm(x) + 1.0)
    for i in range(starts[0], starts[1]):
        if np.isfinite(lo[i]) and ax[i] < lo[i] + eps[i]:
            h[i] = -1
        elif np.isfinite(up[i]) and ax[i] > up[i] - eps[i]:
            h[i] = 1
    return h


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600, help="fine env steps to record")
    parser.add_argument("--tol", type=float, default=1e-9, help="'at a bound', relative")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--controller", default="mpc_ps")
    args = parser.parse_args()
    if min(args.steps, args.rounds) < 1 or not args.tol > 0:
        parser.error(f"--steps and --rounds must be >= 1 and --tol > 0, got {args.steps}, {args.rounds}, {args.tol}")
    sys.path.insert(0, ROOT)
    sys.path.insert(0, os.path.dirname(HERE))
    from kernel_profile import module_from_source, record

    calls = [c[:-1] + (np.inf,) for c in record(args.controller, "fine", args.steps)]
    if not calls:
        raise SystemExit(f"level0_hot: no kernel call in {args.steps} {args.controller} steps")
    none = np.zeros(0, np.int64)
    with tempfile.TemporaryDirectory() as workdir, open(KERNEL) as f:
        mod = module_from_source(variant(f.read()), "level0_hot_kernel", workdir)
        optima = [mod.solve(*c, none, 1, 0)[0] for c in calls]
        hots = [hot_set(c, x, args.tol) for c, x in zip(calls, optima, strict=True)]
        best = {"plain": np.inf, "hot": np.inf}
        outs: dict[str, list] = {}
        for _round in range(args.rounds):
            for label in best:
                t0 = time.perf_counter()
                outs[label] = [mod.solve(*c, h if label == "hot" else none, 1, 0)
                               for c, h in zip(calls, hots, strict=True)]
                best[label] = min(best[label], time.perf_counter() - t0)
        n = len(calls)
        it = {k: np.mean([o[3][0] for o in v]) for k, v in outs.items()}
        c_plain = np.array([cost0(c, o[0]) for c, o in zip(calls, outs["plain"], strict=True)])
        c_hot = np.array([cost0(c, o[0]) for c, o in zip(calls, outs["hot"], strict=True)])
        worse = int(np.sum(c_hot > c_plain * (1 + 1e-6) + 1e-12))
        # the gap one hot step leaves (the cap: 2 iterations, the hot one and its successor's test)
        left = []
        for c, h, x in zip(calls, hots, optima, strict=True):
            f0, f1, fs = cost0(c, c[5]), cost0(c, mod.solve(*c, h, 1, 2)[0]), cost0(c, x)
            if f0 > fs:
                left.append((f1 - fs) / (f0 - fs))
        q = np.quantile(left, [0.1, 0.5, 0.9]) if left else [np.nan] * 3
        print(f"{args.controller} fine: {n} kernel calls in {args.steps} env steps; level 0 alone, best of "
              f"{args.rounds}: plain {best['plain'] / n * 1e3:.3f} ms/call, {it['plain']:.1f} iterations; hot "
              f"{best['hot'] / n * 1e3:.3f} ms/call, {it['hot']:.1f} iterations ({best['plain'] / best['hot']:.2f}x)")
        print(f"  hot set: median {np.median([np.count_nonzero(h) for h in hots]):.0f} rows; level 0's cost "
              f"higher with the hot start on {worse} of {n} calls (1e-6 relative); the gap one hot step leaves: "
              f"median {q[1]:.1%} (10-90 %: {q[0]:.1%}-{q[2]:.1%})")


if __name__ == "__main__":
    main()
