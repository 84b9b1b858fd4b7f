"""The strategies as walking controllers: the paper's MPC_PS (Hierarchy 1) and MPC_TTD (Hierarchy 2),
and MPC_PFS (passive friendly safety, which the paper names: SPEC 8).

These factories are the entry points registered in :mod:`ttd_gym.control` under ``"mpc_ps"`` and
``"mpc_ttd"``.
"""

from __future__ import annotations

from typing import Any

from baselines.mpc.controller import MPCController
from baselines.mpc.hierarchy import passive_friendly_safety, passive_safety, time_to_danger

__all__ = ["mpc_ps", "mpc_ttd", "mpc_pfs"]


def mpc_ps(**kwargs: Any) -> MPCController:
    """MPC_PS: (W) + (C) at every instant + (S) at t_{i+N}; then (O_s) + (O_r)."""
    return MPCController(passive_safety, **kwargs)


def mpc_ttd(**kwargs: Any) -> MPCController:
    """MPC_TTD: (W) + (S); (C) at t_{i+1}; ...; (C) at t_{i+N}; then (O_s) + (O_r)."""
    return MPCController(time_to_danger, **kwargs)


def mpc_pfs(**kwargs: Any) -> MPCController:
    """MPC_PFS: MPC_PS with the zones at its rest instants grown by each person's reaction and
    braking distance (``reaction_time`` 0.5 s, ``braking`` 1.0 m/s^2; SPEC 8)."""
    return MPCController(passive_friendly_safety, **kwargs)
