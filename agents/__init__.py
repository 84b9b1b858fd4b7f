"""RL on top of the MPC: stable-baselines3 PPO / SAC choosing the MPC's reference adjustment.

* :func:`train` (:mod:`agents.training`): train and save ``DIR/model.zip`` + ``DIR/model.json``;
* :func:`load` (:mod:`agents.policy`): a saved model as a :class:`LearnedPolicy` with the
  ``predict(observation, state, episode_start, deterministic)`` protocol of the harness;
* :mod:`agents.layout`: the observation layout (fields, shape, id) checked at load time;
* :mod:`agents.seeds`: validation-crowd seeds, disjoint from :func:`evaluation.scenarios.paper_grid`;
* :mod:`agents.cli`: the ``ttd-gym train`` subcommand.

Only this package imports torch and stable-baselines3, and only when training or loading
(``import agents`` alone imports neither).
"""

from __future__ import annotations

from typing import Any

from agents.errors import AgentError, ModelLoadError, ModelMismatchError
from agents.layout import ObservationLayout, observation_layout
from agents.policy import LearnedPolicy, load, read_metadata
from agents.seeds import validation_seeds

__all__ = [
    "AgentError",
    "LearnedPolicy",
    "ModelLoadError",
    "ModelMismatchError",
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


def __getattr__(name: str) -> Any:
    if name == "TrainedPolicy":
        from agents.training import TrainedPolicy

        return TrainedPolicy
    raise AttributeError(f"module 'agents' has no attribute {name!r}")
