"""Prototype (not a backend): exact level-by-level least squares by a primal active-set method.

Kept for the solver work (docs/solver.md, "A solver of our own: the prototype"): on the corpus
``tests/data/lexcorpus.npz`` it is certified on 55 of 64 `fine` problems (the default path: 61)
and fails to converge on 2, at ~65 ms median in numpy. Run it with
``python bench/lexcorpus.py --backend active-prototype``.

Each level ``k`` is the convex, piecewise-quadratic problem

    minimise    f(y) = sum_i (w_i dist(a_i x, [lower_i, upper_i]))^2,   x = x_ref + Z y
    subject to  the hard rows of the levels above (rows they meet, with their own bounds),

where ``x = x_ref + Z y`` is what the levels above left free: every row a level above could not
meet is **pinned** at the value it takes at that level's optimum (its optimal violation is unique,
so every minimiser of that level gives the row that value), and so is every equality row. Pinned
rows are eliminated, not kept as constraints: ``Z`` is an orthonormal basis of their null space,
computed by an SVD with a rank tolerance (``rank_tol``), so that dependent pinned rows (the
degenerate active sets of the ``paper`` preset, 50-65 rows on 64 variables) are neither a thin band
nor a set of dependent equalities. Rows a level above meets join the hard set with their own
(exact, unwidened) bounds.

A level is solved from the previous level's point (feasible for the hard set) by a primal
active-set method on ``f``, which is convex and continuously differentiable: the working set
holds independent hard rows at a bound; the step minimises the quadratic model of ``f`` (the rows
currently violated, each towards the bound it violates) in the null space of the working set
(minimum-norm least squares); the step length is the exact minimiser of ``f`` along the step
(``f'`` is piecewise linear and non-decreasing along a line: a search over its breakpoints),
capped by the first hard row it would cross, which then joins the working set. At a zero step
the working set's multipliers are checked; a row with a multiplier of the wrong sign leaves it.
No regularisation, no proximal term: at termination the KKT conditions of the level hold, so the
point is the level's exact optimum (to rounding). A level whose rows the current point already
meets costs no iteration.

After the last level, if variables are still free, the minimum-norm point of the final set is
returned (the uniqueness rule of the other backends); the MPC's objectives level has full rank,
so its solution is unique and this step does not run.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from baselines.lexls.errors import ProblemError, SolverError
from baselines.lexls.problem import LexProblem
from baselines.lexls.solution import LexSolution, make_solution

__all__ = ["solve_active", "OPTIONS", "least_squares_level"]

Array = NDArray[np.float64]
_DEBUG = False  # per-iteration trace (development)

#: Options accepted by :func:`solve_active` and their defaults.
OPTIONS: dict[str, Any] = {"zero_tol": 1e-10, "rank_tol": 1e-6, "active_tol": 1e-11,
                           "max_iter": 2000, "min_norm": True, "band": 1e-12}


def _unit_live(A: Array, lo: Array, up: Array) -> tuple[Array, Array, Array, Array, Array]:
    """Rows scaled to unit norm; rows of norm below ``1e-10`` (constant) left out."""
    norms = np.sqrt(np.einsum("ij,ij->i", A, A))
    live = norms > 1e-10
    s = norms[live]
    return A[live] / s[:, None], lo[live] / s, up[live] / s, s, live


def _nnls(C: Array, g: Array) -> tuple[Array, Array]:
    """``min ||C mu - g||`` over ``mu >= 0`` (scipy's Lawson-Hanson); ``mu`` and ``g - C mu``."""
    from scipy.optimize import nnls

    if C.shape[1] == 0:
        return np.zeros(0), g.copy()
    mu, _rnorm = nnls(C, g, maxiter=50 * (C.shape[1] + 1))
    return mu, g - C @ mu


def least_squares_level(H: Array, hl: Array, hu: Array, A: Array, lo: Array, up: Array, w: Array,
                        y: Array, *, active_tol: float = 1e-11, max_iter: int = 2000
                        ) -> tuple[Array, int]:
    """Minimise ``sum (w_i dist(a_i y, [lo_i, up_i]))^2`` subject to ``hl <= H y <= hu`` from ``y``.

    ``y`` must meet the hard rows (to ``active_tol``); every row is unit norm. Returns the optimum
    and the number of iterations.

    Working set: independent hard rows at a bound. The step minimises the quadratic model of the
    cost (the rows violated now, each towards the bound it violates) in the working set's null
    space. At a point where that step is zero, optimality is decided over *every* hard row at a
    bound by a non-negative least-squares fit of the gradient by their signed normals (so a
    degenerate vertex, with more rows at a bound than variables, is handled without cycling): a
    zero residual is the KKT conditions; otherwise the rows with a positive multiplier become the
    working set, and if that changes nothing, or if a model step is blocked at once by a row at a
    bound, the step is the residual itself (the projected steepest descent, feasible for every
    row at a bound).

    Raises
    ------
    SolverError
        ``max_iter`` iterations without meeting the optimality conditions.
    """
    r = y.size
    y = y.copy()
    work: list[int] = []
    Aw = A * w[:, None]
    # a cost below this is zero: every row within 1e-12 of its bounds (unit rows)
    fzero = 1e-24 * float(np.sum(w * w))
    equal = lo == up
    finite_lo = np.isfinite(hl)
    finite_up = np.isfinite(hu)
    projected = False
    last_kkt: Array | None = None  # the point of the last optimality check
    for iteration in range(max_iter):
        ay = A @ y
        above = ay > up
        below = ay < lo
        out = above | below | equal  # an equality row is always a least-squares term
        target = np.where(above, up, lo)
        resid = np.where(out, ay - target, 0.0)
        fval = float(np.sum((w * resid) ** 2))
        if fval <= fzero:
            return y, iteration
        g = 2.0 * (Aw.T @ (w * resid))
        hy = H @ y
        if projected:
            d = None
        else:
            if work:
                q, _ = np.linalg.qr(H[work].T, mode="complete")
                N = q[:, len(work):]
                M = Aw[out] @ N
                t = np.linalg.lstsq(M, -w[out] * resid[out], rcond=None)[0] if M.shape[1] else np.zeros(0)
                d = N @ t
            else:
                d = np.linalg.lstsq(Aw[out], -w[out] * resid[out], rcond=None)[0]
            gain = float(np.sum((Aw[out] @ d) ** 2))
            if gain <= fzero + 1e-14 * fval:
                d = None
        model_step = d is not None
        if _DEBUG:
            print("it", iteration, "out", int(out.sum()), "W", len(work), "fval", repr(fval), "model" if model_step else "kkt", "proj", projected)
        if d is None:
            # optimality over every hard row at a bound
            with np.errstate(invalid="ignore"):
                at_lo = finite_lo & (hy - hl <= active_tol * (1.0 + np.abs(hl)))
                at_up = finite_up & (hu - hy <= active_tol * (1.0 + np.abs(hu)))
            act = np.flatnonzero(at_lo | at_up)
            gnorm = float(np.linalg.norm(g))
            if act.size == 0:
                # no hard row at a bound and no model step left: the model's least-squares step
                # is the exact Newton step of the cost's current piece, so this is its minimum
                return y, iteration
            sign = np.where(at_lo[act], 1.0, -1.0)
            C = (H[act] * sign[:, None]).T  # columns: normals pointing into the feasible side
            mu, rho = _nnls(C, g)
            rnorm = float(np.linalg.norm(rho))
            if rnorm <= 1e-14 * gnorm + 1e-16 * np.sqrt(fval):
                if _DEBUG:
                    print("KKT OK", rnorm, gnorm)
                return y, iteration
            new_work = [int(j) for j in act[mu > 0.0]]
            stalled = last_kkt is not None and np.array_equal(last_kkt, y)
            last_kkt = y.copy()
            if not projected and not stalled and sorted(new_work) != sorted(work):
                work = new_work
                continue
            d = -rho  # projected steepest descent: feasible for every row at a bound (to rounding)
            projected = False
            block_rows = np.ones(H.shape[0], dtype=bool)
            steepest = True
        else:
            block_rows = np.ones(H.shape[0], dtype=bool)
            block_rows[work] = False
            steepest = False
        # the step, capped by the first hard row that it would cross
        alpha_max = np.inf
        block = -1
        if H.shape[0]:
            hd = H @ d
            small = np.full(H.shape[0], 1e-13 * float(np.linalg.norm(d)))
            if steepest:
                # the rows at a bound meet the steepest feasible descent exactly up to rounding:
                # a rounding-size component against them does not block it
                small[act] = 1e-10 * float(np.linalg.norm(d))
            dec = block_rows & (hd < -small) & finite_lo
            inc = block_rows & (hd > small) & finite_up
            for mask, bound in ((dec, hl), (inc, hu)):
                if np.any(mask):
                    steps = np.maximum((bound[mask] - hy[mask]) / hd[mask], 0.0)
                    i = int(np.argmin(steps))
                    if steps[i] < alpha_max:
                        alpha_max, block = float(steps[i]), int(np.flatnonzero(mask)[i])
        if alpha_max <= 0.0:
            if steepest:
                if _DEBUG:
                    print("STEEPEST BLOCKED rnorm", rnorm, "gnorm", gnorm, "block", block, "hd", float((H @ d)[block]), "slack", float(min(abs(hy[block]-hl[block]), abs(hu[block]-hy[block]))), "in act", block in act)
                return y, iteration  # no feasible descent to rounding: optimal
            if not projected and block >= 0 and block not in work and len(work) < r:
                work.append(block)  # blocked at once: the row joins the working set
            else:
                projected = True  # a degenerate vertex: take the projected steepest descent
            continue
        ad = A @ d
        alpha = -1.0
        if model_step:
            # the full step first (it may cross many kinks at once: semismooth Newton), kept if
            # it decreases the cost enough (Armijo); else the exact minimiser along the step
            full = min(1.0, alpha_max)
            z = ay + full * ad
            f_full = float(np.sum((w * (z - np.clip(z, lo, up))) ** 2))
            if f_full <= fval - 2e-4 * full * gain:
                alpha = full
        if alpha < 0.0:
            alpha = _line_min(ay, ad, lo, up, w, alpha_max)
        y = y + alpha * d
        if _DEBUG and H.shape[0]:
            hy2 = H @ y
            bad = max(float(np.max(hl - hy2, initial=0)), float(np.max(hy2 - hu, initial=0)))
            if bad > 1e-9:
                print("VIOLATION", bad, "model" if model_step else "projected", "alpha", alpha, "amax", alpha_max, "block", block)
        if block >= 0 and alpha >= alpha_max and block not in work:
            work.append(block)
    raise SolverError(f"the active-set level solve did not converge in {max_iter} iterations "
                      f"({A.shape[0]} rows, {H.shape[0]} hard rows, {r} free variables)")


def _dphi(alpha: float, ay: Array, ad: Array, lo: Array, up: Array, w2: Array) -> float:
    z = ay + alpha * ad
    return float(np.sum(w2 * ad * (z - np.clip(z, lo, up))))


def _line_min(ay: Array, ad: Array, lo: Array, up: Array, w: Array, alpha_max: float) -> float:
    """Exact minimiser on ``[0, alpha_max]`` of ``sum (w_i dist(ay_i + a ad_i, [lo_i, up_i]))^2``.

    Its derivative is piecewise linear and non-decreasing in ``a``; its kinks are where a row
    reaches a bound. A search over the kinks finds the segment of the root, then the root."""
    w2 = w * w
    with np.errstate(divide="ignore", invalid="ignore"):
        kinks = np.concatenate([(lo - ay) / ad, (up - ay) / ad])
    kinks = kinks[np.isfinite(kinks) & (kinks > 0.0) & (kinks < alpha_max)]
    kinks = np.unique(kinks)
    hi = alpha_max if np.isfinite(alpha_max) else None
    if hi is not None and _dphi(hi, ay, ad, lo, up, w2) <= 0.0:
        return hi
    # points: 0, kinks..., (hi); find the first with dphi >= 0
    pts = kinks if hi is None else np.append(kinks, hi)
    if pts.size == 0:
        pts = np.array([1.0])
    left, right = -1, pts.size - 1  # dphi(0) < 0; find the first index with dphi >= 0
    if _dphi(float(pts[right]), ay, ad, lo, up, w2) < 0.0:
        # beyond the last kink f is one quadratic (hi is None here): go to its minimum
        a0 = float(pts[right])
        g0 = _dphi(a0, ay, ad, lo, up, w2)
        z = ay + a0 * ad
        outside = (z > up) | (z < lo)
        curv = float(np.sum(w2[outside] * ad[outside] ** 2))
        return a0 - g0 / curv if curv > 0.0 else a0
    while right - left > 1:
        mid = (left + right) // 2
        if _dphi(float(pts[mid]), ay, ad, lo, up, w2) >= 0.0:
            right = mid
        else:
            left = mid
    a = 0.0 if left < 0 else float(pts[left])
    b = float(pts[right])
    ga = _dphi(a, ay, ad, lo, up, w2)
    gb = _dphi(b, ay, ad, lo, up, w2)
    if gb - ga <= 0.0:
        return b
    return a - ga * (b - a) / (gb - ga)


class _Space:
    """``x = x_ref + Z y`` left free by the pinned rows, and the hard rows (unit norm, x-space)."""

    def __init__(self, n: int) -> None:
        self.x_ref = np.zeros(n)
        self.Z = np.eye(n)
        self.A = np.zeros((0, n))
        self.lo = np.zeros(0)
        self.up = np.zeros(0)

    @property
    def r(self) -> int:
        return int(self.Z.shape[1])

    def pin(self, A: Array, x: Array, rank_tol: float) -> None:
        self.x_ref = x.copy()
        if A.shape[0] == 0 or self.r == 0:
            return
        _u, s, vt = np.linalg.svd(A @ self.Z, full_matrices=True)
        rank = int(np.sum(s > rank_tol * max(1.0, float(s[0]))))
        self.Z = self.Z @ vt[rank:].T

    def add_hard(self, A: Array, lo: Array, up: Array) -> None:
        self.A = np.vstack([self.A, A])
        self.lo = np.concatenate([self.lo, lo])
        self.up = np.concatenate([self.up, up])

    def reduced(self, A: Array, lo: Array, up: Array) -> tuple[Array, Array, Array, Array, Array]:
        """Rows in ``y`` (unit norm, constant rows left out), their scale and the live mask."""
        ax = A @ self.x_ref
        return _unit_live(A @ self.Z, lo - ax, up - ax)


def solve_active(problem: LexProblem, x0: Array | None = None, **options: Any) -> LexSolution:
    """Solve ``problem`` exactly, level by level (see the module docstring).

    Parameters
    ----------
    problem : LexProblem
        The hierarchy.
    x0 : ndarray, optional
        Ignored (each level starts from the previous level's point; the first from 0).
    zero_tol : float, default 1e-10
        A row whose unit-row violation at its level's optimum is at most this counts as met.
    rank_tol : float, default 1e-9
        Relative singular-value threshold of the pinned rows' rank.
    active_tol : float, default 1e-11
        A hard row within this of a bound (unit rows, times ``1 + |bound|``) starts a level in
        the working set.
    max_iter : int, default 2000
        Active-set iterations per level.
    min_norm : bool, default True
        Return the minimum-norm point of the final set when variables are left free.

    Returns
    -------
    LexSolution
        ``extras``: ``iterations_per_level``, ``free`` (variables left free after the last level).

    Raises
    ------
    ProblemError
        A non-positive tolerance or ``max_iter``.
    SolverError
        A level did not converge in ``max_iter`` iterations.
    """
    for key in ("zero_tol", "rank_tol", "active_tol"):
        value = options[key]
        if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
            raise ProblemError(f"option {key} = {value!r} must be a finite float > 0")
    if not (isinstance(options["max_iter"], (int, np.integer)) and options["max_iter"] >= 1):
        raise ProblemError(f"option max_iter = {options['max_iter']!r} must be an int >= 1")
    zero_tol, rank_tol = float(options["zero_tol"]), float(options["rank_tol"])
    kw = {"active_tol": float(options["active_tol"]), "max_iter": int(options["max_iter"])}
    t0 = time.perf_counter()
    n = problem.n
    space = _Space(n)
    x = np.zeros(n)
    per_level: list[int] = []
    total = 0
    for lev in problem.levels:
        if space.r == 0:
            per_level.append(0)
            continue
        norms = np.sqrt(np.einsum("ij,ij->i", lev.A, lev.A))
        s = np.where(norms > 0.0, norms, 1.0)
        Au, lou, upu = lev.A / s[:, None], lev.lower / s, lev.upper / s
        Ay, loy, upy, sy, live = space.reduced(Au, lou, upu)
        w = lev.weights[live] * s[live] * sy  # type: ignore[index]
        H, hl, hu, _hs, _hlive = space.reduced(space.A, space.lo, space.up)
        y, iters = least_squares_level(H, hl, hu, Ay, loy, upy, w, np.zeros(space.r), **kw)
        per_level.append(iters)
        total += iters
        x = space.x_ref + space.Z @ y
        ax = Au @ x
        viol = ax - np.clip(ax, lou, upu)
        pinned = (np.abs(viol) > zero_tol) | (lou == upu)
        space.pin(Au[pinned], x, rank_tol)
        # a violated row also keeps its band [min(lower, A x*), max(upper, A x*)] as a hard row:
        # in the directions the rank tolerance left free it may move, but never further out
        met = ~(lou == upu)
        # met rows keep their bounds, widened to the point's value if it is outside by less than
        # zero_tol (Kanoun's band): the hard set always contains the current point
        lo_h = np.minimum(lou[met], ax[met])
        up_h = np.maximum(upu[met], ax[met])
        band = float(options["band"])
        space.add_hard(Au[met], lo_h - band * (1.0 + np.abs(lo_h)), up_h + band * (1.0 + np.abs(up_h)))
    if space.r and options["min_norm"]:
        H, hl, hu, _hs, _hlive = space.reduced(space.A, space.lo, space.up)
        target = -(space.Z.T @ space.x_ref)
        y, iters = least_squares_level(H, hl, hu, np.eye(space.r), target, target, np.ones(space.r),
                                       np.zeros(space.r), **kw)
        total += iters
        x = space.x_ref + space.Z @ y
    if not np.all(np.isfinite(x)):
        raise SolverError("the active backend produced a non-finite x")
    return make_solution(problem, x, status="optimal", iterations=total,
                         solve_time=time.perf_counter() - t0, backend="active",
                         extras={"iterations_per_level": per_level, "free": space.r})
