"""The validated, frozen configuration of ``CrowdWalk-v0`` (everything but the controller object).

:meth:`EnvConfig.from_arguments` turns the environment's flat keyword arguments into it; every
invalid argument raises :class:`~ttd_gym.errors.ConfigError` naming it. Variants by
:func:`dataclasses.replace` (which re-validates).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ttd_gym.config import PRESETS, CrowdConfig, Discretisation, PerceptionConfig, RobotConfig
from ttd_gym.config import preset as resolve_preset
from ttd_gym.crowd_models import CrowdModelConfig, crowd_model_config
from ttd_gym.crowd_models.blind import BlindConfig
from ttd_gym.errors import ConfigError
from ttd_gym.validation import (
    check_choice,
    check_finite,
    check_int,
    check_nonnegative,
    check_pair,
    check_positive,
    unknown_key_error,
)
from ttd_gym.world import WorldConfig

__all__ = ["EnvConfig", "REWARD_WEIGHTS", "MAX_OBSERVED_ZONES"]

#: Largest accepted number of zone slots in the observation (16 + 7 K floats): a larger K only
#: builds a huge observation (a 70-million-entry one was accepted before the bound).
MAX_OBSERVED_ZONES = 256

#: Default reward weights (see the environment's docstring).
REWARD_WEIGHTS: dict[str, float] = {"progress": 1.0, "collision": 10.0, "ttd": 0.1, "action": 0.05}
_MIN_PROGRESS_SPEED = 0.1  # [m/s] floor of the progress normaliser


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of one ``CrowdWalk-v0`` environment (units in the comments)."""

    discretisation: Discretisation = field(default_factory=lambda: PRESETS["fine"])
    robot: RobotConfig = field(default_factory=RobotConfig)
    crowd: CrowdConfig = field(default_factory=CrowdConfig)
    perception: PerceptionConfig = field(default_factory=PerceptionConfig)
    crowd_model: CrowdModelConfig = field(default_factory=BlindConfig)
    max_adjustment: float = 0.3  # [m/s] scale of the action
    reference_velocity: tuple[float, float] = (0.5, 0.0)  # [m/s] nominal reference
    max_time: float = 20.0  # [s] episode length
    observed_zones: int = 8  # [-] zone slots K in the observation
    continue_after_collision: bool = False
    reward_weights: tuple[tuple[str, float], ...] = tuple(REWARD_WEIGHTS.items())  # (term, weight) pairs

    def __post_init__(self) -> None:
        WorldConfig(self.robot, self.discretisation, self.crowd, self.perception, self.crowd_model)
        check_nonnegative("max_adjustment", self.max_adjustment)
        object.__setattr__(self, "reference_velocity", check_pair("reference_velocity", self.reference_velocity))
        check_positive("max_time", self.max_time)
        check_int("observed_zones", self.observed_zones, minimum=0, maximum=MAX_OBSERVED_ZONES)
        if not isinstance(self.continue_after_collision, (bool, np.bool_)):
            raise ConfigError(
                f"continue_after_collision must be True or False, got {self.continue_after_collision!r}"
            )
        object.__setattr__(self, "continue_after_collision", bool(self.continue_after_collision))
        object.__setattr__(self, "reward_weights", tuple(_reward_weights(dict(self.reward_weights)).items()))

    @classmethod
    def from_arguments(
        cls,
        preset: str | Discretisation = "fine",
        crowd_size: int | None = None,
        position_error: float = 0.0,
        velocity_error: float = 0.0,
        error_model: str = "fixed",
        max_adjustment: float = 0.3,
        reference_velocity: tuple[float, float] = (0.5, 0.0),
        max_time: float = 20.0,
        observed_zones: int = 8,
        continue_after_collision: bool = False,
        reward_weights: Mapping[str, float] | None = None,
        robot: RobotConfig | None = None,
        crowd_config: CrowdConfig | None = None,
        fov_radius: float = 4.0,
        crowd_model: str = "blind",
        crowd_params: Mapping[str, Any] | None = None,
    ) -> EnvConfig:
        """The configuration of the environment's keyword arguments (same names and meanings)."""
        if not isinstance(preset, (str, Discretisation)):
            raise ConfigError(f"preset must be one of ['fine', 'paper'] or a Discretisation, got {preset!r}")
        if robot is None:
            robot = RobotConfig()
        elif not isinstance(robot, RobotConfig):
            raise ConfigError(f"robot must be a RobotConfig or None, got {robot!r}")
        if crowd_config is None:
            crowd_config = CrowdConfig()
        elif not isinstance(crowd_config, CrowdConfig):
            raise ConfigError(f"crowd_config must be a CrowdConfig or None, got {crowd_config!r}")
        if crowd_size is not None:
            crowd_config = dataclasses.replace(crowd_config, size=check_int("crowd_size", crowd_size, minimum=0))
        perception = PerceptionConfig(
            fov_radius=check_positive("fov_radius", fov_radius),
            position_error=check_nonnegative("position_error", position_error),
            velocity_error=check_nonnegative("velocity_error", velocity_error),
            error_model=check_choice("error_model", error_model, ("fixed", "disc")),
        )
        if reward_weights is not None and not isinstance(reward_weights, Mapping):
            raise ConfigError(f"reward_weights must be a dict or None, got {reward_weights!r}")
        return cls(
            discretisation=resolve_preset(preset),
            robot=robot,
            crowd=crowd_config,
            perception=perception,
            crowd_model=crowd_model_config(crowd_model, crowd_params),
            max_adjustment=check_nonnegative("max_adjustment", max_adjustment),
            reference_velocity=check_pair("reference_velocity", reference_velocity),
            max_time=check_positive("max_time", max_time),
            observed_zones=check_int("observed_zones", observed_zones, minimum=0, maximum=MAX_OBSERVED_ZONES),
            continue_after_collision=continue_after_collision,
            reward_weights=tuple(_reward_weights(reward_weights).items()),
        )

    # --- derived -------------------------------------------------------------------------------
    @property
    def world(self) -> WorldConfig:
        """The world this environment simulates."""
        return WorldConfig(self.robot, self.discretisation, self.crowd, self.perception, self.crowd_model)

    @property
    def weights(self) -> dict[str, float]:
        """The reward weights as a dict."""
        return dict(self.reward_weights)

    @property
    def period(self) -> float:
        """Sampling period T [s]."""
        return self.discretisation.period

    @property
    def horizon_time(self) -> float:
        """MPC horizon N T [s]."""
        return self.discretisation.horizon_time

    @property
    def max_steps(self) -> int:
        """Steps before truncation, ``ceil(max_time / T)``."""
        return max(1, math.ceil(self.max_time / self.period - 1e-9))

    @property
    def progress_scale(self) -> float:
        """``max(|reference_velocity|, 0.1) T`` [m], the normaliser of the progress reward."""
        return max(float(np.linalg.norm(self.reference_velocity)), _MIN_PROGRESS_SPEED) * self.period


def _reward_weights(weights: Mapping[str, float] | None) -> dict[str, float]:
    """The default weights updated by ``weights``; unknown keys raise with a suggestion."""
    merged = dict(REWARD_WEIGHTS)
    if weights is None:
        return merged
    if not isinstance(weights, Mapping):
        raise ConfigError(f"reward_weights must be a dict or None, got {weights!r}")
    for key, value in weights.items():
        if key not in REWARD_WEIGHTS:
            raise unknown_key_error("reward_weights key", str(key), REWARD_WEIGHTS)
        merged[key] = check_finite(f"reward_weights[{key!r}]", value)
    return merged
