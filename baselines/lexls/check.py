"""Independent checks of a lexicographic solution (used by the tests and ``bench/lexagree.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .cascade_ import level_qp, solve_quadprog
from .errors import LexError, ProblemError, SolverError
from .problem import LexProblem

__all__ = ["level_optimum", "level_minimiser", "certify", "LevelCertificate", "null_space", "near_null", "NearNull", "active_rows"]


def level_optimum(problem: LexProblem, x: NDArray[np.float64], k: int, *, band: float = 1e-14,
                  pin_equalities: bool = True, max_solves: int = 50) -> float:
    """Level ``k``'s exact optimal cost with the levels above it held at their values at ``x``:
    its cost at :func:`level_minimiser`'s point (the hold, the band and the errors are that
    function's)."""
    lev_x = level_minimiser(problem, x, k, band=band, pin_equalities=pin_equalities,
                            max_solves=max_solves)
    return problem.levels[k].cost(lev_x)


def level_minimiser(problem: LexProblem, x: NDArray[np.float64], k: int, *, band: float = 1e-14,
                    pin_equalities: bool = True, max_solves: int = 50) -> NDArray[np.float64]:
    """A point minimising level ``k`` with the levels above it held at their values at ``x``.

    "Held": no upper row may be more violated than at ``x``. An upper row ``lower < upper`` is
    kept inside ``[min(lower, A x), max(upper, A x)]``, widened by ``band (1 + |A x|)`` (a few
    ulps by default: rounding room, not freedom); an equality row (``lower == upper``) is pinned
    at its value ``A x`` and eliminated (``pin_equalities``; else it gets the same band). Level
    ``k`` is then solved by quadprog with proximal-point iterations started at ``x`` (up to
    ``max_solves`` QPs). A solution whose level ``k`` costs more than this point's is not
    lexicographically optimal *given its own upper levels* (:func:`level_optimum`).

    Why the band is tiny: on the MPC's hierarchies a lower level's optimum can move by 1e-5
    relative when the upper rows are given 1e-12 of room (docs/solver.md measures it), i.e. a
    wider band lets the certificate buy a lower level with an upper level's deterioration.
    If quadprog calls the held set inconsistent (it contains ``x``; rounding at a vertex), the
    band is widened tenfold, up to 1e-12.

    Raises
    ------
    ProblemError
        ``k`` is not a level index or ``x`` has the wrong shape.
    SolverError
        quadprog fails at every band.
    """
    x = _level_and_point(problem, x, k)
    levs = problem.levels[:k]
    n = problem.n
    Ah = np.vstack([lev.A for lev in levs]) if levs else np.zeros((0, n))
    ax = Ah @ x
    lo = np.concatenate([lev.lower for lev in levs]) if levs else np.zeros(0)
    up = np.concatenate([lev.upper for lev in levs]) if levs else np.zeros(0)
    pinned = (lo == up) if pin_equalities else np.zeros(lo.shape, dtype=bool)
    Z = null_space(Ah[pinned])
    lev = problem.levels[k]
    w = lev.weights
    rho = 1e-8 * (float(np.max(w * np.linalg.norm(lev.A, axis=1), initial=0.0)) or 1.0) ** 2
    H = Ah[~pinned] @ Z
    hx = ax[~pinned]
    b = band
    while True:
        d = b * (1.0 + np.abs(hx))
        hl = np.minimum(lo[~pinned], hx) - d - hx
        hu = np.maximum(up[~pinned], hx) + d - hx
        try:
            y = _prox_level(Z.shape[1], lev.A @ Z, lev.lower - lev.A @ x, lev.upper - lev.A @ x, w,
                            rho, H, hl, hu, max_solves)
            break
        except SolverError:
            if b * 10.0 > 1e-12 * (1.0 + 1e-9):
                raise
            b *= 10.0
    return x + Z @ y


def null_space(M: NDArray[np.float64], rank_tol: float = 1e-12) -> NDArray[np.float64]:
    """Orthonormal basis (columns) of the null space of ``M`` (SVD, relative ``rank_tol``)."""
    n = M.shape[1]
    if M.shape[0] == 0:
        return np.eye(n)
    _u, sv, vt = np.linalg.svd(M, full_matrices=True)
    r = int(np.sum(sv > rank_tol * max(float(sv[0]), 1e-300))) if sv.size else 0
    return vt[r:].T


def _prox_level(r: int, A: NDArray[np.float64], lo: NDArray[np.float64], up: NDArray[np.float64],
                w: NDArray[np.float64], rho: float, H: NDArray[np.float64], hl: NDArray[np.float64],
                hu: NDArray[np.float64], max_solves: int) -> NDArray[np.float64]:
    """``y`` minimising ``sum (w v)^2`` over ``lo <= A y - v <= up``, ``hl <= H y <= hu`` by
    proximal-point iterations from ``y = 0``."""
    if r == 0:
        return np.zeros(0)
    c = np.zeros(r)
    for _ in range(max_solves):
        z, _ = solve_quadprog(*level_qp(r, A, lo, up, w, rho, c, H, hl, hu))
        done = np.max(np.abs(z[:r] - c), initial=0.0) <= 1e-13 * (1 + np.max(np.abs(c), initial=0.0))
        c = z[:r]
        if done:
            break
    return c


@dataclass(frozen=True)
class LevelCertificate:
    """One level of :func:`certify`: its cost at ``x``, its optimum given the levels above, and
    whether the cost is within ``rtol * optimum + atol`` of it (``optimum`` None: the
    certificate's own QP failed, ``ok`` False)."""

    level: int
    name: str
    cost: float
    optimum: float | None
    ok: bool
    #: why the level is not certified ("" where it is): how far above its optimum (or that the
    #: certificate's QP failed), and, where :func:`near_null` finds one, the direction the upper
    #: levels fix only to rounding-size cost, which makes the optimum depend on the hold
    reason: str = ""


def certify(problem: LexProblem, x: NDArray[np.float64], *, rtol: float = 1e-6,
            atol: float = 1e-8, band: float = 1e-14,
            pin_equalities: bool = True) -> tuple[LevelCertificate, ...]:
    """Check every level of ``x`` against :func:`level_optimum` (the upper levels held at ``x``).

    A level that costs at most ``atol`` at ``x`` is certified without a QP (no level costs less
    than 0). ``x`` is lexicographically optimal, to these tolerances, iff every entry is ``ok``.
    """
    x = np.asarray(x, dtype=np.float64)
    out = []
    for k, lev in enumerate(problem.levels):
        cost = lev.cost(x)
        if cost <= atol:
            out.append(LevelCertificate(k, lev.name, cost, 0.0, True))
            continue
        try:
            opt: float | None = level_optimum(problem, x, k, band=band,
                                                    pin_equalities=pin_equalities)
        except LexError:
            opt = None
        ok = opt is not None and cost <= opt * (1.0 + rtol) + atol
        reason = ""
        if not ok:
            reason = ("the certificate's own QP failed on the held set" if opt is None else
                      f"cost {cost:.9g} is {(cost - opt) / max(opt, 1e-300):.2e} relative above its "
                      f"optimum {opt:.9g} given the upper levels (allowed: {rtol:g} relative + {atol:g})")
            dirs = near_null(problem, x, k)
            if dirs:
                d = dirs[0]
                reason += (f"; ill-determined: the upper levels' active rows have {len(dirs)} singular "
                           f"value(s) between {NEAR_NULL[0]:g} and {NEAR_NULL[1]:g} of their largest "
                           f"(smallest {d.sigma:.1e}, mostly variables {d.variables[0]} and "
                           f"{d.variables[1]}): they fix those directions only to ~sigma^2 of their "
                           "cost, so this level's optimum given them depends on how tightly they are "
                           "held, not on the solver (docs/solver.md, 'Which variables span the valley')")
        out.append(LevelCertificate(k, lev.name, cost, opt, ok, reason))
    return tuple(out)


#: the relative singular values :func:`near_null` reports: above rounding, below a clear rank
NEAR_NULL = (1e-12, 1e-5)


@dataclass(frozen=True)
class NearNull:
    """A direction the upper levels fix only weakly (:func:`near_null`): its singular value
    relative to the largest, and the two variables with the largest entries of its right
    singular vector (indices into ``x``)."""

    sigma: float
    variables: tuple[int, int]


def near_null(problem: LexProblem, x: NDArray[np.float64], k: int, *,
              active_tol: float = 1e-9) -> tuple[NearNull, ...]:
    """The near-null directions of the rows of levels ``0..k-1`` that are active at ``x``.

    Active: violated, or within ``active_tol (1 + |a x|)`` of a bound; each row weighted by its
    level's weight. Returned: every singular value of that matrix strictly between
    ``NEAR_NULL[0]`` and ``NEAR_NULL[1]`` of its largest, smallest first. Such a direction moves
    the upper levels' cost only by ~``sigma^2``: where a lower level depends on it at order 1,
    its optimum "given the upper levels" is not determined in double precision (it depends on
    how tightly the upper rows are held), which is why :func:`certify` cannot certify it.
    Empty where there is none (every direction either free or clearly fixed).
    """
    x = _level_and_point(problem, x, k)
    R = active_rows(problem, x, k, active_tol=active_tol)
    if R.shape[0] == 0:
        return ()
    _u, s, vt = np.linalg.svd(R)
    if not s[0] > 0.0:
        return ()
    out = []
    for j in range(s.size - 1, -1, -1):
        rel = float(s[j] / s[0])
        if NEAR_NULL[0] < rel < NEAR_NULL[1]:
            a, b = np.argsort(-np.abs(vt[j]), kind="stable")[:2]
            out.append(NearNull(rel, (int(a), int(b))))
    return tuple(out)


def active_rows(problem: LexProblem, x: NDArray[np.float64], k: int, *,
                active_tol: float = 1e-9) -> NDArray[np.float64]:
    """The rows of levels ``0..k-1`` active at ``x`` (violated, or within
    ``active_tol (1 + |a x|)`` of a bound), each times its weight, stacked (the matrix
    :func:`near_null` decomposes)."""
    x = _level_and_point(problem, x, k)
    rows = [np.zeros((0, problem.n))]
    for lev in problem.levels[:k]:
        ax = lev.A @ x
        tol = active_tol * (1.0 + np.abs(ax))
        active = ((np.abs(ax - lev.lower) <= tol) | (np.abs(ax - lev.upper) <= tol)
                  | (ax < lev.lower) | (ax > lev.upper))
        rows.append((lev.A * lev.weights[:, None])[active])
    return np.vstack(rows)


def _level_and_point(problem: LexProblem, x: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """``x`` as a float array, after checking that ``k`` is a level of ``problem`` and ``x`` one
    of its points (:class:`ProblemError` naming the bad value otherwise)."""
    if not (isinstance(k, (int, np.integer)) and 0 <= k < len(problem)):
        raise ProblemError(f"level index k = {k!r} must be an int in 0..{len(problem) - 1}")
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (problem.n,):
        raise ProblemError(f"x has shape {x.shape}; the problem has {problem.n} variables")
    return x
