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
        if i < N:
            t = now + ahead[i]
            kx = ccx[i + 1]
            ky = ccy[i + 1]
        else:
            f = decay[i - N]
            t = t_N + tail_ahead[i - N]
            kx = f * ccx[N] + (1.0 - f) * pcx
            ky = f * ccy[N] + (1.0 - f) * pcy
        dt = t - t0
        px = pred[i + 1, 0]
        py = pred[i + 1, 1]
        for p in range(P):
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
            normal[i, p, 0] = nx
            normal[i, p, 1] = ny
            L2[i, p] = ((sigma + (nx * cx + ny * cy)) - nx * kx) - ny * ky
            for q in range(n):
                A3[i, p, q] = nx * mx[i, q] + ny * my[i, q]
    return normal, A3, L2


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
    return time.perf_counter() - t
