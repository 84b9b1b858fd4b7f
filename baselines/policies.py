"""The built-in policies: the registered MPC strategies (:mod:`baselines.registry`), by name.

A policy meets :class:`ttd_gym.policy.Policy` (stable-baselines3's ``PolicyPredictor`` protocol,
``predict(observation, state, episode_start, deterministic) -> (action, state)``) so the evaluation
harness treats built-in and learned policies alike. The MPC is the robot's walking controller and
runs inside the environment; a policy only chooses the reference-velocity adjustment, which is
zero for the baselines. ``policy.controller`` names the controller the environment must run.
"""

from __future__ import annotations

import difflib
from typing import Any

import numpy as np

from baselines.registry import strategy, strategy_names
from ttd_gym.errors import ConfigError

__all__ = ["MPCPolicy", "make", "names"]


class MPCPolicy:
    """A baseline: the plain MPC strategy ``controller``, with a zero reference adjustment."""

    action_shape = (2,)

    def __init__(self, name: str) -> None:
        self.name = name
        self.controller = name
        self.preset: str | None = None
        self.description = strategy(name).description

    def __repr__(self) -> str:
        return f"MPCPolicy({self.name!r})"

    def reset(self, seed: int | None = None) -> None:
        """Nothing to reset (the baselines are deterministic)."""

    def predict(
        self,
        observation: np.ndarray | dict[str, Any],
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, Any]:
        """The zero action (one row per observation when given a batch)."""
        obs = np.asarray(observation)
        if obs.ndim >= 2:
            return np.zeros((obs.shape[0], 2), dtype=np.float32), state
        return np.zeros(2, dtype=np.float32), state


def names() -> list[str]:
    """Names of the built-in policies: the registered strategies."""
    return strategy_names()


def make(name: str) -> MPCPolicy:
    """The built-in policy ``name`` (see :func:`names`); an unknown name raises ConfigError."""
    if not isinstance(name, str) or name not in names():
        close = difflib.get_close_matches(str(name), names(), n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"unknown policy {name!r}{hint} (known: {', '.join(names())})")
    return MPCPolicy(name)
