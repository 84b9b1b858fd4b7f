"""The package's exception hierarchy.

Every error raised on purpose by ``ttd_gym``, ``baselines``, ``agents`` and ``evaluation`` derives
from :class:`TTDGymError`, so that ``except ttd_gym.TTDGymError`` catches all of them and nothing
else. Configuration errors are also ``ValueError``\\ s so that generic code that expects a
``ValueError`` for bad input keeps working.
"""

from __future__ import annotations

__all__ = ["TTDGymError", "ConfigError", "SimulationError"]


class TTDGymError(Exception):
    """Root of every exception raised on purpose by this project."""


class ConfigError(TTDGymError, ValueError):
    """A configuration value, keyword argument or input is invalid.

    The message names the field, the value received and what is allowed.
    """


class SimulationError(TTDGymError, RuntimeError):
    """The simulation reached a state it cannot continue from (e.g. a diverging robot)."""
