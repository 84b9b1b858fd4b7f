"""Exact sequential backend: merged feasibility QPs first, least-squares levels only where needed.

Most levels of an MPC hierarchy cost exactly zero at the optimum (every collision level that can
be met is met), and a level of zero optimum needs no least-squares solve: its rows simply become
hard. This backend exploits that, with one exact active-set QP solver (quadprog, Goldfarb-Idnani,
dual, exact to rounding on a strictly convex QP) and no band widening:

1. **Merged attempt.** All remaining levels but the last are imposed as hard rows, the last level
   is the QP's cost (plus ``reg N^2 ||x||^2``, the minimum-norm rule). If this QP is feasible its
   answer is final: every merged level costs zero (its optimum) and the last level is at its
   optimum given them. On recorded MPC problems this settles two thirds of all steps in one QP.
2. **Feasible prefix.** Otherwise a bisection over the remaining levels finds the longest prefix
   that is feasible when hard (feasibility QPs: the distance to the current point as cost).
3. **One least-squares level.** The first level that is infeasible is solved as a QP in
   ``(y, v)``: ``min sum (w_i v_i)^2 + rho ||y||^2`` with its slacks ``v`` free and the kept rows
   hard, re-centred (proximal point) until the step is below ``prox_tol`` or ``prox_iter`` QPs;
   a large level starts with slacks on a guessed subset of its rows and grows it by the hard
   rows' multipliers (``_ls_level``).
4. **Kept set without widening.** A solved level's rows are kept as
   ``[min(lower, A x*), max(upper, A x*)]`` (the optimal violation vector of a least-squares level
   is unique, so this is exactly its set of minimisers); equality rows (``lower == upper``) become
   equalities at ``A x*`` and are *eliminated*: the problem continues in ``x = x* + Z y`` with
   ``Z`` an orthonormal null-space basis (SVD, relative rank tolerance ``rank_tol``), so nearly
   dependent equalities of different levels are dropped instead of making a QP inconsistent.
   One-sided rows (the collision rows) never become thin bands.

Then back to 1 with the remaining levels. The last level is, like the others, minimised exactly;
if it is an equality level (the MPC's objectives) step 1 finishes the solve.
"""

from __future__ import annotations

import math
import time
from itertools import accumulate
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ProblemError, SolverError
from .problem import Level, LexProblem
from .solution import LexSolution, make_solution

__all__ = ["solve_sequential", "merged_attempt", "OPTIONS"]

Array = NDArray[np.float64]

#: Options accepted by :func:`solve_sequential` and their defaults.
OPTIONS: dict[str, Any] = {"reg": 1e-10, "rho": 1e-9, "prox_iter": 2, "prox_tol": 1e-12,
                           "rank_tol": 1e-10, "viol_tol": 1e-9, "widen": 1e-12, "max_widen": 1e-8,
                           "soft_rows": 48, "guess": "daqp"}


class _Infeasible(Exception):
    """quadprog found the constraints inconsistent."""


#: ``solve_qp``'s messages for the routine's error codes.
_QUADPROG_ERRORS = {1: "constraints are inconsistent, no solution", 2: "matrix G is not positive definite"}


_KERNEL: list[Any] = []  # [the compiled module, the routine's address or None], once found


def _compiled_quadprog() -> tuple[Any, int] | None:
    """``(baselines.lexls._quadprog_kernel, quadprog's routine address)`` for the compiled calls,
    or None (then ``solve_qp`` is called); imported on first use (it imports numba)."""
    if not _KERNEL:
        try:
            from . import _quadprog_kernel

            _KERNEL[:] = [_quadprog_kernel, _quadprog_kernel.routine()]
        except ImportError:  # no numba: the wrapper
            _KERNEL[:] = [None, None]
    return None if _KERNEL[1] is None else (_KERNEL[0], _KERNEL[1])


def _quadprog_failed(code: int) -> Exception:
    """The error for the routine's return code ``code`` (not 0), as ``solve_qp`` would raise it."""
    text = _QUADPROG_ERRORS.get(int(code), f"error code {int(code)}")
    return _Infeasible(text) if code == 1 else SolverError(f"quadprog failed: {text}")


def _qp(P: Array, q: Array, C: Array, b: Array, meq: int) -> tuple[Array, Array]:
    """``min 0.5 z'Pz + q'z`` s.t. ``C z = b`` on the first ``meq`` rows of ``C`` (``[E; G]``) and
    ``C z >= b`` on the others: ``(z, multipliers of the inequality rows)``."""
    compiled = _compiled_quadprog()
    if compiled is not None:  # the same routine without solve_qp's wrapper: the same bits, sooner
        kernel, fn = compiled
        code, z, lag = kernel.solve(fn, P, -q, C, b, meq)
        if code != 0:
            raise _quadprog_failed(code)
        return z, lag[meq:]
    import quadprog  # local: importing the package must not need the solver

    try:
        if b.size:
            z, _f, _xu, _it, _lag, _act = quadprog.solve_qp(P, -q, C.T, b, meq)
        else:
            z, _f, _xu, _it, _lag, _act = quadprog.solve_qp(P, -q)
    except ValueError as exc:
        text = str(exc)
        if "inconsistent" in text:
            raise _Infeasible(text) from exc
        raise SolverError(f"quadprog failed: {text}") from exc
    return np.asarray(z), np.asarray(_lag)[meq:]


def _two_sided(C: Array, lo: Array, up: Array) -> tuple[Array, Array]:
    """Rows ``lo <= C y <= up`` as ``G y >= g``: the rows with a finite ``lo``, then those with a
    finite ``up`` (negated)."""
    fl = np.isfinite(lo)
    fu = np.isfinite(up)
    return np.concatenate((C[fl], -C[fu])), np.concatenate((lo[fl], -up[fu]))


class _State:
    """The kept set in the current coordinates ``x = x0 + Z y``.

    :meth:`hard` is computed once per state: setting ``x`` or ``widen``, or changing the kept
    rows, forgets it."""

    def __init__(self, n: int, x0: Array, widen: float) -> None:
        self._hard: tuple[Array, Array] | None = None
        self.widen = widen
        self.x = x0
        self.Z = np.eye(n)
        self.eq = np.zeros((0, n))  # fixed rows (full space), for the null space
        self.H = np.zeros((0, n))  # kept inequality rows (full space) and their bands
        self.hl = np.zeros(0)
        self.hu = np.zeros(0)
        self.violated = np.zeros(0, dtype=bool)  # kept rows violated when kept
        # x = 0 and Z = I (until x is set or a row fixed: the merged QP of the first level):
        # the products with them are skipped
        self.plain = not x0.any()

    @property
    def x(self) -> Array:
        """The current point."""
        return self._x

    @x.setter
    def x(self, value: Array) -> None:
        self._x = value
        self._hard = None
        self.plain = False

    @property
    def widen(self) -> float:
        """The kept bands' rounding room (relative)."""
        return self._widen

    @widen.setter
    def widen(self, value: float) -> None:
        self._widen = value
        self._hard = None

    def keep(self, A: Array, lo: Array, up: Array, rank_tol: float) -> None:
        """Keep rows ``A`` at the current point: equality rows fixed (eliminated), the others in
        their band ``[min(lo, A x), max(up, A x)]`` (Kanoun's rule: exact, because the optimal
        violation vector of a least-squares level is unique). A violated row's band is tight
        at ``x``; :meth:`pin` makes such rows equalities when quadprog finds that degenerate."""
        ax = A @ self.x
        viol = np.maximum(lo - ax, 0.0) + np.maximum(ax - up, 0.0)
        is_eq = lo == up
        self._fix(A[is_eq], rank_tol)
        ne = ~is_eq
        self.H = np.concatenate((self.H, A[ne]))
        self.hl = np.concatenate((self.hl, np.minimum(lo[ne], ax[ne])))
        self.hu = np.concatenate((self.hu, np.maximum(up[ne], ax[ne])))
        self.violated = np.concatenate((self.violated, viol[ne] > 0.0))
        self._hard = None

    def _fix(self, rows: Array, rank_tol: float) -> None:
        if rows.shape[0] == 0:
            return
        self.eq = np.concatenate((self.eq, rows))
        _u, sv, vt = np.linalg.svd(self.eq, full_matrices=True)
        r = int(np.sum(sv > rank_tol * max(float(sv[0]), 1e-300))) if sv.size else 0
        self.Z = vt[r:].T
        self._hard = None
        self.plain = False

    def pin(self, rank_tol: float) -> bool:
        """Fix every kept row that was violated when kept (at its current value); False if none.

        The remedy when quadprog calls a kept set that contains ``x`` inconsistent: the bands of
        violated rows are tight at ``x`` (their violation cannot shrink), so with many of them
        the kept set is a degenerate vertex; as equalities they are eliminated instead."""
        if not np.any(self.violated):
            return False
        v = self.violated
        self._fix(self.H[v], rank_tol)
        self.H, self.hl, self.hu, self.violated = self.H[~v], self.hl[~v], self.hu[~v], v[~v]
        self._hard = None
        return True

    def hard(self) -> tuple[Array, Array]:
        """The kept bands as ``G y >= g`` in ``y`` (computed once per state: the arrays are
        shared, not to be written to)."""
        if self._hard is None:
            self._hard = self._bands()
        return self._hard

    def _bands(self) -> tuple[Array, Array]:
        if self.H.shape[0] == 0:
            return np.zeros((0, self.Z.shape[1])), np.zeros(0)
        HZ = self.H @ self.Z
        hx = self.H @ self.x
        # widened by a few ulps of the row values, so that a band tight at x (a vertex) still
        # contains x after rounding (quadprog calls a rounded-out vertex "inconsistent")
        d = self.widen * (1.0 + np.abs(hx))
        # and never narrower than x itself: the solvers' rounding may leave x a few ulps outside
        # a band that an earlier level set
        lo = np.minimum(self.hl - hx, 0.0) - d
        up = np.maximum(self.hu - hx, 0.0) + d
        return _two_sided(HZ, lo, up)


class _Rows:
    """Every level's rows stacked once per solve (or the problem's own stack, when it was built
    with one: :meth:`LexProblem.trusted`); :meth:`levels` slices them."""

    def __init__(self, problem: LexProblem) -> None:
        self.A, self.lower, self.upper, _, _ = problem.stacked()
        self.start = [0, *accumulate(lev.A.shape[0] for lev in problem.levels)]

    def levels(self, first: int, last: int) -> tuple[Array, Array, Array]:
        """The rows of levels ``first..last`` (none if ``last < first``)."""
        rows = slice(self.start[first], self.start[max(last + 1, first)])
        return self.A[rows], self.lower[rows], self.upper[rows]


def _hard_qp(st: _State, A: Array, lo: Array, up: Array, P: Array, q: Array) -> Array:
    """``y`` minimising ``0.5 y'Py + q'y`` over the kept set and ``lo <= A x <= up``."""
    if st.Z.shape[1] == 0:  # the kept set is one point
        ax = A @ st.x
        slack = 1e-9 * (1.0 + np.abs(ax))
        if np.all(ax >= lo - slack) and np.all(ax <= up + slack):
            return np.zeros(0)
        raise _Infeasible("the kept set is a single point outside these rows")
    is_eq = lo == up
    ne = ~is_eq
    if st.plain:  # x = 0, Z = I
        AZ, ax = A, None
        AZn, lo_n, up_n = A[ne], lo[ne], up[ne]
    else:
        AZ = A @ st.Z
        ax = A @ st.x
        AZn, lo_n, up_n = AZ[ne], lo[ne] - ax[ne], up[ne] - ax[ne]
    fl = np.isfinite(lo_n)
    fu = np.isfinite(up_n)
    Gh, gh = st.hard()
    # [equality rows; kept bands; these rows' lower bounds; their upper bounds (negated)]
    C = np.concatenate((AZ[is_eq], Gh, AZn[fl], -AZn[fu]))
    b = np.concatenate((lo[is_eq] - ax[is_eq] if ax is not None else lo[is_eq], gh, lo_n[fl], -up_n[fu]))
    y, _ = _qp(P, q, C, b, int(np.count_nonzero(is_eq)))
    return y


def _final_cost(st: _State, lev: Any, reg: float, w2: Array, N2: float) -> tuple[Array, Array]:
    """The last (equality) level plus ``reg N^2 ||x||^2`` as a QP cost in ``y`` (``w2`` its
    squared weights, ``N2`` its largest weighted squared row norm or 1: :func:`_norm2`)."""
    if st.plain:  # x = 0, Z = I
        A = lev.A
        P = 2.0 * (A.T @ (w2[:, None] * A))
        P.flat[:: P.shape[0] + 1] += 2.0 * reg * N2  # the diagonal
        return P, -2.0 * A.T @ (w2 * lev.upper)
    AZ = lev.A @ st.Z
    res = lev.upper - lev.A @ st.x
    P = 2.0 * (AZ.T @ (w2[:, None] * AZ)) + 2.0 * reg * N2 * (st.Z.T @ st.Z)
    q = -2.0 * AZ.T @ (w2 * res) + 2.0 * reg * N2 * (st.Z.T @ st.x)
    return P, q


def _norm2(lev: Any, w2: Array) -> float:
    """The level's largest weighted squared row norm ``max w_i^2 |a_i|^2`` (1 if it is 0);
    ``lev`` a level or its ``A``."""
    A = lev.A if isinstance(lev, Level) else lev
    # (np.max(w2 * np.sum(A**2, axis=1), initial=0.0): the same reductions, without the wrappers)
    return float(np.maximum.reduce(w2 * np.add.reduce(A * A, axis=1), initial=0.0)) or 1.0


def _ls_level(st: _State, lev: Any, opts: dict[str, Any],
              guess: Array | None = None) -> tuple[Array, int]:
    """Level ``lev``'s exact least-squares optimum over the kept set: ``(new x, QPs solved)``.

    One QP in ``(y, v)`` with a slack ``v_i`` for each row of a *soft* subset ``S`` and the other
    rows of the level hard. A large level (more than ``soft_rows`` rows) starts with ``S`` = its
    rows violated at ``guess`` (and its equality rows); a hard row whose multiplier says that a
    slack would take it beyond ``viol_tol`` of violation joins ``S`` and the QP is re-solved,
    until no hard row would (the KKT conditions of the whole level); an infeasible subset gives
    ``S`` = every row. Each QP has the proximal term ``rho N^2 ||y - c||^2``, re-centred
    ``prox_iter`` times (proximal point; ``c = 0`` first: the current point).
    """
    A, lo, up, w = lev.A, lev.lower, lev.upper, lev.weights
    m = A.shape[0]
    Z = st.Z
    r = Z.shape[1]
    if r == 0:  # the kept set is one point
        return st.x, 0
    AZ = A @ Z
    ax = A @ st.x
    N2 = _norm2(lev, w**2)
    rho = opts["rho"] * N2
    is_eq = lo == up
    if m <= opts["soft_rows"] or guess is None:
        soft = np.ones(m, dtype=bool)
    else:
        ag = A @ guess
        soft = is_eq | (ag < lo) | (ag > up)
    Gh, gh = st.hard()
    # the rows' bounds relative to the current point, and which are finite (one-sided rows)
    lo_r = lo - ax
    up_r = up - ax
    flo = np.isfinite(lo_r)
    fup = np.isfinite(up_r)
    solves = 0
    while True:
        S = np.flatnonzero(soft)
        hrd = np.flatnonzero(~soft)
        ms = S.size
        P = np.diag(np.concatenate((np.full(r, 2.0 * rho), 2.0 * w[S] ** 2)))
        # soft rows: A_S (x + Z y) - v in [lo, up]; hard rows: A_H (x + Z y) in [lo, up]. C is
        # [soft equality rows; soft rows' lower bounds; their upper bounds; the same for the
        # hard rows; the kept bands], the upper-bound rows negated; the slack columns of a soft
        # row are those of -I (-1 at its slack, -0.0 elsewhere), of the other rows 0
        eqs = is_eq[S]
        sl = ~eqs & flo[S]
        su = ~eqs & fup[S]
        hl = flo[hrd]
        hu = fup[hrd]
        pos = np.concatenate((np.flatnonzero(eqs), np.flatnonzero(sl), np.flatnonzero(su)))
        hrow = np.concatenate((np.flatnonzero(hl), np.flatnonzero(hu)))
        rows = hrd[hrow]
        meq = int(np.count_nonzero(eqs))
        first_hard = pos.size - meq  # the first hard row among the inequality rows
        hard_rows = first_hard + hrow.size
        top = pos.size + hrow.size
        C = np.empty((top + Gh.shape[0], r + ms))
        C[:pos.size, :r] = AZ[S[pos]]
        C[:pos.size, r:] = -0.0
        C[np.arange(pos.size), r + pos] = -1.0
        C[pos.size:top, :r] = AZ[rows]
        C[pos.size:, r:] = 0.0
        C[top:, :r] = Gh
        for neg in (slice(meq + int(np.count_nonzero(sl)), pos.size),
                    slice(pos.size + int(np.count_nonzero(hl)), top)):
            np.negative(C[neg], out=C[neg])
        lo_s, up_s, lo_h, up_h = lo_r[S], up_r[S], lo_r[hrd], up_r[hrd]
        b = np.concatenate((lo_s[eqs], lo_s[sl], -up_s[su], lo_h[hl], -up_h[hu], gh))
        centre = np.zeros(r)
        try:
            for it in range(opts["prox_iter"]):
                q = np.zeros(r + ms)
                q[:r] = -2.0 * rho * centre
                z, lag = _qp(P, q, C, b, meq)
                solves += 1
                step = float(np.max(np.abs(z[:r] - centre), initial=0.0))
                centre = z[:r]
                # a hard row with multiplier lam would, given a slack, be violated by
                # lam / (2 w^2): it joins S (checked after the first solve of each S)
                lam = lag[first_hard:hard_rows]
                wants = rows[lam > 2.0 * w[rows] ** 2 * opts["viol_tol"]]
                if wants.size:  # not optimal: every hard row at its bound joins S
                    wants = np.union1d(wants, rows[lam > 0.0])
                    break
                if step <= opts["prox_tol"] * (1.0 + float(np.max(np.abs(centre), initial=0.0))):
                    break
        except _Infeasible:
            if soft.all():
                raise
            soft[:] = True
            continue
        if wants.size == 0:
            return st.x + Z @ z[:r], solves
        soft[wants] = True


def _daqp_guess(problem: LexProblem) -> Array | None:
    """DAQP's answer to the whole problem (its hierarchical mode, ~1 ms), or None if it fails."""
    from . import daqp_

    try:
        return np.asarray(daqp_.solve_daqp(problem, None, **daqp_.OPTIONS).x)
    except Exception:  # any failure only means no guess
        return None


def _robust(st: _State, fn: Any, options: dict[str, Any], remedies: list[str],
            what: str) -> tuple[Any, int]:
    """``fn()`` (a QP over a kept set that contains ``x``, so feasible), with remedies when
    quadprog calls it inconsistent: the violated kept rows pinned as equalities, then the bands
    widened tenfold up to ``max_widen``. Returns ``(fn(), tries)``; SolverError if all fail."""
    tries = 0
    while True:
        tries += 1
        try:
            return fn(), tries
        except _Infeasible as exc:
            if st.pin(options["rank_tol"]):
                remedies.append(f"pinned@{what}")
                continue
            if st.widen * 10.0 <= options["max_widen"]:
                st.widen *= 10.0
                remedies.append(f"widen {st.widen:.0e}@{what}")
                continue
            raise SolverError(f"quadprog calls the QP of {what} inconsistent although its kept "
                              f"set contains the current point ({exc}; remedies tried: "
                              f"{', '.join(remedies) or 'none'})") from exc


#: The merged QP's last cost matrices, ``(shape, rows' bytes, weights' bytes, reg, P)``, newest
#: last: an MPC's last level (its objectives) has the same rows and weights at every instant of a
#: gait pattern, and their ``P`` costs more than finding it here (compared byte for byte, so a
#: hit is the same ``P`` bit for bit).
_COST_CACHE: list[tuple[tuple[int, ...], bytes, bytes, float, Array]] = []
_COST_CACHE_SIZE = 8


def _merged_cost_matrix(lastA: Array, last_w: Array, w2: Array, reg: float) -> Array:
    """``2 A^T diag(w^2) A + 2 reg N^2 I`` of the last level (``N^2`` from :func:`_norm2`), from
    :data:`_COST_CACHE` where the same rows, weights and ``reg`` were seen (quadprog does not
    write to its cost matrix: the cached array is shared, not to be written to)."""
    shape = lastA.shape
    key_a = lastA.tobytes()
    key_w = last_w.tobytes()
    for entry in reversed(_COST_CACHE):  # (a list of tuples: safe to read from several threads)
        if entry[0] == shape and entry[3] == reg and entry[1] == key_a and entry[2] == key_w:
            return entry[4]
    P = 2.0 * (lastA.T @ (w2[:, None] * lastA))
    P.flat[:: P.shape[0] + 1] += 2.0 * reg * _norm2(lastA, w2)  # the diagonal
    _COST_CACHE.append((shape, key_a, key_w, reg, P))
    if len(_COST_CACHE) > _COST_CACHE_SIZE:
        del _COST_CACHE[0]
    return P


def merged_attempt(problem: LexProblem, reg: float, widen: float) -> Array | None:
    """The first step of :func:`solve_sequential` alone: every level but the last hard, the last
    (an equality level) as the QP's cost plus ``reg N^2 ||x||^2``. Returns that QP's point when
    it is feasible (then it is the lexicographic optimum, the same bits as
    :func:`solve_sequential`'s answer), else None (also when the last level is not an equality
    level or the problem has one level)."""
    L = len(problem)
    if L < 2:
        return None
    # the last level's own arrays (of the problem's stack where it has one: the levels are not made)
    lastA, last_lo, last_up, last_w = problem.level_rows(L - 1)
    if not bool((last_lo == last_up).all()):
        return None
    # what _State (x = 0, Z = I, nothing kept), _Rows, _final_cost and _hard_qp compute for this
    # first QP, written out: the same arrays in the same operations, without the general case's
    # objects (a third of this call's time went to them)
    w2 = last_w**2
    A_all, lo_all, up_all, _w, bp = problem.stacked()
    top = int(bp[L - 2])  # the rows of levels 0..L-2
    A, lo, up = A_all[:top], lo_all[:top], up_all[:top]
    if A.shape[1] == 0:  # no variables: the kept set is the one point x = 0 (as _hard_qp says)
        ax = A @ np.zeros(0)
        slack = 1e-9 * (1.0 + np.abs(ax))
        return np.zeros(0) if bool((ax >= lo - slack).all() and (ax <= up + slack).all()) else None
    P = _merged_cost_matrix(lastA, last_w, w2, reg)
    q = -2.0 * lastA.T @ (w2 * last_up)
    compiled = _compiled_quadprog()
    if compiled is not None:
        # the rows gathered and the routine called in one compiled pass (the same C, b and
        # routine as below, so the same bits)
        kernel, fn = compiled
        code, y = kernel.merged_qp(fn, P, -q, A, lo, up)
        if code == 1:
            return None
        if code != 0:
            raise _quadprog_failed(code)
        return y + 0.0
    is_eq = lo == up
    ne = ~is_eq
    lo_n, up_n = lo[ne], up[ne]
    fl = np.isfinite(lo_n)
    fu = np.isfinite(up_n)
    rows_l = np.flatnonzero(ne)[fl]
    rows_u = np.flatnonzero(ne)[fu]
    meq = int(np.count_nonzero(is_eq))
    # [equality rows; the other rows' lower bounds; their upper bounds (negated)]: one gather
    C = A[np.concatenate((np.flatnonzero(is_eq), rows_l, rows_u))]
    np.negative(C[meq + rows_l.size:], out=C[meq + rows_l.size:])
    b = np.concatenate((lo[is_eq], lo_n[fl], -up_n[fu]))
    try:
        y, _ = _qp(P, q, C, b, meq)
    except _Infeasible:
        return None
    # x = 0 + I y (what st.x + st.Z @ y gives: y, with a -0.0 entry made +0.0)
    return y + 0.0


def solve_sequential(problem: LexProblem, x0: NDArray[np.float64] | None = None,
                     **options: Any) -> LexSolution:
    """Solve ``problem`` exactly (see the module docstring).

    Options (``OPTIONS``): ``reg`` the minimum-norm weight of the last level (relative to its
    largest squared row norm), ``rho`` the proximal weight of least-squares levels (relative),
    ``prox_iter``/``prox_tol`` their proximal-point loop, ``rank_tol`` the relative rank tolerance
    of the null spaces, ``viol_tol`` the violation a hard row's multiplier must promise to join a
    level's soft rows, ``widen``/``max_widen`` the kept bands' rounding room and its remedy cap,
    ``soft_rows`` the level size above which soft rows start from a guess, ``guess`` that guess
    (``"daqp"``: DAQP's answer; ``"objective"``: the last level's optimum without the level).

    Raises
    ------
    SolverError
        quadprog failed on a QP it should solve (a least-squares level or the final QP).
    """
    t0 = time.perf_counter()
    for key in ("reg", "rho", "prox_tol", "rank_tol", "viol_tol", "widen", "max_widen"):
        v = options[key]
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
            raise ProblemError(f"option {key}={v!r} must be a finite number >= 0")
    if options["guess"] not in ("daqp", "objective"):
        raise ProblemError(f"option guess={options['guess']!r} must be 'daqp' or 'objective'")
    if not (isinstance(options["soft_rows"], int) and options["soft_rows"] >= 0):
        raise ProblemError(f"option soft_rows={options['soft_rows']!r} must be an int >= 0")
    if not (isinstance(options["prox_iter"], int) and options["prox_iter"] >= 1):
        raise ProblemError(f"option prox_iter={options['prox_iter']!r} must be an int >= 1")
    levels = problem.levels
    L = len(levels)
    n = problem.n
    st = _State(n, np.zeros(n), options['widen'])
    rows = _Rows(problem)
    last = levels[-1]
    last_eq = bool(np.all(last.lower == last.upper))
    last_w2 = last.weights**2
    last_N2 = _norm2(last, last_w2)
    qps = 0
    ls_levels: list[int] = []
    merged_at: int | None = None
    k = 0
    rank_tol = options["rank_tol"]
    violated = False  # the last least-squares level had a positive optimum
    daqp_guess: Array | None = None
    remedies: list[str] = []
    while k < L:
        r = st.Z.shape[1]
        # 1. the remaining levels but the last hard, the last as the cost (skipped right after a
        #    level that could not be met: the next one rarely can, and its own QP says so)
        if last_eq and k == L - 1:  # only the last level left: its QP over the kept set
            def final() -> Array:
                P, q = _final_cost(st, last, options["reg"], last_w2, last_N2)
                return _hard_qp(st, np.zeros((0, n)), np.zeros(0), np.zeros(0), P, q)

            y, n_qp = _robust(st, final, options, remedies, f"level {k} ({last.name!r})")
            qps += n_qp
            st.x = st.x + st.Z @ y
            merged_at = k
            break
        if last_eq and not violated:
            A, lo, up = rows.levels(k, L - 2)
            P, q = _final_cost(st, last, options["reg"], last_w2, last_N2)
            try:
                qps += 1
                y = _hard_qp(st, A, lo, up, P, q)
                st.x = st.x + st.Z @ y
                merged_at = k
                break
            except _Infeasible:
                pass
        hi = L - 2 if last_eq else L - 1  # levels k..hi hard: infeasible (or not yet known)
        good = k - 1
        if not violated:
            # 2. longest feasible prefix k..K (K in [k-1, hi-1])
            bad = hi
            y_good = np.zeros(r)
            while bad - good > 1:
                mid = (good + bad) // 2
                A, lo, up = rows.levels(k, mid)
                try:
                    qps += 1
                    y_good = _hard_qp(st, A, lo, up, np.eye(r), np.zeros(r))
                    good = mid
                except _Infeasible:
                    bad = mid
            if good >= k:
                A, lo, up = rows.levels(k, good)
                st.x = st.x + st.Z @ y_good
                st.keep(A, lo, up, rank_tol)
        # 3. the next level by least squares
        j = good + 1
        if j >= L:
            break
        guess = None
        if levels[j].m > options["soft_rows"]:
            # which rows a large level violates: a guess (DAQP's answer to the whole problem, or
            # the last level's optimum without this one: the reference motion), corrected by the
            # level's own multipliers (_ls_level), so the guess never changes the answer
            if options["guess"] == "daqp" and daqp_guess is None:
                daqp_guess = _daqp_guess(problem)
            guess = daqp_guess if options["guess"] == "daqp" else None
            if guess is None and last_eq:
                try:
                    qps += 1
                    P, q = _final_cost(st, last, options["reg"], last_w2, last_N2)
                    guess = st.x + st.Z @ _hard_qp(st, np.zeros((0, n)), np.zeros(0), np.zeros(0), P, q)
                except _Infeasible:
                    guess = st.x
        (x, solves), n_qp = _robust(st, lambda: _ls_level(st, levels[j], options, guess), options,
                                    remedies, f"level {j} ({levels[j].name!r})")
        qps += solves + n_qp - 1
        ls_levels.append(j)
        st.x = x
        violated = levels[j].cost(x) > 0.0
        st.keep(levels[j].A, levels[j].lower, levels[j].upper, rank_tol)
        k = j + 1
    if not np.all(np.isfinite(st.x)):
        raise SolverError("the sequential backend produced a non-finite point")
    return make_solution(problem, st.x, status="optimal", iterations=qps,
                         solve_time=time.perf_counter() - t0, backend="sequential",
                         extras={"qps": qps, "ls_levels": tuple(ls_levels), "merged_at": merged_at,
                                 "remedies": tuple(remedies), "widen_used": st.widen})
