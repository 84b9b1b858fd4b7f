"""Backend ``"activeset"``: one primal active-set method for the whole hierarchy, compiled by numba.

Levels are solved in priority order from one point ``x`` that is carried from level to level, so
each level starts where the previous one ended and only the rows whose status changes cost work
(the idea of LexLS, Dimitrov et al.). For level ``k`` the method minimises

    f_k(x) = sum_i (w_i v_i)^2,   v_i = a_i x - clip(a_i x, l_i, u_i),

over the *kept set* of the levels above (Kanoun's rule: every row of an upper level stays in the
band ``[min(l, a x*), max(u, a x*)]`` it had at that level's optimum ``x*``; an upper equality row
stays at its value). Exact, because a least-squares level's optimal violation vector is unique.

One level, from a feasible ``x`` and a working set ``W`` of kept rows held at a band edge:

1. Rows of level ``k`` are *violated* (below ``l`` or above ``u``: a quadratic term towards that
   bound) or *satisfied* (no term). The model ``m(x)`` of these terms majorises ``f_k`` on the
   violated side and equals it, with its gradient, at ``x``.
2. The step ``p`` minimises the model over ``C_W p = 0`` (the model's least squares in the null
   space of the working rows: Cholesky of the smaller Gram matrix when its pivots are safe and
   the step lowers the model, else a Householder QR with column pivoting, cut at ``rcond`` times
   the model's norm).
3. Ratio test: the step stops at the first kept row it would push out of its band (the row joins
   ``W``) or at the exact minimiser of ``f_k`` along the step (its derivative is piecewise linear:
   a search over the breakpoints). Violated rows that the step satisfies do *not* stop it: the
   model only over-estimates them, so ``f_k`` decreases at least as much as the model
   (majorisation); they are re-classified after the step.
4. When the step's predicted decrease vanishes, ``x`` is stationary on ``W``; the multipliers
   ``C_W^T nu = grad f_k`` decide: a kept inequality row whose multiplier has the wrong sign leaves
   ``W``; if none, the level is at its optimum (KKT of the convex level). Degenerate vertices get
   distinct rounding-size widenings of the bands at their edge, then Bland's rule.

The last level adds ``reg N^2 ||x||^2`` (``N`` its largest weighted row norm): among optima the
minimum-norm ``x``, as the sequential backend does. A level's equality rows are held at their
value from then on (permanently in ``W`` when independent of it), and its violated rows join ``W``
at their band edge (a warm start for the next level; the multiplier test may drop them again).

Linear algebra is dense and small (the MPC has 36 or 64 variables) and updated, not recomputed:
the working rows' ``C_W^T = Q R`` grows by one re-orthogonalised Gram-Schmidt step per added row
and loses a leaving row's column by Givens rotations; the null space loses one Householder
reflection's direction per added row and gains the freed direction per removed one; both are
rebuilt from scratch after 64 removals, or when a blocking row shows that they have drifted apart.
``docs/solver.md`` has the details and the measurements.

Compiled on first use (``cache=True``: the compiled code is kept on disk, so later processes only
load it); :func:`warm_up` compiles it explicitly.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import sequential_
from .errors import ProblemError, SolverError
from .problem import LexProblem
from .solution import LexSolution, make_solution

__all__ = ["solve_activeset", "OPTIONS", "warm_up"]

Array = NDArray[np.float64]

#: Options accepted by :func:`solve_activeset` and their defaults.
OPTIONS: dict[str, Any] = {"reg": 1e-10, "rank_tol": 1e-10, "rcond": 1e-12, "dual_tol": 1e-9,
                           "decrease_tol": 1e-14, "max_iter": 20, "gram_tol": 1e-8,
                           "merged_first": True, "stop_above": math.inf}


def _compiled() -> Any:
    """The compiled kernel module (imported on first use: importing numba takes ~0.3 s)."""
    try:
        from . import _activeset_kernel
    except ImportError as exc:  # numba is a declared dependency; say so if it is missing
        raise SolverError(f"the 'activeset' backend needs numba: {exc}") from exc
    return _activeset_kernel




def warm_up() -> float:
    """Compile (or load from numba's cache) the solver; returns the seconds it took.

    Worth calling in a parent process before it starts workers: on a fresh installation the
    first call compiles (~35 s) and writes the cache, which the workers then only load."""
    t = time.perf_counter()
    kern = _compiled()
    A = np.array([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    kern.solve(A, np.array([-np.inf, 0.0, 1.0]), np.array([1.0, 0.0, 1.0]), np.ones(3),
       np.array([0, 2, 3], np.int64), np.zeros(2), 1e-10, 1e-10, 1e-12, 1e-9, 1e-14, 20, 1e-8,
       np.inf)
    return time.perf_counter() - t


def solve_activeset(problem: LexProblem, x0: Array | None = None, **options: Any) -> LexSolution:
    """Solve ``problem`` with the compiled active-set method (see the module docstring).

    Options (``OPTIONS``): ``reg`` the last level's minimum-norm weight (relative to its largest
    squared weighted row norm), ``rank_tol`` the relative size below which a row counts as
    dependent on the working rows, ``rcond`` the least-squares solve's relative singular-value
    cut, ``dual_tol`` the relative multiplier size that makes a working row leave, ``decrease_tol``
    the relative predicted decrease below which a point is stationary, ``max_iter`` the iteration
    cap per level, times (rows + variables), ``gram_tol`` the Cholesky pivot ratio below which
    the model's step is solved by the pivoted QR, ``merged_first`` whether to try the sequential backend's
    merged QP first (every level but the last met at once: then that QP's point is the answer,
    the same bits as the sequential backend's; else the active-set method runs), ``stop_above``
    (default ``inf``: off) a violation, in the rows' units, above which the first level ends the
    solve: where the first level's optimum violates one of its rows by more than it, the lower
    levels are not solved and the answer is that optimum, with status ``"stopped"`` (every
    optimum of a level has the same violations, so no lower level could bring them below it; the
    MPC passes its acceptance tolerance, since it discards such an answer anyway). ``x0`` is the
    active-set method's starting point (default 0); where the method fails from ``x0`` (its
    iteration cap, or a non-finite point), it runs once more from 0 (``extras["restarted"]``).

    Raises
    ------
    SolverError
        The iteration cap was reached or the point became non-finite (names the level).
    """
    t0 = time.perf_counter()
    for key in ("reg", "rank_tol", "rcond", "dual_tol", "decrease_tol", "gram_tol"):
        v = options[key]
        try:
            ok = isinstance(v, (int, float)) and math.isfinite(v) and v >= 0
        except OverflowError:  # an int too large for a float
            ok = False
        if not ok:
            raise ProblemError(f"option {key}={v!r} must be a finite number >= 0")
    if not (isinstance(options["max_iter"], int) and options["max_iter"] >= 1):
        raise ProblemError(f"option max_iter={options['max_iter']!r} must be an int >= 1")
    stop = options["stop_above"]
    try:  # (a number >= 0; inf allowed, NaN not)
        ok = isinstance(stop, (int, float)) and not isinstance(stop, bool) and float(stop) >= 0
    except OverflowError:  # an int too large for a float
        ok = False
    if not ok:
        raise ProblemError(f"option stop_above={stop!r} must be a number >= 0 (inf: never stop)")
    if not isinstance(options["merged_first"], bool):
        raise ProblemError(f"option merged_first={options['merged_first']!r} must be a bool")
    if options["merged_first"]:
        # the common MPC step: every level but the last can be met at once, and one QP (the
        # sequential backend's first, the same bits) is the answer
        x = sequential_.merged_attempt(problem, float(options["reg"]), sequential_.OPTIONS["widen"])
        if x is not None and np.isfinite(x).all():
            return make_solution(problem, x, status="optimal", iterations=1,
                                 solve_time=time.perf_counter() - t0, backend="activeset",
                                 extras={"merged": True, "level_iterations": (), "widened": 0})
    kern = _compiled()
    A, lo, up, w, bp = problem.stacked()
    starts = np.concatenate([[0], bp]).astype(np.int64)
    # fresh writable C arrays: numba compiles (and caches) one specialisation per array layout
    x_start = np.zeros(problem.n) if x0 is None else np.array(x0, dtype=np.float64)
    # (a problem's own stack is read-only: numba would compile a second specialisation for it)
    A = A if A.flags.writeable and A.flags.c_contiguous and A.dtype == np.float64 else np.array(A, np.float64, order="C")
    def run(start: Array) -> tuple:
        return kern.solve(A, np.array(lo), np.array(up), np.array(w), starts, start,
                          float(options["reg"]), float(options["rank_tol"]),
                          float(options["rcond"]), float(options["dual_tol"]),
                          float(options["decrease_tol"]), int(options["max_iter"]),
                          float(options["gram_tol"]), float(options["stop_above"]))

    x, code, at, iters, widened = run(x_start)
    restarted = False
    if code != kern.OK and code != kern.STOPPED and x0 is not None:
        # a warm start can lead the method into a cycle that a start from 0 avoids (10 of
        # 819 143 `fine` protocol steps hit the cap from the MPC's carried answer; with this,
        # 2 steps of those episodes still do): once more from 0 before giving up
        x, code, at, iters, widened = run(np.zeros(problem.n))
        restarted = True
    if code != kern.OK and code != kern.STOPPED:
        lev = problem.levels[at]
        why = "reached its iteration cap" if code == kern.MAX_ITER else "produced a non-finite point"
        raise SolverError(f"the activeset backend {why} at level {at} ({lev.name!r}) after "
                          f"{int(iters[at])} iterations")
    return make_solution(problem, x, status="stopped" if code == kern.STOPPED else "optimal",
                         iterations=int(iters.sum()),
                         solve_time=time.perf_counter() - t0, backend="activeset",
                         extras={"merged": False, "level_iterations": tuple(int(i) for i in iters),
                                 "widened": int(widened), "restarted": restarted})
