"""Random hierarchies shaped like the MPC's, for tests and benchmarks.

:func:`mpc_like` builds: level 0 = two-sided box rows around a point ``x_f`` plus two equalities
(feasible, or slightly infeasible with probability ``p_infeasible``); 16 levels of one-sided rows
``a x <= u``, some satisfied at ``x_f`` and some not; last level = weighted equalities of every
variable ``x = x_ref``. Row norms span two decades so that row normalisation would show.
"""

from __future__ import annotations

import numpy as np

from .problem import Level, LexProblem

__all__ = ["mpc_like"]


def mpc_like(rng: np.random.Generator, n: int | None = None, m_total: int | None = None,
             n_levels: int = 18, p_infeasible: float = 0.2) -> LexProblem:
    """Draw one random MPC-like hierarchy.

    Parameters
    ----------
    rng : numpy.random.Generator
        Source of randomness.
    n : int, optional
        Number of variables (default: uniform in 40..70).
    m_total : int, optional
        Total number of rows (default: uniform in 100..500, at least ``n + 2 + 3 (n_levels - 2)``).
    n_levels : int, default 18
        Number of levels (>= 3).
    p_infeasible : float, default 0.2
        Probability that level 0 cannot be met exactly.

    Returns
    -------
    LexProblem
    """
    n = int(rng.integers(40, 71)) if n is None else n
    n_mid = n_levels - 2
    m_min = n + 2 + 2 * n + 3 * n_mid
    m_total = int(rng.integers(100, 501)) if m_total is None else m_total
    m_total = max(m_total, m_min)
    x_f = rng.normal(size=n)

    def rows(m: int) -> np.ndarray:
        a = rng.normal(size=(m, n)) * (rng.random((m, n)) < 0.3)  # sparse-ish, like MPC rows
        a[np.arange(m), rng.integers(0, n, m)] += 1.0  # no zero row
        return a * 10.0 ** rng.uniform(-1, 1, size=(m, 1))

    levels = []
    # level 0: box rows on every variable (two-sided) + 2 equalities
    a_box = np.eye(n) * 10.0 ** rng.uniform(-0.5, 0.5, size=(n, 1))
    a_box = np.vstack([a_box, rows(n)])
    half = rng.uniform(0.5, 2.0, size=2 * n)
    c = a_box @ x_f
    a_eq = rows(2)
    b_eq = a_eq @ x_f
    if rng.random() < p_infeasible:  # one more equality contradicting the first
        a_eq = np.vstack([a_eq, a_eq[0]])
        b_eq = np.append(b_eq, b_eq[0] + rng.uniform(0.1, 1.0))
    levels.append(Level(np.vstack([a_box, a_eq]), np.concatenate([c - half, b_eq]),
                        np.concatenate([c + half, b_eq]), name="box+eq"))
    # middle levels: one-sided rows, random sizes summing to the rest
    m_rest = m_total - (2 * n + len(b_eq)) - n
    cuts = np.sort(rng.choice(np.arange(1, m_rest), size=n_mid - 1, replace=False))
    sizes = np.diff(np.concatenate([[0], cuts, [m_rest]]))
    for k, mk in enumerate(sizes):
        a = rows(int(mk))
        margin = rng.normal(0.0, 1.0, size=int(mk)) * np.linalg.norm(a, axis=1)
        levels.append(Level.inequality(a, a @ x_f + margin, name=f"ineq{k + 1}"))
    # last level: weighted equalities of every variable
    levels.append(Level.equality(np.eye(n), rng.normal(size=n) * 2.0,
                                 weights=10.0 ** rng.uniform(-1, 1, size=n), name="track"))
    return LexProblem(tuple(levels))
