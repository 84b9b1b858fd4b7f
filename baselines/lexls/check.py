"""Independent checks of a lexicographic solution (used by the tests and ``bench/lexagree.py``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .cascade_ import level_qp, solve_quadprog
from .errors import LexError, ProblemError
from .problem import LexProblem

__all__ = ["level_optimum", "certify", "LevelCertificate"]


def level_optimum(problem: LexProblem, x: NDArray[np.float64], k: int, *, band: float = 1e-12,
                  max_solves: int = 50) -> float:
    """Level ``k``'s exact optimal cost with the levels above it held at their values at ``x``.

    The upper levels' rows are kept inside ``[min(lower, A x), max(upper, A x)]`` (widened by
    ``band (1 + |A x|)``); level ``k`` is then solved by quadprog with proximal-point iterations
    started at ``x`` (up to ``max_solves`` QPs). A solution whose level ``k`` costs more than this
    is not lexicographically optimal *given its own upper levels*; a solution that costs no more
    but differs from another solver's answer got there through different upper levels.

    Raises
    ------
    ProblemError
        ``k`` is not a level index or ``x`` has the wrong shape.
    """
    if not (isinstance(k, (int, np.integer)) and 0 <= k < len(problem)):
        raise ProblemError(f"level index k = {k!r} must be an int in 0..{len(problem) - 1}")
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (problem.n,):
        raise ProblemError(f"x has shape {x.shape}; the problem has {problem.n} variables")
    levs = problem.levels[:k]
    n = problem.n
    Ah = np.vstack([lev.A for lev in levs]) if levs else np.zeros((0, n))
    ax = Ah @ x
    lo = np.concatenate([lev.lower for lev in levs]) if levs else np.zeros(0)
    up = np.concatenate([lev.upper for lev in levs]) if levs else np.zeros(0)
    d = band * (1.0 + np.abs(ax))
    lev = problem.levels[k]
    w = lev.weights
    rho = 1e-8 * (float(np.max(w * np.linalg.norm(lev.A, axis=1), initial=0.0)) or 1.0) ** 2
    c = x.copy()
    for _ in range(max_solves):
        z, _ = solve_quadprog(*level_qp(n, lev.A, lev.lower, lev.upper, w, rho, c, Ah,
                                          np.minimum(lo, ax) - d, np.maximum(up, ax) + d))
        done = np.max(np.abs(z[:n] - c), initial=0.0) <= 1e-13 * (1 + np.max(np.abs(c), initial=0.0))
        c = z[:n]
        if done:
            break
    return lev.cost(c)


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


def certify(problem: LexProblem, x: NDArray[np.float64], *, rtol: float = 1e-6,
            atol: float = 1e-8, band: float = 1e-12) -> tuple[LevelCertificate, ...]:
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
            opt: float | None = level_optimum(problem, x, k, band=band)
        except LexError:
            opt = None
        ok = opt is not None and cost <= opt * (1.0 + rtol) + atol
        out.append(LevelCertificate(k, lev.name, cost, opt, ok))
    return tuple(out)
