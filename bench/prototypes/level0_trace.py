"""Prototype (not the solver): the iterations of MPC_PS's level 0, one line each, on recorded calls.

MPC_PS's level 0 (walking, collision, settling tail, stop) is ~70 % of an ``activeset`` kernel
call and takes ~29 iterations on ``fine`` (docs/solver.md). This prints, for each iteration of
level 0 of the chosen recorded calls: how many rows the model holds (the violated ones), the
step length the exact line search chose, the model's predicted decrease relative to its value,
and the level's cost before the step, after it and at the model's full step (``alpha = 1``).
Runs a pure-Python copy of this checkout's kernel (one anchor: after the line search; refused
with the missing anchor where the kernel moved), so it is slow: a few calls at a time.

It shows why level 0 takes its iterations: after a long step the rows the step carried inside
their bounds leave the model, the next model (blind to them) asks for a step hundreds of times
too long (the cost at ``alpha = 1`` 1e4-1e7 times the current one), the line search stops at the
first of those rows' breakpoints (``alpha`` 1e-6..1e-2), and the rows come back into the model one
an iteration until the next long step releases them again.

    python bench/prototypes/level0_trace.py [--steps 60] [--calls 5,40]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
KERNEL = os.path.join(ROOT, "baselines", "lexls", "_activeset_kernel.py")

_ANCHOR = "                k_before = k\n"
_TRACE = ("                if lev == 0:\n"
          "                    TRACE.append((nv, alpha, pred / rr if rr > 0.0 else 0.0,\n"
          "                                  _cost(0.0, axl, sl, lol, upl, w2), _cost(alpha, axl, sl, lol, upl, w2),\n"
          "                                  _cost(1.0, axl, sl, lol, upl, w2)))\n")
_COST = '''
TRACE = []


def _cost(alpha, axl, sl, lo, up, w2):
    """The level's cost (its rows' weighted squared violations) at ``x + alpha p``."""
    f = 0.0
    for i in range(axl.size):
        y = axl[i] + alpha * sl[i]
        if y < lo[i]:
            f += w2[i] * (y - lo[i]) ** 2
        elif y > up[i]:
            f += w2[i] * (y - up[i]) ** 2
    return f
'''


def traced(source: str) -> str:
    """The kernel's source as plain Python with a trace of level 0's iterations."""
    if source.count(_ANCHOR) != 1:
        raise SystemExit(f"level0_trace: anchor not found once in the kernel: {_ANCHOR!r}")
    s = source.replace(_ANCHOR, _TRACE + _ANCHOR)
    s = s.replace("@njit(cache=True)\n", "")
    return s + _COST


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60, help="fine env steps to record")
    parser.add_argument("--calls", default="5,40", help="which recorded kernel calls to trace")
    parser.add_argument("--controller", default="mpc_ps")
    args = parser.parse_args()
    try:
        picked = [int(c) for c in args.calls.split(",")]
    except ValueError:
        parser.error(f"--calls must be comma-separated call numbers, got {args.calls!r}")
    if args.steps < 1 or min(picked) < 0:
        parser.error("--steps must be >= 1 and --calls >= 0")
    sys.path.insert(0, ROOT)
    sys.path.insert(0, os.path.dirname(HERE))
    from kernel_profile import module_from_source, record

    calls = record(args.controller, "fine", args.steps)
    with tempfile.TemporaryDirectory() as workdir, open(KERNEL) as f:
        mod = module_from_source(traced(f.read()), "level0_traced", workdir)
        for c in picked:
            if c >= len(calls):
                print(f"call {c}: only {len(calls)} kernel calls in {args.steps} steps")
                continue
            mod.TRACE.clear()
            _x, _code, _lev, iters, _wid = mod.solve(*calls[c])
            print(f"call {c}: level 0 of {calls[c][4][1]} rows, {iters[0]} iterations")
            print("   rows   alpha      pred/model  cost before  cost after   cost at alpha=1")
            for nv, alpha, rel, f0, fa, f1 in mod.TRACE:
                print(f"  {nv:5d}  {alpha:9.3g}  {rel:10.3g}  {f0:11.6g}  {fa:11.6g}  {f1:11.4g}")


if __name__ == "__main__":
    main()
