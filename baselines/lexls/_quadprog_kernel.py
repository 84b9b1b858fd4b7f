"""quadprog's Goldfarb-Idnani routine (``qpgen2_``) called from compiled code, without its wrapper.

``quadprog.solve_qp`` spends ~25-30 us a call in its Python wrapper (four copies, five
allocations, memoryviews) before the routine runs: a quarter of the MPC's merged QP (~100-120 us
on `fine`). Here numba makes the same copies and calls the same compiled routine of the installed
quadprog through its address, so the answers are those of ``solve_qp`` bit for bit (the same
routine on the same inputs), ~15-18 us a call sooner on the MPC's QPs. :func:`merged_qp` also gathers the merged QP's
constraint rows (what :func:`baselines.lexls.sequential_.merged_attempt` did with a dozen NumPy
calls) in the same pass.

The routine's C signature is that of quadprog 0.1.14 (the installed version is checked against
:data:`VERIFIED`; any other, or a quadprog whose library cannot be read through ctypes, makes
:func:`routine` return None and the callers use ``solve_qp``). The routine is passed to the
compiled functions as its address (an int, called through :func:`_qpgen2`), so that numba can
cache them: a ctypes function as a global would be compiled in as a constant address.
"""

from __future__ import annotations

import ctypes
import functools
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic

#: quadprog versions whose ``qpgen2_`` has the signature called here (checked bit for bit
#: against ``solve_qp`` on recorded MPC problems: ``tests/test_lexls.py``).
VERIFIED = ("0.1.14",)

#: The routine's return codes (``solve_qp`` raises on 1 and 2).
INCONSISTENT = 1
NOT_POSITIVE_DEFINITE = 2


@functools.lru_cache(maxsize=1)
def routine() -> int | None:
    """The address of the installed quadprog's ``qpgen2_``, or None (another version, or its
    library unreadable)."""
    try:
        from importlib.metadata import version

        import quadprog

        if version("quadprog") not in VERIFIED:
            return None
        fn = ctypes.CDLL(quadprog.__file__).qpgen2_
    except Exception:  # no quadprog, no metadata, no such symbol: the wrapper is used
        return None
    address = ctypes.cast(fn, ctypes.c_void_p).value
    return int(address) if address else None


@intrinsic
def _qpgen2(typingctx, address, G, av, n, sol, lagr, crval, C, bv, q, meq, iact, counts, work):  # type: ignore[no-untyped-def]
    """``qpgen2_(G, av, n, sol, lagr, crval, C, bv, q, meq, iact, &counts[0], &counts[1], work,
    0)`` through the routine's address (an int: numba can cache the callers, which a ctypes
    function as a global would prevent), the C signature::

        int qpgen2_(double *G, double *av, int n, double *xv, double *lagr, double *obj,
                    double *C, double *bv, int q, int meq, int *iact, int *nact, int *iter,
                    double *work, int factorized)
    """
    floats = (G, av, sol, lagr, crval, C, bv, work)
    ints = (iact, counts)
    if not (all(isinstance(t, types.Array) and t.dtype == types.float64 for t in floats)
            and all(isinstance(t, types.Array) and t.dtype == types.int32 for t in ints)
            and all(isinstance(t, types.Integer) for t in (address, n, q, meq))):
        return None  # (a typing error: the routine reads these as double* and int*)
    sig = types.int32(address, G, av, n, sol, lagr, crval, C, bv, q, meq, iact, counts, work)

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        i32 = ir.IntType(32)
        dptr = ir.DoubleType().as_pointer()
        iptr = i32.as_pointer()
        tys = signature.args

        def data(k):  # the data pointer of array argument k
            return context.make_array(tys[k])(context, builder, args[k]).data

        def small(k):  # int argument k as a C int
            return builder.trunc(args[k], i32)

        fnty = ir.FunctionType(i32, [dptr, dptr, i32, dptr, dptr, dptr, dptr, dptr, i32, i32,
                                     iptr, iptr, iptr, dptr, i32])
        fn = builder.inttoptr(args[0], fnty.as_pointer())
        counts = data(12)
        return builder.call(fn, [data(1), data(2), small(3), data(4), data(5), data(6), data(7),
                                 data(8), small(9), small(10), data(11), counts,
                                 builder.gep(counts, [ir.Constant(i32, 1)]), data(13),
                                 ir.Constant(i32, 0)])

    return sig, codegen


@njit(cache=True)
def _run(fn: int, P: np.ndarray, a: np.ndarray, Cf: np.ndarray, bv: np.ndarray, meq: int) -> tuple:
    """``solve_qp(P, a, Cf.T, bv, meq)``'s routine call: ``(code, x, multipliers)``. ``Cf`` (m, n)
    C-ordered is ``Cf.T``'s Fortran buffer (what the wrapper's copy makes); ``Cf`` and ``bv``
    are the caller's fresh arrays (the routine may negate equality rows)."""
    n = P.shape[0]
    m = Cf.shape[0]
    r = min(n, m)
    nw = 2 * n + 2 * m + r * (r + 5) // 2
    # one buffer for the routine's arrays (what the wrapper allocates one by one), zeroed where
    # the wrapper's are zeros: [G | av | sol | lagr | crval | work]
    buf = np.empty(n * n + 3 * n + m + 1 + nw)
    G = buf[:n * n].reshape((n, n))  # the wrapper's Fortran-ordered copy of P
    for i in range(n):
        for j in range(n):
            G[j, i] = P[i, j]
    av = buf[n * n:n * n + n]
    for i in range(n):  # (not ``av[:] = a``: numba's shape check for it costs seconds of compile)
        av[i] = a[i]
    rest = buf[n * n + n:]
    rest[:] = 0.0
    sol = rest[:n]
    lagr = rest[n:n + m]
    crval = rest[n + m:n + m + 1]
    work = rest[n + m + 1:]
    ints = np.zeros(m + 3, np.int32)  # [iact | nact, the two iteration counts]
    iact = ints[:m]
    counts = ints[m:]
    code = _qpgen2(fn, G, av, n, sol, lagr, crval, Cf, bv, m, meq, iact, counts, work)
    return code, sol, lagr


@njit(cache=True)
def solve(fn: int, P: np.ndarray, a: np.ndarray, C: np.ndarray, b: np.ndarray, meq: int) -> tuple:
    """``quadprog.solve_qp(P, a, C.T, b, meq)`` (``C`` (m, n), C-ordered); with no rows
    ``solve_qp(P, a)`` (whose wrapper adds the row ``0 x >= -1``): ``(code, x, multipliers)``.
    Shapes are checked here (the routine would read past a short array): ValueError."""
    n = P.shape[0]
    if P.shape[1] != n or a.size != n or C.shape[1] != n or b.size != C.shape[0]:
        raise ValueError("quadprog call: P must be (n, n), a (n,), C (m, n) and b (m,)")
    if meq < 0 or meq > C.shape[0]:
        raise ValueError("quadprog call: meq must be in [0, m]")
    if C.shape[0] == 0:
        Cf = np.zeros((1, P.shape[0]))
        bv = np.full(1, -1.0)
        return _run(fn, P, a, Cf, bv, np.int64(0))  # (an int64, not the literal 0: numba would
        # compile a second specialisation for it)
    return _run(fn, P, a, C.copy(), b.copy(), meq)


@njit(cache=True)
def merged_qp(fn: int, P: np.ndarray, a: np.ndarray, A: np.ndarray, lo: np.ndarray,
              up: np.ndarray) -> tuple:
    """The merged QP of :func:`baselines.lexls.sequential_.merged_attempt`: the rows
    ``lo <= A x <= up`` as ``[equality rows; the other rows' finite lower bounds; their finite
    upper bounds, negated]`` (each group in row order), then ``solve_qp(P, a, C.T, b, meq)``:
    ``(code, x)``. Shapes are checked here: ValueError."""
    m, n = A.shape
    if P.shape[0] != n or P.shape[1] != n or a.size != n or lo.size != m or up.size != m:
        raise ValueError("merged QP: P must be (n, n), a (n,), A (m, n), lo and up (m,)")
    meq = np.int64(0)  # (int64 from the start: a literal 0 costs a second specialisation of _run)
    nl = 0
    nu = 0
    for i in range(m):
        if lo[i] == up[i]:
            meq += 1
        else:
            if np.isfinite(lo[i]):
                nl += 1
            if np.isfinite(up[i]):
                nu += 1
    rows = meq + nl + nu
    if rows == 0:
        code, x, _ = solve(fn, P, a, np.zeros((0, n)), np.zeros(0), np.int64(0))
        return code, x
    Cf = np.empty((rows, n))
    bv = np.empty(rows)
    e = 0
    l = meq
    u = meq + nl
    for i in range(m):
        if lo[i] == up[i]:
            for j in range(n):
                Cf[e, j] = A[i, j]
            bv[e] = lo[i]
            e += 1
        else:
            if np.isfinite(lo[i]):
                for j in range(n):
                    Cf[l, j] = A[i, j]
                bv[l] = lo[i]
                l += 1
            if np.isfinite(up[i]):
                for j in range(n):
                    Cf[u, j] = -A[i, j]
                bv[u] = -up[i]
                u += 1
    code, x, _ = _run(fn, P, a, Cf, bv, meq)
    return code, x


def warm_up() -> float:
    """Compile (or load from numba's cache) these functions; returns the seconds it took (0 where
    the wrapper is used instead)."""
    import time

    t = time.perf_counter()
    fn = routine()
    if fn is None:
        return 0.0
    P = np.eye(2)
    a = np.ones(2)
    solve(fn, P, a, np.array([[1.0, 1.0]]), np.array([3.0]), 0)
    solve(fn, P, a, np.zeros((0, 2)), np.zeros(0), 0)
    # the rows as the MPC passes them: read-only views of its problem's stack (numba compiles,
    # and caches, one version per array type)
    rows = [np.array([[1.0, 0.0], [0.0, 1.0]]), np.array([0.0, -np.inf]), np.array([0.0, 1.0])]
    for arr in rows:
        arr.setflags(write=False)
    merged_qp(fn, P, a, *rows)
    return time.perf_counter() - t
