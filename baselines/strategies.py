"""The strategies as walking controllers, one factory per registered strategy.

Thin conveniences over :mod:`baselines.registry` (the one source of the strategies):
``mpc_ps(**kw)`` is ``registry.make_controller("mpc_ps", **kw)``. The environment does not use
these names: it finds the registry through the ``ttd_gym.controllers`` entry point.
"""

from __future__ import annotations

from typing import Any

from baselines.mpc.controller import MPCController
from baselines.registry import make_controller

__all__ = ["mpc_ps", "mpc_ttd", "mpc_pfs", "mpc_ttd_curb", "mpc_ttd_gentle"]


def mpc_ps(**kwargs: Any) -> MPCController:
    """MPC_PS: (W) + (C) at every instant + (S) at t_{i+N}; then (O_s) + (O_r)."""
    return make_controller("mpc_ps", **kwargs)


def mpc_ttd(**kwargs: Any) -> MPCController:
    """MPC_TTD: (W) + (S); (C) at t_{i+1}; ...; (C) at t_{i+N}; then (O_s) + (O_r)."""
    return make_controller("mpc_ttd", **kwargs)


def mpc_pfs(**kwargs: Any) -> MPCController:
    """MPC_PFS: MPC_PS with the zones at its rest instants grown by each person's reaction and
    braking distance (``reaction_time`` 0.5 s, ``braking`` 1.0 m/s^2; SPEC 8)."""
    return make_controller("mpc_pfs", **kwargs)


def mpc_ttd_curb(**kwargs: Any) -> MPCController:
    """MPC_TTD_CURB: MPC_TTD with both components of the CoM's velocity bounded by ``curb_speed``
    (0.1 m/s; ``curb_mode="speed"``) at the instants where the followed plan violates a collision
    row, each such curb just below that instant's collision level."""
    return make_controller("mpc_ttd_curb", **kwargs)


def mpc_ttd_gentle(**kwargs: Any) -> MPCController:
    """MPC_TTD_GENTLE: MPC_TTD with, in one level right below the walking constraints (above every
    collision level), the CoM's velocity relative to each person whose collision row the followed
    plan violates kept in an octagon of inradius ``curb_speed`` (0.4 m/s; ``curb_mode="relative"``)
    at those instants."""
    return make_controller("mpc_ttd_gentle", **kwargs)
