"""Single-threaded numerical libraries in worker processes.

A pool of worker processes that already uses every core (the evaluation harness, the RL
trainer's vectorised environments) gains nothing from BLAS or OpenMP threads inside each worker:
they only compete with the other workers, and an idle OpenBLAS thread spins before it sleeps. The
libraries read their thread counts from the environment when they load, so the variables must
be set before a worker starts: :func:`single_threaded_children` sets them in this process's
environment (unless already set) for the processes started inside the ``with`` block, and
restores them after.

The env's results do not depend on it: an MPC_TTD episode trace hashes the same with
``OPENBLAS_NUM_THREADS=1`` and without, and ``bench/train_steps.py`` trains on the same
episodes either way. On a quiet 2-core machine training runs at the same speed; under load, one
env process made 1.05-1.16x more steps/s single-threaded (docs/agents.md).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator

__all__ = ["SINGLE_THREAD_ENV", "single_threaded_children"]

#: The variables that keep a process's numerical libraries single-threaded.
SINGLE_THREAD_ENV: dict[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


@contextlib.contextmanager
def single_threaded_children() -> Iterator[None]:
    """Processes started inside this block get single-threaded numerical libraries (a variable
    the user has set is kept); this process's own libraries, already loaded, are unaffected."""
    saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
    for k, v in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(k, v)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
