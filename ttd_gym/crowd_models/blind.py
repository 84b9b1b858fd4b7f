"""``blind``: the paper's crowd (§III). People walk at constant velocity and never react."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ttd_gym.crowd import Crowd
from ttd_gym.crowd_models.base import CrowdModelConfig, PeopleMotion
from ttd_gym.errors import ConfigError
from ttd_gym.robot.lipm import LIPMTrajectory

__all__ = ["BlindConfig", "BlindCrowd"]


@dataclass(frozen=True)
class BlindConfig(CrowdModelConfig):
    """The blind crowd has no parameters."""

    name: ClassVar[str] = "blind"


class BlindCrowd:
    """Person ``j`` is at ``positions[j] + velocities[j] t`` whatever the robot does.

    The arithmetic is the crowd's own (one piece referred to ``t = 0``), so episodes are bit for bit
    those of the code before crowd models existed.
    """

    name = "blind"
    Config = BlindConfig

    def __init__(self, config: BlindConfig | None = None) -> None:
        self.config = BlindConfig() if config is None else config
        if not isinstance(self.config, BlindConfig):
            raise ConfigError(f"crowd model 'blind' needs a BlindConfig, got {config!r}")
        self._crowd: Crowd | None = None
        self._time = 0.0

    def reset(self, crowd: Crowd, robot_radius: float = 0.5) -> None:
        if not isinstance(crowd, Crowd):
            raise ConfigError(f"blind.reset: crowd must be a Crowd, got {type(crowd).__name__}")
        self._crowd = crowd
        self._time = 0.0

    def _require(self) -> Crowd:
        if self._crowd is None:
            raise ConfigError("crowd model 'blind' used before reset()")
        return self._crowd

    def advance(self, robot: LIPMTrajectory, start: float, end: float) -> PeopleMotion:
        crowd = self._require()
        self._time = end
        return PeopleMotion(
            np.array([start, end], dtype=np.float64),
            np.zeros(1),
            crowd.positions[None],
            crowd.velocities[None],
            crowd.radius,
        )

    @property
    def time(self) -> float:
        return self._time

    @property
    def positions(self) -> np.ndarray:
        crowd = self._require()
        return crowd.positions + crowd.velocities * self._time

    @property
    def velocities(self) -> np.ndarray:
        return self._require().velocities
