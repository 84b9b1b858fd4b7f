"""Baselines: the lexicographic least-squares solver and the MPC strategies.

* :mod:`baselines.lexls`: lexicographic (hierarchical) least squares, DAQP and a reference cascade.
* :mod:`baselines.mpc`: the walking MPC's model (one method per block), hierarchies and
  receding-horizon controller.
* :mod:`baselines.registry`: the strategies by name (:class:`Strategy`: hierarchy, description,
  model options), the one source of the names below and of the environment's ``controller=``.
* :mod:`baselines.strategies`: ``mpc_ps()``, ``mpc_ttd()``, ... as controllers.
* :func:`make` / :func:`names`: the strategies as policies with SB3's ``predict`` protocol.
"""

from baselines.policies import MPCPolicy, make, names
from baselines.registry import Strategy, register_strategy, strategy

__all__ = ["MPCPolicy", "Strategy", "make", "names", "register_strategy", "strategy", "warm_up"]


def warm_up(parallel: bool = False) -> float:
    """Compile (or load from numba's cache) every kernel an MPC episode runs: the default
    ``activeset`` solver, its merged QP's call of quadprog, the MPC's collision rows and the env's
    geometry; returns the seconds it took. A parent process calls it before starting workers, so
    that on a fresh installation they load the cache instead of each compiling.

    With ``parallel``, where the solver has no cache yet (a fresh installation: it takes ~39 s of
    the ~47 s), a second Python process compiles it while this one compiles the rest, and this one
    then loads what it wrote (on 2 cores ~34 s instead of ~47 s). Where that process cannot
    start, fails or runs past 10 min, this one compiles the solver itself. The evaluation
    harness, which starts worker processes anyway, uses it."""
    import subprocess
    import time

    from baselines.lexls._quadprog_kernel import warm_up as warm_up_merged
    from baselines.lexls.activeset_ import warm_up as warm_up_solver
    from baselines.mpc._build_kernel import warm_up as warm_up_build
    from ttd_gym.geometry import warm_up as warm_up_geometry

    t0 = time.perf_counter()
    child = _start_solver_compile() if parallel and not _solver_cached() else None
    warm_up_build()
    warm_up_geometry()
    warm_up_merged()
    if child is not None:
        try:
            child.wait(timeout=600)  # (~40 s; a process that hangs is given up, below)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        except BaseException:  # interrupted: do not leave it compiling
            child.kill()
            raise
    warm_up_solver()  # loads the cache the second process wrote (or compiles)
    return time.perf_counter() - t0


def _solver_cached() -> bool:
    """Whether numba's cache index of the ``activeset`` solver exists (True where that cannot be
    told: then no second process is started)."""
    import os

    from baselines.lexls import activeset_

    try:
        return bool(os.path.exists(activeset_._compiled().solve._cache._cache_file._index_path))
    except Exception:  # numba's cache internals differ, or numba is missing (the solver says so)
        return True


def _start_solver_compile():
    """A second Python process compiling the ``activeset`` solver into numba's cache, or None."""
    import os
    import subprocess
    import sys

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env = dict(os.environ)
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    try:
        return subprocess.Popen(
            [sys.executable, "-c", "from baselines.lexls.activeset_ import warm_up; warm_up()"],
            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    except OSError:
        return None
