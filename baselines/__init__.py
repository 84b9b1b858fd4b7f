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

__all__ = ["MPCPolicy", "Strategy", "make", "names", "register_strategy", "strategy"]
