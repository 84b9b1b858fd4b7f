"""The result of a lexicographic solve.

Violations are always recomputed from the returned ``x`` (never read from a solver's slacks), so
that two backends can be compared on what they actually return.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import accumulate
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
        ``"optimal"``; a failure raises :class:`SolverError` instead of being returned.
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
    levels = problem.levels
    # each level's A x on its own (the same products as Level.violation), then the element-wise
    # rest for all levels at once (the same values) and each level's sum of its own slice
    ax = np.concatenate([lev.A @ x for lev in levels])
    _, lower, upper, weights, _ = problem.stacked()  # the problem's own stack where it has one
    v = ax - np.clip(ax, lower, upper)
    sq = (weights * v) ** 2
    bounds = [0, *accumulate(lev.A.shape[0] for lev in levels)]
    viols = tuple(v[a:b] for a, b in zip(bounds[:-1], bounds[1:]))
    # np.add.reduce(., None) is what np.sum calls, without its Python wrapper
    norms = np.array([float(np.add.reduce(sq[a:b], None)) for a, b in zip(bounds[:-1], bounds[1:])])
    return LexSolution(x, viols, norms, status, int(iterations), float(solve_time), backend, extras)
