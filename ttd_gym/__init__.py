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


def _register_envs() -> None:
    """Register ``ttd_gym/CrowdWalk-v0`` (and its bare alias ``CrowdWalk-v0``, the id that
    ``gymnasium.make("ttd_gym:CrowdWalk-v0")`` looks up after importing this package), and the
    training env ``ttd_gym/CrowdWalkGrid-v0`` (:class:`agents.grid.GridCrowdWalkEnv`: a random
    condition of the evaluation grid and a training crowd every episode).

    The entry points are lazy strings, so registering imports neither the environments nor their
    controllers. No ``max_episode_steps``: the environment truncates itself at ``max_time``.
    """
    from gymnasium.envs.registration import register, registry

    for env_id in ("ttd_gym/CrowdWalk-v0", "CrowdWalk-v0"):
        if env_id not in registry:
            register(id=env_id, entry_point="ttd_gym.envs.crowd_walk:CrowdWalkEnv")
    for env_id in ("ttd_gym/CrowdWalkGrid-v0", "CrowdWalkGrid-v0"):
        if env_id not in registry:
            register(id=env_id, entry_point="agents.grid:GridCrowdWalkEnv")


_register_envs()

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
