"""RL on top of the MPC: PPO, SAC, RecurrentPPO or a Lagrangian PPO choosing the MPC's reference adjustment.

* :func:`train` (:mod:`agents.training`): train and save ``DIR/model.zip`` + ``DIR/model.json``,
  on one crowd condition or across the grid (:mod:`agents.grid`); :func:`resume` a killed run;
* :func:`load` (:mod:`agents.policy`): a saved model as a :class:`LearnedPolicy` with the
  ``predict(observation, state, episode_start, deterministic)`` protocol of the harness;
* :mod:`agents.layout`: the observation layout (fields, shape, id) checked at load time;
* :mod:`agents.seeds`: validation- and training-crowd seeds, disjoint from :func:`evaluation.scenarios.paper_grid`;
* :mod:`agents.lagrangian`: ``LagrangianPPO``, the constrained variant on ``info["cost"]``;
* :mod:`agents.checkpoints`: resumable, atomically written checkpoints;
* :mod:`agents.cli`: the ``ttd-gym train`` subcommand.

Only this package imports torch and stable-baselines3, and only when training or loading
(``import agents`` alone imports neither).
"""

from __future__ import annotations

from typing import Any

from agents.errors import AgentError, ModelLoadError, ModelMismatchError, ResumeError
from agents.layout import ObservationLayout, observation_layout
from agents.policy import LearnedPolicy, load, read_metadata
from agents.seeds import validation_seeds

__all__ = [
    "AgentError",
    "LearnedPolicy",
    "ModelLoadError",
    "ModelMismatchError",
    "ResumeError",
    "resume",
    "ObservationLayout",
    "TrainedPolicy",
    "load",
    "observation_layout",
    "read_metadata",
    "train",
    "validation_seeds",
]


def train(*args: Any, **kwargs: Any) -> Any:
    """Train a policy; see :func:`agents.training.train` (imports torch on first call)."""
    from agents.training import train as _train

    return _train(*args, **kwargs)


def resume(*args: Any, **kwargs: Any) -> Any:
    """Resume a killed or stopped run; see :func:`agents.training.resume`."""
    from agents.training import resume as _resume

    return _resume(*args, **kwargs)


def __getattr__(name: str) -> Any:
    if name == "TrainedPolicy":
        from agents.training import TrainedPolicy

        return TrainedPolicy
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
