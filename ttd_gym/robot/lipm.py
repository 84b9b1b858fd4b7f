"""Linear inverted pendulum dynamics, ``c_ddot = omega^2 (c - p)``, per horizontal axis.

State per axis: ``(c, c_dot, c_ddot)``; the CoP is ``p = c - c_ddot / omega^2``; the control is the
CoP velocity ``p_dot``, constant over each interval (so the CoP is continuous, piecewise linear).
States of both axes are stored together as arrays of shape ``(3, 2)``: rows ``c, c_dot, c_ddot``,
columns ``x, y``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "discretisation",
    "propagate",
    "cop",
    "capture_point",
    "LIPMTrajectory",
]


def discretisation(omega: float, period: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation ``x_{k+1} = A x_k + B u_k`` over one interval of length ``period``.

    ``A = [[1, sh/w, (ch-1)/w^2], [0, ch, sh/w], [0, w sh, ch]]``, ``B = [T - sh/w, 1 - ch, -w sh]``
    with ``ch = cosh(w T)``, ``sh = sinh(w T)``. Returns ``A`` (3, 3) and ``B`` (3,).
    """
    ch = np.cosh(omega * period)
    sh = np.sinh(omega * period)
    a = np.array(
        [
            [1.0, sh / omega, (ch - 1.0) / omega**2],
            [0.0, ch, sh / omega],
            [0.0, omega * sh, ch],
        ]
    )
    b = np.array([period - sh / omega, 1.0 - ch, -omega * sh])
    return a, b


def propagate(state: np.ndarray, cop_velocity: np.ndarray, tau: np.ndarray, omega: float) -> np.ndarray:
    """States after ``tau`` seconds (any shape of times >= 0) of constant CoP velocity.

    ``state`` is (3, 2), ``cop_velocity`` (2,); returns an array of shape ``tau.shape + (3, 2)``.
    Exact (closed form), vectorised over ``tau``.
    """
    tau = np.asarray(tau, dtype=np.float64)
    t = tau[..., None]  # broadcast over axes
    ch = np.cosh(omega * t)
    sh = np.sinh(omega * t)
    c, v, a = state[0], state[1], state[2]
    u = cop_velocity
    pos = c + v * sh / omega + a * (ch - 1.0) / omega**2 + u * (t - sh / omega)
    vel = v * ch + a * sh / omega + u * (1.0 - ch)
    acc = v * omega * sh + a * ch - u * omega * sh
    return np.stack([pos, vel, acc], axis=-2)


def cop(state: np.ndarray, omega: float) -> np.ndarray:
    """Centre of pressure ``p = c - c_ddot / omega^2`` of a (…, 3, 2) state array."""
    return state[..., 0, :] - state[..., 2, :] / omega**2


def capture_point(state: np.ndarray, omega: float) -> np.ndarray:
    """Capture point ``xi = c + c_dot / omega`` of a (…, 3, 2) state array."""
    return state[..., 0, :] + state[..., 1, :] / omega


@dataclass(frozen=True)
class LIPMTrajectory:
    """A continuous CoM/CoP trajectory made of LIPM intervals of constant CoP velocity.

    Interval ``k`` starts at ``times[k]`` in state ``states[k]`` (3, 2) and lasts until
    ``times[k + 1]`` with CoP velocity ``cop_velocities[k]`` (2,). Each interval carries its own
    start state, so evaluating it never chains the unstable dynamics across intervals. Used both for
    the MPC's plans and for the robot's real (applied) motion.
    """

    times: np.ndarray  # [s] (K + 1,) interval boundaries, increasing
    states: np.ndarray  # (K, 3, 2) state at the start of each interval
    cop_velocities: np.ndarray  # [m/s] (K, 2)
    omega: float  # [1/s]

    @property
    def start(self) -> float:
        """Start time [s]."""
        return float(self.times[0])

    @property
    def end(self) -> float:
        """End time [s]."""
        return float(self.times[-1])

    def _locate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=np.float64)
        if np.any(t < self.times[0] - 1e-12) or np.any(t > self.times[-1] + 1e-12):
            raise ValueError(
                f"times must lie in [{self.times[0]}, {self.times[-1]}], got "
                f"[{np.min(t)}, {np.max(t)}]"
            )
        k = np.searchsorted(self.times, t, side="right") - 1
        k = np.clip(k, 0, len(self.states) - 1)
        return k, np.maximum(t - self.times[k], 0.0)

    def state(self, t: np.ndarray) -> np.ndarray:
        """States (…, 3, 2) at the absolute times ``t`` (…)."""
        t = np.asarray(t, dtype=np.float64)
        k, tau = self._locate(t)
        flat_k, flat_tau = k.reshape(-1), tau.reshape(-1)
        if len(self.states) == 1:  # one interval (an applied step): no grouping by interval
            one = propagate(self.states[0], self.cop_velocities[0], flat_tau, self.omega)
            return np.asarray(one, dtype=np.float64).reshape(t.shape + (3, 2))
        out = np.empty((flat_k.size, 3, 2))
        for kk in np.unique(flat_k):
            sel = flat_k == kk
            out[sel] = propagate(self.states[kk], self.cop_velocities[kk], flat_tau[sel], self.omega)
        return out.reshape(t.shape + (3, 2))

    def position(self, t: np.ndarray) -> np.ndarray:
        """CoM positions (…, 2) at the absolute times ``t``."""
        return self.state(t)[..., 0, :]

    def velocity(self, t: np.ndarray) -> np.ndarray:
        """CoM velocities (…, 2) at the absolute times ``t``."""
        return self.state(t)[..., 1, :]

    def cop(self, t: np.ndarray) -> np.ndarray:
        """CoP positions (…, 2) at the absolute times ``t``."""
        return cop(self.state(t), self.omega)

    def speed_bound(self, t0: float, t1: float) -> float:
        """An upper bound on the CoM speed over ``[t0, t1]`` (for certified contact search).

        Over an interval the acceleration magnitude per axis is bounded by
        ``w |c_dot - p_dot| sinh(w tau) + |c_ddot| cosh(w tau)``, increasing in ``tau``; the speed
        is bounded by the speed at ``t0`` plus that bound times the duration. Valid when
        ``[t0, t1]`` lies inside one interval or spans several (the worst interval is used).
        """
        if t1 < t0:
            raise ValueError(f"t1 must be >= t0, got [{t0}, {t1}]")
        k0, _ = self._locate(np.array(t0))
        k1, _ = self._locate(np.array(t1))
        bound = 0.0
        for k in range(int(k0), int(k1) + 1):
            a = max(t0, float(self.times[k]))
            b = min(t1, float(self.times[k + 1]))
            if b < a:
                continue
            s = propagate(self.states[k], self.cop_velocities[k], np.array(a - self.times[k]), self.omega)
            dt = b - a
            w = self.omega
            acc = w * np.abs(s[1] - self.cop_velocities[k]) * np.sinh(w * dt) + np.abs(s[2]) * np.cosh(w * dt)
            bound = max(bound, float(np.linalg.norm(s[1]) + np.linalg.norm(acc) * dt))
        return bound
