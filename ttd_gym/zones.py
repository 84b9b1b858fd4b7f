"""Danger zones (paper eq. 10-12).

The danger zone of person ``i`` perceived at time ``t_i`` is, ``t`` seconds later,
``ball(centre_i + velocity_i t, radius_i + growth_i t)``: the estimated position moved with the
estimated velocity, of radius ``R_person + |z~|`` growing at ``|z~dot|``. The crowd's zone is their
union. :class:`DangerZones` holds all zones perceived at one instant (possibly none).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ttd_gym.validation import check_array, check_finite

__all__ = ["DangerZones"]


@dataclass(frozen=True, eq=False)
class DangerZones:
    """The zones of the people perceived at ``time``; arrays have one row per perceived person."""

    time: float  # [s] perception instant t_i
    centres: np.ndarray  # [m] (P, 2) estimated positions at t_i
    velocities: np.ndarray  # [m/s] (P, 2) estimated velocities
    radii: np.ndarray  # [m] (P,) R_person + |z~| at t_i
    growth: np.ndarray  # [m/s] (P,) |z~dot|, rate at which the radius grows
    ids: np.ndarray  # (P,) int, index of each person in the crowd

    def __post_init__(self) -> None:
        check_finite("DangerZones.time", self.time)
        centres = check_array("DangerZones.centres", self.centres, (None, 2))
        p = centres.shape[0]
        arrays = {
            "centres": centres,
            "velocities": check_array("DangerZones.velocities", self.velocities, (p, 2)),
            "radii": check_array("DangerZones.radii", self.radii, (p,)),
            "growth": check_array("DangerZones.growth", self.growth, (p,)),
        }
        ids = np.asarray(self.ids, dtype=np.int64).reshape(-1)
        if ids.shape != (p,):
            from ttd_gym.errors import ConfigError

            raise ConfigError(f"DangerZones.ids must have shape ({p},), got {ids.shape}")
        arrays["ids"] = ids
        for name, value in arrays.items():
            value.setflags(write=False)
            object.__setattr__(self, name, value)

    @classmethod
    def trusted(cls, time: float, centres: np.ndarray, velocities: np.ndarray, radii: np.ndarray,
                growth: np.ndarray, ids: np.ndarray) -> DangerZones:
        """Zones from arrays their caller guarantees valid (finite float64 of the shapes above,
        ``ids`` int64; what :func:`~ttd_gym.perception.perceive_people` computes from checked
        inputs): no copy, no check; the arrays are made read-only. The same zones as the
        validating constructor (tests/test_perception.py)."""
        centres.setflags(write=False)
        velocities.setflags(write=False)
        radii.setflags(write=False)
        growth.setflags(write=False)
        ids.setflags(write=False)
        zones = object.__new__(cls)
        # the fields set at once (what the frozen dataclass's object.__setattr__ does one by one)
        zones.__dict__.update(time=time, centres=centres, velocities=velocities, radii=radii, growth=growth, ids=ids)
        return zones

    @classmethod
    def empty(cls, time: float) -> DangerZones:
        """No person perceived."""
        return cls(time, np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0, int))

    def __len__(self) -> int:
        return int(self.centres.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, DangerZones):
            return NotImplemented
        return self.time == other.time and all(
            np.array_equal(getattr(self, n), getattr(other, n))
            for n in ("centres", "velocities", "radii", "growth", "ids")
        )

    def at(self, t: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Centres (…, P, 2) and radii (…, P) of the zones at absolute time(s) ``t >= time``."""
        dt = np.asarray(t, dtype=np.float64)[..., None] - self.time
        centres = self.centres + self.velocities * dt[..., None]
        radii = self.radii + self.growth * dt
        return centres, radii
