"""The observation layout of ``CrowdWalk-v0`` as one table: field, unit, bounds, extractor.

:data:`OBSERVATION_TABLE` is the fixed part (robot, plan, controller), :data:`ZONE_TABLE` the
fields of each of the ``K = observed_zones`` danger-zone slots that follow. The environment builds
its ``Box`` bounds and every observation from these tables, and ``agents`` reads the field names
from them, so the layout is written once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from ttd_gym.envs.env_config import EnvConfig

__all__ = [
    "OBSERVATION_FIELDS",
    "OBSERVATION_TABLE",
    "ZONE_FIELDS",
    "ZONE_TABLE",
    "Field",
    "Snapshot",
    "ZoneSlots",
    "observation_bounds",
    "VELOCITY_BOUND",
    "VIOLATION_CAP",
]

VELOCITY_BOUND = 3.0  # [m/s] robot and people velocities in the observation are clipped to this
COM_BOUND = 2.0  # [m] CoM relative to the support centre
CAPTURE_BOUND = 3.0  # [m] capture point relative to the support centre
VIOLATION_CAP = 20.0  # log1p-scaled violations are clipped to [0, cap]; NaN (not solved) -> cap
MIN_BOUND_WIDTH = 0.01  # half-width / upper bound used where a range would collapse to a point


@dataclass(frozen=True)
class Snapshot:
    """The quantities the fixed part of an observation is extracted from (one instant)."""

    velocity: np.ndarray  # [m/s] (2,) CoM velocity
    com_rel_support: np.ndarray  # [m] (2,)
    capture_rel_support: np.ndarray  # [m] (2,)
    reference_velocity: np.ndarray  # [m/s] (2,) applied over the last interval
    support: float  # +1 left, -1 right, 0 double support
    time_fraction: float  # time / max_time, <= 1
    ttd_scaled: float  # min(TTD, N T) / (N T)
    ttd_infinite: float  # 1 if TTD is +inf
    fallback: float  # 1 on a fallback
    violations: tuple[float, float, float]  # log1p-scaled, capped (first, middle, last levels)


@dataclass(frozen=True)
class ZoneSlots:
    """The perceived zones of one instant, nearest first, as arrays of the ``n <= K`` filled slots."""

    rel: np.ndarray  # [m] (n, 2) estimated centre minus CoM
    velocities: np.ndarray  # [m/s] (n, 2)
    radii: np.ndarray  # [m] (n,) radius now
    growth: np.ndarray  # [m/s] (n,)


Bounds = Callable[["EnvConfig"], tuple[float, float]]


@dataclass(frozen=True)
class Field:
    """One observation field: its name, unit, bounds (from the env's configuration) and extractor."""

    name: str
    unit: str
    bounds: Bounds
    extract: Callable[[Any], Any]  # Snapshot -> float (fixed part) / ZoneSlots -> (n,) array (zones)


def _const(low: float, high: float) -> Bounds:
    return lambda config: (low, high)


def _reference(axis: int) -> Bounds:
    def bounds(config: EnvConfig) -> tuple[float, float]:
        adj = max(config.max_adjustment, MIN_BOUND_WIDTH)  # equal bounds would make a degenerate Box
        return (config.reference_velocity[axis] - adj, config.reference_velocity[axis] + adj)

    return bounds


def _reach(config: EnvConfig) -> tuple[float, float]:
    reach = config.perception.fov_radius + config.perception.position_error
    return (-reach, reach)


_V, _CM, _CP, _CAP = VELOCITY_BOUND, COM_BOUND, CAPTURE_BOUND, VIOLATION_CAP

#: The fixed part of the observation, in order.
OBSERVATION_TABLE: tuple[Field, ...] = (
    Field("com_velocity_x", "m/s", _const(-_V, _V), lambda s: s.velocity[0]),
    Field("com_velocity_y", "m/s", _const(-_V, _V), lambda s: s.velocity[1]),
    Field("com_rel_support_x", "m, CoM minus the support centre", _const(-_CM, _CM), lambda s: s.com_rel_support[0]),
    Field("com_rel_support_y", "m", _const(-_CM, _CM), lambda s: s.com_rel_support[1]),
    Field("capture_point_rel_support_x", "m, capture point minus the support centre", _const(-_CP, _CP),
          lambda s: s.capture_rel_support[0]),
    Field("capture_point_rel_support_y", "m", _const(-_CP, _CP), lambda s: s.capture_rel_support[1]),
    Field("reference_velocity_x", "m/s, applied over the last interval", _reference(0), lambda s: s.reference_velocity[0]),
    Field("reference_velocity_y", "m/s", _reference(1), lambda s: s.reference_velocity[1]),
    Field("support", "+1 left foot, -1 right foot, 0 standing double support", _const(-1, 1), lambda s: s.support),
    Field("time_fraction", "time / max_time", _const(0, 1), lambda s: s.time_fraction),
    Field("ttd_scaled", "min(TTD, N T) / (N T) of the plan followed over the last interval", _const(0, 1),
          lambda s: s.ttd_scaled),
    Field("ttd_infinite", "1 if that TTD is +inf", _const(0, 1), lambda s: s.ttd_infinite),
    Field("fallback", "1 if the controller fell back on its previous plan", _const(0, 1), lambda s: s.fallback),
    Field("violation_first_level", "min(log1p(v_1), cap)", _const(0, _CAP), lambda s: s.violations[0]),
    Field("violation_collision_levels", "min(log1p(sum of the levels between first and last), cap)",
          _const(0, _CAP), lambda s: s.violations[1]),
    Field("violation_last_level", "min(log1p(v_P), cap)", _const(0, _CAP), lambda s: s.violations[2]),
)

#: Fields of each danger-zone slot, in order (an empty slot is all zeros).
ZONE_TABLE: tuple[Field, ...] = (
    Field("rel_x", "m, estimated centre minus CoM", _reach, lambda z: z.rel[:, 0]),
    Field("rel_y", "m", _reach, lambda z: z.rel[:, 1]),
    Field("velocity_x", "m/s, estimated velocity", _const(-_V, _V), lambda z: z.velocities[:, 0]),
    Field("velocity_y", "m/s", _const(-_V, _V), lambda z: z.velocities[:, 1]),
    Field("radius", "m, current radius of the zone",
          lambda c: (0.0, c.crowd.person_radius + c.perception.position_error), lambda z: z.radii),
    Field("growth", "m/s, growth rate of the radius",
          lambda c: (0.0, max(c.perception.velocity_error, MIN_BOUND_WIDTH)), lambda z: z.growth),
    Field("present", "1 for a perceived zone, 0 for an empty slot", _const(0.0, 1.0), lambda z: np.ones(len(z.radii))),
)

OBSERVATION_FIELDS: tuple[str, ...] = tuple(f.name for f in OBSERVATION_TABLE)
ZONE_FIELDS: tuple[str, ...] = tuple(f.name for f in ZONE_TABLE)


def observation_bounds(config: EnvConfig) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 arrays of the observation space of an environment configured so."""
    head = [f.bounds(config) for f in OBSERVATION_TABLE]
    zone = [f.bounds(config) for f in ZONE_TABLE] * config.observed_zones
    pairs = head + zone
    low = np.array([p[0] for p in pairs], dtype=np.float32)
    high = np.array([p[1] for p in pairs], dtype=np.float32)
    return low, high


def build_observation(snapshot: Snapshot, slots: ZoneSlots, observed_zones: int) -> np.ndarray:
    """The unclipped float64 observation vector of ``snapshot`` and ``slots``."""
    head, width = len(OBSERVATION_TABLE), len(ZONE_TABLE)
    obs = np.zeros(head + observed_zones * width)
    obs[:head] = [f.extract(snapshot) for f in OBSERVATION_TABLE]
    n = len(slots.radii)
    if n:
        table = obs[head:].reshape(observed_zones, width)  # a view: the zone slots, row by row
        for i, f in enumerate(ZONE_TABLE):
            table[:n, i] = f.extract(slots)
    return obs
