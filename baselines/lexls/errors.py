"""Exceptions raised by the lexicographic least-squares solver.

All derive from :class:`LexError`, the solver's own root (``baselines.lexls`` depends on numpy and
its QP libraries only, not on ``ttd_gym``), so that callers can catch every solver error at once. :class:`ProblemError` and :class:`BackendNotFound` are also
``ValueError``\\ s (bad input); :class:`SolverError` is also a ``RuntimeError`` (a backend failed).
"""

from __future__ import annotations

__all__ = ["LexError", "ProblemError", "SolverError", "BackendNotFound"]


class LexError(Exception):
    """Root of every exception raised on purpose by :mod:`baselines.lexls`."""


class ProblemError(LexError, ValueError):
    """A malformed problem or option; the message names the level, the row and the value."""


class SolverError(LexError, RuntimeError):
    """A backend failed (bad exit flag, iteration cap, foreign exception); no ``x`` is returned."""


class BackendNotFound(LexError, ValueError):
    """The requested backend name is unknown; the message lists the backends and a close match."""
