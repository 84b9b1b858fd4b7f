"""Compiled parts of the MPC's problem building (see :meth:`baselines.mpc.model.MPCModel.collision_rows`).

numba compiles these functions on first call and keeps them in its on-disk cache
(``cache=True``). Each computes, element by element, the same operations in the same order as
the numpy expressions it replaces (no fused multiply-add, no reordered sums), so the same bits.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from numpy.typing import NDArray

Array = NDArray[np.float64]


@njit(cache=True, inline="always")
def _instant(i: int, N: int, now: float, ahead: Array, tail_ahead: Array, t_N: float, t0: float,
             ccx: Array, ccy: Array, pcx: float, pcy: float, decay: Array) -> tuple:
    """Collision instant ``i`` (``0..N-1`` the horizon's ``1..N``, then the settling tail): the
    CoM map's constants there and the time since the zones' instant ``t0``."""
    if i < N:
        t = now + ahead[i]
        kx = ccx[i + 1]
        ky = ccy[i + 1]
    else:
        f = decay[i - N]
        t = t_N + tail_ahead[i - N]
        kx = f * ccx[N] + (1.0 - f) * pcx
        ky = f * ccy[N] + (1.0 - f) * pcy
    return kx, ky, t - t0


@njit(cache=True, inline="always")
def _row(p: int, dt: float, centres0: Array, velocities: Array, radii0: Array, growth: Array,
         radius: float, margin: float, px: float, py: float, com: Array, kx: float,
         ky: float) -> tuple:
    """Person ``p``'s collision row at an instant ``dt`` after the zones' instant: its unit normal
    from the zone's centre to the predicted CoM ``(px, py)`` (to the CoM now ``com`` where they
    are within 1e-9, else -x) and its lower bound given the CoM map's constants ``kx``/``ky``."""
    cx = centres0[p, 0] + velocities[p, 0] * dt
    cy = centres0[p, 1] + velocities[p, 1] * dt
    sigma = (radius + (radii0[p] + growth[p] * dt)) + margin
    nx = px - cx
    ny = py - cy
    dist = np.sqrt(nx * nx + ny * ny)
    if dist < 1e-9:
        fx = com[0] - cx
        fy = com[1] - cy
        fdist = np.sqrt(fx * fx + fy * fy)
        if fdist > 1e-9:
            nx = fx / max(fdist, 1e-12)
            ny = fy / max(fdist, 1e-12)
        else:
            nx = -1.0
            ny = 0.0
    else:
        nx = nx / dist
        ny = ny / dist
    return nx, ny, ((sigma + (nx * cx + ny * cy)) - nx * kx) - ny * ky


@njit(cache=True)
def collision_rows(now: float, ahead: Array, tail_ahead: Array, t0: float, centres0: Array,
                   velocities: Array, radii0: Array, growth: Array, radius: float, margin: float,
                   pred: Array, com: Array, mx: Array, my: Array, ccx: Array, ccy: Array,
                   pcx: float, pcy: float, decay: Array) -> tuple:
    """The linearised collision rows ``A3[i, p] x >= L2[i, p]`` at the ``K = N + J`` instants
    ``now + ahead`` (N,) then ``t_N + tail_ahead`` (J,), for the zones (centres
    ``centres0 + velocities (t - t0)``, radii ``radii0 + growth (t - t0)``), each row's unit
    normal from the zone's centre to the predicted CoM ``pred[i + 1]`` (or, where that CoM is
    within 1e-9 of the centre, from the centre to the CoM now ``com``, else -x). ``mx``/``my``
    (K, n) are the CoM's map at each instant, ``ccx``/``ccy`` (N+1,) its constants at instants
    0..N; in the tail the constant is ``f c_N + (1 - f) p_N`` (``f = decay[j]``, ``p_N``'s constant
    ``pcx``/``pcy``). Returns ``(normal (K, P, 2), A3 (K, P, n), L2 (K, P))``."""
    N = ahead.size
    J = tail_ahead.size
    K = N + J
    P = centres0.shape[0]
    n = mx.shape[1]
    normal = np.empty((K, P, 2))
    A3 = np.empty((K, P, n))
    L2 = np.empty((K, P))
    t_N = now + ahead[N - 1]
    for i in range(K):
        kx, ky, dt = _instant(i, N, now, ahead, tail_ahead, t_N, t0, ccx, ccy, pcx, pcy, decay)
        for p in range(P):
            nx, ny, low = _row(p, dt, centres0, velocities, radii0, growth, radius, margin,
                               pred[i + 1, 0], pred[i + 1, 1], com, kx, ky)
            normal[i, p, 0] = nx
            normal[i, p, 1] = ny
            L2[i, p] = low
            for q in range(n):
                A3[i, p, q] = nx * mx[i, q] + ny * my[i, q]
    return normal, A3, L2


@njit(cache=True)
def assemble(now: float, ahead: Array, tail_ahead: Array, t0: float, centres0: Array,
             velocities: Array, radii0: Array, growth: Array, radius: float, margin: float,
             pred: Array, com: Array, known: Array, current: NDArray[np.bool_], mx: Array, my: Array,
             decay: Array, coefs: Array, omega: float, omega2: float, stop0: float, halves: Array,
             step_lo: Array, step_up: Array, vx: float, vy: float, template_A: Array,
             starts: NDArray[np.int64], coll_start: NDArray[np.int64]) -> tuple:
    """The MPC's whole stacked problem at one instant for the built-in blocks "walking" (outside
    the standing double support), "stop", "collision@k", "settle" and "objectives"
    (:meth:`baselines.mpc.model.MPCModel.stacked_problem`): the same operations, in the same
    order, as the blocks' numpy code and the controller's stacking, so the same bits.

    ``template_A`` is the stack's rows with those that depend on the gait pattern or the layout
    only already in place (the collision rows are written here; the weights depend on nothing
    else, so the caller's template is the stack's);
    ``starts`` the first rows of "walking", "stop" and "objectives" (-1 where absent),
    ``coll_start`` (N+J,) the row of each collision instant's first person (-1: not in the
    hierarchy). ``coefs`` (6, N+1): the CoM maps' coefficients of ``p_0`` and ``e_0`` (c, v, p)
    and a zero row; ``halves`` the CoP and CoM box half sizes (x, y, x, y); ``known`` the known
    foot's centre, ``current`` (N,) the instants on it, ``vx``/``vy`` the reference velocity.
    Returns ``(A, lower, upper, consts (3, 2, N+1), ok)``: ``consts`` the maps' constants (c, v, p per axis), ``ok`` False
    where a row is not finite or a bound pair is inconsistent (the caller then builds the
    problem by the validating path, which names the row)."""
    N = ahead.size
    J = tail_ahead.size
    P = centres0.shape[0]
    n = template_A.shape[1]
    m = template_A.shape[0]
    A = template_A.copy()
    lower = np.empty(m)
    upper = np.empty(m)
    consts = np.empty((3, 2, N + 1))
    p0s = np.empty(2)  # the CoP now, per axis
    feet = np.empty((2, N))  # the support centres' constants at instants 1..N (MPCModel._feet_both)
    # the CoM maps' constants (MPCModel._com_maps_both)
    for a in range(2):
        p0 = com[0, a] - com[2, a] / omega2
        p0s[a] = p0
        eta0 = com[0, a] - com[1, a] / omega
        e0 = eta0 - p0
        for k in range(N + 1):
            consts[0, a, k] = coefs[0, k] * p0 + coefs[3, k] * e0
            consts[1, a, k] = coefs[1, k] * p0 + coefs[4, k] * e0
            consts[2, a, k] = coefs[2, k] * p0 + coefs[5, k]
        for k in range(N):
            feet[a, k] = known[a] if current[k] else 0.0
    c = consts[0]
    v = consts[1]
    pc = consts[2]
    # "walking" (MPCModel.block_walking, both axes at once): (2) and (3) per axis, then (4)
    r = starts[0]
    if r >= 0:
        for a in range(2):
            for k in range(N):
                dp = feet[a, k] - pc[a, k + 1]
                lower[r + k] = dp - halves[a]
                upper[r + k] = dp + halves[a]
            r += N
            for k in range(N):
                dc = feet[a, k] - c[a, k + 1]
                lower[r + k] = dc - halves[2 + a]
                upper[r + k] = dc + halves[2 + a]
            r += N
        for j in range(step_lo.size):
            off = known[j] if j < 2 else 0.0
            lower[r + j] = step_lo[j] + off
            upper[r + j] = step_up[j] + off
    # "stop" (MPCModel.block_stop)
    r = starts[1]
    if r >= 0:
        for a in range(2):
            p0 = p0s[a]
            xi0 = com[0, a] + com[1, a] / omega
            b = (xi0 - p0) - stop0 * p0
            lower[r + a] = b
            upper[r + a] = b
    # "objectives" (MPCModel.block_objectives): O_s per axis, then O_r per axis
    r = starts[2]
    if r >= 0:
        for a in range(2):
            for k in range(N):
                b = (vx if a == 0 else vy) - v[a, k + 1]
                lower[r + a * N + k] = b
                upper[r + a * N + k] = b
        r += 2 * N
        for a in range(2):
            for k in range(N):
                b = feet[a, k] - pc[a, k + 1]
                lower[r + a * N + k] = b
                upper[r + a * N + k] = b
    # "collision@k" and "settle" (MPCModel.collision_rows)
    if P > 0:
        t_N = now + ahead[N - 1]
        ccx = c[0]
        ccy = c[1]
        pcx = pc[0, N]
        pcy = pc[1, N]
        for i in range(N + J):
            r = coll_start[i]
            if r < 0:
                continue
            kx, ky, dt = _instant(i, N, now, ahead, tail_ahead, t_N, t0, ccx, ccy, pcx, pcy, decay)
            for p in range(P):
                nx, ny, low = _row(p, dt, centres0, velocities, radii0, growth, radius, margin,
                                   pred[i + 1, 0], pred[i + 1, 1], com[0], kx, ky)
                lower[r + p] = low
                upper[r + p] = np.inf
                for q in range(n):
                    A[r + p, q] = nx * mx[i, q] + ny * my[i, q]
    # what the controller's stack is trusted on: finite rows, lower <= upper, no lower bound
    # +inf, no upper bound -inf (False at any NaN)
    ok = True
    for i in range(m):
        lo = lower[i]
        up = upper[i]
        if not (lo <= up and lo < np.inf and up > -np.inf):
            ok = False
        for q in range(n):
            if not np.isfinite(A[i, q]):
                ok = False
    return A, lower, upper, consts, ok


@njit(cache=True)
def shift(x: Array, N: int, m_old: int, m_new: int, old_first: int, new_future: NDArray[np.int64],
          new_foot: NDArray[np.int64], old_last: int, d: int) -> Array:
    """:meth:`baselines.mpc.model.MPCModel.shift` once its instants are known to follow (``d``
    intervals on, ``0 <= d < N``): the same copies and the same one product and sum for a
    footstep beyond the old horizon, so the same bits. ``m_old``/``m_new`` the footstep counts,
    ``old_first`` the old first future footstep's index, ``new_future`` the new ones, ``new_foot``
    (N+1,) the new instants' footsteps, ``old_last`` the old horizon's last footstep."""
    out = np.empty(2 * N + 2 * m_new)
    for a in range(2):
        ob = 2 * N + a * m_old
        nb = 2 * N + a * m_new
        if m_old == 0:  # no footstep planned before: where the old CoP plan ends
            val = x[a * N + N - 1]
            for j in range(m_new):
                out[nb + j] = val
            continue
        last = x[ob + m_old - 1]
        stride = x[ob + m_old - 1] - x[ob + m_old - 2] if m_old >= 2 else 0.0
        for j in range(m_new):
            k = new_future[j] - old_first
            if k < m_old:
                out[nb + j] = x[ob + max(k, 0)]
            else:
                out[nb + j] = last + stride * (k - m_old + 1)
    for a in range(2):
        base = a * N
        for t in range(N - d):
            out[base + t] = x[base + d + t]
        for t in range(d):
            j = new_foot[N - d + 1 + t]
            fresh = m_new > 0 and j != old_last and j >= new_future[0]
            if fresh:
                out[base + N - d + t] = out[2 * N + a * m_new + (j - new_future[0])]
            else:
                out[base + N - d + t] = x[base + N - 1]
    return out


def warm_up() -> float:
    """Compile (or load from numba's cache) this module's functions; returns the seconds it took
    (a parent process calls it before starting workers, :func:`baselines.warm_up`)."""
    import time

    def frozen(a: Array) -> Array:
        a.setflags(write=False)
        return a

    t = time.perf_counter()
    # the argument types of MPCModel.collision_rows' call (the zones', the state's and the
    # cached maps' arrays are read-only): the signature it compiles is the one the MPC uses
    collision_rows(0.0, np.ones(1), np.ones(1), 0.0, frozen(np.zeros((1, 2))),
                   frozen(np.zeros((1, 2))), frozen(np.ones(1)), frozen(np.zeros(1)), 0.3, 0.01,
                   np.ones((3, 2)), frozen(np.zeros(2)), frozen(np.zeros((2, 3))),
                   frozen(np.zeros((2, 3))), np.zeros(2), np.zeros(2), 0.0, 0.0, np.ones(1))
    # and MPCModel.stacked_problem's call of assemble (the plan's and the model's constant arrays
    # are read-only, the predicted CoM and the instants' offsets writable)
    assemble(0.0, np.ones(1), np.ones(1), 0.0, frozen(np.zeros((1, 2))), frozen(np.zeros((1, 2))),
             frozen(np.ones(1)), frozen(np.zeros(1)), 0.3, 0.01, np.ones((3, 2)), frozen(np.zeros((3, 2))),
             frozen(np.zeros(2)), frozen(np.ones(1, np.bool_)), frozen(np.zeros((2, 2))),
             frozen(np.zeros((2, 2))), np.ones(1), frozen(np.ones((6, 2))), 3.0, 9.0, 0.5,
             frozen(np.ones(4)), frozen(np.zeros(2)), frozen(np.ones(2)), 0.5, 0.0,
             frozen(np.zeros((9, 2))), frozen(np.array([0, 6, 7], np.int64)),
             frozen(np.array([8, -1], np.int64)))
    # and MPCModel.shift's (the answer, the supports' arrays: read-only)
    shift(frozen(np.zeros(6)), 2, 1, 1, 1, frozen(np.array([2], np.int64)),
          frozen(np.array([1, 1, 2], np.int64)), 1, 1)
    return time.perf_counter() - t
