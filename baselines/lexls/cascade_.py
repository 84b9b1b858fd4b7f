"""Reference backend: the level-by-level cascade of Kanoun et al. (2011), solved exactly.

Level ``k`` is one strictly convex QP in ``(x, v)``::

    minimise    sum_i (w_i v_i)^2 + reg N_k^2 ||x - c||^2
    subject to  lower_k <= A_k x - v <= upper_k          (this level, slack v free)
                lower'_j <= A_j x <= upper'_j, j < k      (upper levels, hard)

with ``N_k = max_i w_i ||a_i||``. The proximal term makes the Hessian positive definite (what an
exact active-set solver such as quadprog needs); its bias is removed by *proximal-point
iterations*: the QP is re-solved with the centre ``c`` moved to the last solution (``c = 0``
first, so that ties go to the small-norm point) until ``x`` stops moving (``prox_tol``) or
``prox_iter`` solves. At the fixed point the proximal term has zero gradient, so ``v`` is the
exact optimal violation of the level (not ``reg``-biased).

Kept set: the optimal violation vector of a weighted least-squares level is unique, so the
minimisers of level ``k`` inside the kept set are exactly the points with rows inside
``[min(lower, A x*), max(upper, A x*)]`` (Kanoun's rule). Those bounds are kept as hard rows,
widened by ``tol * (1 + |A x*|)`` only so that the next QP's feasible set has an interior at the
solver's rounding. That widening is the one remaining bias: a lower level can push an upper
level's row by at most ``tol (1 + |a x|)``, i.e. change an upper level's cost by at most about
``2 sum_i w_i^2 |v_i| tol (1 + |a_i x|)`` (reported per level in ``extras["tol_bound"]``).
A level whose rows the current ``x`` already satisfies has zero optimal violation and is skipped.
Last, ``x`` is replaced by the minimum-norm point of the kept set (the uniqueness rule shared
with the daqp backend).

Face polish (``polish=True``, the default; quadprog only): the proximal loop stops at a step of
``prox_tol``, and the kept bands are ``tol`` wide, so ``x`` sits up to that far from the exact
optimum; on ill-conditioned hierarchies the lower levels amplify it. After each level, ``x`` is
moved to the exact optimum of the active face quadprog reports (equalities at the unwidened kept
bounds, least squares on the level's active rows, by null spaces), if that point is feasible and
no worse. The MPC's retry in the control loop uses ``tol=1e-10, polish=False`` (the settings its
committed results were produced with; see ``baselines.mpc.controller.RETRY_OPTIONS``).

QP solvers (``qp_solver``): ``"quadprog"`` (default; Goldfarb-Idnani dual active set, exact to
rounding, called directly), ``"daqp"`` (DAQP's plain QP mode, an independent active-set code but
the same library as the daqp backend), ``"proxqp"`` (proxsuite's dense API with capped
iterations; an interior/ALM method: on MPC-size hierarchies it reports primal infeasibility on
the thin kept bands or stops at ``max_iter``, so it is kept as an option, not the reference),
or any other qpsolvers backend name.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ProblemError, SolverError
from .problem import Level, LexProblem
from .solution import LexSolution, make_solution

__all__ = ["solve_cascade", "OPTIONS", "level_qp", "solve_quadprog", "QPSolver", "QPResult"]

#: Options accepted by :func:`solve_cascade` and their defaults.
OPTIONS: dict[str, Any] = {"reg": 1e-8, "min_norm": True, "qp_solver": "quadprog", "max_iter": 2000,
                           "eps_abs": 1e-10, "tol": 1e-13, "skip_tol": 1e-12, "prox_iter": 30,
                           "prox_tol": 1e-13, "polish": True, "rank_tol": 1e-11}

Array = NDArray[np.float64]


def level_qp(n: int, A: Array, lo: Array, up: Array, w: Array, rho: float, centre: Array,
              Ah: Array, loh: Array, uph: Array) -> tuple[Array, Array, Array, Array, Array]:
    """Data ``(P, q, C, l, u)`` of level ``k``'s QP in ``z = (x, v)`` (cost ``0.5 z'Pz + q'z``)."""
    m = A.shape[0]
    P = np.zeros((n + m, n + m))
    P[np.arange(n), np.arange(n)] = 2.0 * rho
    P[np.arange(n, n + m), np.arange(n, n + m)] = 2.0 * w**2
    q = np.zeros(n + m)
    q[:n] = -2.0 * rho * centre
    C = np.zeros((m + Ah.shape[0], n + m))
    C[:m, :n] = A
    C[np.arange(m), n + np.arange(m)] = -1.0
    C[m:, :n] = Ah
    return P, q, C, np.concatenate([lo, loh]), np.concatenate([up, uph])


def _split(C: Array, lo: Array, up: Array) -> tuple[Array, Array, Array, Array, Array]:
    """Split rows into equalities ``(E, b)`` (``lo == up``) and two-sided rows ``(G, gl, gu)``."""
    eq = lo == up
    return C[eq], up[eq], C[~eq], lo[~eq], up[~eq]


def solve_quadprog(P: Array, q: Array, C: Array, lo: Array, up: Array) -> tuple[Array, int]:
    """One strictly convex QP with quadprog (``min 0.5 z'Pz + q'z``, ``lo <= C z <= up``)."""
    z, iters, _side = _solve_quadprog_active(P, q, C, lo, up)
    return z, iters


def _solve_quadprog_active(P: Array, q: Array, C: Array, lo: Array,
                           up: Array) -> tuple[Array, int, NDArray[np.int8]]:
    """As :func:`solve_quadprog`, plus the active set: ``side[i]`` is ``0`` (row ``i`` of ``C``
    inactive), ``-1`` (at ``lo``), ``+1`` (at ``up``) or ``2`` (an equality, ``lo == up``)."""
    import quadprog  # local: importing the package must not need the solver

    eq = lo == up
    rows = np.arange(C.shape[0])
    E, b, G, gl, gu = _split(C, lo, up)
    hi = np.isfinite(gu)
    lw = np.isfinite(gl)
    Ct = np.vstack([E, G[lw], -G[hi]]).T
    bb = np.concatenate([b, gl[lw], -gu[hi]])
    try:
        z, _f, _xu, iters, _lag, act = quadprog.solve_qp(P, -q, Ct if bb.size else None,
                                                         bb if bb.size else None, E.shape[0])
    except Exception as exc:  # foreign errors (ValueError "inconsistent") re-raised as ours
        raise SolverError(f"quadprog failed on a level QP: {exc}") from exc
    if not np.all(np.isfinite(z)):
        raise SolverError("quadprog returned a non-finite point")
    # column j of Ct -> (row of C, side)
    col_row = np.concatenate([rows[eq], rows[~eq][lw], rows[~eq][hi]])
    col_side = np.concatenate([np.full(int(eq.sum()), 2), np.full(int(lw.sum()), -1),
                               np.full(int(hi.sum()), 1)]).astype(np.int8)
    side = np.zeros(C.shape[0], dtype=np.int8)
    act = np.asarray(act, dtype=np.intp)
    act = act[act > 0] - 1  # 1-based, zero-padded
    side[col_row[act]] = col_side[act]
    side[rows[eq]] = 2
    return np.asarray(z), int(iters[0]), side


@dataclass(frozen=True)
class QPResult:
    """One QP's answer: ``z``, the solver's iterations and, where the solver reports it, its
    active set (per row of ``C``: ``0`` inactive, ``-1`` at ``lo``, ``+1`` at ``up``, ``2`` an
    equality), else ``None``."""

    z: Array
    iterations: int
    active: NDArray[np.int8] | None = None


class QPSolver:
    """A QP backend of the cascade: ``solve(P, q, C, lo, up) -> QPResult`` for
    ``min 0.5 z'Pz + q'z`` s.t. ``lo <= C z <= up``.

    ``"quadprog"`` (exact active set, reports it), ``"proxqp"`` (proxsuite's dense API),
    ``"daqp"`` (DAQP's plain QP mode) or any qpsolvers backend name; only quadprog reports an
    active set (``reports_active_set``)."""

    def __init__(self, name: str, *, max_iter: int = 2000, eps_abs: float = 1e-10) -> None:
        self.name = name
        self.max_iter = int(max_iter)
        self.eps_abs = float(eps_abs)
        self.reports_active_set = name == "quadprog"

    def solve(self, P: Array, q: Array, C: Array, lo: Array, up: Array) -> QPResult:
        if self.name == "quadprog":
            z, its, side = _solve_quadprog_active(P, q, C, lo, up)
            return QPResult(z, its, side)
        if self.name == "proxqp":
            z, its = _solve_proxqp(P, q, C, lo, up, self.max_iter, self.eps_abs)
        elif self.name == "daqp":
            z, its = _solve_daqp_qp(P, q, C, lo, up, self.max_iter)
        else:
            z, its = _solve_qpsolvers(P, q, C, lo, up, self.name, self.max_iter, self.eps_abs)
        return QPResult(z, its)


def _solve_proxqp(P: Array, q: Array, C: Array, lo: Array, up: Array, max_iter: int,
                  eps_abs: float) -> tuple[Array, int]:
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
            qp.init(P, q, E if E.size else None, b if E.size else None,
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


def _solve_daqp_qp(P: Array, q: Array, C: Array, lo: Array, up: Array,
                   max_iter: int) -> tuple[Array, int]:
    """One level QP with DAQP's plain (non-hierarchical) QP mode; ``f=None`` when ``q = 0``.

    (qpsolvers always passes a linear term, which DAQP rejects when it is zero: exit flag -8.)
    """
    import daqp  # local: importing the package must not need the solver

    try:
        z, _f, flag, info = daqp.solve(P, q if np.any(q) else None, C, np.minimum(up, 1e30),
                                       np.maximum(lo, -1e30), iter_limit=max_iter)
    except Exception as exc:  # foreign errors re-raised as ours
        raise SolverError(f"daqp raised {type(exc).__name__}: {exc}") from exc
    if flag != 1 or not np.all(np.isfinite(z)):
        raise SolverError(f"daqp failed on a level QP: exit flag {flag} after {info['iterations']} "
                          "iterations")
    return np.asarray(z), int(info["iterations"])


def _solve_qpsolvers(P: Array, q: Array, C: Array, lo: Array, up: Array, solver: str,
                     max_iter: int, eps_abs: float) -> tuple[Array, int]:
    import qpsolvers  # local: importing the package must not need the solver

    E, b, Cg, gl, gu = _split(C, lo, up)
    hi_rows = np.isfinite(gu)
    lo_rows = np.isfinite(gl)
    G = np.vstack([Cg[hi_rows], -Cg[lo_rows]])
    h = np.concatenate([gu[hi_rows], -gl[lo_rows]])
    kwargs: dict[str, Any] = {}
    if solver == "clarabel":
        kwargs = {"max_iter": max_iter}
    qp = qpsolvers.Problem(P, q, G if G.size else None, h if G.size else None,
                           E if E.size else None, b if E.size else None)
    try:
        sol = qpsolvers.solve_problem(qp, solver=solver, **kwargs)
    except Exception as exc:  # foreign errors re-raised as ours
        raise SolverError(f"qpsolvers/{solver} raised {type(exc).__name__}: {exc}") from exc
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        raise SolverError(f"qpsolvers/{solver} found no solution of a level QP")
    return np.asarray(sol.x, dtype=np.float64), 0


def _lstsq_min(M: Array, rhs: Array, rank_tol: float) -> Array:
    """Minimum-norm least-squares solution of ``M y = rhs`` (SVD, relative ``rank_tol``)."""
    if M.shape[0] == 0 or M.shape[1] == 0:
        return np.zeros(M.shape[1])
    return np.linalg.lstsq(M, rhs, rcond=rank_tol)[0]


def _null_space(M: Array, rank_tol: float) -> Array:
    """Orthonormal basis of the null space of ``M`` (columns)."""
    if M.shape[0] == 0:
        return np.eye(M.shape[1])
    # full V only; U is not needed (full U of a tall M would cost O(m^2 n))
    _u, sv, vt = np.linalg.svd(M, full_matrices=M.shape[0] < M.shape[1])
    r = int(np.sum(sv > rank_tol * max(float(sv[0]), 1e-300))) if sv.size else 0
    return vt[r:].T


def _face_point(x: Array, E: Array, d: Array, B: Array, b: Array, wb: Array,
                rank_tol: float) -> Array:
    """The exact point of an active face closest to ``x``: minimise ``||wb (B y - b)||^2`` over
    ``E y = d`` (least squares if inconsistent), and among the minimisers the one closest to ``x``.
    """
    y = x + _lstsq_min(E, d - E @ x, rank_tol) if E.shape[0] else x.copy()
    if B.shape[0]:
        Z = _null_space(E, rank_tol) if E.shape[0] else np.eye(x.size)
        if Z.shape[1]:
            y = y + Z @ _lstsq_min(wb[:, None] * (B @ Z), wb * (b - B @ y), rank_tol)
    return y


def _within(C: Array, lo: Array, up: Array, x: Array, slack: float) -> bool:
    """``lo - e <= C x <= up + e`` with ``e = slack (1 + ||c_i|| ||x||_inf + |C x|)``."""
    cx = C @ x
    e = slack * (1.0 + np.linalg.norm(C, axis=1) * float(np.max(np.abs(x), initial=0.0))
                 + np.abs(cx))
    return bool(np.all(cx >= lo - e) and np.all(cx <= up + e))


def _polish_level(x: Array, lev: Level, Ah: Array, loh: Array, uph: Array, loh0: Array,
                  uph0: Array, side: NDArray[np.int8], rank_tol: float) -> Array | None:
    """Level ``k``'s exact optimum on the face that quadprog found active, or ``None``.

    ``side`` is the active set of the level's QP (rows: this level's ``m``, then the kept rows).
    Kept rows active at a bound become equalities; this level's active rows become least-squares
    terms towards their active bound (a row inside its interval costs nothing, so the face's least
    squares is an upper bound of the level cost that is tight at the optimum). The result is
    accepted only if it keeps every kept row inside its band and costs no more than ``x``.
    """
    A, lo, up = lev.A, lev.lower, lev.upper
    w = lev.weights
    sk, sl = side[lev.m:], side[:lev.m]
    ek = sk != 0
    E = Ah[ek]
    d = np.where(sk[ek] == -1, loh0[ek], uph0[ek])
    el = sl != 0
    B = A[el]
    b = np.where(sl[el] == -1, lo[el], up[el])
    y = _face_point(x, E, d, B, b, w[el], rank_tol)
    if not np.all(np.isfinite(y)) or not _within(Ah, loh, uph, y, 1e-12):
        return None
    return y if lev.cost(y) <= lev.cost(x) * (1.0 + 1e-8) + 1e-300 else None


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
    reg : float, default 1e-8
        Relative weight of the proximal term (``reg * N_k^2 * ||x - c||^2`` on level ``k``). It
        makes the QP strictly convex; proximal-point iterations remove its bias, so it changes
        the speed of convergence, not the answer. Must be > 0 for quadprog.
    min_norm : bool, default True
        Finish with the minimum-norm ``x`` of the set kept from all levels (the uniqueness rule).
    qp_solver : str, default "quadprog"
        ``"quadprog"`` (called directly), ``"proxqp"`` (proxsuite's dense API, ``max_iter`` and
        ``eps_abs`` apply), ``"daqp"`` (DAQP's plain QP mode); any other name goes through
        ``qpsolvers.solve_problem(..., solver=qp_solver)``.
    max_iter : int, default 2000
        Iteration cap per QP (proxqp, daqp).
    eps_abs : float, default 1e-10
        ProxQP's absolute accuracy.
    tol : float, default 1e-13
        Relative widening of the bounds kept from solved levels (the only bias; see the module).
        Raised tenfold, up to 1e-7, only while a QP fails. (1e-10, the default before, made
        ill-conditioned hierarchies disagree with DAQP: the vertices of thin kept bands moved by
        ``tol`` times the conditioning; measured in docs/solver.md.)
    skip_tol : float, default 1e-12
        A level is skipped when every row's violation at the current ``x`` is below
        ``skip_tol * (1 + |a_i x|)``.
    prox_iter : int, default 30
        Most proximal-point solves per level.
    prox_tol : float, default 1e-13
        Proximal iterations stop when ``||x_new - x_old||_inf <= prox_tol * (1 + ||x||_inf)``.
    polish : bool, default True
        After a level's proximal loop (quadprog only), move ``x`` to the exact optimum of the face
        that quadprog found active: kept rows active at a bound as equalities at their *unwidened*
        bounds, this level's active rows as least squares, the point of that face closest to
        ``x`` (null-space method). Accepted only if it keeps every kept row in its band and
        costs no more (1e-8 relative); else ``x`` stays. The final minimum-norm point is polished
        the same way. ``extras["polished"]`` says, per solved level (and last the minimum-norm
        step), whether it was.
    rank_tol : float, default 1e-11
        Relative singular-value threshold of the polish's rank decisions.

    Returns
    -------
    LexSolution
        ``extras``: ``qp_solver``, ``skipped_levels``, ``prox_solves`` (QPs per level) and
        ``tol_bound`` (per level, the bound on how much the kept-band widening can change that
        level's cost).

    Raises
    ------
    SolverError
        A level's QP failed or hit ``max_iter`` with residuals too large to use.
    """
    reg = float(options["reg"])
    if not (np.isfinite(reg) and reg >= 0):
        raise ProblemError(f"option reg = {reg!r} must be finite and >= 0")
    solver = str(options["qp_solver"])
    if solver not in ("proxqp", "quadprog", "daqp"):
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise SolverError(f"qp_solver {solver!r} is not installed; qpsolvers has "
                              f"{sorted(qpsolvers.available_solvers)}")
    if solver == "quadprog" and reg <= 0:
        raise ProblemError("qp_solver 'quadprog' needs reg > 0 (a positive definite Hessian)")
    max_iter = int(options["max_iter"])
    eps_abs = float(options["eps_abs"])
    tol = float(options["tol"])
    skip_tol = float(options["skip_tol"])
    prox_iter = max(1, int(options["prox_iter"]))
    prox_tol = float(options["prox_tol"])

    backend = QPSolver(solver, max_iter=max_iter, eps_abs=eps_abs)

    t0 = time.perf_counter()
    n = problem.n
    x = np.zeros(n)
    kept_ax: list[Array] = []  # A_j x* of every solved level j (its kept bounds' anchor)
    tol_k = tol  # current widening; raised tenfold (to at most tol_max) when a QP fails
    tol_max = max(tol, 1e-7)

    def kept_parts() -> tuple[Array, Array, Array, Array]:
        """Rows kept from the solved levels, their unwidened bounds and ``1 + |A x*|``."""
        levs = problem.levels[: len(kept_ax)]
        if not levs:
            return np.zeros((0, n)), np.zeros(0), np.zeros(0), np.zeros(0)
        return (np.vstack([lev.A for lev in levs]),
                np.concatenate([np.minimum(lev.lower, a) for lev, a in zip(levs, kept_ax)]),
                np.concatenate([np.maximum(lev.upper, a) for lev, a in zip(levs, kept_ax)]),
                1.0 + np.abs(np.concatenate(kept_ax)))

    def kept(t: float) -> tuple[Array, Array, Array]:
        """The kept rows with their bounds widened by ``t (1 + |A x*|)``."""
        Ah, lo0, up0, scale = kept_parts()
        return Ah, lo0 - t * scale, up0 + t * scale

    def qp_widening(build: Any) -> QPResult:
        nonlocal tol_k
        while True:
            try:
                return backend.solve(*build(*kept(tol_k)))
            except SolverError:
                if tol_k * 10.0 > tol_max * (1.0 + 1e-12):
                    raise
                tol_k *= 10.0

    iterations = 0
    skipped: list[int] = []
    prox_solves: list[int] = []
    polished: list[bool] = []
    polish = bool(options["polish"])
    rank_tol = float(options["rank_tol"])
    for k, lev in enumerate(problem.levels):
        w = lev.weights
        ax = lev.A @ x
        v = ax - np.clip(ax, lev.lower, lev.upper)
        solves = 0
        if np.all(np.abs(v) <= skip_tol * (1.0 + np.abs(ax))):
            skipped.append(k)
        else:
            rho = reg * (float(np.max(w * np.linalg.norm(lev.A, axis=1), initial=0.0)) or 1.0) ** 2
            centre = np.zeros(n)
            while solves < prox_iter:
                c_ = centre
                res = qp_widening(lambda Ah, loh, uph: level_qp(
                    n, lev.A, lev.lower, lev.upper, w, rho, c_, Ah, loh, uph))
                z = res.z
                iterations += res.iterations
                solves += 1
                x = z[:n]
                step = float(np.max(np.abs(x - centre), initial=0.0))
                centre = x
                if step <= prox_tol * (1.0 + float(np.max(np.abs(x), initial=0.0))):
                    break
            if polish and res.active is not None:
                Ah, lo0, up0, scale = kept_parts()
                y = _polish_level(x, lev, Ah, lo0 - tol_k * scale, up0 + tol_k * scale, lo0, up0,
                                  res.active, rank_tol)
                x = x if y is None else y
                polished.append(y is not None)
            ax = lev.A @ x
        prox_solves.append(solves)
        kept_ax.append(ax)  # keep the level (Kanoun): bounds moved to include A x*
    if options["min_norm"] and len(skipped) < len(problem):
        res = qp_widening(lambda Ah, loh, uph: (2.0 * np.eye(n), np.zeros(n), Ah, loh, uph))
        x = res.z
        iterations += res.iterations
        if polish and res.active is not None:
            Ah, lo0, up0, scale = kept_parts()
            side = res.active
            act = side != 0
            # the minimum-norm point of the active face: the min-norm solution of its equalities
            y = _lstsq_min(Ah[act], np.where(side[act] == -1, lo0[act], up0[act]), rank_tol)
            ok = bool(np.all(np.isfinite(y))
                      and _within(Ah, lo0 - tol_k * scale, up0 + tol_k * scale, y, 1e-12)
                      and float(y @ y) <= float(x @ x) * (1.0 + 1e-12) + 1e-300)
            x = y if ok else x
            polished.append(ok)
    tol_bound = []
    for lev, a in zip(problem.levels, kept_ax):
        d = tol_k * (1.0 + np.abs(a))
        v = a - np.clip(a, lev.lower, lev.upper)
        tol_bound.append(float(np.sum(lev.weights**2 * (2.0 * np.abs(v) + d) * d)))
    elapsed = time.perf_counter() - t0
    return make_solution(problem, x, status="optimal", iterations=iterations, solve_time=elapsed,
                         backend="cascade", extras={"qp_solver": solver, "skipped_levels": skipped,
                                                    "prox_solves": prox_solves, "tol_used": tol_k,
                                                    "tol_bound": np.array(tol_bound),
                                                    "polished": polished})
