"""Baselines: the lexicographic least-squares solver and the paper's MPC strategies."""
