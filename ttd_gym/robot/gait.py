"""The stepping schedule shared by the MPC and the plant.

Sampling instants are counted by the *gait instant* ``g`` (0 at the start of the walk; it advances
by one each time a planned interval is executed). Each instant is assigned a support:

* ``g < initial_double_support``: the standing double support, the CoP anywhere in the convex hull
  of both (initial) feet (:data:`DOUBLE_SUPPORT`, foot index -1);
* afterwards footstep ``j = (g - initial_double_support) // samples_per_step``, counted from the
  first stance foot ``j = 0`` (the initial right foot, which never moves before it is lifted).
  Even ``j`` are right feet, odd ``j`` left feet.

The CoP must be inside the support of each instant. The interval from instant ``g`` to ``g + 1`` is
a *transfer* when the two instants have different footsteps ``j >= 0``: footstep ``j + 1`` lands at
the start of that interval and the CoP moves from one foot to the next inside the convex hull of
the two (a double-support interval). Because the CoP is linear inside an interval, constraining it
at both ends covers the whole interval.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from ttd_gym.config import Discretisation

__all__ = ["DOUBLE_SUPPORT", "LEFT", "RIGHT", "Gait", "Support"]

DOUBLE_SUPPORT = -1
LEFT = 0
RIGHT = 1


@dataclass(frozen=True)
class Support:
    """The support of the sampling instants of a horizon, from gait instant ``g0``.

    ``foot[k]`` is the absolute footstep index of instant ``k`` (``k = 0..N``), -1 for the
    standing double support. ``first`` is the footstep index of instant 0 (the current stance, or
    -1); footsteps ``first + 1 .. last`` are the future ones, decided by the plan.
    """

    g0: int
    foot: np.ndarray  # (N + 1,) int

    # (computed once per object: the gait hands out the same Support for the same instants, and
    # the MPC asks for these ~10 times a step; cached_property writes the instance's __dict__,
    # which the frozen dataclass allows)
    @cached_property
    def first(self) -> int:
        """Footstep of instant 0 (-1 while standing in double support)."""
        return int(self.foot[0])

    @cached_property
    def last(self) -> int:
        """Footstep of the horizon's last instant."""
        return int(self.foot[-1])

    @cached_property
    def future(self) -> np.ndarray:
        """Absolute indices of the footsteps the plan places (may be empty; read-only)."""
        out = np.arange(max(self.first, 0) + 1, self.last + 1) if self.last > self.first else np.arange(0)
        out.setflags(write=False)
        return out

    @cached_property
    def transfers(self) -> np.ndarray:
        """Boolean (N,): interval k is a transfer (a footstep lands at its start; read-only)."""
        f = self.foot
        out = (f[1:] != f[:-1]) & (f[:-1] >= 0)
        out.setflags(write=False)
        return out


class Gait:
    """The fixed-timing stepping schedule of a :class:`~ttd_gym.config.Discretisation`."""

    def __init__(self, discretisation: Discretisation) -> None:
        self.discretisation = discretisation
        self.initial = discretisation.initial_double_support
        self.per_step = discretisation.samples_per_step
        self._supports: dict[tuple[int, int], Support] = {}  # support()'s cache

    def foot_index(self, g: int | np.ndarray) -> np.ndarray:
        """Footstep index of gait instant(s) ``g`` (-1 in the standing double support)."""
        g = np.asarray(g)
        return np.where(g < self.initial, DOUBLE_SUPPORT, (g - self.initial) // self.per_step)

    def foot(self, g: int) -> int:
        """:meth:`foot_index` of one gait instant, as an int (no array round trip)."""
        g = int(g)
        return DOUBLE_SUPPORT if g < self.initial else (g - self.initial) // self.per_step

    @staticmethod
    def side(j: int) -> int:
        """Which foot footstep ``j`` is: :data:`RIGHT` for even ``j``, :data:`LEFT` for odd."""
        if j < 0:
            raise ValueError(f"footstep index must be >= 0, got {j}")
        return RIGHT if j % 2 == 0 else LEFT

    def support(self, g0: int, horizon: int) -> Support:
        """Supports of the instants ``g0 .. g0 + horizon`` (``foot`` read-only: the same object
        is returned again for the same instants, from a cache of the last few hundred)."""
        key = (int(g0), int(horizon))
        out = self._supports.get(key)
        if out is None:
            foot = self.foot_index(np.arange(g0, g0 + horizon + 1)).astype(int)
            foot.setflags(write=False)
            if len(self._supports) >= 512:
                self._supports.clear()
            out = self._supports[key] = Support(g0=key[0], foot=foot)
        return out

    def is_transfer(self, g: int) -> bool:
        """Whether the interval from gait instant ``g`` to ``g + 1`` lands a new footstep."""
        a, b = self.foot(g), self.foot(int(g) + 1)
        return a >= 0 and b != a
