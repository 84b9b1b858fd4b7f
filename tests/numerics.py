"""Whether NumPy's elementary functions round here as the C library's do (the compiled kernels')."""

from __future__ import annotations

import math

import numpy as np


def numpy_rounds_like_libm() -> bool:
    """Whether NumPy's float64 ``cosh``/``sinh``/``hypot`` here are the C library's (as numba's are).

    On CPUs with AVX-512, NumPy dispatches ``cosh``/``sinh`` to SVML, which rounds differently in
    the last bit; there the compiled kernels cannot equal the NumPy references bit for bit (they
    still pass every certification test of tests/test_geometry.py and tests/test_clearance.py)."""
    xs = np.random.default_rng(0).uniform(-8.0, 8.0, 4096)
    ys = np.random.default_rng(1).uniform(-8.0, 8.0, 4096)
    return (np.array_equal(np.cosh(xs), [math.cosh(x) for x in xs.tolist()])
            and np.array_equal(np.sinh(xs), [math.sinh(x) for x in xs.tolist()])
            and bool(np.all(np.hypot(xs, ys) == _numba_hypot(xs, ys))))


def _numba_hypot(xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    from numba import njit

    @njit
    def each(a, b):  # type: ignore[no-untyped-def]
        out = np.empty(a.size)
        for i in range(a.size):
            out[i] = math.hypot(a[i], b[i])
        return out

    return each(xs, ys)
