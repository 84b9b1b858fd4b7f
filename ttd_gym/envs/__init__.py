"""Gymnasium environments of ttd-gym.

``import ttd_gym`` registers them (see :mod:`ttd_gym`); the classes are importable from here.
"""

from __future__ import annotations

from ttd_gym.envs.crowd_walk import OBSERVATION_FIELDS, CrowdWalkEnv
from ttd_gym.envs.env_config import EnvConfig
from ttd_gym.envs.observation import OBSERVATION_TABLE, ZONE_FIELDS, ZONE_TABLE

__all__ = ["CrowdWalkEnv", "EnvConfig", "OBSERVATION_FIELDS", "OBSERVATION_TABLE", "ZONE_FIELDS", "ZONE_TABLE"]
