"""ttd-gym: a LIPM biped walking through a blind crowd, Time to Danger and Passive Safety.

``import ttd_gym`` registers the Gymnasium environment ``ttd_gym/CrowdWalk-v0``.
"""

from __future__ import annotations

from ttd_gym.config import (
    PRESETS,
    CrowdConfig,
    Discretisation,
    PerceptionConfig,
    RobotConfig,
    preset,
    preset_names,
)
from ttd_gym.errors import ConfigError, SimulationError, TTDGymError

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "PRESETS",
    "CrowdConfig",
    "Discretisation",
    "PerceptionConfig",
    "RobotConfig",
    "preset",
    "preset_names",
    "ConfigError",
    "SimulationError",
    "TTDGymError",
]
