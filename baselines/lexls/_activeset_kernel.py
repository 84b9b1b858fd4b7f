"""The compiled kernel of the ``"activeset"`` backend (see :mod:`baselines.lexls.activeset_`).

A separate module so that importing :mod:`baselines.lexls` does not import numba; numba compiles
these functions on first call and keeps them in its on-disk cache (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]

# exit codes of :func:`solve`
OK, MAX_ITER, NONFINITE = 0, 1, 2

@njit(cache=True)
def _orth_add(Qr: Array, Rr: Array, k: int, c: Array, rank_tol: float) -> bool:
    """Gram-Schmidt step (twice): add row ``c`` to the orthonormal basis ``Qr[:, :k]``."""
    n = c.size
    v = c.copy()
    coef = np.zeros(k)
    for _rep in range(2):
        for j in range(k):
            d = 0.0
            for t in range(n):
                d += Qr[t, j] * v[t]
            coef[j] += d
            for t in range(n):
                v[t] -= d * Qr[t, j]
    nv = np.sqrt(np.sum(v * v))
    nc = np.sqrt(np.sum(c * c))
    if not nv > rank_tol * nc:
        return False
    for t in range(n):
        Qr[t, k] = v[t] / nv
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
    kk = 0
    for j in range(k):
        if _orth_add(Qr, Rr, kk, A[W[j]].copy(), rank_tol):
            W[kk] = W[j]
            kk += 1
    return kk

@njit(cache=True)
def solve(A: Array, lo: Array, up: Array, w: Array, starts: NDArray[np.int64], x0: Array,
           reg: float, rank_tol: float, rcond: float, dual_tol: float, decrease_tol: float,
           max_iter: int) -> tuple:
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
    k = 0
    Qr = np.zeros((n, n + 1))
    Rr = np.zeros((n + 1, n + 1))
    iters = np.zeros(L, np.int64)
    for lev in range(L):
        s0 = starts[lev]
        s1 = starts[lev + 1]
        mk = s1 - s0
        if mk == 0:
            continue
        last = lev == L - 1
        nreg = 0
        sreg = 0.0
        if last and reg > 0.0:
            N2 = 0.0
            for i in range(s0, s1):
                N2 = max(N2, w[i] * w[i] * rnorm[i] * rnorm[i])
            if N2 == 0.0:
                N2 = 1.0
            sreg = np.sqrt(reg * N2)
            nreg = n
        vst = np.zeros(mk, np.int64)  # -1 below lower, +1 above upper, 0 satisfied
        for i in range(s0, s1):
            ax = np.dot(A[i], x)
            if ax < lo[i]:
                vst[i - s0] = -1
            elif ax > up[i]:
                vst[i - s0] = 1
        cap = max_iter * (mk + n) + 50
        it = 0
        while True:
            it += 1
            if it > cap:
                iters[lev] = it
                return x, MAX_ITER, lev, iters, k
            nv = 0
            for i in range(mk):
                if vst[i] != 0:
                    nv += 1
            rows = nv + nreg
            g = np.zeros(n)
            p = np.zeros(n)
            pred = 0.0
            rr = 0.0
            floor = 0.0
            if rows > 0:
                M = np.empty((rows, n))
                r = np.empty(rows)
                t = 0
                floor = 0.0  # the residuals' rounding level: below it, nothing is left to gain
                xn0 = np.sqrt(np.dot(x, x))
                for i in range(s0, s1):
                    s = vst[i - s0]
                    if s != 0:
                        tgt = lo[i] if s < 0 else up[i]
                        M[t] = w[i] * A[i]
                        r[t] = w[i] * (np.dot(A[i], x) - tgt)
                        floor += (1e-15 * w[i] * (rnorm[i] * xn0 + abs(tgt) + 1.0)) ** 2
                        t += 1
                for q in range(nreg):
                    M[t] = 0.0
                    M[t, q] = sreg
                    r[t] = sreg * x[q]
                    t += 1
                g = M.T @ r
                rr = np.dot(r, r)
                # project the working rows out: M P, P = I - Qr Qr^T
                if k > 0:
                    Qk = np.ascontiguousarray(Qr[:, :k])
                    MP = M - (M @ Qk) @ Qk.T
                else:
                    MP = M
                # minimum-norm least squares by SVD, singular values below rcond ||M||_F cut
                # (relative to M, not to M P: with the working rows projected out, M P may be
                # rounding noise only, and a relative cut would invert that noise)
                U, S, Vt = np.linalg.svd(MP, full_matrices=False)
                cut = rcond * np.sqrt(np.sum(M * M))
                c = U.T @ r
                for q in range(S.size):
                    c[q] = -c[q] / S[q] if S[q] > cut else 0.0
                u = Vt.T @ c
                if k > 0:
                    p = u - Qk @ (Qk.T @ u)
                else:
                    p = u
                res = r + M @ p
                pred = rr - np.dot(res, res)
            if not (pred > decrease_tol * rr and pred > floor) or rows == 0:
                # stationary on W: the multipliers of W's inequality rows decide
                if k == 0:
                    break
                Qk = np.ascontiguousarray(Qr[:, :k])
                b = Qk.T @ g
                nu = np.zeros(k)
                for j in range(k - 1, -1, -1):  # Rr nu = Qr^T g (C_W^T = Qr Rr)
                    acc = b[j]
                    for q in range(j + 1, k):
                        acc -= Rr[j, q] * nu[q]
                    nu[j] = acc / Rr[j, j]
                gn = np.sqrt(np.dot(g, g))
                worst = -1
                worst_v = dual_tol * gn
                for j in range(k):
                    i = W[j]
                    if side[i] != 0:
                        v = nu[j] * side[i] * rnorm[i]
                        if v > worst_v:
                            worst_v = v
                            worst = j
                if worst < 0:
                    break
                inW[W[worst]] = False
                for j in range(worst, k - 1):
                    W[j] = W[j + 1]
                k = _rebuild(A, W, k - 1, Qr, Rr, rank_tol)
                continue
            # ratio test
            pn = np.sqrt(np.dot(p, p))
            alpha = 1.0
            block = -1
            bside = 0
            for i in range(m):
                kept_row = kept[i] and not inW[i]
                own = i >= s0 and i < s1 and vst[i - s0] == 0
                if not (kept_row or own):
                    continue
                lo_i = klo[i] if kept_row else lo[i]
                hi_i = khi[i] if kept_row else up[i]
                s = np.dot(A[i], p)
                thr = 10.0 * rank_tol * rnorm[i] * pn
                if s < -thr and lo_i > -np.inf:
                    a = (lo_i - np.dot(A[i], x)) / s
                    a = max(a, 0.0)
                    if a < alpha:
                        alpha, block, bside = a, i, -1
                elif s > thr and hi_i < np.inf:
                    a = (hi_i - np.dot(A[i], x)) / s
                    a = max(a, 0.0)
                    if a < alpha:
                        alpha, block, bside = a, i, 1
            x = x + alpha * p
            if block >= 0:
                if block >= s0 and block < s1 and not kept[block]:
                    vst[block - s0] = bside
                elif k < n and _orth_add(Qr, Rr, k, A[block].copy(), rank_tol):
                    W[k] = block
                    k += 1
                    inW[block] = True
                    side[block] = bside
            # re-classify this level's violated rows at the new point
            xn = np.sqrt(np.dot(x, x))
            for i in range(s0, s1):
                s = vst[i - s0]
                # (a row exactly at its bound stays a term: the model is exact there)
                if s != 0:
                    ax = np.dot(A[i], x)
                    if ax > up[i]:
                        vst[i - s0] = 1
                    elif ax < lo[i]:
                        vst[i - s0] = -1
                    elif i != block:  # leaves the model only when clearly satisfied
                        eps = 1e-12 * (rnorm[i] * xn + 1.0)
                        if (s < 0 and ax > lo[i] + eps) or (s > 0 and ax < up[i] - eps):
                            vst[i - s0] = 0
        iters[lev] = it
        for q in range(n):
            if not np.isfinite(x[q]):
                return x, NONFINITE, lev, iters, k
        # keep the level: bands at its optimum, equalities fixed, violated rows into W
        for i in range(s0, s1):
            ax = np.dot(A[i], x)
            kept[i] = True
            if lo[i] == up[i]:
                klo[i] = ax
                khi[i] = ax
                if k < n and _orth_add(Qr, Rr, k, A[i].copy(), rank_tol):
                    W[k] = i
                    k += 1
                    inW[i] = True
                    side[i] = 0
                continue
            klo[i] = min(lo[i], ax)
            khi[i] = max(up[i], ax)
            if ax < lo[i] or ax > up[i]:
                if k < n and _orth_add(Qr, Rr, k, A[i].copy(), rank_tol):
                    W[k] = i
                    k += 1
                    inW[i] = True
                    side[i] = -1 if ax < lo[i] else 1
    return x, OK, L, iters, k
