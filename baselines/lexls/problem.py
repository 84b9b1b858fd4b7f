"""Problem types: one prioritised level of linear rows, and the hierarchy of levels.

A level holds rows ``lower <= A x <= upper`` (``-inf``/``+inf`` allowed for one-sided rows,
``lower == upper`` for equalities) and positive row weights. The level's cost is
``sum_i (weights_i * v_i)**2`` with ``v_i = a_i.x - clip(a_i.x, lower_i, upper_i)`` the violation
of row ``i``. A :class:`LexProblem` minimises these costs lexicographically, level 0 first.
Everything is validated on construction; a bad input raises :class:`ProblemError` naming the
level (index and name), the row and the value.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import ProblemError

__all__ = ["Level", "LexProblem", "violation"]


def violation(A: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64],
              x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Signed violation ``A x - clip(A x, lower, upper)`` of each row (0 where satisfied).

    Parameters
    ----------
    A, lower, upper : ndarray
        Rows ``lower <= A x <= upper``.
    x : ndarray
        The point, shape ``(n,)``.

    Returns
    -------
    ndarray
        Shape ``(m,)``: positive above ``upper``, negative below ``lower``.
    """
    ax = A @ x
    return ax - np.clip(ax, lower, upper)


def _label(index: int | None, name: str) -> str:
    where = f"level {index}" if index is not None else "level"
    return f"{where} ({name!r})" if name else where


@dataclass(frozen=True, eq=False)
class Level:
    """One priority level: rows ``lower <= A x <= upper`` with weights.

    Parameters
    ----------
    A : array_like, shape (m, n)
        Finite row matrix.
    lower, upper : array_like, shape (m,)
        Bounds; ``-inf`` lower / ``+inf`` upper for one-sided rows; ``lower == upper`` for
        equalities. NaN, ``lower > upper``, ``upper == -inf`` and ``lower == +inf`` are rejected.
    weights : array_like, shape (m,), optional
        Finite positive row weights (default 1). The level minimises ``sum (weights * v)**2``.
    name : str
        Label used in error messages and reports.

    Raises
    ------
    ProblemError
        On any malformed field; the message names the level, the row and the value.
    """

    A: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    #: Row weights: an array after construction (``None`` given = all ones).
    weights: NDArray[np.float64] = None  # type: ignore[assignment]
    name: str = ""
    _index: int | None = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        label = _label(self._index, self.name)
        A = np.array(self.A, dtype=np.float64, copy=True)
        if A.ndim == 1 and A.size == 0:
            A = A.reshape(0, 0)
        if A.ndim != 2:
            raise ProblemError(f"{label}: A must be 2-D (m, n), got shape {A.shape}")
        m = A.shape[0]
        bad = np.argwhere(~np.isfinite(A))
        if bad.size:
            i, j = bad[0]
            raise ProblemError(f"{label}, row {i}: A[{i}, {j}] = {float(A[i, j])!r} is not finite")
        lower = self._vector(self.lower, "lower", m, label)
        upper = self._vector(self.upper, "upper", m, label)
        for name, vec in (("lower", lower), ("upper", upper)):
            nan = np.flatnonzero(np.isnan(vec))
            if nan.size:
                raise ProblemError(f"{label}, row {nan[0]}: {name}[{nan[0]}] is NaN")
        i = np.flatnonzero(upper == -np.inf)
        if i.size:
            raise ProblemError(f"{label}, row {i[0]}: upper[{i[0]}] = -inf (no x satisfies it; "
                               "use a finite bound)")
        i = np.flatnonzero(lower == np.inf)
        if i.size:
            raise ProblemError(f"{label}, row {i[0]}: lower[{i[0]}] = +inf (no x satisfies it; "
                               "use a finite bound)")
        i = np.flatnonzero(lower > upper)
        if i.size:
            k = i[0]
            raise ProblemError(f"{label}, row {k}: lower[{k}] = {float(lower[k])!r} > upper[{k}] = {float(upper[k])!r}")
        if self.weights is None:
            weights = np.ones(m)
        else:
            weights = self._vector(self.weights, "weights", m, label)
            i = np.flatnonzero(~(np.isfinite(weights) & (weights > 0)))
            if i.size:
                k = i[0]
                raise ProblemError(f"{label}, row {k}: weights[{k}] = {float(weights[k])!r} must be finite "
                                   "and > 0")
        for arr in (A, lower, upper, weights):
            arr.setflags(write=False)
        object.__setattr__(self, "A", A)
        object.__setattr__(self, "lower", lower)
        object.__setattr__(self, "upper", upper)
        object.__setattr__(self, "weights", weights)
        if not isinstance(self.name, str):
            raise ProblemError(f"{label}: name must be a str, got {type(self.name).__name__}")

    @staticmethod
    def _vector(value: Any, what: str, m: int, label: str) -> NDArray[np.float64]:
        try:
            vec = np.array(value, dtype=np.float64, copy=True)
        except (TypeError, ValueError) as exc:
            raise ProblemError(f"{label}: {what} is not a float vector: {exc}") from exc
        if vec.ndim == 0:
            vec = np.full(m, float(vec))
        if vec.shape != (m,):
            raise ProblemError(f"{label}: {what} has shape {vec.shape}, expected ({m},) to match "
                               f"A's {m} rows")
        return vec

    # ------------------------------------------------------------------ constructors
    @classmethod
    def equality(cls, A: ArrayLike, b: ArrayLike, weights: ArrayLike | None = None,
                 name: str = "") -> Level:
        """Rows ``A x = b``."""
        return cls(np.asarray(A, dtype=float), b, b, weights, name)

    @classmethod
    def inequality(cls, A: ArrayLike, upper: ArrayLike, lower: ArrayLike | None = None,
                   weights: ArrayLike | None = None, name: str = "") -> Level:
        """Rows ``lower <= A x <= upper`` (``lower`` defaults to ``-inf``: one-sided rows)."""
        A = np.asarray(A, dtype=float)
        if lower is None:
            lower = np.full(A.shape[0] if A.ndim == 2 else 0, -np.inf)
        return cls(A, lower, upper, weights, name)

    # ------------------------------------------------------------------ properties
    @property
    def m(self) -> int:
        """Number of rows."""
        return int(self.A.shape[0])

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.A.shape[1])

    def violation(self, x: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unweighted signed violation of each row at ``x``, shape ``(m,)``."""
        return violation(self.A, self.lower, self.upper, x)

    def cost(self, x: NDArray[np.float64]) -> float:
        """The level's cost ``sum (weights * v)**2`` at ``x``."""
        w = self.weights
        return float(np.sum((w * self.violation(x)) ** 2))

    @classmethod
    def trusted(cls, A: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64],
                weights: NDArray[np.float64], name: str, index: int) -> Level:
        """A level built from arrays its caller guarantees valid (the MPC's own blocks): no copy,
        no check. ``A`` (m, n), ``lower``/``upper``/``weights`` (m,) float64, finite ``A`` and
        weights > 0, ``lower <= upper``. The arrays are made read-only. Gives the same level as
        the validating constructor (checked in tests/test_lexls.py), about 30x faster."""
        for arr in (A, lower, upper, weights):
            arr.setflags(write=False)
        return cls.trusted_views(A, lower, upper, weights, name, index)

    @classmethod
    def trusted_views(cls, A: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64],
                      weights: NDArray[np.float64], name: str, index: int) -> Level:
        """:meth:`trusted` for arrays that are already read-only (e.g. row slices of a read-only
        stack, as the MPC's build makes them): the same level, without the flag calls."""
        lev = object.__new__(cls)
        # the fields set at once (what the frozen dataclass's object.__setattr__ does one by one)
        lev.__dict__.update(A=A, lower=lower, upper=upper, weights=weights, name=name, _index=index)
        return lev

    def _with_index(self, index: int) -> Level:
        """Re-validate under its index so that messages name it (internal)."""
        return Level(self.A, self.lower, self.upper, self.weights, self.name, index)


@dataclass(frozen=True, eq=False)
class LexProblem:
    """A hierarchy of levels, in priority order (index 0 = highest).

    Parameters
    ----------
    levels : sequence of Level
        At least one level, all with the same number of variables.

    Raises
    ------
    ProblemError
        Zero levels, a non-Level entry, or levels with different ``n``.
    """

    levels: tuple[Level, ...]

    @classmethod
    def trusted(cls, levels: tuple[Level, ...],
                stacked: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                               NDArray[np.float64], NDArray[np.int64]] | None = None) -> LexProblem:
        """A problem of levels made by :meth:`Level.trusted` with indices ``0..P-1`` and one
        ``n``: no check (the MPC's fast path). ``stacked``: what :meth:`stacked` returns, when
        the caller already has it (the levels are row slices of those arrays, e.g. the MPC's
        build): kept, made read-only, and returned by :meth:`stacked` instead of a new stack."""
        problem = object.__new__(cls)
        object.__setattr__(problem, "levels", tuple(levels))
        if stacked is not None:
            for arr in stacked:
                arr.setflags(write=False)
            object.__setattr__(problem, "_stacked", tuple(stacked))
        return problem

    @classmethod
    def trusted_stack(cls, stacked: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                          NDArray[np.float64], NDArray[np.int64]],
                      names: tuple[str, ...]) -> LexProblem:
        """A problem given by its stack (what :meth:`stacked` returns: ``A``, ``lower``,
        ``upper``, ``weights``, ``break_points``) and its levels' names, its caller guaranteeing
        what :meth:`Level.trusted` asks of each level, at least one row in each and one name per
        break point: no check (the MPC's fast path). The arrays are made read-only; the levels,
        row slices of them (:meth:`Level.trusted_views`: the same levels as
        ``trusted(levels, stacked)`` holds), are made on the first use of :attr:`levels` (the
        solvers' fast paths read the stack: most steps never need them)."""
        names = tuple(names)
        if len(names) != stacked[4].size:
            raise ProblemError(f"trusted_stack: {len(names)} names for {stacked[4].size} levels")
        problem = object.__new__(cls)
        for arr in stacked:
            arr.setflags(write=False)
        object.__setattr__(problem, "_stacked", tuple(stacked))
        object.__setattr__(problem, "_names", names)
        return problem

    def __getattr__(self, name: str) -> Any:
        # only called where the attribute is missing: the levels of a trusted_stack problem
        if name == "levels" and "_names" in self.__dict__:
            A, lower, upper, weights, bp = self.__dict__["_stacked"]
            levels = []
            start = 0
            for k, (stop, label) in enumerate(zip(bp.tolist(), self.__dict__["_names"], strict=True)):
                rows = slice(start, stop)
                levels.append(Level.trusted_views(A[rows], lower[rows], upper[rows], weights[rows], label, k))
                start = stop
            levels_t = tuple(levels)
            object.__setattr__(self, "levels", levels_t)
            return levels_t
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def level_rows(self, k: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                                          NDArray[np.float64]]:
        """Level ``k``'s ``(A, lower, upper, weights)``: the level's own arrays (the rows of the
        problem's stack where it was made with one, without making the levels)."""
        L = len(self)
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or not -L <= k < L:
            raise ProblemError(f"level index {k!r} must be an int in [{-L}, {L - 1}] (this problem has {L} levels)")
        k = int(k) % L
        stacked = self.__dict__.get("_stacked")
        if stacked is None:
            lev = self.levels[k]
            return lev.A, lev.lower, lev.upper, lev.weights
        A, lower, upper, weights, bp = stacked
        start = int(bp[k - 1]) if k > 0 else 0
        stop = int(bp[k])
        return A[start:stop], lower[start:stop], upper[start:stop], weights[start:stop]

    def __post_init__(self) -> None:
        levels = tuple(self.levels)
        if not levels:
            raise ProblemError("a LexProblem needs at least one level, got zero")
        out = []
        for k, lev in enumerate(levels):
            if not isinstance(lev, Level):
                raise ProblemError(f"level {k}: expected a Level, got {type(lev).__name__}")
            out.append(lev._with_index(k) if lev._index != k else lev)
        n0 = out[0].n
        for k, lev in enumerate(out):
            if lev.n != n0:
                raise ProblemError(f"{_label(k, lev.name)}: A has {lev.n} columns but level 0 "
                                   f"({out[0].name!r}) has n = {n0}")
        object.__setattr__(self, "levels", tuple(out))

    @property
    def n(self) -> int:
        """Number of variables."""
        stacked = self.__dict__.get("_stacked")
        return int(stacked[0].shape[1]) if stacked is not None else self.levels[0].n

    @property
    def m(self) -> int:
        """Total number of rows."""
        stacked = self.__dict__.get("_stacked")
        return int(stacked[0].shape[0]) if stacked is not None else sum(lev.m for lev in self.levels)

    def __len__(self) -> int:
        stacked = self.__dict__.get("_stacked")
        return int(stacked[4].size) if stacked is not None else len(self.levels)

    def stacked(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                               NDArray[np.float64], NDArray[np.int64]]:
        """All levels stacked: ``(A, lower, upper, weights, break_points)``.

        ``break_points[k]`` is the cumulative row count after level ``k`` (DAQP's convention),
        so level ``k`` is rows ``break_points[k-1]:break_points[k]``. The arrays are read-only
        when the problem was made with them (:meth:`trusted`, :meth:`trusted_stack`), fresh
        copies otherwise.
        """
        cached = self.__dict__.get("_stacked")
        if cached is not None:
            return cached
        A = np.vstack([lev.A for lev in self.levels])
        lower = np.concatenate([lev.lower for lev in self.levels])
        upper = np.concatenate([lev.upper for lev in self.levels])
        weights = np.concatenate([lev.weights for lev in self.levels])
        bp = np.cumsum([lev.m for lev in self.levels]).astype(np.int64)
        return A, lower, upper, weights, bp

    @classmethod
    def from_stacked(cls, A: ArrayLike, lower: ArrayLike, upper: ArrayLike,
                     weights: ArrayLike | None, break_points: ArrayLike,
                     names: list[str] | None = None) -> LexProblem:
        """Inverse of :meth:`stacked` (``break_points`` cumulative, last = total rows)."""
        A = np.asarray(A, dtype=float)
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        w = np.ones(A.shape[0]) if weights is None else np.asarray(weights, dtype=float)
        bp = np.asarray(break_points, dtype=np.int64).ravel()
        if A.ndim != 2 or bp.size == 0 or bp[-1] != A.shape[0] or np.any(np.diff(bp) < 0) or bp[0] < 0:
            raise ProblemError(f"break_points {bp.tolist()} must be non-decreasing cumulative row "
                               f"counts ending at the {A.shape[0] if A.ndim == 2 else '?'} rows of A")
        starts = np.concatenate([[0], bp[:-1]])
        levels = [Level(A[s:e], lower[s:e], upper[s:e], w[s:e],
                        names[k] if names else "", k) for k, (s, e) in enumerate(zip(starts, bp))]
        return cls(tuple(levels))
