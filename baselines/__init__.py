"""Baselines: the lexicographic least-squares solver and the paper's MPC strategies.

* :mod:`baselines.lexls`: lexicographic (hierarchical) least squares, DAQP and a reference cascade.
* :mod:`baselines.mpc`: the walking MPC's model, hierarchies and receding-horizon controller.
* :mod:`baselines.strategies`: ``mpc_ps()`` and ``mpc_ttd()``, the controllers the environment runs.
* :func:`make` / :func:`names`: the two baselines as policies with SB3's ``predict`` protocol.
"""

from baselines.policies import MPCPolicy, make, names

__all__ = ["MPCPolicy", "make", "names"]
