"""Independent checks of a lexicographic solution (used by the tests and ``bench/lexagree.py``)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .cascade_ import _level_qp, _solve_quadprog
from .errors import ProblemError
from .problem import LexProblem

__all__ = ["level_optimum"]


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
    w = lev.weights if lev.weights is not None else np.ones(lev.m)
    rho = 1e-8 * (float(np.max(w * np.linalg.norm(lev.A, axis=1), initial=0.0)) or 1.0) ** 2
    c = x.copy()
    for _ in range(max_solves):
        z, _ = _solve_quadprog(*_level_qp(n, lev.A, lev.lower, lev.upper, w, rho, c, Ah,
                                          np.minimum(lo, ax) - d, np.maximum(up, ax) + d))
        done = np.max(np.abs(z[:n] - c), initial=0.0) <= 1e-13 * (1 + np.max(np.abs(c), initial=0.0))
        c = z[:n]
        if done:
            break
    return lev.cost(c)
