"""The paper's two strategies as walking controllers: MPC_PS (Hierarchy 1) and MPC_TTD (Hierarchy 2).

These factories are the entry points registered in :mod:`ttd_gym.control` under ``"mpc_ps"`` and
``"mpc_ttd"``.
"""

from __future__ import annotations

from typing import Any

from baselines.mpc.controller import MPCController
from baselines.mpc.hierarchy import passive_safety, time_to_danger

__all__ = ["mpc_ps", "mpc_ttd"]


def mpc_ps(**kwargs: Any) -> MPCController:
    """MPC_PS: (W) + (C) at every instant + (S) at t_{i+N}; then (O_s) + (O_r)."""
    return MPCController(passive_safety, **kwargs)


def mpc_ttd(**kwargs: Any) -> MPCController:
    """MPC_TTD: (W) + (S); (C) at t_{i+1}; ...; (C) at t_{i+N}; then (O_s) + (O_r)."""
    return MPCController(time_to_danger, **kwargs)
