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


def warm_up() -> float:
    """Compile (or load from numba's cache) every kernel an MPC episode runs: the default
    ``activeset`` solver, the MPC's collision rows and the env's geometry; returns the seconds it
    took. A parent process calls it before starting workers, so that on a fresh installation
    they load the cache instead of each compiling."""
    from baselines.lexls.activeset_ import warm_up as warm_up_solver
    from baselines.mpc._build_kernel import warm_up as warm_up_build
    from ttd_gym.geometry import warm_up as warm_up_geometry

    return warm_up_solver() + warm_up_build() + warm_up_geometry()
