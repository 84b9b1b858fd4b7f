"""Prototype (not the solver): MPC_PS's level 0 without the pivoted QR, measured on recorded calls.

MPC_PS's level 0 (walking, collision, settling tail, stop) is ~70 % of an ``activeset`` kernel
call (``--upto 1`` times it alone), and its model steps fall back on the pivoted QR because the
violated rows are exactly rank deficient (the settling tail's collision rows span 4 dimensions,
docs/solver.md). This variant tries, where the Gram matrix's Cholesky fails and the level has no
minimum-norm term, a slightly regularised Gauss-Newton step instead: ``(B^T B + mu I) u = -B^T r``
with ``mu = --mu`` times the largest diagonal entry; where that step would stop the level (its
predicted decrease below the kernel's thresholds), the exact step (the pivoted QR) decides, so
the level ends on the same test as the kernel's.

The variant is made from this checkout's kernel source by replacing fixed anchors (refused with
the missing anchor where the kernel moved). Calls are recorded as ``bench/kernel_profile.py``
records them (16 people, the paper's perception errors, zero action, seeded crowds), then both
kernels replay them, interleaved, best of ``--rounds``; the answers are compared and certified
(``baselines.lexls.check.certify``, the corpus test's tolerances) on every ``--certify-every``-th
call. It prints ms per call, the ratio, how far the answers move and how many certify.

    python bench/prototypes/level0_step.py [--steps 600] [--paper-steps 100] [--mu 1e-12]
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
    """The kernel's source with the regularised step (its ``solve`` takes ``lm_mu`` and the
    number of levels to solve)."""
    from kernel_profile import replace_anchors

    return replace_anchors(source.replace("cache=True", "cache=False"), [
        ("                gram_tol: float) -> Array:", "                gram_tol: float, lm_mu: float) -> Array:"),
        ("    if sreg2 > 0.0:  # the minimum-norm term as rows\n",
            "    if sreg2 == 0.0 and lm_mu > 0.0:\n"
            "        G = B.T @ B\n"
            "        dmax = 0.0\n"
            "        for i in range(q):\n"
            "            dmax = max(dmax, G[i, i])\n"
            "        for i in range(q):\n"
            "            G[i, i] += lm_mu * dmax\n"
            "        if dmax > 0.0 and _chol(G, 0.0, 0.0):\n"
            "            return _chol_solve(G, -(B.T @ r))\n"
            "    if sreg2 > 0.0:  # the minimum-norm term as rows\n"),
        ("          max_iter: int, gram_tol: float, stop_above: float) -> tuple:",
            "          max_iter: int, gram_tol: float, stop_above: float, lm_mu: float, upto: int) -> tuple:"),
        ("    for lev in range(L):\n", "    for lev in range(min(L, upto)):\n"),
        ("                    u = _model_step(Bm if eye else Bm @ Z, r[:nv], sreg * sreg,\n"
            "                                    x.copy() if eye else Z.T @ x, rcond, np.sqrt(mn2), gram_tol)\n"
            "                    p = u if eye else Z @ u\n"
            "                    res = r + M @ p\n"
            "                    pred = rr - np.dot(res, res)\n",
            "                    Bz = Bm if eye else Bm @ Z\n"
            "                    zxv = x.copy() if eye else Z.T @ x\n"
            "                    u = _model_step(Bz, r[:nv], sreg * sreg, zxv, rcond, np.sqrt(mn2), gram_tol, lm_mu)\n"
            "                    p = u if eye else Z @ u\n"
            "                    res = r + M @ p\n"
            "                    pred = rr - np.dot(res, res)\n"
            "                    if lm_mu > 0.0 and not (pred > decrease_tol * rr and pred > floor):\n"
            "                        u = _model_step(Bz, r[:nv], sreg * sreg, zxv, rcond, np.sqrt(mn2), gram_tol, 0.0)\n"
            "                        p = u if eye else Z @ u\n"
            "                        res = r + M @ p\n"
            "                        pred = rr - np.dot(res, res)\n"),
    ], "level0_step")


def load(workdir: str) -> object:
    from kernel_profile import module_from_source

    with open(KERNEL) as f:
        return module_from_source(variant(f.read()), "level0_variant", workdir)


def certified(call: tuple, x: np.ndarray) -> bool:
    from baselines.lexls.check import certify
    from baselines.lexls.problem import Level, LexProblem

    A, lo, up, w, starts = call[:5]
    levels = tuple(Level(A[a:b], lo[a:b], up[a:b], w[a:b], f"level {k}", k)
                   for k, (a, b) in enumerate(zip(starts[:-1], starts[1:], strict=True)))
    return all(c.ok for c in certify(LexProblem(levels), x))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=600, help="fine env steps")
    parser.add_argument("--paper-steps", type=int, default=100, help="paper env steps")
    parser.add_argument("--mu", type=float, default=1e-12, help="the regularisation, relative")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--certify-every", type=int, default=1)
    parser.add_argument("--controller", default="mpc_ps")
    args = parser.parse_args()
    if min(args.steps, args.paper_steps, args.rounds, args.certify_every) < 1 or not args.mu > 0:
        parser.error("--steps, --paper-steps, --rounds and --certify-every must be >= 1, --mu > 0")
    sys.path.insert(0, ROOT)
    sys.path.insert(0, os.path.dirname(HERE))
    from kernel_profile import record

    from baselines.lexls import _activeset_kernel as kern

    with tempfile.TemporaryDirectory() as workdir:
        mod = load(workdir)
        for preset, steps in (("fine", args.steps), ("paper", args.paper_steps)):
            # (every level solved, as the prototype compares whole hierarchies: the controller's
            # stop_above, the calls' last argument, off)
            calls = [c[:-1] + (np.inf,) for c in record(args.controller, preset, steps)]
            if not calls:
                print(f"{args.controller} {preset}: no kernel call in {steps} steps")
                continue
            mod.solve(*calls[0], args.mu, 99)  # compile outside the timing
            mod.solve(*calls[0], 0.0, 1)
            best = {"kernel": np.inf, "variant": np.inf, "level 0": np.inf}
            xs: dict[str, list[np.ndarray]] = {}
            for _round in range(args.rounds):
                for label in best:
                    out = []
                    t0 = time.perf_counter()
                    for c in calls:
                        if label == "kernel":
                            out.append(kern.solve(*c)[0])
                        elif label == "variant":
                            out.append(mod.solve(*c, args.mu, 99)[0])
                        else:
                            mod.solve(*c, 0.0, 1)
                    best[label] = min(best[label], time.perf_counter() - t0)
                    xs[label] = out
            n = len(calls)
            move = np.array([np.max(np.abs(a - b)) / (1.0 + np.max(np.abs(b)))
                             for a, b in zip(xs["variant"], xs["kernel"], strict=True)])
            picked = range(0, n, args.certify_every)
            cert_k = sum(certified(calls[i], xs["kernel"][i]) for i in picked)
            cert_v = sum(certified(calls[i], xs["variant"][i]) for i in picked)
            print(f"{args.controller} {preset}: {n} kernel calls in {steps} env steps; kernel "
                  f"{best['kernel'] / n * 1e3:.3f} ms/call (level 0 alone {best['level 0'] / n * 1e3:.3f}), "
                  f"variant {best['variant'] / n * 1e3:.3f} ms/call: {best['kernel'] / best['variant']:.2f}x")
            print(f"  |x_variant - x_kernel| / (1 + |x|): median {np.median(move):.1e}, p95 "
                  f"{np.percentile(move, 95):.1e}, max {move.max():.1e}; identical {int(np.sum(move == 0))} / {n}; "
                  f"certified: kernel {cert_k}, variant {cert_v} of {len(picked)}")


if __name__ == "__main__":
    main()
