"""DAQP backend: the whole hierarchy in one call of DAQP's native hierarchical mode.

DAQP (``daqp.solve`` with ``break_points``) solves level after level inside one C call: each level's
rows are made soft, a least-distance problem (``0.5 ||x||^2`` plus a heavy penalty on the slacks)
is solved, then the level's rows become hard with their bounds shifted by the optimal slack. Two facts make the raw call wrong for our problem, and this
module corrects both exactly:

* DAQP normalises every row to unit norm, so its slack of row ``i`` is ``v_i / ||a_i||``: row norms
  and our weights would be ignored. We append one auxiliary variable ``z``, pinned to ``0`` by a
  level of its own placed first, and give row ``i`` of level ``k`` the coefficient ``c_i`` on ``z``
  with ``||a_i||^2 + c_i^2 = (N_k / w_i)^2`` (``N_k = max_i w_i ||a_i||``). As ``z = 0`` the
  feasible set and the violations do not change, but DAQP's normalised slack becomes
  ``w_i v_i / N_k``: the level's cost is exactly ``sum (w_i v_i)^2`` up to a constant.
* The tie-break: DAQP's soft slack enters as ``rho_soft * s_hat`` with ``||s_hat||^2`` penalised
  next to ``||x||^2`` (``rho_soft`` is a setting, 1e-6 in daqp 0.11's Python defaults), so each
  level trades its cost against ``||x||^2`` at a relative ``rho_soft^2 = 1e-12``: DAQP returns the
  lexicographic optimum and, among the optima, the (near) minimum-norm ``x``. Smaller
  ``rho_soft`` (1e-10) or ``primal_tol`` (1e-11) make DAQP fail (exit flag 3) or grossly
  suboptimal on MPC-size hierarchies (measured), so both stay at 1e-6 / 1e-9.

Checked independently (tests/test_lexls.py): every level of DAQP's answer is the exact optimum
(quadprog, upper levels held at DAQP's own point) to 1e-6 relative; what remains between the
backends is the amplification, on ill-conditioned hierarchies, of tolerance-level (1e-9..1e-7
relative) differences at upper levels into ~1e-6 differences lower down.

Exit flag 3 (daqp >= 0.10, ``src/hierarchical.c``): one level's LDP failed (iteration limit,
cycling, ...); DAQP restores ``x`` from before that level and returns 3, i.e. only a prefix of
the hierarchy is solved. That is not a solution of the problem: raised as :class:`SolverError`
(the MPC then falls back to its retry backend).

Also: ``f=None`` (a zero linear term makes DAQP return exit flag -8), infinite bounds mapped to
DAQP's ``1e30``, and every exit flag other than 1 (optimal) and 2 (optimal, soft constraints
violated) raised as :class:`SolverError`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import SolverError
from .problem import LexProblem
from .solution import LexSolution, make_solution

__all__ = ["solve_daqp", "DAQP_RHO_SOFT", "DAQP_EXIT_FLAGS", "OPTIONS"]

DAQP_RHO_SOFT = 1e-6  # daqp.solve(..., rho_soft=) default in daqp 0.11 (left as is)
_DAQP_INF = 1e30
#: Meaning of DAQP's exit flags (``daqp/include/constants.h``).
DAQP_EXIT_FLAGS: dict[int, str] = {
    3: "a level failed (iteration limit, cycling, ...); x is the point before that level, lower "
       "levels unsolved",
    2: "soft optimal", 1: "optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
    -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial active set",
    -7: "time limit", -8: "zero linear term (pass f=None)", -9: "too many active constraints",
}
#: Options accepted by :func:`solve_daqp` and their defaults.
OPTIONS: dict[str, Any] = {"iter_limit": 10000, "primal_tol": 1e-9, "z_tol": 1e-7, "rescue": False,
                           "rescue_widen": 1e-9}


def build(problem: LexProblem) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                   NDArray[np.float64], NDArray[np.intc]]:
    """Build DAQP's augmented hierarchy ``(A, upper, lower, break_points)``.

    Parameters
    ----------
    problem : LexProblem
        The problem.
    Returns
    -------
    A : ndarray, shape (1 + m, n + 1)
        Row 0 pins ``z = 0``; then every level's rows, each of unit norm, with the ``z`` column.
    upper, lower : ndarray, shape (1 + m,)
        Bounds, scaled with the rows, infinite ones as ``+-1e30``.
    break_points : ndarray of intc
        Cumulative row counts, one per non-empty level plus the ``z`` level.
    """
    n = problem.n
    levels = [lev for lev in problem.levels if lev.m]
    sizes = np.fromiter((lev.m for lev in levels), dtype=np.intp, count=len(levels))
    m = int(sizes.sum())
    A = np.empty((1 + m, n + 1))
    A[0, :n] = 0.0
    A[0, n] = 1.0  # z = 0, its own first (hard) level
    np.concatenate([lev.A for lev in levels], axis=0, out=A[1:, :n])
    w = np.concatenate([lev.weights for lev in levels])
    up = np.empty(1 + m)
    lo = np.empty(1 + m)
    up[0] = lo[0] = 0.0
    np.concatenate([lev.upper for lev in levels], out=up[1:])
    np.concatenate([lev.lower for lev in levels], out=lo[1:])
    rn = np.sqrt(np.einsum("ij,ij->i", A[1:, :n], A[1:, :n]))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    big_n = np.maximum.reduceat(w * rn, starts) if m else np.zeros(0)
    big_n[big_n == 0.0] = 1.0  # only zero rows: constant violation, any scale
    t = np.repeat(big_n, sizes) / w  # target norm of each augmented row
    A[1:, n] = np.sqrt(np.maximum(t * t - rn * rn, 0.0))
    A[1:] /= t[:, None]
    np.clip(up[1:] / t, None, _DAQP_INF, out=up[1:])
    np.clip(lo[1:] / t, -_DAQP_INF, None, out=lo[1:])
    bps = np.concatenate([[1], 1 + np.cumsum(sizes)]).astype(np.intc)
    return A, up, lo, bps


def solve_daqp(problem: LexProblem, x0: NDArray[np.float64] | None = None,
               **options: Any) -> LexSolution:
    """Solve ``problem`` with DAQP's hierarchical mode (one C call).

    Parameters
    ----------
    problem : LexProblem
        The hierarchy.
    x0 : ndarray, shape (n,), optional
        Warm start: DAQP's initial active set is taken from the rows nearly active at ``x0``.
    iter_limit : int, default 10000
        DAQP's iteration cap (all levels together).
    primal_tol : float, default 1e-9
        DAQP's primal feasibility tolerance (on unit-norm rows).
    z_tol : float, default 1e-7
        Largest accepted value of the pinned auxiliary variable (a sanity check).

    Returns
    -------
    LexSolution

    Raises
    ------
    SolverError
        DAQP's exit flag is not 1 or 2 (3 = a level failed, only a prefix solved), DAQP raised,
        or the result is not finite.
    """
    import daqp  # local: importing the package must not need the solver

    t0 = time.perf_counter()
    A, up, lo, bp = build(problem)
    kwargs: dict[str, Any] = {"iter_limit": int(options["iter_limit"]),
                              "primal_tol": float(options["primal_tol"])}
    if x0 is not None:  # measured (bench/lexsolve.py --warm): no speed-up, see docs/solver.md
        kwargs["primal_start"] = np.append(np.asarray(x0, dtype=np.float64), 0.0)
    try:
        xa, _fval, flag, info = daqp.solve(None, None, A, up, lo, None, bp, **kwargs)
    except Exception as exc:  # foreign errors re-raised as ours
        raise SolverError(f"daqp raised {type(exc).__name__}: {exc}") from exc
    rescued = False
    if flag == 3 and options["rescue"]:
        rescue = _rescue(daqp, problem, A, up, lo, bp, kwargs, float(options["rescue_widen"]))
        if rescue is None:
            rescue = _rescue_by_levels(daqp, A, up, lo, bp, kwargs, float(options["rescue_widen"]))
        if rescue is not None:
            xa, flag, info = rescue
            rescued = True
    elapsed = time.perf_counter() - t0
    if flag not in (1, 2):
        raise SolverError(f"daqp failed: exit flag {flag} ({DAQP_EXIT_FLAGS.get(flag, 'unknown')}) "
                          f"after {info.get('iterations')} iterations on a problem with n = "
                          f"{problem.n}, {problem.m} rows, {len(problem)} levels"
                          + ("; the top-level rescue failed too" if options["rescue"] and flag == 3 else ""))
    xa = np.asarray(xa)
    if not np.all(np.isfinite(xa)):
        raise SolverError("daqp returned a non-finite x")
    x = xa[: problem.n]
    z = float(xa[problem.n])
    if abs(z) > float(options["z_tol"]) * (1.0 + float(np.max(np.abs(x), initial=0.0))):
        raise SolverError(f"daqp moved the pinned auxiliary variable to z = {z:g}; the result "
                          "does not solve the problem")
    return make_solution(problem, x, status="optimal", iterations=int(info["iterations"]),
                         solve_time=elapsed, backend="daqp",
                         extras={"exitflag": int(flag), "z": z, "rescued": rescued,
                                 "daqp_solve_time": float(info["solve_time"]),
                                 "daqp_setup_time": float(info["setup_time"])})


def _rescue(daqp: Any, problem: LexProblem, A: NDArray[np.float64], up: NDArray[np.float64],
            lo: NDArray[np.float64], bp: NDArray[np.intc], kwargs: dict[str, Any],
            widen: float) -> tuple[NDArray[np.float64], int, dict[str, Any]] | None:
    """Exit flag 3 after a top level that cannot be met exactly, handled by solving it first.

    When the highest level is infeasible by a hair (1e-9..1e-3 on the MPC's walking + stop
    rows, with perception errors), DAQP hardens that level's bounds shifted by slacks it rounds
    below ``primal_tol``, and the next level is then declared infeasible. Solving the top level
    alone gives its optimal violations; its rows become the band
    ``[min(lower, A x*), max(upper, A x*)]`` (exact for a least-squares level, Kanoun's rule),
    widened by ``widen (1 + |A x*|)`` (unit rows) so that the band has an interior at DAQP's
    tolerance, and the whole hierarchy is solved again with that band as its (feasible) top
    level. Returns ``(x, flag, info)`` of the second call, or None if it fails too (then the
    caller reports the original exit flag).
    """
    top = slice(int(bp[0]), int(bp[1]))  # the first real level (after the z pin)
    try:
        x1, _f, flag1, _info1 = daqp.solve(None, None, A[: bp[1]], up[: bp[1]], lo[: bp[1]], None,
                                           bp[:2].copy(), **kwargs)
    except Exception:
        return None
    if flag1 not in (1, 2):
        return None
    ax = A[top] @ np.asarray(x1)
    band = widen * (1.0 + np.abs(ax))
    up2 = up.copy()
    lo2 = lo.copy()
    up2[top] = np.maximum(up[top], ax + band)
    lo2[top] = np.minimum(lo[top], ax - band)
    try:
        xa, _f, flag, info = daqp.solve(None, None, A, up2, lo2, None, bp, **kwargs)
    except Exception:
        return None
    if flag not in (1, 2):
        return None
    return np.asarray(xa), int(flag), info


def _rescue_by_levels(daqp: Any, A: NDArray[np.float64], up: NDArray[np.float64],
                      lo: NDArray[np.float64], bp: NDArray[np.intc], kwargs: dict[str, Any],
                      widen: float) -> tuple[NDArray[np.float64], int, dict[str, Any]] | None:
    """Exit flag 3 at a lower level: the hierarchy one level at a time, each a two-group DAQP
    call (the z pin and the levels above as one band group, then the level), each solved
    level's rows becoming the band ``[min(lower, A x*), max(upper, A x*)]`` widened by
    ``widen (1 + |A x*|)``. Returns ``(x, 1, info)`` or None if a level fails."""
    up2 = up.copy()
    lo2 = lo.copy()
    xa = None
    iterations = 0
    for k in range(1, len(bp)):
        s, e = int(bp[k - 1]), int(bp[k])
        rows = np.r_[0:e]
        group = np.array([int(bp[k - 1]), e], dtype=np.intc) if k > 1 else bp[:2].copy()
        try:
            x, _f, flag, info = daqp.solve(None, None, A[rows], up2[rows], lo2[rows], None, group, **kwargs)
        except Exception:
            return None
        if flag not in (1, 2):
            return None
        iterations += int(info["iterations"])
        xa = np.asarray(x)
        ax = A[s:e] @ xa
        band = widen * (1.0 + np.abs(ax))
        up2[s:e] = np.maximum(up[s:e], ax + band)
        lo2[s:e] = np.minimum(lo[s:e], ax - band)
    if xa is None:
        return None
    return xa, 1, {"iterations": iterations, "solve_time": 0.0, "setup_time": 0.0}
