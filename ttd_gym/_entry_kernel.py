"""The certified first-entry search of :mod:`ttd_gym.geometry`, compiled by numba.

The same arithmetic, operation for operation, as the NumPy version it replaces (``_Balls.search``
and ``_Balls._scan`` before 2026-12-17): the closed forms of the LIPM state, the gaps
``hypot(c - z_j) - robot_radius - radius_j``, the speed bound, the Lipschitz lower bound per piece
and ball, the 8-way split of uncertain pieces (only their uncertain balls kept), scanned in time
order, depth first. Elementwise NumPy and scalar code round alike (IEEE operations in the same
order, the same libm ``cosh``/``sinh``/``hypot``; numba does not contract into FMAs without
``fastmath``), so the answers are bit-identical (``tests/test_geometry.py`` compares the two on
random inputs; ``bench/trace_equal.py`` on env steps).

Compiled on first use (``cache=True``: later processes load it from numba's cache).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _state(states, u, k, tau, omega, omega2, out, row):
    """``out[row] = (cx, cy, vx, vy, ax, ay)`` after ``tau`` on interval ``k`` (``_propagate_many``)."""
    wt = omega * tau
    ch = math.cosh(wt)
    sh = math.sinh(wt)
    for d in range(2):
        c = states[k, 0, d]
        v = states[k, 1, d]
        a = states[k, 2, d]
        ud = u[k, d]
        out[row, d] = c + v * sh / omega + a * (ch - 1.0) / omega2 + ud * (tau - sh / omega)
        out[row, 2 + d] = v * ch + a * sh / omega + ud * (1.0 - ch)
        out[row, 4 + d] = (v - ud) * omega * sh + a * ch


@njit(cache=True)
def _norms(st, u, k, row, out, col):
    """``_speed_norms``: ``(|c_dot|, |c_dot - p_dot|, |c_ddot|)`` of ``st[row]`` into ``out[:, col]``."""
    vx = st[row, 2]
    vy = st[row, 3]
    out[0, col] = math.hypot(vx, vy)
    out[1, col] = math.hypot(vx - u[k, 0], vy - u[k, 1])
    out[2, col] = math.hypot(st[row, 4], st[row, 5])


@njit(cache=True)
def _gap(px, py, t, j, centres, velocities, radii, growth, t_ref, robot_radius):
    """``f_j(t)`` for the CoM at ``(px, py)`` (``_Balls.gaps``)."""
    dt = t - t_ref
    cx = centres[j, 0] + velocities[j, 0] * dt
    cy = centres[j, 1] + velocities[j, 1] * dt
    r = radii[j] + growth[j] * dt
    return math.hypot(px - cx, py - cy) - robot_radius - r


@njit(cache=True)
def _scan(ta, tb, na, nb, fa, fb, ks, people, states, u, times, omega, omega2, centres, velocities, radii,
          growth, rate, t_ref, robot_radius, tol, split, steps):
    """``_Balls._scan``: ``(found, t, j)`` of the first entry over pieces ``[ta[i], tb[i]]``."""
    n = ta.shape[0]
    nball = people.shape[0]
    for i in range(n):
        dt = tb[i] - ta[i]
        wdt = omega * dt
        chm1 = math.cosh(wdt) - 1.0
        shw = math.sinh(wdt) / omega
        speed = min(na[0, i] + na[1, i] * chm1 + na[2, i] * shw, nb[0, i] + nb[1, i] * chm1 + nb[2, i] * shw)
        count = 0
        for q in range(nball):
            lip = speed + rate[people[q]]
            if 0.5 * (fa[i, q] + fb[i, q] - lip * dt) < 0.0:
                count += 1
        if count == 0:
            continue
        sub = np.empty(count, np.int64)
        fa_s = np.empty(count)
        fb_s = np.empty(count)
        c = 0
        for q in range(nball):
            lip = speed + rate[people[q]]
            if 0.5 * (fa[i, q] + fb[i, q] - lip * dt) < 0.0:
                sub[c] = people[q]
                fa_s[c] = fa[i, q]
                fb_s[c] = fb[i, q]
                c += 1
        if dt <= tol:
            best = 0
            for q in range(count):
                if fb_s[q] < fb_s[best]:
                    best = q
            if fb_s[best] < 0.0:
                return True, tb[i], sub[best]
            continue  # an unresolved graze shallower than L tol / 2
        k = ks[i]
        a = ta[i]
        b = tb[i]
        step = (b - a) / split
        points = np.empty(split + 1)
        if step == 0.0:  # np.linspace's handling of a subnormal step
            for p in range(split + 1):
                points[p] = steps[p] / split * (b - a) + a
        else:
            for p in range(split + 1):
                points[p] = steps[p] * step + a
        points[split] = b
        inner = np.empty((split + 1, 6))
        norms = np.empty((3, split + 1))
        for r in range(3):
            norms[r, 0] = na[r, i]
            norms[r, split] = nb[r, i]
        f = np.empty((split + 1, count))
        for q in range(count):
            f[0, q] = fa_s[q]
            f[split, q] = fb_s[q]
        for p in range(1, split):
            _state(states, u, k, points[p] - times[k], omega, omega2, inner, p)
            _norms(inner, u, k, p, norms, p)
            for q in range(count):
                f[p, q] = _gap(inner[p, 0], inner[p, 1], points[p], sub[q], centres, velocities, radii, growth,
                               t_ref, robot_radius)
        sub_ks = np.full(split, k, np.int64)
        found, t_hit, j_hit = _scan(points[:-1].copy(), points[1:].copy(), np.ascontiguousarray(norms[:, :-1]),
                                    np.ascontiguousarray(norms[:, 1:]), f[:-1].copy(), f[1:].copy(), sub_ks, sub,
                                    states, u, times, omega, omega2, centres, velocities, radii, growth, rate,
                                    t_ref, robot_radius, tol, split, steps)
        if found:
            return True, t_hit, j_hit
    return False, 0.0, -1


@njit(cache=True)
def search(states, u, times, omega, omega2, centres, velocities, radii, growth, t_ref, robot_radius, tol,
           t_start, t_end, split):
    """``_Balls.search``: ``(found, t, j)``, the first ``(t, j)`` in ``[t_start, t_end]`` with
    ``f_j(t) < 0``."""
    nball = centres.shape[0]
    if nball == 0:
        return False, 0.0, -1
    last = states.shape[0] - 1
    k0 = min(max(np.searchsorted(times, t_start, side="right") - 1, 0), last)
    k1 = min(max(np.searchsorted(times, t_end, side="left") - 1, k0), last)
    total = k1 - k0 + 1
    keep = np.empty(total, np.bool_)
    m = 0
    for i in range(total):
        k = k0 + i
        keep[i] = min(times[k + 1], t_end) > max(times[k], t_start)
        if keep[i]:
            m += 1
    if m == 0:  # a zero-length window
        m = 1
        ks = np.array([k0], np.int64)
        ta = np.array([t_start])
        tb = np.array([t_start])
    else:
        ks = np.empty(m, np.int64)
        ta = np.empty(m)
        tb = np.empty(m)
        c = 0
        for i in range(total):
            if keep[i]:
                k = k0 + i
                ks[c] = k
                ta[c] = max(times[k], t_start)
                tb[c] = min(times[k + 1], t_end)
                c += 1
    ends = np.empty((2 * m, 6))
    norms = np.empty((3, 2 * m))
    for i in range(m):
        k = ks[i]
        _state(states, u, k, ta[i] - times[k], omega, omega2, ends, i)
        _state(states, u, k, tb[i] - times[k], omega, omega2, ends, m + i)
    fa = np.empty((m, nball))
    fb = np.empty((m, nball))
    for i in range(m):
        for j in range(nball):
            fa[i, j] = _gap(ends[i, 0], ends[i, 1], ta[i], j, centres, velocities, radii, growth, t_ref, robot_radius)
            fb[i, j] = _gap(ends[m + i, 0], ends[m + i, 1], tb[i], j, centres, velocities, radii, growth, t_ref,
                            robot_radius)
    best = 0
    for j in range(nball):
        if fa[0, j] < fa[0, best]:
            best = j
    if fa[0, best] < 0.0:
        return True, ta[0], best
    for i in range(m):
        _norms(ends, u, ks[i], i, norms, i)
        _norms(ends, u, ks[i], m + i, norms, m + i)
    rate = np.empty(nball)
    for j in range(nball):
        rate[j] = math.hypot(velocities[j, 0], velocities[j, 1]) + growth[j]
    people = np.arange(nball)
    steps = np.arange(split + 1).astype(np.float64)
    return _scan(ta, tb, np.ascontiguousarray(norms[:, :m]), np.ascontiguousarray(norms[:, m:]), fa, fb, ks,
                 people, states, u, times, omega, omega2, centres, velocities, radii, growth, rate, t_ref,
                 robot_radius, tol, split, steps)


_FLOAT64 = np.dtype(np.float64)


def frozen(x: np.ndarray) -> np.ndarray:
    """``x`` as a C-contiguous float64 array (at least 1-d) that is read-only: ``x`` itself when
    it already is one, else a read-only view of it (of a copy if it is not C-contiguous float64).

    Every array argument of :func:`search` goes through this, so the kernel has one signature
    (numba compiles one specialisation per combination of writeable flags)."""
    if type(x) is np.ndarray and x.dtype is _FLOAT64 and x.ndim:
        flags = x.flags
        if flags.c_contiguous:
            if not flags.writeable:
                return x
            v = x.view()
            v.setflags(write=False)
            return v
    v = np.ascontiguousarray(x, dtype=np.float64).view()
    v.flags.writeable = False
    return v


def warm_up() -> float:
    """Compile (or load from numba's cache) the search; returns the seconds it took."""
    import time

    t = time.perf_counter()
    f = frozen
    search(f(np.zeros((1, 3, 2))), f(np.zeros((1, 2))), f(np.array([0.0, 0.1])), 3.0, 9.0, f(np.array([[1.0, 0.0]])),
           f(np.zeros((1, 2))), f(np.array([0.3])), f(np.zeros(1)), 0.0, 0.3, 1e-6, 0.0, 0.1, 8)
    return time.perf_counter() - t
