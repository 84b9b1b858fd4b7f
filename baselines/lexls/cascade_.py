"""Reference backend: the level-by-level cascade of Kanoun et al. (2011).

Level ``k`` is one QP in ``(x, v)``::

    minimise    sum_i (w_i v_i)^2 + reg N_k^2 ||x||^2          (reg tiny: numerical only)
    subject to  lower_k <= A_k x - v <= upper_k          (this level, slack v free)
                lower'_j <= A_j x <= upper'_j, j < k      (upper levels, hard)

with ``N_k = max_i w_i ||a_i||``; its optimal ``v`` is exactly the rows' violation. Then level
``k``'s rows are kept as hard rows with their bounds moved to include ``A_k x*`` and relaxed by
``tol * (1 + |A_k x*|)``. A level whose rows the current ``x`` already satisfies has zero optimal
violation and is skipped (no QP). Last, ``x`` is replaced by the minimum-norm point of the set kept
from all levels (one QP in ``x`` alone) - the uniqueness rule shared with the daqp backend. The QPs are solved by ProxQP through proxsuite's own dense API,
with capped iterations (``max_iter``; ProxQP can stall for seconds on an infeasible level), or by
any qpsolvers backend named by ``qp_solver``.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ProblemError, SolverError
from .problem import LexProblem
from .solution import LexSolution, make_solution

__all__ = ["solve_cascade", "OPTIONS"]

#: Options accepted by :func:`solve_cascade` and their defaults.
OPTIONS: dict[str, Any] = {"reg": 1e-12, "min_norm": True, "qp_solver": "proxqp", "max_iter": 2000, "eps_abs": 1e-10,
                           "tol": 1e-9, "skip_tol": 1e-10, "snap": 1e-7}


def _level_qp(n: int, A: NDArray[np.float64], lo: NDArray[np.float64], up: NDArray[np.float64],
              w: NDArray[np.float64], reg: float, Ah: NDArray[np.float64], loh: NDArray[np.float64],
              uph: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                 NDArray[np.float64], NDArray[np.float64]]:
    """Data ``(P, C, l, u)`` of level ``k``'s QP in ``z = (x, v)`` (cost ``0.5 z'Pz``)."""
    m = A.shape[0]
    big_n = float(np.max(w * np.linalg.norm(A, axis=1), initial=0.0)) or 1.0
    P = np.zeros((n + m, n + m))
    P[np.arange(n), np.arange(n)] = 2.0 * reg * big_n**2
    P[np.arange(n, n + m), np.arange(n, n + m)] = 2.0 * w**2
    C = np.zeros((m + Ah.shape[0], n + m))
    C[:m, :n] = A
    C[np.arange(m), n + np.arange(m)] = -1.0
    C[m:, :n] = Ah
    return P, C, np.concatenate([lo, loh]), np.concatenate([up, uph])


def _split(C: NDArray[np.float64], lo: NDArray[np.float64], up: NDArray[np.float64]) -> tuple[
        NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
        NDArray[np.float64]]:
    """Split rows into equalities ``(E, b)`` (``lo == up``) and two-sided rows ``(G, gl, gu)``."""
    eq = lo == up
    return C[eq], up[eq], C[~eq], lo[~eq], up[~eq]


def _solve_proxqp(P: NDArray[np.float64], C: NDArray[np.float64], lo: NDArray[np.float64],
                  up: NDArray[np.float64], max_iter: int, eps_abs: float) -> tuple[NDArray[np.float64], int]:
    import proxsuite  # local: importing the package must not need the solver

    nz = P.shape[0]
    E, b, G, gl, gu = _split(C, lo, up)
    out = proxsuite.proxqp.QPSolverOutput
    iters = 0
    # First as posed; if ProxQP's infeasibility test fires (it can on the thin bands kept from
    # solved levels), again in its closest-feasible mode, accepted only with a tiny residual.
    for closest in (False, True):
        try:
            qp = proxsuite.proxqp.dense.QP(nz, E.shape[0], G.shape[0])
            qp.settings.eps_abs = eps_abs
            qp.settings.eps_rel = 0.0
            qp.settings.max_iter = max_iter
            qp.settings.verbose = False
            qp.settings.primal_infeasibility_solving = closest
            qp.init(P, np.zeros(nz), E if E.size else None, b if E.size else None,
                    G if G.size else None, gl if G.size else None, gu if G.size else None)
            qp.solve()
        except Exception as exc:  # foreign errors re-raised as ours
            raise SolverError(f"proxqp raised {type(exc).__name__}: {exc}") from exc
        info = qp.results.info
        iters += int(info.iter)
        small = info.pri_res <= 100 * eps_abs and info.dua_res <= 1e4 * eps_abs
        if info.status == out.PROXQP_SOLVED or (
                info.status in (out.PROXQP_MAX_ITER_REACHED, out.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE)
                and small):
            return np.array(qp.results.x), iters
        if info.status != out.PROXQP_PRIMAL_INFEASIBLE:
            break
    raise SolverError(f"proxqp failed: {info.status.name} after {info.iter} iterations "
                      f"(primal residual {info.pri_res:.3g}, dual residual {info.dua_res:.3g}, "
                      f"max_iter = {max_iter})")


def _solve_daqp_qp(P: NDArray[np.float64], C: NDArray[np.float64], lo: NDArray[np.float64],
                   up: NDArray[np.float64], max_iter: int) -> tuple[NDArray[np.float64], int]:
    """One level QP with DAQP's plain (non-hierarchical) QP mode; ``f=None`` avoids exit flag -8.

    (qpsolvers always passes a linear term, which DAQP rejects when it is zero.)
    """
    import daqp  # local: importing the package must not need the solver

    try:
        z, _f, flag, info = daqp.solve(P, None, C, np.minimum(up, 1e30), np.maximum(lo, -1e30),
                                       iter_limit=max_iter)
    except Exception as exc:  # foreign errors re-raised as ours
        raise SolverError(f"daqp raised {type(exc).__name__}: {exc}") from exc
    if flag != 1 or not np.all(np.isfinite(z)):
        raise SolverError(f"daqp failed on a level QP: exit flag {flag} after {info['iterations']} "
                          "iterations")
    return np.asarray(z), int(info["iterations"])


def _solve_qpsolvers(P: NDArray[np.float64], C: NDArray[np.float64], lo: NDArray[np.float64],
                     up: NDArray[np.float64], solver: str, max_iter: int,
                     eps_abs: float) -> tuple[NDArray[np.float64], int]:
    import qpsolvers  # local: importing the package must not need the solver

    E, b, Cg, gl, gu = _split(C, lo, up)
    hi_rows = np.isfinite(gu)
    lo_rows = np.isfinite(gl)
    G = np.vstack([Cg[hi_rows], -Cg[lo_rows]])
    h = np.concatenate([gu[hi_rows], -gl[lo_rows]])
    kwargs: dict[str, Any] = {}
    if solver == "proxqp":
        kwargs = {"eps_abs": eps_abs, "eps_rel": 0.0, "max_iter": max_iter}
    elif solver == "daqp":
        kwargs = {"iter_limit": max_iter}
    qp = qpsolvers.Problem(P, np.zeros(P.shape[0]), G if G.size else None, h if G.size else None,
                           E if E.size else None, b if E.size else None)
    try:
        sol = qpsolvers.solve_problem(qp, solver=solver, **kwargs)
    except Exception as exc:  # foreign errors re-raised as ours
        raise SolverError(f"qpsolvers/{solver} raised {type(exc).__name__}: {exc}") from exc
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        raise SolverError(f"qpsolvers/{solver} found no solution of a level QP")
    iters = 0
    for key in ("iter", "iterations"):
        val = sol.extras.get(key) if isinstance(sol.extras, dict) else None
        if val is None:
            info = sol.extras.get("info") if isinstance(sol.extras, dict) else None
            val = info.get(key) if isinstance(info, dict) else getattr(info, key, None)
        if isinstance(val, (int, np.integer)):
            iters = int(val)
            break
    return np.asarray(sol.x, dtype=np.float64), iters


def solve_cascade(problem: LexProblem, x0: NDArray[np.float64] | None = None,
                  **options: Any) -> LexSolution:
    """Solve ``problem`` level by level (the reference).

    Parameters
    ----------
    problem : LexProblem
        The hierarchy.
    x0 : ndarray, optional
        Ignored (accepted for interface symmetry); the cascade starts at ``x = 0``, the
        minimum-norm point, so that its skipped levels agree with the tie-break rule.
    reg : float, default 1e-12
        Relative Tikhonov weight (``reg * N_k^2 * ||x||^2`` on level ``k``), a numerical
        regularisation only (it biases each level's cost by about ``reg``).
    min_norm : bool, default True
        Finish with the minimum-norm ``x`` of the set kept from all levels (the uniqueness rule).
    qp_solver : str, default "proxqp"
        ``"proxqp"`` uses proxsuite's dense API directly, ``"daqp"`` DAQP's plain QP mode directly
        (qpsolvers' wrapper passes a zero linear term, which DAQP rejects); any other name goes
        through ``qpsolvers.solve_problem(..., solver=qp_solver)``.
    max_iter : int, default 2000
        Iteration cap per QP.
    eps_abs : float, default 1e-10
        ProxQP's absolute accuracy.
    tol : float, default 1e-9
        Relative relaxation of the bounds kept from solved levels.
    snap : float, default 1e-7
        A row whose violation after its level's QP is below ``snap * (1 + |a_i x|)`` keeps its own
        bounds (that violation is the bias of ``reg``, not a conflict).
    skip_tol : float, default 1e-10
        A level is skipped when every row's violation at the current ``x`` is below
        ``skip_tol * (1 + |a_i x|)``.

    Returns
    -------
    LexSolution

    Raises
    ------
    SolverError
        A level's QP failed or hit ``max_iter`` with residuals too large to use.
    """
    reg = float(options["reg"])
    if not (np.isfinite(reg) and reg >= 0):
        raise ProblemError(f"option reg = {reg!r} must be finite and >= 0")
    solver = str(options["qp_solver"])
    if solver != "proxqp":
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise SolverError(f"qp_solver {solver!r} is not installed; qpsolvers has "
                              f"{sorted(qpsolvers.available_solvers)}")
    max_iter = int(options["max_iter"])
    eps_abs = float(options["eps_abs"])
    tol = float(options["tol"])
    skip_tol = float(options["skip_tol"])
    snap = float(options["snap"])
    direct = solver == "proxqp"
    thin_eq = direct
    t0 = time.perf_counter()
    n = problem.n
    x = np.zeros(n)
    Ah = np.zeros((0, n))
    loh = np.zeros(0)
    uph = np.zeros(0)
    iterations = 0
    skipped: list[int] = []
    for k, lev in enumerate(problem.levels):
        w = lev.weights if lev.weights is not None else np.ones(lev.m)
        ax = lev.A @ x
        v = ax - np.clip(ax, lev.lower, lev.upper)
        if np.all(np.abs(v) <= skip_tol * (1.0 + np.abs(ax))):
            skipped.append(k)
        else:
            P, C, lo, up = _level_qp(n, lev.A, lev.lower, lev.upper, w, reg, Ah, loh, uph)
            if direct:
                z, it = _solve_proxqp(P, C, lo, up, max_iter, eps_abs)
            elif solver == "daqp":
                z, it = _solve_daqp_qp(P, C, lo, up, max_iter)
            else:
                z, it = _solve_qpsolvers(P, C, lo, up, solver, max_iter, eps_abs)
            iterations += it
            x = z[:n]
            ax = lev.A @ x
        # keep the level: bounds moved to include A x*, relaxed by tol; equality rows stay
        # equalities (moved to A x*), as thin bands make ProxQP's infeasibility test misfire
        slack = tol * (1.0 + np.abs(ax))
        # rows violated only by the regularisation's bias keep their own bounds
        v = ax - np.clip(ax, lev.lower, lev.upper)
        ax = np.where(np.abs(v) <= snap * (1.0 + np.abs(ax)), ax - v, ax)
        is_eq = (lev.lower == lev.upper) & (np.abs(lev.violation(x)) == 0.0) if thin_eq else \
            np.zeros(lev.m, dtype=bool)
        Ah = np.vstack([Ah, lev.A])
        loh = np.concatenate([loh, np.where(is_eq, ax, np.minimum(lev.lower, ax) - slack)])
        uph = np.concatenate([uph, np.where(is_eq, ax, np.maximum(lev.upper, ax) + slack)])
    if options["min_norm"] and len(skipped) < len(problem):
        P = 2.0 * np.eye(n)
        if direct:
            x, it = _solve_proxqp(P, Ah, loh, uph, max_iter, eps_abs)
        elif solver == "daqp":
            x, it = _solve_daqp_qp(P, Ah, loh, uph, max_iter)
        else:
            x, it = _solve_qpsolvers(P, Ah, loh, uph, solver, max_iter, eps_abs)
        iterations += it
    elapsed = time.perf_counter() - t0
    return make_solution(problem, x, status="optimal", iterations=iterations, solve_time=elapsed,
                         backend="cascade", extras={"qp_solver": solver, "skipped_levels": skipped})
