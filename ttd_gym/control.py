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


# --- Controller registry -------------------------------------------------------------------------
# Controllers are registered by name with a lazy "module:callable" entry point (as Gymnasium does
# for environments), so that ``ttd_gym`` never imports the packages that implement them. The two
# paper strategies are registered here as data; ``baselines`` provides them.

_REGISTRY: dict[str, str] = {
    "mpc_ps": "baselines.strategies:mpc_ps",
    "mpc_ttd": "baselines.strategies:mpc_ttd",
    "mpc_pfs": "baselines.strategies:mpc_pfs",
}


def register_controller(name: str, entry_point: str) -> None:
    """Register a controller factory under ``name`` (``entry_point`` = ``"module:callable"``)."""
    from ttd_gym.errors import ConfigError

    if not isinstance(name, str) or not name:
        raise ConfigError(f"controller name must be a non-empty string, got {name!r}")
    if not isinstance(entry_point, str) or entry_point.count(":") != 1:
        raise ConfigError(f"entry_point must look like 'module:callable', got {entry_point!r}")
    _REGISTRY[name] = entry_point


def controller_names() -> list[str]:
    """Names of the registered controllers."""
    return sorted(_REGISTRY)


def make_controller(name: str, **kwargs: object) -> WalkingController:
    """Create the registered controller ``name`` (keyword arguments go to its factory)."""
    import importlib

    from ttd_gym.validation import check_choice

    check_choice("controller", name, _REGISTRY)
    module_name, attr = _REGISTRY[name].split(":")
    factory = getattr(importlib.import_module(module_name), attr)
    controller = factory(**kwargs)
    if not isinstance(controller, WalkingController):
        from ttd_gym.errors import ConfigError

        raise ConfigError(f"the factory of controller {name!r} returned {controller!r}, not a WalkingController")
    return controller


__all__ += ["register_controller", "controller_names", "make_controller"]
