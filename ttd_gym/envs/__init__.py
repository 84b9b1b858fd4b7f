"""Gymnasium environments of ttd-gym.

``import ttd_gym`` registers them (see :mod:`ttd_gym`); the classes are importable from here.
"""

from __future__ import annotations

from ttd_gym.envs.crowd_walk import OBSERVATION_FIELDS, CrowdWalkEnv, WallTime

__all__ = ["CrowdWalkEnv", "OBSERVATION_FIELDS", "WallTime"]
