"""Lexicographic (prioritised) linear least squares.

Levels of rows ``lower <= A x <= upper`` are minimised in priority order: level 0's weighted
squared violation first, then level 1's among the minimisers of level 0, and so on. Four
backends give the same answer (to their accuracy):

``"sequential"`` (default)
    Exact: merged feasibility QPs first, a least-squares QP only for the levels that cannot be
    met, all with quadprog, equalities eliminated (see :mod:`baselines.lexls.sequential_`).
``"daqp"``
    DAQP's hierarchical mode, one C call per problem, with the row-normalisation of DAQP corrected
    exactly (see :mod:`baselines.lexls.daqp_`).
``"cascade"``
    The reference: one QP per level (Kanoun et al. 2011) over ProxQP or any qpsolvers backend
    (see :mod:`baselines.lexls.cascade_`).
``"activeset"``
    The MPC's default (``baselines.mpc``; ``solve`` itself defaults to ``"sequential"``): the
    sequential backend's merged QP, then one primal active-set method carried across the levels,
    compiled by numba (see :mod:`baselines.lexls.activeset_`; the first call compiles, later
    processes load a cache).

Uniqueness rule (both backends): level ``k`` minimises
``sum_i (w_i v_i)^2 + reg * N_k^2 * ||x||^2`` with ``N_k = max_i w_i ||a_i||`` and
``reg = 1e-8`` by default, i.e. among (near-)lexicographic optima the smaller-norm ``x`` wins.

Example
-------
>>> import numpy as np
>>> from baselines.lexls import Level, LexProblem, solve
>>> p = LexProblem((Level.inequality([[1.0]], [1.0]), Level.equality([[1.0]], [3.0])))
>>> round(float(solve(p).x[0]), 6)
1.0
"""

from __future__ import annotations

import difflib
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from . import activeset_, cascade_, daqp_, sequential_
from .errors import BackendNotFound, LexError, ProblemError, SolverError
from .problem import Level, LexProblem
from .solution import LexSolution

__all__ = ["Level", "LexProblem", "LexSolution", "solve", "backends", "LexError", "ProblemError",
           "SolverError", "BackendNotFound"]

_BACKENDS: dict[str, tuple[Callable[..., LexSolution], dict[str, Any]]] = {
    "sequential": (sequential_.solve_sequential, sequential_.OPTIONS),
    "daqp": (daqp_.solve_daqp, daqp_.OPTIONS),
    "cascade": (cascade_.solve_cascade, cascade_.OPTIONS),
    "activeset": (activeset_.solve_activeset, activeset_.OPTIONS),
}


def backends() -> tuple[str, ...]:
    """Names of the available backends, default first."""
    return tuple(_BACKENDS)


def solve(problem: LexProblem, backend: str = "sequential", *, x0: ArrayLike | None = None,
          **options: Any) -> LexSolution:
    """Solve a lexicographic least-squares problem.

    Parameters
    ----------
    problem : LexProblem
        The hierarchy (validated on construction).
    backend : str, default "sequential"
        One of :func:`backends`.
    x0 : array_like, shape (n,), optional
        Warm start (used by ``"daqp"`` and ``"activeset"``, its starting point; ignored by
        ``"cascade"`` and ``"sequential"``).
    **options
        Backend options; see ``daqp_.OPTIONS`` / ``cascade_.OPTIONS`` and the backend functions.
        ``reg`` (both, default 1e-8) is the relative Tikhonov weight of the uniqueness rule.

    Returns
    -------
    LexSolution
        ``x`` and every level's violation recomputed from ``x``.

    Raises
    ------
    BackendNotFound
        Unknown backend (the message lists them and suggests a close match).
    ProblemError
        ``problem`` is not a LexProblem, ``x0`` is malformed, or an option is unknown or invalid.
    SolverError
        The backend failed; no ``x`` is returned.
    """
    if backend not in _BACKENDS:
        close = difflib.get_close_matches(str(backend), list(_BACKENDS), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise BackendNotFound(f"unknown backend {backend!r}; available: {list(_BACKENDS)}{hint}")
    if not isinstance(problem, LexProblem):
        raise ProblemError(f"problem must be a LexProblem, got {type(problem).__name__}")
    fn, defaults = _BACKENDS[backend]
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        close = difflib.get_close_matches(unknown[0], list(defaults), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ProblemError(f"unknown option {unknown[0]!r} for backend {backend!r}; accepted: "
                           f"{sorted(defaults)}{hint}")
    x0_arr = None
    if x0 is not None:
        x0_arr = np.asarray(x0, dtype=np.float64)
        if x0_arr.shape != (problem.n,) or not np.isfinite(x0_arr).all():
            raise ProblemError(f"x0 must be a finite vector of shape ({problem.n},), got shape "
                               f"{x0_arr.shape}")
    return fn(problem, x0_arr, **{**defaults, **options})
