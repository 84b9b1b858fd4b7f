"""Time of the MPC's lexicographic solve as a user runs it, against a reference checkout.

By default: records every problem the MPC solves over ``--steps`` ``fine`` and ``--paper-steps``
``paper`` env steps of MPC_TTD and MPC_PS (16 people, the paper's perception errors 0.15 m /
0.05 m/s, zero action, seeded crowds, the next seed after each episode: ``bench/_episodes.py``),
each with the warm start and the options this checkout's controller passed. Then each checkout
solves those same problems as its own ``MPCController.step`` would: the backend its controller
uses by default (the recorded warm start and options where that is the recorded backend, only
the options it knows), and its safety net (the retry backend) where that raises. ``--reference
DIR`` (a ``git worktree`` of an older commit) runs in the same run, interleaved round by round,
each in a fresh process with its compiled kernels loaded before any timing. Prints per
configuration the problems, the median and 99th percentile of one solve, its rate (1 / mean),
the retries and failures, and the ratio of the means.

    python bench/lexsolve.py [--steps 300] [--paper-steps 40] [--rounds 2] [--reference DIR]

``--compare-backends`` is the earlier comparison of DAQP and the reference cascade on the same
problems (random MPC-like hierarchies, ``baselines.lexls.generate.mpc_like``, unless
``--problems`` names an npz file of recorded problems)::

    python bench/lexsolve.py --compare-backends [--count 50] [--seed 0] [--problems FILE.npz]
                             [--cascade-solver proxqp] [--levels 18] [--ideal-warm]

The npz format of ``--problems``, for problem ``i`` (``i = 0, 1, ...``):

``A_i`` (m, n) stacked rows of all levels; ``lower_i``, ``upper_i`` (m,) bounds (+-inf allowed);
``weights_i`` (m,) row weights; ``bp_i`` (P,) int cumulative row counts per level (DAQP's
``break_points``: level k is rows ``bp[k-1]:bp[k]``, last entry = m).

With ``--compare-backends`` it prints, per backend, median and p95 solve time per problem, the
speed ratio, the failures, and the largest difference in per-level violation norm between the
backends. ``--levels L`` keeps only the problems with ``L`` levels. ``--ideal-warm`` also times
DAQP started from each problem's *own optimal* working set (its nonzero multipliers, as
``sense`` flags): the best any active-set warm start across MPC steps could do.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import sys
import tempfile
import time

import numpy as np
from _episodes import run_worker  # (this directory's module)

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


HERE = os.path.dirname(os.path.abspath(__file__))


def record(controller: str, preset: str, steps: int, path: str) -> int:
    """The problems this checkout's MPC solves over ``steps`` user env steps, with the backend,
    warm start and options it passed, saved to ``path``; returns their number."""
    sys.path.insert(0, HERE)
    from _episodes import drive, user_env

    import baselines
    from baselines.mpc import controller as ctrl_module

    baselines.warm_up()
    plain = ctrl_module.solve
    arrays: dict[str, np.ndarray] = {}
    count = 0

    def recorder(problem, backend="sequential", *, x0=None, **options):  # type: ignore[no-untyped-def]
        nonlocal count
        A, lo, up, w, bp = problem.stacked()
        i = count
        arrays.update({f"A_{i}": np.array(A), f"lower_{i}": np.array(lo), f"upper_{i}": np.array(up),
                       f"weights_{i}": np.array(w), f"bp_{i}": np.array(bp),
                       f"x0_{i}": np.zeros(0) if x0 is None else np.array(x0, dtype=np.float64),
                       f"meta_{i}": np.array(json.dumps({
                           "names": [lev.name for lev in problem.levels], "backend": backend,
                           "warm": x0 is not None, "options": options}))})
        count += 1
        return plain(problem, backend, x0=x0, **options)

    ctrl_module.solve = recorder
    try:
        drive(user_env(controller, preset), steps)
    finally:
        ctrl_module.solve = plain
    np.savez(path, **arrays)
    return count


def worker(path: str) -> dict:
    """This process's checkout solving the problems of ``path`` as its MPC would: per problem the
    wall time [s] of the solve (and of the retry where the first backend raised)."""
    import importlib

    import ttd_gym
    from baselines.lexls import LexError, LexProblem
    from baselines.lexls import solve as lex_solve
    from baselines.mpc import controller as ctrl_module

    params = inspect.signature(ctrl_module.MPCController.__init__).parameters
    solver = params["solver"].default
    retry = params["retry_solver"].default if "retry_solver" in params else None
    retry_options = dict(getattr(ctrl_module, "RETRY_OPTIONS", {})) if retry == "cascade" else {}
    try:
        known = set(importlib.import_module(f"baselines.lexls.{solver}_").OPTIONS)
    except (ImportError, AttributeError):
        known = set()
    takes_x0 = "x0" in inspect.signature(lex_solve).parameters
    # compile or load every compiled kernel outside the timing (whichever this checkout has)
    for name in ("baselines.lexls.activeset_", "baselines.mpc._build_kernel"):
        try:
            importlib.import_module(name).warm_up()
        except (ImportError, AttributeError):
            pass
    data = np.load(path)
    problems = []
    i = 0
    while f"A_{i}" in data:
        meta = json.loads(str(data[f"meta_{i}"]))
        stack = tuple(np.array(data[f"{k}_{i}"]) for k in ("A", "lower", "upper", "weights", "bp"))
        if hasattr(LexProblem, "trusted_stack"):  # what the MPC builds (no validation)
            problem = LexProblem.trusted_stack(stack, tuple(meta["names"]))
        else:
            problem = LexProblem.from_stacked(*stack, meta["names"])
            problem.stacked()
        same = meta["backend"] == solver
        opts = {k: v for k, v in meta["options"].items() if k in known} if same else {}
        x0 = data[f"x0_{i}"] if same and meta["warm"] and takes_x0 else None
        problems.append((problem, x0, opts))
        i += 1
    times, retries, failures = [], 0, 0
    for problem, x0, opts in problems:
        t0 = time.perf_counter()
        try:
            if x0 is not None:
                lex_solve(problem, solver, x0=x0, **opts)
            else:
                lex_solve(problem, solver, **opts)
        except LexError:
            retries += 1
            try:
                if retry is None or retry == solver:
                    raise
                lex_solve(problem, retry, **retry_options)
            except LexError:
                failures += 1
        times.append(time.perf_counter() - t0)
    return {"times": times, "retries": retries, "failures": failures, "backend": solver,
            "root": os.path.dirname(os.path.dirname(ttd_gym.__file__))}


def run_in(root: str, path: str) -> dict:
    """:func:`worker` in a fresh process of the checkout ``root``."""
    return run_worker([sys.executable, os.path.abspath(__file__), "--worker", path], root)


def user_main(args: argparse.Namespace) -> None:
    """The default benchmark: the MPC's own problems, this checkout against ``--reference``."""
    if args.reference and not os.path.isdir(os.path.join(args.reference, "baselines", "lexls")):
        raise SystemExit(f"--reference {args.reference!r} is not a checkout of this project")
    here = os.path.dirname(HERE)
    configs = [(c, p) for c in args.controllers.split(",") for p in args.presets.split(",")]
    results: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        files = {}
        for controller, preset in configs:
            steps = args.steps if preset == "fine" else args.paper_steps
            files[(controller, preset)] = path = os.path.join(tmp, f"{controller}_{preset}.npz")
            n = record(controller, preset, steps, path)
            print(f"{controller} {preset}: {n} MPC problems recorded in {steps} env steps", file=sys.stderr)
        for _ in range(args.rounds):
            for key, path in files.items():
                for label, root in (("this", here), ("reference", args.reference)):
                    if root is None:
                        continue
                    r = run_in(root, path)
                    acc = results.setdefault((*key, label), {"times": [], "retries": 0, "failures": 0})
                    acc["times"] += r["times"]
                    acc["retries"] += r["retries"]
                    acc["failures"] += r["failures"]
                    acc["backend"] = r["backend"]
    print(f"the MPC's solve (its default backend, its retry where that raises) on the problems of "
          f"{args.steps} fine / {args.paper_steps} paper env steps: 16 people, perception errors "
          f"0.15 m / 0.05 m/s, zero action; {args.rounds} rounds")
    head = (f"{'controller':<8} {'preset':<6} {'checkout':<10} {'backend':<11} {'solves/s':>9} "
            f"{'p50 ms':>7} {'p99 ms':>8} {'retries':>12} {'failures':>8}")
    if args.reference:
        head += f" {'speed-up':>9}"
    print(head)
    print("-" * len(head))
    for controller, preset in configs:
        base = None
        for label in ("this", "reference"):
            r = results.get((controller, preset, label))
            if r is None:
                continue
            t = np.asarray(r["times"])
            rate = len(t) / t.sum()
            line = (f"{controller:<8} {preset:<6} {label:<10} {r['backend']:<11} {rate:>9.1f} "
                    f"{1e3 * np.median(t):>7.3f} {1e3 * np.percentile(t, 99):>8.2f} "
                    f"{r['retries']:>5d}/{len(t):<6d} {r['failures']:>8d}")
            if label == "this":
                base = rate
            elif base is not None:
                line += f" {base / rate:>8.2f}x"
            print(line)


def main() -> None:
    """Run the benchmark."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="fine env steps per strategy (recorded once)")
    ap.add_argument("--paper-steps", type=int, default=40, help="paper env steps per strategy")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--reference", default=None, help="a checkout to compare against, interleaved")
    ap.add_argument("--controllers", default="mpc_ttd,mpc_ps")
    ap.add_argument("--presets", default="fine,paper")
    ap.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--compare-backends", action="store_true",
                    help="the DAQP / cascade comparison on random or recorded problems")
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--problems", default=None)
    ap.add_argument("--cascade-solver", default="quadprog")
    ap.add_argument("--levels", type=int, default=None)
    ap.add_argument("--ideal-warm", action="store_true")
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker)))
        return
    for name in ("steps", "paper_steps", "rounds", "count"):
        if getattr(args, name) < 1:
            ap.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    if not args.compare_backends:
        if args.problems or args.levels is not None or args.ideal_warm:
            ap.error("--problems, --levels and --ideal-warm belong to --compare-backends")
        user_main(args)
        return
    compare_backends(args)


def compare_backends(args: argparse.Namespace) -> None:
    """DAQP against the reference cascade on the same problems (``--compare-backends``)."""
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
