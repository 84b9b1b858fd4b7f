"""The interface through which the environment receives its walking controller.

``ttd_gym`` defines it; ``baselines`` implements it (MPC_PS, MPC_TTD, ...) and declares its
controllers in the ``ttd_gym.controllers`` entry-point group, so imports flow one way.
At each sampling instant the environment calls :meth:`WalkingController.step` with the robot's
state, the danger zones perceived now and the reference velocity; the controller returns what to
apply for the next interval, and what it planned.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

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
# ``ttd_gym`` never imports the packages that implement controllers. It finds them through the
# ``ttd_gym.controllers`` entry-point group: each entry point names a callable (loaded lazily, the
# first time a controller name is asked for) that returns ``{name: factory}``. ``baselines``
# declares one (pyproject.toml: ``baselines = "baselines.registry:controller_factories"``), so its
# strategy registry is the one list of names. :func:`register_controller` adds a controller by a
# lazy ``"module:callable"`` factory without an installed entry point (tests, notebooks).

ENTRY_POINT_GROUP = "ttd_gym.controllers"

_EXPLICIT: dict[str, str] = {}  # name -> "module:callable", from register_controller
_PROVIDERS: list[tuple[str, str, Any]] | None = None  # (name, value, object) of each entry point, loaded once


def _load_entry_point(value: str) -> Any:
    import importlib

    module_name, _, attr = value.partition(":")
    target: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        target = getattr(target, part)
    return target


def _discovered() -> dict[str, Any]:
    """``{name: factory}`` of the ``ttd_gym.controllers`` entry points. The entry points are
    loaded once; their providers are asked every time, so that a strategy registered after the
    first call (``baselines.register_strategy``) is found."""
    global _PROVIDERS
    from ttd_gym.errors import ConfigError

    if _PROVIDERS is None:
        from importlib.metadata import entry_points

        providers = []
        for point in sorted(entry_points(group=ENTRY_POINT_GROUP), key=lambda p: p.name):
            try:
                providers.append((point.name, point.value, point.load()))
            except ImportError as error:
                raise ConfigError(
                    f"the {ENTRY_POINT_GROUP!r} entry point {point.name!r} ({point.value}) cannot be "
                    f"imported: {error}; reinstall the package that declares it"
                ) from error
        _PROVIDERS = providers
    found: dict[str, Any] = {}
    for point_name, value, provider in _PROVIDERS:
        factories = provider() if callable(provider) else provider
        if not isinstance(factories, Mapping):
            raise ConfigError(
                f"the {ENTRY_POINT_GROUP!r} entry point {point_name!r} ({value}) must give "
                f"{{name: factory}}, got {type(factories).__name__}"
            )
        for name, factory in factories.items():
            if name in found:
                raise ConfigError(f"controller {name!r} is declared by two {ENTRY_POINT_GROUP!r} entry points")
            found[str(name)] = factory
    if not found and not _EXPLICIT:
        raise ConfigError(
            f"no walking controller is installed: no {ENTRY_POINT_GROUP!r} entry point gives any; "
            "install ttd-gym (pip install -e .) so that baselines declares its strategies"
        )
    return found


def register_controller(name: str, entry_point: str) -> None:
    """Register a controller factory under ``name`` (``entry_point`` = ``"module:callable"``);
    it takes precedence over an entry-point controller of the same name."""
    from ttd_gym.errors import ConfigError

    if not isinstance(name, str) or not name:
        raise ConfigError(f"controller name must be a non-empty string, got {name!r}")
    if not isinstance(entry_point, str) or entry_point.count(":") != 1:
        raise ConfigError(f"entry_point must look like 'module:callable', got {entry_point!r}")
    _EXPLICIT[name] = entry_point


def controller_names() -> list[str]:
    """Names of the available controllers (entry points and :func:`register_controller`)."""
    return sorted(set(_discovered()) | set(_EXPLICIT))


def make_controller(name: str, **kwargs: object) -> WalkingController:
    """Create the controller ``name`` (keyword arguments go to its factory)."""
    from ttd_gym.errors import ConfigError
    from ttd_gym.validation import check_choice

    check_choice("controller", name, controller_names())
    factory = _load_entry_point(_EXPLICIT[name]) if name in _EXPLICIT else _discovered()[name]
    controller = factory(**kwargs)
    if not isinstance(controller, WalkingController):
        raise ConfigError(f"the factory of controller {name!r} returned {controller!r}, not a WalkingController")
    return controller


__all__ += ["ENTRY_POINT_GROUP", "register_controller", "controller_names", "make_controller"]
