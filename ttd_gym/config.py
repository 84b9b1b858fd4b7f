"""Frozen, validated configuration objects (units in the field comments).

Variants are made with :func:`dataclasses.replace`, which re-runs the validation. Every invalid
value raises :class:`~ttd_gym.errors.ConfigError` naming the field, the value and what is allowed.
Defaults follow ``SPEC.md``: HRP-2's LIPM parameters, the paper's crowd scenario (§VII-A) and the
two discretisation presets ``fine`` (default, T = 0.1 s) and ``paper`` (T = 1 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ttd_gym.validation import (
    check_choice,
    check_finite,
    check_int,
    check_interval,
    check_nonnegative,
    check_pair,
    check_positive,
)

__all__ = [
    "RobotConfig",
    "Discretisation",
    "PRESETS",
    "preset",
    "preset_names",
    "CrowdConfig",
    "PerceptionConfig",
]


@dataclass(frozen=True)
class RobotConfig:
    """The linear-inverted-pendulum biped (HRP-2 parameters) and its walking regions.

    Feet keep a fixed orientation (the robot walks along +x). Step bounds are relative to the
    previous footstep: ``step_x`` bounds the forward displacement, ``step_y`` the *absolute*
    lateral distance (a left foot lands on the +y side of the right one and vice versa), bounded
    away from 0 so the legs never cross.
    """

    com_height: float = 0.814  # [m] constant CoM height h (HRP-2)
    gravity: float = 9.81  # [m/s^2]
    radius: float = 0.5  # [m] robot disc, centred on the CoM
    sole_size: tuple[float, float] = (0.2172, 0.138)  # [m] HRP-2 sole, x by y
    cop_margin: float = 0.04  # [m] margin kept from each edge of the sole for the CoP
    com_half_size: tuple[float, float] = (0.3, 0.2)  # [m] CoM box around the support foot
    step_x: tuple[float, float] = (-0.2, 0.6)  # [m] forward displacement of a step
    step_y: tuple[float, float] = (0.16, 0.4)  # [m] lateral distance between consecutive feet
    foot_separation: float = 0.19  # [m] lateral distance between the feet when standing

    def __post_init__(self) -> None:
        check_positive("RobotConfig.com_height", self.com_height)
        check_positive("RobotConfig.gravity", self.gravity)
        check_positive("RobotConfig.radius", self.radius)
        check_pair("RobotConfig.sole_size", self.sole_size, positive=True)
        check_nonnegative("RobotConfig.cop_margin", self.cop_margin)
        if self.cop_margin >= min(self.sole_size) / 2.0:
            raise_config(
                "RobotConfig.cop_margin",
                self.cop_margin,
                f"< half the smallest sole dimension ({min(self.sole_size) / 2.0})",
            )
        check_pair("RobotConfig.com_half_size", self.com_half_size, positive=True)
        check_interval("RobotConfig.step_x", self.step_x, strict=True)
        low, _ = check_interval("RobotConfig.step_y", self.step_y, strict=True)
        if low <= 0.0:
            raise_config("RobotConfig.step_y[0]", low, "> 0 (legs must never cross)")
        check_positive("RobotConfig.foot_separation", self.foot_separation)

    @property
    def omega(self) -> float:
        """Natural frequency of the pendulum, sqrt(g / h) [1/s]."""
        return math.sqrt(self.gravity / self.com_height)

    @property
    def cop_half_size(self) -> tuple[float, float]:
        """Half-sizes of the CoP box around a foot centre [m] (0.0686 x 0.029 for HRP-2)."""
        return (
            self.sole_size[0] / 2.0 - self.cop_margin,
            self.sole_size[1] / 2.0 - self.cop_margin,
        )


@dataclass(frozen=True)
class Discretisation:
    """Sampling of the MPC and of the simulation, and the stepping schedule.

    Gait: the first ``initial_double_support`` sampling instants are a standing double-support
    phase (the CoP anywhere in the hull of both feet). From then on each footstep holds the CoP
    for ``samples_per_step`` instants; the interval between the last instant on one foot and the
    first on the next is a transfer (double-support) interval, and the new foot lands at its
    start. ``fine`` therefore has 0.8 s steps of 1 double-support + 7 single-support intervals;
    ``paper`` has one footstep per 1 s interval, every interval a transfer.
    """

    name: str = "fine"
    period: float = 0.1  # [s] sampling period T
    horizon: int = 16  # [-] number of intervals N
    samples_per_step: int = 8  # [-] sampling instants per footstep
    initial_double_support: int = 4  # [-] standing double-support instants at start

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise_config("Discretisation.name", self.name, "a non-empty string")
        check_positive("Discretisation.period", self.period)
        check_int("Discretisation.horizon", self.horizon, minimum=1)
        check_int("Discretisation.samples_per_step", self.samples_per_step, minimum=1)
        check_int("Discretisation.initial_double_support", self.initial_double_support, minimum=1)

    @property
    def horizon_time(self) -> float:
        """Length of the horizon, N T [s]."""
        return self.horizon * self.period


PRESETS: dict[str, Discretisation] = {
    "fine": Discretisation(
        name="fine", period=0.1, horizon=16, samples_per_step=8, initial_double_support=4
    ),
    "paper": Discretisation(
        name="paper", period=1.0, horizon=16, samples_per_step=1, initial_double_support=2
    ),
}


def preset_names() -> list[str]:
    """Names of the discretisation presets."""
    return list(PRESETS)


def preset(name: str | Discretisation) -> Discretisation:
    """The preset called ``name`` (``"fine"`` or ``"paper"``); a Discretisation passes through."""
    if isinstance(name, Discretisation):
        return name
    return PRESETS[check_choice("preset", name, PRESETS)]


@dataclass(frozen=True)
class CrowdConfig:
    """The paper's blind-crowd scenario generator (§VII-A).

    People are placed uniformly over ``area_x`` x ``area_y`` (relative to the robot's start),
    rejected while inside the robot's field of view at t = 0 or overlapping another person
    (``allow_overlap=False``), and walk at constant velocity: ``velocity_x`` along x and a
    uniform draw from ``velocity_y`` along y.
    """

    size: int = 16  # [-] number of people Z
    person_radius: float = 0.5  # [m]
    area_x: tuple[float, float] = (4.0, 14.0)  # [m]
    area_y: tuple[float, float] = (-4.0, 4.0)  # [m]
    velocity_x: float = -0.5  # [m/s]
    velocity_y: tuple[float, float] = (-0.2, 0.2)  # [m/s]
    allow_overlap: bool = False
    max_attempts: int = 100_000  # [-] rejection-sampling draws before giving up

    def __post_init__(self) -> None:
        check_int("CrowdConfig.size", self.size, minimum=0)
        check_positive("CrowdConfig.person_radius", self.person_radius)
        check_interval("CrowdConfig.area_x", self.area_x, strict=True)
        check_interval("CrowdConfig.area_y", self.area_y, strict=True)
        check_finite("CrowdConfig.velocity_x", self.velocity_x)
        check_interval("CrowdConfig.velocity_y", self.velocity_y)
        if not isinstance(self.allow_overlap, bool):
            raise_config("CrowdConfig.allow_overlap", self.allow_overlap, "True or False")
        check_int("CrowdConfig.max_attempts", self.max_attempts, minimum=1)


#: Largest accepted perception errors (see PerceptionConfig).
MAX_POSITION_ERROR = 3.0  # [m]
MAX_VELOCITY_ERROR = 2.0  # [m/s]


@dataclass(frozen=True)
class PerceptionConfig:
    """Field of view and perception errors (paper §III, eq. 8-10).

    ``error_model="fixed"`` (the literal reading) draws errors of exactly the given magnitudes in
    a uniformly random direction; ``"disc"`` draws them uniformly in the disc of that radius. In
    both cases the danger zone uses the magnitude bound, so the true person is always inside it.
    """

    fov_radius: float = 4.0  # [m] R_max, disc around the CoM
    position_error: float = 0.0  # [m] |z~|
    velocity_error: float = 0.0  # [m/s] |z~dot|
    error_model: str = "fixed"  # "fixed" or "disc"

    def __post_init__(self) -> None:
        check_positive("PerceptionConfig.fov_radius", self.fov_radius)
        check_nonnegative("PerceptionConfig.position_error", self.position_error)
        check_nonnegative("PerceptionConfig.velocity_error", self.velocity_error)
        # Bounds that keep every step's certified TTD search cheap (bench/worst_step.py): its cost
        # grows with the perceived speeds, and beyond these the danger zones cover the field of
        # view within a second anyway. 10-20x the paper's largest errors (0.30 m, 0.10 m/s).
        for name, value, limit, unit in (("position_error", self.position_error, MAX_POSITION_ERROR, "m"),
                                         ("velocity_error", self.velocity_error, MAX_VELOCITY_ERROR, "m/s")):
            if value > limit:
                from ttd_gym.errors import ConfigError

                raise ConfigError(f"{name} = {value!r} {unit} is above the largest supported perception "
                                  f"error, {limit} {unit} (the paper's largest is "
                                  f"{0.3 if name == 'position_error' else 0.1} {unit})")
        check_choice("PerceptionConfig.error_model", self.error_model, ("fixed", "disc"))


def raise_config(name: str, value: object, allowed: str) -> None:
    """Raise the ConfigError for ``name`` = ``value``, stating what is allowed."""
    from ttd_gym.errors import ConfigError

    raise ConfigError(f"{name} must be {allowed}, got {value!r}")
