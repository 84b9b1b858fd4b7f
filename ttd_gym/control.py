"""The interface through which the environment receives its walking controller.

``ttd_gym`` defines it; ``baselines`` implements it (MPC_PS, MPC_TTD), so imports flow one way.
At each sampling instant the environment calls :meth:`WalkingController.step` with the robot's
state, the danger zones perceived now and the reference velocity; the controller returns what to
apply for the next interval, and what it planned.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from ttd_gym.config import Discretisation, RobotConfig
from ttd_gym.robot.plan import Plan
from ttd_gym.robot.plant import RobotState
from ttd_gym.zones import DangerZones

__all__ = ["ControlStep", "WalkingController"]


@dataclass(frozen=True, eq=False)
class ControlStep:
    """A controller's decision at one sampling instant."""

    cop_velocity: np.ndarray  # [m/s] (2,) to apply over the next interval
    landing: np.ndarray | None  # [m] (2,) footstep landing at the start of the interval, if any
    advance: bool  # False: standing still beyond the end of the followed plan (gait held)
    plan: Plan  # the plan being followed (the new one, or the old one on fallback)
    fallback: bool  # True when the new plan was rejected and the old one is followed
    ttd: float  # [s] Time to Danger of the followed plan from now, w.r.t. the zones; inf if none
    violations: np.ndarray  # (P,) each level's optimal squared violation (NaN where not solved)
    status: str  # solver status ("optimal", or the failure)
    solve_time: float  # [s] wall time of problem building + solving
    extras: dict = field(default_factory=dict)


@runtime_checkable
class WalkingController(Protocol):
    """What the environment needs from a walking controller."""

    name: str
    level_names: tuple[str, ...]

    def configure(self, robot: RobotConfig, discretisation: Discretisation) -> None:
        """Called by the environment before the first reset with its robot and sampling."""

    def reset(self) -> None:
        """Forget the plan of the previous episode."""

    def step(
        self, state: RobotState, zones: DangerZones, reference_velocity: np.ndarray
    ) -> ControlStep:
        """Plan from ``state`` and return what to apply over the next interval."""
