"""The compiled kernel of the ``"activeset"`` backend (see :mod:`baselines.lexls.activeset_`).

A separate module so that importing :mod:`baselines.lexls` does not import numba; numba compiles
these functions on first call and keeps them in its on-disk cache (``cache=True``).

Two habits keep that first compile short (~28 s instead of ~37 s): an integer that reaches another
compiled function starts as ``np.int64(...)``, not as a literal (numba would type the call once
with the literal's own type and again with ``int64``: a second copy of the callee), and arrays are
copied into slices by element loops, not by slice assignment (numba compiles a shape-mismatch
error helper for the first of those in a process, ~4 s).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

# exit codes of :func:`solve` (STOPPED: the first level's optimum violates a row by more than
# ``stop_above``; the lower levels were not solved)
OK, MAX_ITER, NONFINITE, STOPPED = 0, 1, 2, 3

#: Zero-length steps in a row after which a level's leaving row is chosen by Bland's rule (the
#: wrong-signed row of smallest index) instead of the most wrong multiplier. The bands' widening
#: at a degenerate vertex comes first (after 20, and it restarts the count), so Bland's rule is
#: the last resort against cycling: after 3, as until 2026-12-23, it ran most of the degenerate
#: pivots at the `fine` objectives' optimum (the point no longer moving), one row at a time.
BLAND_AFTER = 50
#: The line search's first breakpoints tried one by one (smallest first) before it sorts the rest:
#: of `fine` MPC_PS's line searches the minimum lies at one of the first 4 breakpoints or past the
#: last one in 89 % (of ~100 breakpoints on average).
LINE_PROBES = 4


@njit(cache=True)
def _orth_add(Qr: Array, Rr: Array, k: int, c: Array, rank_tol: float) -> bool:
    """Gram-Schmidt step (twice): add row ``c`` to the orthonormal basis ``Qr[:k]`` (the basis
    vectors are ``Qr``'s rows: contiguous)."""
    n = c.size
    v = c.copy()
    coef = np.zeros(k)
    for _rep in range(2):
        for j in range(k):
            qj = Qr[j]
            d = 0.0
            for t in range(n):
                d += qj[t] * v[t]
            coef[j] += d
            for t in range(n):
                v[t] -= d * qj[t]
    nv = np.sqrt(np.sum(v * v))
    nc = np.sqrt(np.sum(c * c))
    if not nv > rank_tol * nc:
        return False
    for t in range(n):
        Qr[k, t] = v[t] / nv
    for j in range(k):
        Rr[j, k] = coef[j]
    Rr[k, k] = nv
    for j in range(k + 1, Rr.shape[0]):
        Rr[j, k] = 0.0
    return True


@njit(cache=True)
def _rebuild(A: Array, W: NDArray[np.int64], k: int, Qr: Array, Rr: Array,
             rank_tol: float) -> int:
    """Orthonormal basis of the rows ``A[W[:k]]`` from scratch; dependent rows are dropped
    from ``W`` (returns the new ``k``)."""
    kk = np.int64(0)
    for j in range(k):
        if _orth_add(Qr, Rr, kk, A[W[j]].copy(), rank_tol):
            W[kk] = W[j]
            kk += 1
    return kk


@njit(cache=True)
def _remove(Qr: Array, Rr: Array, W: NDArray[np.int64], k: int, j: int) -> int:
    """Working row ``W[j]`` leaves: its column is deleted from ``C_W^T = Qr^T Rr`` and Givens
    rotations restore ``Rr``'s triangle (applied to ``Qr``'s rows too), so ``Qr[k - 1]``
    becomes the direction the null space gains. ``O(k (n + k))`` instead of a rebuild's
    ``O(k^2 n)``. Returns the new count."""
    n = Qr.shape[1]
    for t in range(j, k - 1):
        W[t] = W[t + 1]
        for r in range(k):
            Rr[r, t] = Rr[r, t + 1]
    for r in range(k):
        Rr[r, k - 1] = 0.0
    for t in range(j, k - 1):  # zero the subdiagonal entry (t + 1, t)
        a = Rr[t, t]
        b = Rr[t + 1, t]
        h = np.hypot(a, b)
        if h == 0.0:
            continue
        c = a / h
        s = b / h
        for q in range(t, k - 1):
            u = Rr[t, q]
            v = Rr[t + 1, q]
            Rr[t, q] = c * u + s * v
            Rr[t + 1, q] = -s * u + c * v
        Rr[t + 1, t] = 0.0
        qa = Qr[t]
        qb = Qr[t + 1]
        for r in range(n):
            u = qa[r]
            v = qb[r]
            qa[r] = c * u + s * v
            qb[r] = -s * u + c * v
    return k - 1


@njit(cache=True)
def _project_out(v: Array, B: Array, cols: int) -> None:
    """``v`` less its components along ``B[:, :cols]`` (orthonormal columns), one column at a
    time (modified Gram-Schmidt), in place."""
    n = v.size
    for j in range(cols):
        d = 0.0
        for t in range(n):
            d += B[t, j] * v[t]
        for t in range(n):
            v[t] -= d * B[t, j]


@njit(cache=True)
def _project_out_rows(v: Array, B: Array, rows: int) -> None:
    """``v`` less its components along ``B[:rows]`` (orthonormal rows), as :func:`_project_out`
    (the same operations in the same order)."""
    n = v.size
    for j in range(rows):
        bj = B[j]
        d = 0.0
        for t in range(n):
            d += bj[t] * v[t]
        for t in range(n):
            v[t] -= d * bj[t]


@njit(cache=True)
def _grow(Z: Array, Qr: Array, k: int) -> Array:
    """The null space ``Z`` plus the direction ``Qr[k]`` a removed row gave back, made
    orthogonal (twice) to ``Z`` and to the working rows' basis ``Qr[:k]``."""
    n, q = Z.shape
    v = Qr[k].copy()
    for _rep in range(2):
        _project_out(v, Z, q)
        _project_out_rows(v, Qr, k)
    nv = np.sqrt(np.dot(v, v))
    out = np.empty((n, q + 1))
    # (element loops here and below, not slice assignments from arrays: the module docstring)
    for t in range(n):
        for s in range(q):
            out[t, s] = Z[t, s]
        out[t, q] = v[t] / nv
    return out


@njit(cache=True)
def _complement(Qr: Array, k: int, n: int) -> Array:
    """An orthonormal basis of the orthogonal complement of ``Qr[:k]`` (the working rows'
    null space), by a Householder QR of ``[Qr[:k]^T, I]``."""
    if k == 0:
        return np.eye(n)
    B = np.zeros((n, k + n))
    for t in range(n):  # [Qr[:k]^T, I]
        for s in range(k):
            B[t, s] = Qr[s, t]
        B[t, k + t] = 1.0
    Q, _R = np.linalg.qr(B)
    return np.ascontiguousarray(Q[:, k:n])


@njit(cache=True)
def _is_eye(Z: Array) -> bool:
    """Whether the square ``Z`` is exactly the identity."""
    n = Z.shape[0]
    for i in range(n):
        zi = Z[i]
        for j in range(n):
            if zi[j] != (1.0 if i == j else 0.0):
                return False
    return True


@njit(cache=True)
def _dphi(alpha: float, axl: Array, sl: Array, lo: Array, up: Array, w2: Array, c0: float,
          c1: float) -> float:
    """Half the derivative along the step of the level's cost at ``x + alpha p``: rows of values
    ``axl + alpha sl``, plus the minimum-norm term's ``c0 + alpha c1``."""
    d = c0 + alpha * c1
    for i in range(axl.size):
        y = axl[i] + alpha * sl[i]
        if y < lo[i]:
            d += w2[i] * sl[i] * (y - lo[i])
        elif y > up[i]:
            d += w2[i] * sl[i] * (y - up[i])
    return d


@njit(cache=True)
def _line_min(axl: Array, sl: Array, lo: Array, up: Array, w2: Array, c0: float, c1: float,
              a_hi: float) -> float:
    """The minimiser over ``[0, a_hi]`` of the level's convex piecewise-quadratic cost along the
    step. Its derivative is piecewise linear and non-decreasing: the first breakpoint where it is
    >= 0 is found (the last breakpoint first, then the ``LINE_PROBES`` smallest by selection,
    then a binary search over the rest, sorted), then the zero of the linear piece before it.
    Where the derivative is monotone in floating point too, this is the breakpoint a binary
    search over all of them sorted finds, and the same values of the derivative give the same
    bits."""
    mk = axl.size
    bps = np.empty(2 * mk + 1)
    nb = 0
    for i in range(mk):
        if sl[i] != 0.0:
            for bound in (lo[i], up[i]):
                if np.isfinite(bound):
                    t_b = (bound - axl[i]) / sl[i]
                    if t_b > 0.0 and t_b < a_hi:
                        bps[nb] = t_b
                        nb += 1
    if np.isfinite(a_hi):
        bps[nb] = a_hi
        nb += 1
    # j0: the first breakpoint (in ascending order) where the derivative is >= 0, nb if none
    # (the derivative is non-decreasing). Most line minima lie at one of the first few
    # breakpoints or past the last, so: the last one first, then the smallest ones by selection,
    # and only then a sort and a binary search over the rest
    j0 = nb
    left = 0.0
    d_left = 0.0
    d_right = 0.0
    if nb > 0:
        jmax = 0
        for j in range(1, nb):
            if bps[j] > bps[jmax]:
                jmax = j
        d_last = _dphi(bps[jmax], axl, sl, lo, up, w2, c0, c1)
        if d_last < 0.0:
            left = bps[jmax]
            d_left = d_last
        else:
            j0 = -1
            d_prev = 0.0
            for j in range(min(nb, LINE_PROBES)):
                jm = j  # the j-th smallest into place j (a partial selection sort)
                for t in range(j + 1, nb):
                    if bps[t] < bps[jm]:
                        jm = t
                bps[j], bps[jm] = bps[jm], bps[j]
                d_j = _dphi(bps[j], axl, sl, lo, up, w2, c0, c1)
                if d_j >= 0.0:
                    j0 = j
                    d_right = d_j
                    break
                d_prev = d_j
            if j0 < 0:  # beyond the probes: the rest sorted, a binary search over them
                lo_j = min(nb, LINE_PROBES)
                rest = np.sort(bps[lo_j:nb])
                for t in range(nb - lo_j):
                    bps[lo_j + t] = rest[t]
                j1 = nb - 1  # the last breakpoint's derivative is >= 0
                j0 = lo_j
                while j0 < j1:
                    mid = (j0 + j1) // 2
                    if _dphi(bps[mid], axl, sl, lo, up, w2, c0, c1) >= 0.0:
                        j1 = mid
                    else:
                        j0 = mid + 1
                left = bps[j0 - 1]
                d_left = _dphi(left, axl, sl, lo, up, w2, c0, c1)
                d_right = _dphi(bps[j0], axl, sl, lo, up, w2, c0, c1)
            elif j0 > 0:
                left = bps[j0 - 1]
                d_left = d_prev
    if j0 == 0:  # no breakpoint, or the derivative already >= 0 at the first: the piece from 0
        d_left = _dphi(0.0, axl, sl, lo, up, w2, c0, c1)
    if j0 < nb:  # the zero lies in [left, bps[j0]], where the derivative is linear
        right = bps[j0]
        if d_right <= d_left:
            return right
        return min(max(left - d_left * (right - left) / (d_right - d_left), left), right)
    if np.isfinite(a_hi):  # still descending at the cap
        return a_hi
    slope = _dphi(left + 1.0, axl, sl, lo, up, w2, c0, c1) - d_left  # linear past the last one
    return left - d_left / slope if slope > 0.0 else left


@njit(cache=True)
def _add(Qr: Array, Rr: Array, W: NDArray[np.int64], k: int, inW: NDArray[np.bool_],
         side: NDArray[np.int64], A: Array, i: int, s: int, rank_tol: float, Z: Array,
         zk: int) -> tuple:
    """Row ``i`` joins the working rows at side ``s`` if independent of them. Returns the new
    count and the null space ``Z`` with the count of rows it is of: when ``Z`` was up to date it
    loses the row's direction (:func:`_shrink`) instead of being recomputed."""
    if k < A.shape[1] and _orth_add(Qr, Rr, k, A[i].copy(), rank_tol):
        W[k] = i
        inW[i] = True
        side[i] = s
        if zk == k:
            Z = _shrink(Z, A[i])
            zk = k + 1
        return k + 1, Z, zk
    return k, Z, zk


@njit(cache=True)
def _chol(G: Array, tol: float, floor: float) -> bool:
    """In-place Cholesky factor (lower) of the symmetric ``G``; False if a pivot falls below
    ``tol`` times the largest diagonal entry or below ``floor`` (then the caller solves by the
    pivoted QR instead). (Four rows of a column at a time: independent sums, each in the same
    order as one at a time, so the same bits, without waiting on one sum's rounding chain.)"""
    q = G.shape[0]
    dmax = 0.0
    for i in range(q):
        dmax = max(dmax, G[i, i])
    if not dmax > 0.0:
        return False
    for j in range(q):
        d = G[j, j]
        for t in range(j):
            d -= G[j, t] * G[j, t]
        if not (d > tol * dmax and d > floor):
            return False
        d = np.sqrt(d)
        G[j, j] = d
        i = j + 1
        while i + 3 < q:
            v0 = G[i, j]
            v1 = G[i + 1, j]
            v2 = G[i + 2, j]
            v3 = G[i + 3, j]
            for t in range(j):
                gj = G[j, t]
                v0 -= G[i, t] * gj
                v1 -= G[i + 1, t] * gj
                v2 -= G[i + 2, t] * gj
                v3 -= G[i + 3, t] * gj
            G[i, j] = v0 / d
            G[i + 1, j] = v1 / d
            G[i + 2, j] = v2 / d
            G[i + 3, j] = v3 / d
            i += 4
        while i < q:
            v = G[i, j]
            for t in range(j):
                v -= G[i, t] * G[j, t]
            G[i, j] = v / d
            i += 1
    return True


@njit(cache=True)
def _chol_solve(Lf: Array, b: Array) -> Array:
    """``(L L^T)^{-1} b`` for the lower factor ``L`` of :func:`_chol`."""
    q = b.size
    y = b.copy()
    for i in range(q):
        for t in range(i):
            y[i] -= Lf[i, t] * y[t]
        y[i] /= Lf[i, i]
    for i in range(q - 1, -1, -1):
        for t in range(i + 1, q):
            y[i] -= Lf[t, i] * y[t]
        y[i] /= Lf[i, i]
    return y


@njit(cache=True)
def _model_step(B: Array, r: Array, sreg2: float, zx: Array, rcond: float, mnorm: float,
                gram_tol: float) -> Array:
    """A ``u`` minimising ``||B u + r||^2 + sreg2 ||u + zx||^2``.

    By Cholesky of the smaller Gram matrix when it is well conditioned (every pivot above
    ``gram_tol`` of the largest: the squared conditioning then costs at most ~1e-8 of ``u``, and
    the next iteration corrects that), else by QR with column pivoting (:func:`_qrcp_solve`),
    its rank cut at ``rcond * mnorm`` (relative to the model's norm, not to ``B``'s: where the
    model's rows lie in the working rows' span, ``B`` is rounding noise, and a cut relative to
    it would invert that noise). Where ``B`` is rank deficient this is a basic minimiser, not
    the minimum-norm one; with the last level's minimum-norm term (``sreg2 > 0``) the minimiser
    is unique."""
    rows, q = B.shape
    u = np.zeros(0)
    # a pivot below the rank cut (squared: the Gram's) would invert directions the pivoted QR
    # cuts: where the model's rows lie nearly in the working rows' span, B is small in absolute
    # terms but well conditioned, and Cholesky alone gave steps 1e11 long (`paper` MPC_TTD)
    floor = (rcond * mnorm) ** 2
    if rows >= q or sreg2 > 0.0:  # normal equations in u
        G = B.T @ B
        for i in range(q):
            G[i, i] += sreg2
        if _chol(G, gram_tol, floor):
            u = _chol_solve(G, -(B.T @ r) - sreg2 * zx)
    else:  # fewer rows than unknowns: u = B^T y, (B B^T) y = -r (the minimum-norm solution)
        G = B @ B.T
        if _chol(G, gram_tol, floor):
            u = B.T @ _chol_solve(G, -r)
    if u.size == q:
        # the squared conditioning can still spoil a factor whose pivots passed: a step that
        # does not lower the model (u = 0 does not) is rounding, and the QR below decides
        res = B @ u + r
        f_u = np.dot(res, res)
        f_0 = np.dot(r, r)
        if sreg2 > 0.0:
            f_u += sreg2 * np.dot(u + zx, u + zx)
            f_0 += sreg2 * np.dot(zx, zx)
        if f_u <= f_0:
            return u
    if sreg2 > 0.0:  # the minimum-norm term as rows
        Bs = np.zeros((rows + q, q))
        rs = np.zeros(rows + q)
        for i in range(rows):
            for t in range(q):
                Bs[i, t] = B[i, t]
            rs[i] = r[i]
        sr = np.sqrt(sreg2)
        for i in range(q):
            Bs[rows + i, i] = sr
            rs[rows + i] = sr * zx[i]
        B = Bs
        r = rs
    return _qrcp_solve(B, r, rcond * mnorm)


@njit(cache=True)
def _qrcp_solve(B: Array, r: Array, cut: float) -> Array:
    """A minimiser ``u`` of ``||B u + r||^2`` by Householder QR with column pivoting, the rank
    cut where the next pivot's column norm falls to ``cut``: the basic solution (the free
    columns' entries zero), which never inverts the directions below the cut. Several times
    cheaper than an SVD of the same matrix, and as rank-revealing for this use. (The columns
    are kept as rows of ``R^T``, contiguous, and each reflection is applied to four columns at
    a time: independent sums, each in the order of one at a time, so the same bits.)"""
    m, q = B.shape
    Rt = np.ascontiguousarray(B.T)  # Rt[t, i] = R[i, t]
    b = -r.copy()
    perm = np.arange(q)
    cn = np.zeros(q)
    for j in range(q):
        acc = 0.0
        for i in range(m):
            acc += Rt[j, i] * Rt[j, i]
        cn[j] = acc
    rank = 0
    v = np.empty(m)
    for j in range(min(m, q)):
        best = j
        for t in range(j + 1, q):
            if cn[t] > cn[best]:
                best = t
        if best != j:
            for i in range(m):
                tmp = Rt[j, i]
                Rt[j, i] = Rt[best, i]
                Rt[best, i] = tmp
            tmp2 = perm[j]
            perm[j] = perm[best]
            perm[best] = tmp2
            tmp = cn[j]
            cn[j] = cn[best]
            cn[best] = tmp
        nrm = 0.0
        for i in range(j, m):
            nrm += Rt[j, i] * Rt[j, i]
        nrm = np.sqrt(nrm)
        if not nrm > cut:
            break
        alpha = -nrm if Rt[j, j] >= 0.0 else nrm
        vv = 0.0
        for i in range(j, m):
            v[i] = Rt[j, i]
        v[j] -= alpha
        for i in range(j, m):
            vv += v[i] * v[i]
        Rt[j, j] = alpha
        for i in range(j + 1, m):
            Rt[j, i] = 0.0
        if vv > 0.0:
            f = 2.0 / vv
            d = 0.0
            for i in range(j, m):
                d += v[i] * b[i]
            d *= f
            for i in range(j, m):
                b[i] -= d * v[i]
            # each remaining column: the reflection, then its norm below row j (the same
            # sums, in the same order, fused into one pass; four columns at a time)
            vj = v[j]
            t = j + 1
            while t + 3 < q:
                d0 = 0.0
                d1 = 0.0
                d2 = 0.0
                d3 = 0.0
                for i in range(j, m):
                    vi = v[i]
                    d0 += vi * Rt[t, i]
                    d1 += vi * Rt[t + 1, i]
                    d2 += vi * Rt[t + 2, i]
                    d3 += vi * Rt[t + 3, i]
                d0 *= f
                d1 *= f
                d2 *= f
                d3 *= f
                Rt[t, j] -= d0 * vj
                Rt[t + 1, j] -= d1 * vj
                Rt[t + 2, j] -= d2 * vj
                Rt[t + 3, j] -= d3 * vj
                a0 = 0.0
                a1 = 0.0
                a2 = 0.0
                a3 = 0.0
                for i in range(j + 1, m):
                    vi = v[i]
                    y0 = Rt[t, i] - d0 * vi
                    y1 = Rt[t + 1, i] - d1 * vi
                    y2 = Rt[t + 2, i] - d2 * vi
                    y3 = Rt[t + 3, i] - d3 * vi
                    Rt[t, i] = y0
                    Rt[t + 1, i] = y1
                    Rt[t + 2, i] = y2
                    Rt[t + 3, i] = y3
                    a0 += y0 * y0
                    a1 += y1 * y1
                    a2 += y2 * y2
                    a3 += y3 * y3
                cn[t] = a0
                cn[t + 1] = a1
                cn[t + 2] = a2
                cn[t + 3] = a3
                t += 4
            while t < q:
                d = 0.0
                for i in range(j, m):
                    d += v[i] * Rt[t, i]
                d *= f
                Rt[t, j] -= d * vj
                acc = 0.0
                for i in range(j + 1, m):
                    y = Rt[t, i] - d * v[i]
                    Rt[t, i] = y
                    acc += y * y
                cn[t] = acc
                t += 1
        else:  # no reflection: the remaining columns' norms below row j
            for t in range(j + 1, q):
                acc = 0.0
                for i in range(j + 1, m):
                    acc += Rt[t, i] * Rt[t, i]
                cn[t] = acc
        rank = j + 1
    ub = np.zeros(rank)
    for i in range(rank - 1, -1, -1):
        acc = b[i]
        for t in range(i + 1, rank):
            acc -= Rt[t, i] * ub[t]
        ub[i] = acc / Rt[i, i]
    u = np.zeros(q)
    for i in range(rank):
        u[perm[i]] = ub[i]
    return u


@njit(cache=True)
def _shrink(Z: Array, c: Array) -> Array:
    """The null space ``Z`` (orthonormal columns) less the direction of ``c``'s projection onto
    it: one Householder reflection in ``Z``'s coordinates, its first column dropped."""
    z = Z.T @ c
    nz = np.sqrt(np.dot(z, z))
    v = z.copy()
    v[0] += nz if z[0] >= 0.0 else -nz
    vv = np.dot(v, v)
    if vv == 0.0:
        return np.ascontiguousarray(Z[:, 1:])
    Zv = Z @ v
    # Z - outer(Zv, v) (2 / vv) without its first column, written once (the same operations
    # on each entry as the full product and a copy: the same bits)
    f = 2.0 / vv
    n, q = Z.shape
    out = np.empty((n, q - 1))
    for t in range(n):
        zt = Zv[t]
        for j in range(1, q):
            out[t, j - 1] = Z[t, j] - (zt * v[j]) * f
    return out


@njit(cache=True)
def solve(A: Array, lo: Array, up: Array, w: Array, starts: NDArray[np.int64], x0: Array,
          reg: float, rank_tol: float, rcond: float, dual_tol: float, decrease_tol: float,
          max_iter: int, gram_tol: float, stop_above: float) -> tuple:
    """The lexicographic optimum (see :mod:`baselines.lexls.activeset_`): ``(x, exit code,
    level reached, iterations per level, degeneracy widenings)``. Where the first level's
    optimum violates one of its rows by more than ``stop_above`` (``|a x - clip(a x, lo, up)|``),
    it returns that optimum with ``STOPPED`` instead of solving the lower levels."""
    m, n = A.shape
    L = starts.size - 1
    x = x0.copy()
    rnorm = np.empty(m)
    for i in range(m):
        rnorm[i] = np.sqrt(np.sum(A[i] * A[i]))
    klo = np.full(m, -np.inf)  # kept bands
    khi = np.full(m, np.inf)
    kept = np.zeros(m, np.bool_)
    inW = np.zeros(m, np.bool_)
    side = np.zeros(m, np.int64)  # in W: -1 at the band's lower edge, +1 upper, 0 fixed
    W = np.empty(n + 1, np.int64)
    k = np.int64(0)
    Qr = np.zeros((n + 1, n))  # the working rows' orthonormal basis, one vector a row
    Rr = np.zeros((n + 1, n + 1))
    iters = np.zeros(L, np.int64)
    wid = np.full(m, 1e-12)  # each kept row's next degeneracy widening (relative)
    widened = 0
    Z = np.eye(n)
    zk = 0  # Z is the null space of the first zk working rows
    updates = 0  # removals since Z was last computed from scratch
    zfresh = True  # Z is the complement of the working rows' basis, not updated since
    for lev in range(L):
        s0 = starts[lev]
        s1 = starts[lev + 1]
        mk = s1 - s0
        if mk == 0:
            continue
        nreg = 0
        sreg = 0.0
        if lev == L - 1 and reg > 0.0:  # the last level: the minimum-norm term
            N2 = 0.0
            for i in range(s0, s1):
                N2 = max(N2, w[i] * w[i] * rnorm[i] * rnorm[i])
            sreg = np.sqrt(reg * (N2 if N2 > 0.0 else 1.0))
            nreg = n
        Al = np.ascontiguousarray(A[s0:s1])
        lol = lo[s0:s1]
        upl = up[s0:s1]
        w2 = w[s0:s1] ** 2
        vst = np.zeros(mk, np.int64)  # -1 below lower, +1 above upper, 0 satisfied
        axl = Al @ x
        for i in range(mk):
            if axl[i] < lol[i]:
                vst[i] = -1
            elif axl[i] > upl[i]:
                vst[i] = 1
        cap = max_iter * (mk + n) + 50
        it = 0
        zero_steps = 0
        bland = False
        while True:
            it += 1
            if it > cap:
                iters[lev] = it
                return x, MAX_ITER, lev, iters, widened
            nv = 0
            for i in range(mk):
                if vst[i] != 0:
                    nv += 1
            rows = nv + nreg
            p = np.zeros(n)
            g = np.zeros(n)
            pred = 0.0
            rr = 0.0
            floor = 0.0  # the residuals' rounding level: no decrease below it is real
            if rows > 0:
                M = np.empty((rows, n))
                r = np.empty(rows)
                t = 0
                xn = np.sqrt(np.dot(x, x))
                mn2 = 0.0  # the model's squared Frobenius norm (from the rows' norms)
                for i in range(mk):
                    if vst[i] != 0:
                        tgt = lol[i] if vst[i] < 0 else upl[i]
                        wi = w[s0 + i]
                        for q in range(n):  # (no temporary row: the same products)
                            M[t, q] = wi * Al[i, q]
                        r[t] = wi * (axl[i] - tgt)
                        floor += (1e-15 * wi * (rnorm[s0 + i] * xn + abs(tgt) + 1.0)) ** 2
                        mn2 += (wi * rnorm[s0 + i]) ** 2
                        t += 1
                for q in range(nreg):
                    M[t] = 0.0
                    M[t, q] = sreg
                    r[t] = sreg * x[q]
                    t += 1
                mn2 += nreg * sreg * sreg
                g = M.T @ r
                rr = np.dot(r, r)
                # the model's minimiser in the working rows' null space, p = Z u (the
                # minimum-norm term, rows sreg I, is handled inside _model_step: Z is orthonormal)
                if zk != k:
                    Z = _complement(Qr, k, n)
                    zk = k
                    zfresh = True
                if Z.shape[1] > 0:
                    # no working row (the first level): Z is the identity, and its products are
                    # the operands themselves (the same bits), skipped
                    eye = Z.shape[1] == n and _is_eye(Z)
                    Bm = np.ascontiguousarray(M[:nv])
                    u = _model_step(Bm if eye else Bm @ Z, r[:nv], sreg * sreg,
                                    x.copy() if eye else Z.T @ x, rcond, np.sqrt(mn2), gram_tol)
                    p = u if eye else Z @ u
                    res = r + M @ p
                    pred = rr - np.dot(res, res)
            stalled = False
            if pred > decrease_tol * rr and pred > floor:
                # the step: capped by the kept rows' ratio test; within the cap, the exact
                # minimiser of the level's cost along p
                pn = np.sqrt(np.dot(p, p))
                a_hi = np.inf
                block = np.int64(-1)
                bside = np.int64(0)
                # the kept rows are the upper levels' rows, A[:s0]: two products for all
                Ak = A[:s0]
                Akp = Ak @ p
                Akx = Ak @ x
                for i in range(s0):
                    if inW[i]:
                        continue
                    sp = Akp[i]
                    thr = 10.0 * rank_tol * rnorm[i] * pn
                    if sp < -thr and klo[i] > -np.inf:
                        a = max((klo[i] - Akx[i]) / sp, 0.0)
                        if a < a_hi:
                            a_hi, block, bside = a, i, -1
                    elif sp > thr and khi[i] < np.inf:
                        a = max((khi[i] - Akx[i]) / sp, 0.0)
                        if a < a_hi:
                            a_hi, block, bside = a, i, 1
                sl = Al @ p
                alpha = _line_min(axl, sl, lol, upl, w2, sreg * sreg * np.dot(x, p),
                                  sreg * sreg * np.dot(p, p), a_hi)
                k_before = k
                if block >= 0 and alpha == 0.0 and zero_steps >= 20 and wid[block] <= 1e-9:
                    # still stepping nowhere at a degenerate vertex: every kept row at
                    # a band edge (outside W) moves that edge out by a rounding-size, distinct
                    # amount, ~1e-12 (1 + |a x|) (tenfold on each repeat for a row, at most
                    # 1e-9), which breaks the ties (the perturbation remedy of active-set
                    # solvers, like the sequential backend's band widening)
                    for i in range(m):
                        if not kept[i] or inW[i] or wid[i] > 1e-9:
                            continue
                        ax = np.dot(A[i], x)
                        d = wid[i] * (1.0 + abs(ax)) * (1.0 + 0.1 * (i % 10))
                        tight = 1e-12 * (1.0 + abs(ax))
                        if ax - klo[i] <= tight:
                            klo[i] -= d
                            wid[i] *= 10.0
                            widened += 1
                        elif khi[i] - ax <= tight:
                            khi[i] += d
                            wid[i] *= 10.0
                            widened += 1
                    zero_steps = 0
                    continue
                if block >= 0 and alpha >= a_hi:
                    k, Z, zk = _add(Qr, Rr, W, k, inW, side, A, block, bside, rank_tol, Z, zk)
                    if k == k_before and not zfresh:
                        # the blocking row is dependent on the working rows, yet the step moves
                        # it: the updated null space has drifted from their basis (nearly
                        # dependent working rows amplify rounding), and the same tiny step would
                        # repeat to the iteration cap (`paper`: 183 of 67 253 protocol steps).
                        # Both bases from scratch, and the step again from the same point.
                        k = _rebuild(A, W, k, Qr, Rr, rank_tol)
                        zk = np.int64(-1)
                        updates = 0
                        continue
                    if k != k_before:
                        zfresh = False
                xn = np.sqrt(np.dot(x, x))
                # a step too short to move x beyond rounding counts as zero-length (a cycle of
                # such steps at a degenerate vertex, one of 1e-17 among zeros, seen in the RL
                # evaluation, must reach the widening and Bland's rule)
                moved = alpha * pn > 1e-15 * (1.0 + xn)
                if not moved and k == k_before:
                    # no real move: satisfied rows at their bound that the step would violate
                    # join the model (exact at the bound, an over-estimate on their satisfied
                    # side), and the step is recomputed; if there are none, the model promises
                    # a decrease the cost does not have (rounding): x is stationary to rounding
                    joined = 0
                    for i in range(mk):
                        if vst[i] == 0:
                            eps = 1e-12 * (rnorm[s0 + i] * xn + 1.0)
                            if sl[i] < 0.0 and axl[i] <= lol[i] + eps:
                                vst[i] = -1
                                joined += 1
                            elif sl[i] > 0.0 and axl[i] >= upl[i] - eps:
                                vst[i] = 1
                                joined += 1
                    zero_steps += 1
                    if zero_steps >= BLAND_AFTER:
                        bland = True
                    if joined > 0:
                        continue
                    stalled = True
                else:
                    zero_steps = 0 if moved else zero_steps + 1
                    if zero_steps >= BLAND_AFTER:
                        bland = True
                    if alpha > 0.0:
                        x = x + alpha * p
                if not stalled:
                    # re-classify the level's rows at the new point
                    axl = Al @ x
                    xn = np.sqrt(np.dot(x, x))
                    for i in range(mk):
                        if axl[i] > upl[i]:
                            vst[i] = 1
                        elif axl[i] < lol[i]:
                            vst[i] = -1
                        elif vst[i] != 0:  # a term leaves the model only when clearly satisfied
                            # (the model is exact at the bound, an over-estimate past it)
                            eps = 1e-12 * (rnorm[s0 + i] * xn + 1.0)
                            if (vst[i] < 0 and axl[i] > lol[i] + eps) or (vst[i] > 0 and axl[i] < upl[i] - eps):
                                vst[i] = 0
                    continue
            # stationary on W (or stalled by rounding): the multipliers of W's inequality rows decide
            # (none when the level has no term: its gradient is zero, so is every multiplier)
            if k == 0 or rows == 0:
                break
            b = np.ascontiguousarray(Qr[:k].T).T @ g
            nu = np.zeros(k)
            for j in range(k - 1, -1, -1):  # Rr nu = Qr^T g  (C_W^T = Qr Rr)
                acc = b[j]
                for q in range(j + 1, k):
                    acc -= Rr[j, q] * nu[q]
                nu[j] = acc / Rr[j, j]
            # the row leaving: the most wrong multiplier; after BLAND_AFTER zero steps in a row (a
            # degenerate vertex: more rows at a bound than variables) Bland's rule instead, the
            # wrong-signed row of smallest index (the ratio test already takes the smallest
            # index among ties), which cannot cycle
            worst = np.int64(-1)
            tol_v = dual_tol * np.sqrt(np.dot(g, g))
            worst_v = tol_v
            for j in range(k):
                i = W[j]
                if side[i] != 0:
                    v = nu[j] * side[i] * rnorm[i]
                    if bland:
                        if v > tol_v and (worst < 0 or i < W[worst]):
                            worst = j
                    elif v > worst_v:
                        worst_v = v
                        worst = j
            if worst < 0:
                break
            inW[W[worst]] = False
            k = _remove(Qr, Rr, W, k, worst)
            if zk == k + 1 and updates < 64:
                Z = _grow(Z, Qr, k)
                zk = k
                updates += 1
                zfresh = False
            else:  # both bases from scratch now and then: the updates' rounding does not
                # accumulate
                k = _rebuild(A, W, k, Qr, Rr, rank_tol)
                zk = np.int64(-1)
                updates = 0
            continue
        iters[lev] = it
        for q in range(n):
            if not np.isfinite(x[q]):
                return x, NONFINITE, lev, iters, widened
        if lev == 0 and stop_above < np.inf:
            # the first level's worst violation: the same at every optimum of that level (its
            # violations are), so the lower levels cannot bring it below stop_above
            worst0 = 0.0
            for i in range(mk):
                worst0 = max(worst0, lol[i] - axl[i], axl[i] - upl[i])
            if worst0 > stop_above:
                return x, STOPPED, lev, iters, widened
        # keep the level: bands at its optimum, equalities fixed, violated rows into W
        if zk == k:
            zfresh = False  # the rows added below update Z
        for i in range(s0, s1):
            ax = axl[i - s0]
            kept[i] = True
            if lo[i] == up[i]:
                klo[i] = ax
                khi[i] = ax
                k, Z, zk = _add(Qr, Rr, W, k, inW, side, A, i, np.int64(0), rank_tol, Z, zk)
                continue
            klo[i] = min(lo[i], ax)
            khi[i] = max(up[i], ax)
            if ax < lo[i] or ax > up[i]:
                k, Z, zk = _add(Qr, Rr, W, k, inW, side, A, i, -1 if ax < lo[i] else 1, rank_tol, Z, zk)
    return x, OK, L, iters, widened
