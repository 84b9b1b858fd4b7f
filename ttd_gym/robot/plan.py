"""A motion plan over the horizon: CoP at the sampling instants, footsteps, and the CoM it gives."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ttd_gym.robot.gait import Support
from ttd_gym.robot.lipm import LIPMTrajectory

__all__ = ["Plan"]


@dataclass(frozen=True, eq=False)
class Plan:
    """A plan made at gait instant ``support.g0`` and time ``t0``, over ``N`` intervals of ``period``.

    ``cop[k]`` is the CoP at instant ``k`` (linear in between), ``com[k]`` the CoM state (3, 2) at
    instant ``k``, ``footsteps[m]`` the position of the future footstep ``support.future[m]``.
    Beyond its last instant a plan stands still: the CoP stays where it is and no foot lands
    (``interval(k)`` for ``k >= N``), which is how a robot that follows an old plan to its end
    stops and stays balanced (its capture point is on the CoP when (S) holds).
    """

    t0: float  # [s]
    period: float  # [s]
    support: Support
    com: np.ndarray  # (N + 1, 3, 2)
    cop: np.ndarray  # [m] (N + 1, 2)
    footsteps: np.ndarray  # [m] (M, 2)
    omega: float  # [1/s]

    # (computed once per plan: a plan is read at every step it is followed; cached_property
    # writes the instance's __dict__, which the frozen dataclass allows)
    @cached_property
    def horizon(self) -> int:
        """Number of intervals N."""
        return int(self.cop.shape[0] - 1)

    @cached_property
    def cop_velocities(self) -> np.ndarray:
        """CoP velocity (N, 2) of each interval [m/s] (read-only)."""
        cop = self.cop
        out = (cop[1:] - cop[:-1]) / self.period  # (np.diff's subtraction, without its wrapper)
        out.setflags(write=False)
        return out

    @property
    def times(self) -> np.ndarray:
        """Absolute times (N + 1,) of the sampling instants [s]."""
        return self.t0 + self.period * np.arange(self.horizon + 1)

    def footstep(self, j: int) -> np.ndarray:
        """Position (2,) of the future footstep with absolute index ``j``."""
        future = self.support.future
        where = np.nonzero(future == j)[0]
        if where.size == 0:
            raise KeyError(f"footstep {j} is not placed by this plan (it places {future.tolist()})")
        return self.footsteps[int(where[0])]

    def interval(self, k: int) -> tuple[np.ndarray, np.ndarray | None, bool]:
        """What to apply for the plan's interval ``k``: (CoP velocity, landing or None, advance).

        For ``k >= N`` the plan stands still: zero CoP velocity, no landing, gait held.
        """
        if k < 0:
            raise ValueError(f"interval index must be >= 0, got {k}")
        if k >= self.horizon:
            return np.zeros(2), None, False
        landing = None
        if self.support.transfers[k]:
            landing = self.footstep(int(self.support.foot[k + 1])).copy()
        return self.cop_velocities[k].copy(), landing, True

    def trajectory(self) -> LIPMTrajectory:
        """The plan's continuous CoM/CoP motion, interval by interval."""
        return LIPMTrajectory(
            times=self.times, states=self.com[:-1].copy(), cop_velocities=self.cop_velocities, omega=self.omega
        )
