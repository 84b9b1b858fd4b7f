"""The blind crowd (paper §III) and the paper's scenario generator (§VII-A).

People walk at constant velocity, never react to the robot and ignore each other: person ``j`` is at
``positions[j] + velocities[j] t`` at time ``t`` [s]. :class:`Crowd` holds a whole crowd at
``t = 0``; :func:`generate_crowd` draws one as in the paper, from a caller-supplied
:class:`numpy.random.Generator` only (never the global ``np.random``), so that a seed fixes a crowd
on every machine and in every process.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ttd_gym.config import CrowdConfig
from ttd_gym.errors import ConfigError
from ttd_gym.validation import check_array, check_finite, check_pair, check_positive

__all__ = ["Crowd", "generate_crowd", "check_generator"]


def _people_array(name: str, value: object) -> np.ndarray:
    """``value`` as a finite (Z, 2) array; one pair is one person, an empty sequence nobody."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be a list of (x, y) pairs, got {value!r}") from None
    if array.size == 0:
        array = array.reshape(0, 2)
    elif array.shape == (2,):
        array = array.reshape(1, 2)
    return check_array(name, array, (None, 2))


def check_generator(name: str, rng: object) -> np.random.Generator:
    """Return ``rng`` if it is a :class:`numpy.random.Generator`, else raise a ConfigError."""
    if not isinstance(rng, np.random.Generator):
        raise ConfigError(
            f"{name} must be a numpy.random.Generator (e.g. np.random.default_rng(seed)), "
            f"got {type(rng).__name__} {rng!r}"
        )
    return rng


@dataclass(frozen=True, eq=False)
class Crowd:
    """A blind crowd: ``Z`` people of one radius walking at constant velocity.

    Arrays are copied, validated (finite, shapes ``(Z, 2)``) and made read-only. Equality is exact
    (same arrays bit for bit, same radius).
    """

    positions: np.ndarray  # [m] (Z, 2) centres at t = 0
    velocities: np.ndarray  # [m/s] (Z, 2)
    radius: float = 0.5  # [m] R_person

    def __post_init__(self) -> None:
        positions = check_array("Crowd.positions", self.positions, (None, 2))
        z = positions.shape[0]
        velocities = check_array("Crowd.velocities", self.velocities, (z, 2))
        radius = check_positive("Crowd.radius", self.radius)
        positions.setflags(write=False)
        velocities.setflags(write=False)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "velocities", velocities)
        object.__setattr__(self, "radius", radius)

    @classmethod
    def from_people(
        cls,
        positions: Sequence[Sequence[float]] | np.ndarray,
        velocities: Sequence[Sequence[float]] | np.ndarray,
        radius: float = 0.5,
    ) -> Crowd:
        """A hand-made crowd: one ``(x, y)`` position [m] and velocity [m/s] per person.

        An empty sequence gives an empty crowd; a single person may be given as one pair.
        """
        p = _people_array("Crowd.from_people positions", positions)
        v = _people_array("Crowd.from_people velocities", velocities)
        if p.shape != v.shape:
            raise ConfigError(
                f"Crowd.from_people needs one velocity per position, got {p.shape[0]} positions "
                f"and {v.shape[0]} velocities"
            )
        return cls(p, v, radius)

    @classmethod
    def empty(cls, radius: float = 0.5) -> Crowd:
        """A crowd of nobody."""
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), radius)

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Crowd):
            return NotImplemented
        return (
            self.radius == other.radius
            and np.array_equal(self.positions, other.positions)
            and np.array_equal(self.velocities, other.velocities)
        )

    __hash__ = None  # type: ignore[assignment]  # mutable-looking arrays: not hashable

    def positions_at(self, t: float | np.ndarray) -> np.ndarray:
        """Centres at absolute time(s) ``t`` [s]: shape ``t.shape + (Z, 2)``."""
        t = np.asarray(t, dtype=np.float64)
        if not np.all(np.isfinite(t)):
            raise ConfigError(f"Crowd.positions_at: t must be finite, got {t!r}")
        return self.positions + self.velocities * t[..., None, None]


def generate_crowd(
    config: CrowdConfig,
    rng: np.random.Generator,
    fov_radius: float = 4.0,
    robot_position: tuple[float, float] | Sequence[float] = (0.0, 0.0),
) -> Crowd:
    """Draw the paper's crowd scenario (§VII-A) from ``rng``.

    Positions are uniform over ``config.area_x`` x ``config.area_y``, one person at a time; a draw
    is rejected while its centre is within ``fov_radius`` [m] of ``robot_position`` (inside the
    field of view at t = 0) or, unless ``config.allow_overlap``, while its disc overlaps an already
    placed person (centres closer than two radii). Velocities: x = ``config.velocity_x``, y uniform
    in ``config.velocity_y``; they are drawn after all positions. ``config.max_attempts`` bounds the
    total number of position draws; exceeding it raises a ConfigError (the area is too crowded).
    The draw order is fixed, so one seed gives the same crowd everywhere.
    """
    if not isinstance(config, CrowdConfig):
        raise ConfigError(f"config must be a CrowdConfig, got {type(config).__name__}")
    rng = check_generator("generate_crowd rng", rng)
    fov = check_positive("generate_crowd fov_radius", fov_radius)
    origin = np.array(check_pair("generate_crowd robot_position", robot_position))
    (x0, x1), (y0, y1) = config.area_x, config.area_y
    z = config.size
    radius = config.person_radius
    placed = np.empty((z, 2))
    count = 0
    attempts = 0
    min_gap_sq = (2.0 * radius) ** 2
    fov_sq = fov * fov
    while count < z:
        if attempts >= config.max_attempts:
            raise ConfigError(
                f"generate_crowd placed only {count} of {z} people in {config.max_attempts} draws "
                f"(CrowdConfig.max_attempts): the area {config.area_x} x {config.area_y} is too small "
                "for this many non-overlapping people outside the field of view; enlarge the area, "
                "reduce CrowdConfig.size, set allow_overlap=True or raise max_attempts"
            )
        attempts += 1
        candidate = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if float(np.sum((candidate - origin) ** 2)) <= fov_sq:
            continue
        if not config.allow_overlap and count:
            if float(np.min(np.sum((placed[:count] - candidate) ** 2, axis=1))) < min_gap_sq:
                continue
        placed[count] = candidate
        count += 1
    velocities = np.empty((z, 2))
    velocities[:, 0] = check_finite("CrowdConfig.velocity_x", config.velocity_x)
    velocities[:, 1] = rng.uniform(config.velocity_y[0], config.velocity_y[1], size=z)
    return Crowd(placed, velocities, radius)
