"""The sampling and Lipschitz screen of :func:`ttd_gym.geometry._min_distance`, compiled by numba.

The vectorised first half of the exact clearance, operation for operation as in NumPy: the CoM
states at the samples (:func:`ttd_gym.robot.lipm.propagate`'s closed form), the people's
positions on their pieces, the sampled centre distances (``sqrt(dx^2 + dy^2)``, as
``np.linalg.norm``), the brackets' own end values at interval and piece boundaries
(``_propagate_many`` and ``hypot``), and the screen ``(d_a + d_b - (S + V) dt) / 2`` per bracket
and person. It returns the best distance so far and the pairs to refine, most promising first
(a stable sort, as ``np.argsort(kind="stable")``); the refinement of those pairs stays in
:mod:`ttd_gym.geometry` (plain Python floats, whose ``math.hypot`` is CPython's own and rounds
differently from the C library's in ~0.5 % of cases). Bit-identical to the NumPy code it
replaces (``tests/test_clearance.py``; ``bench/trace_equal.py`` on env steps).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ttd_gym._entry_kernel import frozen  # read-only views: one kernel signature


@njit(cache=True)
def _com(states, u, times, omega, omega2, t, out):
    """``LIPMTrajectory.state(t)`` (``lipm.propagate``) into ``out`` (n, 6): c, c_dot, c_ddot."""
    last = states.shape[0] - 1
    for i in range(t.shape[0]):
        k = min(max(np.searchsorted(times, t[i], side="right") - 1, 0), last)
        tau = max(t[i] - times[k], 0.0)
        wt = omega * tau
        ch = math.cosh(wt)
        sh = math.sinh(wt)
        for d in range(2):
            c = states[k, 0, d]
            v = states[k, 1, d]
            a = states[k, 2, d]
            ud = u[k, d]
            out[i, d] = c + v * sh / omega + a * (ch - 1.0) / omega2 + ud * (tau - sh / omega)
            out[i, 2 + d] = v * ch + a * sh / omega + ud * (1.0 - ch)
            out[i, 4 + d] = v * omega * sh + a * ch - ud * omega * sh


@njit(cache=True)
def _distances(com, p_times, t_ref, origins, velocities, t):
    """Centre distances (n, Z) at the samples (``np.linalg.norm(z - c, axis=2)``)."""
    n = t.shape[0]
    z = origins.shape[1]
    last = t_ref.shape[0] - 1
    out = np.empty((n, z))
    for i in range(n):
        m = min(max(np.searchsorted(p_times, t[i], side="right") - 1, 0), last)
        s = t[i] - t_ref[m]
        for j in range(z):
            dx = origins[m, j, 0] + velocities[m, j, 0] * s - com[i, 0]
            dy = origins[m, j, 1] + velocities[m, j, 1] * s - com[i, 1]
            out[i, j] = math.sqrt(dx * dx + dy * dy)
    return out


@njit(cache=True)
def screen(states, u, times, omega, omega2, p_times, t_ref, origins, velocities, t_in, tol):
    """``(best, stop, ta, tb, k, p, pairs_i, pairs_j, pairs_screen)``.

    ``stop``: ``best`` is final (no refinement: a window of zero length, or no pair screened in;
    with ``tol < 0``, the ``tol=None`` sampled minimum). Otherwise the pairs ``(bracket, person)``
    whose screen is below ``best - tol``, sorted by screen (stable), for the refinement."""
    t = t_in.copy()  # writable, as np.unique's result below (one array type for numba)
    n0 = t.shape[0]
    com = np.empty((n0, 6))
    _com(states, u, times, omega, omega2, t, com)
    distance = _distances(com, p_times, t_ref, origins, velocities, t)
    sampled = np.min(distance)
    empty_f = np.empty(0)
    empty_i = np.empty(0, np.int64)
    if tol < 0.0 or not t[n0 - 1] > t[0]:
        return sampled, True, empty_f, empty_f, empty_i, empty_i, empty_i, empty_i, empty_f
    # cut at the LIPM boundaries too
    count = 0
    missing = False
    for q in range(1, times.shape[0] - 1):
        b = times[q]
        if b > t[0] and b < t[n0 - 1]:
            count += 1
            found = False
            for i in range(n0):
                if t[i] == b:
                    found = True
                    break
            if not found:
                missing = True
    if count > 0 and missing:
        both = np.empty(n0 + count)
        for i in range(n0):  # (not ``both[:n0] = t``: numba's shape check for it costs seconds of compile)
            both[i] = t[i]
        c = n0
        for q in range(1, times.shape[0] - 1):
            b = times[q]
            if b > t[0] and b < t[n0 - 1]:
                both[c] = b
                c += 1
        t = np.unique(both)
        com = np.empty((t.shape[0], 6))
        _com(states, u, times, omega, omega2, t, com)
        distance = _distances(com, p_times, t_ref, origins, velocities, t)
    n = t.shape[0]
    nb = n - 1
    z = origins.shape[1]
    ta = t[:-1].copy()
    tb = t[1:].copy()
    k = np.empty(nb, np.int64)
    p = np.empty(nb, np.int64)
    for i in range(nb):
        mid = 0.5 * (ta[i] + tb[i])
        k[i] = np.searchsorted(times, mid, side="right") - 1
        p[i] = np.searchsorted(p_times, mid, side="right") - 1
    distance_b = distance[1:].copy()
    ends = np.zeros(nb, np.bool_)
    for i in range(nb - 1):
        if k[i + 1] != k[i] or p[i + 1] != p[i]:
            ends[i] = True
    last_k = min(np.searchsorted(times, tb[nb - 1], side="right") - 1, states.shape[0] - 1)
    last_p = min(np.searchsorted(p_times, tb[nb - 1], side="right") - 1, t_ref.shape[0] - 1)
    if last_k != k[nb - 1] or last_p != p[nb - 1]:  # the window ends where the next interval or piece starts
        ends[nb - 1] = True
    for i in range(nb):
        if not ends[i]:
            continue
        ke = k[i]
        pe = p[i]
        te = tb[i]
        tau = te - times[ke]
        wt = omega * tau
        ch = math.cosh(wt)
        sh = math.sinh(wt)
        own0 = states[ke, 0, 0] + states[ke, 1, 0] * sh / omega + states[ke, 2, 0] * (ch - 1.0) / omega2 + u[ke, 0] * (tau - sh / omega)
        own1 = states[ke, 0, 1] + states[ke, 1, 1] * sh / omega + states[ke, 2, 1] * (ch - 1.0) / omega2 + u[ke, 1] * (tau - sh / omega)
        s = te - t_ref[pe]
        for j in range(z):
            zx = origins[pe, j, 0] + velocities[pe, j, 0] * s
            zy = origins[pe, j, 1] + velocities[pe, j, 1] * s
            d = math.hypot(zx - own0, zy - own1)
            distance_b[i, j] = min(distance_b[i, j], d)  # both attained (limits)
    best = min(sampled, np.min(distance_b))
    target = max(best - tol, 0.0)
    # the Lipschitz screen: ||d|| changes at most (CoM speed bound + person's speed) per second
    pieces = t_ref.shape[0]
    people_speed = np.empty(pieces)
    for m in range(pieces):
        fastest = -np.inf
        for j in range(z):
            fastest = max(fastest, math.hypot(velocities[m, j, 0], velocities[m, j, 1]))
        people_speed[m] = fastest
    values = np.empty((nb, z))
    count = 0
    for i in range(nb):
        dt = tb[i] - ta[i]
        lag = math.hypot(com[i, 2] - u[k[i], 0], com[i, 3] - u[k[i], 1])
        speed = math.hypot(com[i, 2], com[i, 3]) + lag * (math.cosh(omega * dt) - 1.0) + math.hypot(
            com[i, 4], com[i, 5]) * math.sinh(omega * dt) / omega
        reach = (speed + people_speed[p[i]]) * dt
        for j in range(z):
            values[i, j] = 0.5 * (distance[i, j] + distance_b[i, j] - reach)
            if values[i, j] < target:
                count += 1
    if count == 0:
        return best, True, empty_f, empty_f, empty_i, empty_i, empty_i, empty_i, empty_f
    pi = np.empty(count, np.int64)
    pj = np.empty(count, np.int64)
    ps = np.empty(count)
    c = 0
    for i in range(nb):
        for j in range(z):
            if values[i, j] < target:
                pi[c] = i
                pj[c] = j
                ps[c] = values[i, j]
                c += 1
    order = np.argsort(ps, kind="mergesort")  # stable: the most promising first, ties in row order
    return best, False, ta, tb, k, p, pi[order], pj[order], ps[order]


def warm_up() -> float:
    """Compile (or load from numba's cache) the screen; returns the seconds it took."""
    import time

    start = time.perf_counter()
    f = frozen
    screen(f(np.zeros((1, 3, 2))), f(np.zeros((1, 2))), f(np.array([0.0, 0.1])), 3.0, 9.0, f(np.array([0.0, 0.1])),
           f(np.zeros(1)), f(np.ones((1, 1, 2))), f(np.zeros((1, 1, 2))), f(np.array([0.0, 0.05, 0.1])), 1e-9)
    return time.perf_counter() - start
