"""Errors raised by :mod:`evaluation`; all derive from :class:`ttd_gym.errors.TTDGymError`.

The command line maps :class:`~ttd_gym.errors.ConfigError` (bad arguments) to exit status 2 and
every other :class:`~ttd_gym.errors.TTDGymError` to exit status 1, each with a one-line message.
"""

from __future__ import annotations

from ttd_gym.errors import TTDGymError

__all__ = ["CorruptResultsError", "EvaluationError", "RunLockedError", "StorageError", "WorkerDiedError"]


class EvaluationError(TTDGymError):
    """Root of the errors of :mod:`evaluation`."""


class StorageError(EvaluationError, OSError):
    """Reading or writing an evaluation directory failed (disk full, read-only, not a directory).

    The message names the path and the operating system's reason. Rows written before the failure
    are kept; a rerun of the same command resumes.
    """


class CorruptResultsError(EvaluationError, ValueError):
    """A line of ``episodes.csv`` is not a valid row: the message names the file, line and column.

    The file is left untouched; ``ttd-gym repair DIR`` (:func:`evaluation.results.drop_bad_lines`)
    moves the bad lines to ``episodes.rejected.csv``.
    """


class RunLockedError(EvaluationError):
    """Another process is evaluating into the same output directory (the message names it)."""


class WorkerDiedError(EvaluationError, RuntimeError):
    """A worker process died (killed, out of memory, a crash in native code) during an episode.

    Every episode running at that moment is reported with this error, since which one caused it is
    unknown; none of them is recorded and a rerun retries them.
    """
