"""The result of a lexicographic solve.

Violations are always recomputed from the returned ``x`` (never read from a solver's slacks), so
that two backends can be compared on what they actually return.
"""

from __future__ import annotations

import operator
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .problem import LexProblem

__all__ = ["LexSolution", "make_solution"]


@dataclass(frozen=True, eq=False)
class LexSolution:
    """Solution of a :class:`~baselines.lexls.LexProblem`.

    Attributes
    ----------
    x : ndarray, shape (n,)
        The solution.
    violations : tuple of ndarray
        Per level, the unweighted signed violation ``A x - clip(A x, lower, upper)`` at ``x``.
    violation_norms : ndarray, shape (P,)
        Per level, the weighted squared norm ``sum (weights * v)**2`` at ``x``.
    status : str
        ``"optimal"``, or ``"stopped"`` where the ``activeset`` backend's option ``stop_above``
        ended the solve after the first level (``x`` is that level's optimum; the lower levels
        were not solved); a failure raises :class:`SolverError` instead of being returned.
    iterations : int
        Solver iterations, summed over the QPs solved.
    solve_time : float
        Wall time of the solve, including the backend's setup [s].
    backend : str
        The backend name.
    extras : dict
        Backend-specific details (exit flags, skipped levels, ...).
    """

    x: NDArray[np.float64]
    violations: tuple[NDArray[np.float64], ...]
    violation_norms: NDArray[np.float64]
    status: str
    iterations: int
    solve_time: float  # [s]
    backend: str
    extras: dict[str, Any] = field(default_factory=dict)


def make_solution(problem: LexProblem, x: NDArray[np.float64], *, status: str, iterations: int,
                  solve_time: float, backend: str, extras: dict[str, Any]) -> LexSolution:
    """Build a :class:`LexSolution`, computing every level's violation from ``x``.

    Parameters
    ----------
    problem : LexProblem
        The problem solved.
    x : ndarray, shape (n,)
        The backend's answer (copied).
    status, iterations, solve_time, backend, extras
        As in :class:`LexSolution`.

    Returns
    -------
    LexSolution
    """
    x = np.array(x, dtype=np.float64, copy=True)
    x.setflags(write=False)
    # every level at once on the problem's stack (one product; its own where it has one), each
    # level's violations a view of its rows and its norm a segment sum
    A, lower, upper, weights, bp = problem.stacked()
    if A.shape[0] == 0:
        L = len(problem)
        return LexSolution(x, tuple(np.zeros(0) for _ in range(L)), np.zeros(L), status,
                           int(iterations), float(solve_time), backend, extras)
    ax = A @ x
    v = ax - ax.clip(lower, upper)
    sq = (weights * v) ** 2
    stops = bp.tolist()
    starts = [0, *stops[:-1]]
    viols = tuple([v[a:b] for a, b in zip(starts, stops)])
    if all(map(operator.lt, starts, stops)):
        norms = np.add.reduceat(sq, starts)
    else:  # a level without rows: reduceat would give it the next row's value
        norms = np.array([float(np.add.reduce(sq[a:b], None)) for a, b in zip(starts, stops)])
    return LexSolution(x, viols, norms, status, int(iterations), float(solve_time), backend, extras)
