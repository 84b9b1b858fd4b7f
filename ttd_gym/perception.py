"""Perception of a blind crowd: field of view, estimation errors and danger zones (paper §III).

At a perception instant ``t_i`` the robot perceives every person whose *true* centre is within
``fov_radius`` of its CoM (a closed disc, no occlusions). Each perceived person ``j`` gets the
estimates of paper eq. (8), ``z_hat = z - z_err`` and ``v_hat = v - v_err``, and the danger zone of
eq. (10): centre ``z_hat``, velocity ``v_hat``, radius ``R_person + position_error`` growing at
``velocity_error``. The zone uses the error *bounds*, so with either error model the true person's
disc is inside its zone at every later time (Assumption 1).

Error models (``PerceptionConfig.error_model``): ``"fixed"`` (the paper's literal reading) draws
errors of exactly the configured magnitudes in a uniformly random direction; ``"disc"`` draws them
uniformly in the disc of that radius.

Random stream: every call draws the same block of ``4 Z`` uniforms, ``rng.random((Z, 4))`` (per
person: position-error angle, velocity-error angle, position-error radius, velocity-error radius),
for *all* ``Z`` people, perceived or not, whatever the error model and magnitudes. The stream a
policy consumes therefore never depends on how the robot moves, so two policies run on the same
seed see the same errors for the same person at the same instant (a paired comparison).
"""

from __future__ import annotations

import math

import numpy as np

from ttd_gym.config import PerceptionConfig
from ttd_gym.crowd import Crowd, check_generator
from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_array, check_finite, check_nonnegative
from ttd_gym.zones import DangerZones

__all__ = ["perceive", "perceive_people", "draw_errors", "zone_contains", "crowd_zone_contains", "CONTAINMENT_TOL"]

CONTAINMENT_TOL = 1e-9  # [m] rounding slack of the containment helpers
_TWO_PI = 2.0 * math.pi


def draw_errors(
    size: int, config: PerceptionConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity error vectors ``(z_err, v_err)``, each ``(size, 2)``, for everyone.

    Consumes exactly ``rng.random((size, 4))`` whatever ``config`` says (see the module docstring).
    """
    uniforms = rng.random((size, 4))
    angle_p = _TWO_PI * uniforms[:, 0]
    angle_v = _TWO_PI * uniforms[:, 1]
    if config.error_model == "disc":  # one magnitude per person, (size, 1)
        mag_p = (config.position_error * np.sqrt(uniforms[:, 2]))[:, None]
        mag_v = (config.velocity_error * np.sqrt(uniforms[:, 3]))[:, None]
    else:
        mag_p = config.position_error
        mag_v = config.velocity_error
    # (cos, sin) of each angle, column by column, times its magnitude
    z_err = np.empty((size, 2))
    v_err = np.empty((size, 2))
    z_err[:, 0] = np.cos(angle_p)
    z_err[:, 1] = np.sin(angle_p)
    v_err[:, 0] = np.cos(angle_v)
    v_err[:, 1] = np.sin(angle_v)
    z_err *= mag_p
    v_err *= mag_v
    return z_err, v_err


def perceive(
    crowd: Crowd,
    time: float,
    com_position: np.ndarray | tuple[float, float],
    config: PerceptionConfig,
    rng: np.random.Generator,
) -> DangerZones:
    """The danger zones the robot perceives at ``time`` [s] with its CoM at ``com_position`` [m].

    Returns one zone per person whose true centre is within ``config.fov_radius`` of the CoM
    (``ids`` ascending), all referred to ``time``. Errors are drawn for every person of the crowd
    (perceived or not) in a fixed order; see the module docstring.
    """
    if not isinstance(crowd, Crowd):
        raise ConfigError(f"perceive: crowd must be a Crowd, got {type(crowd).__name__}")
    if not isinstance(config, PerceptionConfig):
        raise ConfigError(f"perceive: config must be a PerceptionConfig, got {type(config).__name__}")
    return perceive_people(crowd.positions + crowd.velocities * check_finite("perceive time", time),
                           crowd.velocities, crowd.radius, time, com_position, config, rng)


def perceive_people(
    positions: np.ndarray,
    velocities: np.ndarray,
    person_radius: float,
    time: float,
    com_position: np.ndarray | tuple[float, float],
    config: PerceptionConfig,
    rng: np.random.Generator,
) -> DangerZones:
    """:func:`perceive` for people whose true centres (Z, 2) and velocities (Z, 2) at ``time`` are given.

    This is what the world calls with a crowd model's current state (reactive people included):
    the robot still models each perceived person as moving at constant velocity.
    """
    if not isinstance(config, PerceptionConfig):
        raise ConfigError(f"perceive: config must be a PerceptionConfig, got {type(config).__name__}")
    time = check_finite("perceive time", time)
    person_radius = check_finite("perceive person_radius", person_radius)
    # (read only: the zones are new arrays computed from them, so the world's own arrays are not
    # copied)
    com = check_array("perceive com_position", com_position, (2,), copy=False)
    rng = check_generator("perceive rng", rng)
    true_positions = check_array("perceive positions", positions, (None, 2), copy=False)
    velocities = check_array("perceive velocities", velocities, (true_positions.shape[0], 2), copy=False)
    z_err, v_err = draw_errors(true_positions.shape[0], config, rng)
    offset = true_positions - com
    distance_sq = np.add.reduce(offset * offset, axis=1)
    seen = (distance_sq <= config.fov_radius**2).nonzero()[0]
    count = seen.size
    radii = np.empty(count)
    radii.fill(person_radius + config.position_error)
    growth = np.empty(count)
    growth.fill(config.velocity_error)
    # every array below is computed from the checked inputs: the zones need no second check
    return DangerZones.trusted(
        time,
        (true_positions - z_err)[seen],
        (velocities - v_err)[seen],
        radii,
        growth,
        seen.astype(np.int64, copy=False),
    )


def zone_contains(
    zones: DangerZones, point: np.ndarray | tuple[float, float], t: float, radius: float = 0.0
) -> np.ndarray:
    """Boolean (P,): whether the disc of ``radius`` [m] at ``point`` is inside each zone at ``t``.

    Inside means ``||point - centre(t)|| + radius <= radius_zone(t) + CONTAINMENT_TOL`` (the
    tolerance absorbs floating-point rounding only). ``t`` must be >= ``zones.time``.
    """
    t = check_finite("zone_contains t", t)
    if t < zones.time:
        raise ConfigError(f"zone_contains t must be >= zones.time = {zones.time}, got {t}")
    p = check_array("zone_contains point", point, (2,))
    r = check_nonnegative("zone_contains radius", radius)
    centres, radii = zones.at(t)
    return np.linalg.norm(centres - p, axis=1) + r <= radii + CONTAINMENT_TOL


def crowd_zone_contains(zones: DangerZones, point: np.ndarray | tuple[float, float], t: float) -> bool:
    """Whether ``point`` [m] lies in the crowd's danger zone (the union, eq. 12) at time ``t``."""
    return bool(np.any(zone_contains(zones, point, t)))
