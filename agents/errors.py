"""Errors raised by :mod:`agents`; all derive from :class:`ttd_gym.errors.TTDGymError`."""

from __future__ import annotations

from ttd_gym.errors import ConfigError, TTDGymError

__all__ = ["AgentError", "ModelLoadError", "ModelMismatchError", "ResumeError"]


class AgentError(TTDGymError):
    """Root of the errors of :mod:`agents`."""


class ModelLoadError(AgentError, OSError):
    """A saved model or its metadata is missing, unreadable or corrupt."""


class ModelMismatchError(AgentError, ValueError):
    """A saved model does not fit the environment it is asked to run in.

    Raised when the model's observation layout (shape, layout id, fields) differs from the
    environment's, or when an observation of another shape reaches :meth:`LearnedPolicy.predict`.
    The message names both layouts.
    """


class ResumeError(AgentError, ConfigError):
    """A run cannot be resumed: the directory is not a training run, has no checkpoint, is
    complete, or the settings given differ from the run's (the message names the setting, the
    recorded value and the given one). A :class:`~ttd_gym.errors.ConfigError`, so ``ttd-gym train
    --resume`` exits with status 2."""
