"""``social_force``: Helbing–Molnár social forces with a repulsion from the robot.

Each person ``j`` relaxes towards their preferred (paper) velocity ``v0_j`` and is pushed away from
the robot (``PedRobotForce`` of robot_sf: a repulsion from the robot's position along the line of
centres, with an exponential potential of the surface distance) and, with ``mutual_avoidance``,
from the other people (Helbing & Molnár 1995's circular exponential)::

    dv_j/dt = (v0_j - v_j) / tau
              + [reacting_j] A_r exp((R_robot + R_person - d_jr) / B_r) n_jr   (d_jr <= perception_radius)
              + sum_i A_p exp((2 R_person - d_ji) / B_p) n_ji                  (mutual, d_ji <= perception_radius)

with ``n`` the unit vector from the robot (person ``i``) to person ``j``. Integrated with the
semi-implicit Euler step of the internal step ``dt`` (<= 0.1 s): ``v <- v + dt dv/dt``, capped at
``max_speed_factor |v0_j|``, then the person moves at ``v`` for ``dt`` (piecewise-linear motion).

Why our own vectorised implementation rather than PySocialForce 1.1.2: PySocialForce has no robot
term, no per-person awareness or reaction delay, a 1.0 s default step, a desired-force goal model
(a goal point, not a preferred velocity) and numba compilation on first use (seconds per
process); the model above is a few NumPy lines per step and reduces exactly to the blind crowd for
people who do not react (their acceleration is exactly 0 at ``v = v0``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ttd_gym.crowd_models.base import ReactiveConfig, ReactiveCrowd
from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_finite, check_positive

__all__ = ["SocialForceConfig", "SocialForceCrowd"]


@dataclass(frozen=True)
class SocialForceConfig(ReactiveConfig):
    """Social-force parameters (besides :class:`~ttd_gym.crowd_models.base.ReactiveConfig`'s)."""

    name: ClassVar[str] = "social_force"

    relaxation_time: float = 0.5  # [s] tau (Helbing & Molnar 1995)
    robot_strength: float = 5.0  # [m/s^2] A_r, repulsion at contact
    robot_range: float = 0.3  # [m] B_r, decay length of the robot repulsion
    people_strength: float = 2.1  # [m/s^2] A_p (mutual_avoidance only)
    people_range: float = 0.3  # [m] B_p (Helbing & Molnar's sigma)
    max_speed_factor: float = 1.3  # [-] speed cap as a multiple of the preferred speed (>= 1)

    def __post_init__(self) -> None:
        super().__post_init__()
        for field in ("relaxation_time", "robot_strength", "robot_range", "people_strength", "people_range"):
            check_positive(f"social_force.{field}", getattr(self, field))
        f = check_finite("social_force.max_speed_factor", self.max_speed_factor)
        if f < 1.0:
            raise ConfigError(f"social_force.max_speed_factor must be >= 1, got {self.max_speed_factor!r}")


class SocialForceCrowd(ReactiveCrowd):
    """People under social forces; see the module docstring."""

    name = "social_force"
    Config = SocialForceConfig

    def __init__(self, config: SocialForceConfig | None = None) -> None:
        super().__init__(SocialForceConfig() if config is None else config)

    def _new_velocities(self, positions, velocities, preferred, robot_position, robot_velocity, reacting, dt):
        cfg: SocialForceConfig = self.config  # type: ignore[assignment]
        crowd = self._require()
        radius = crowd.radius
        acceleration = (preferred - velocities) / cfg.relaxation_time
        away = positions - robot_position
        distance = np.hypot(away[:, 0], away[:, 1])
        push = reacting & (distance <= cfg.perception_radius) & (distance > 0.0)
        if np.any(push):
            magnitude = cfg.robot_strength * np.exp((self._robot_radius + radius - distance[push]) / cfg.robot_range)
            acceleration[push] += (magnitude / distance[push])[:, None] * away[push]
        if cfg.mutual_avoidance and positions.shape[0] > 1:
            diff = positions[:, None, :] - positions[None, :, :]
            d = np.hypot(diff[..., 0], diff[..., 1])
            near = (d <= cfg.perception_radius) & (d > 0.0)
            scale = np.where(near, cfg.people_strength * np.exp((2 * radius - d) / cfg.people_range) / np.where(near, d, 1.0), 0.0)
            acceleration += np.sum(scale[..., None] * diff, axis=1)
        new = velocities + dt * acceleration
        cap = cfg.max_speed_factor * np.hypot(preferred[:, 0], preferred[:, 1])
        speed = np.hypot(new[:, 0], new[:, 1])
        over = speed > cap
        if np.any(over):
            new[over] *= (cap[over] / speed[over])[:, None]
        # people with no force on them keep their velocity exactly (v + dt * 0 == v)
        return new
