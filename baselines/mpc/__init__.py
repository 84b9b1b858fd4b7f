"""The lexicographic walking MPC: prediction model, hierarchies and the receding-horizon controller."""

from baselines.mpc.controller import MPCController
from baselines.mpc.hierarchy import Hierarchy, passive_safety, time_to_danger
from baselines.mpc.model import Block, Layout, MPCModel

__all__ = [
    "MPCController",
    "Hierarchy",
    "passive_safety",
    "time_to_danger",
    "Block",
    "Layout",
    "MPCModel",
]
